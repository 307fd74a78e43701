"""`prefnav bench state`: its pieces against known answers, and the smoke preset end to end."""

import json

import numpy as np

from prefnav.bench.state import CANDIDATES, TARGET_ANGLES_DEG, probe, sample_poses, scores
from prefnav.cli import main


def test_poses_lie_on_the_lanes_and_clear_of_kerbs():
    from prefnav.sim.town import footprint_blocked, footprint_offsets
    from prefnav.sim.town10hd import load_town10hd
    from prefnav.sim.vehicle import VehicleParams

    town, footprint = load_town10hd(), footprint_offsets(VehicleParams())
    poses = sample_poses(town, 50, np.random.default_rng(1), footprint)
    assert poses.shape == (50, 3)
    assert not any(footprint_blocked(town.blocked, town.mpp, x, y, yaw, footprint) for x, y, yaw in poses)
    again = sample_poses(town, 50, np.random.default_rng(1), footprint)
    np.testing.assert_array_equal(poses, again)


def test_the_probe_recovers_a_target_the_features_hold_and_not_one_they_do_not():
    rng = np.random.default_rng(0)
    feats = rng.random((600, 4)).astype(np.float32)
    held = 40 * feats[:, :2]  # two targets the features determine, one they do not
    noise = 40 * rng.random((600, 1))
    targets = np.concatenate([held, noise], axis=1)
    pred = probe(feats, targets, 480, epochs=60, seed=0)
    r2 = 1 - ((pred - targets[480:]) ** 2).sum(0) / ((targets[480:] - targets[480:].mean(0)) ** 2).sum(0)
    assert r2[0] > 0.9 and r2[1] > 0.9 and r2[2] < 0.2


def test_scores_split_ahead_and_sides():
    true = np.tile(np.arange(10, dtype=float)[:, None], (1, len(TARGET_ANGLES_DEG))) + np.arange(
        len(TARGET_ANGLES_DEG))
    s = scores(true.copy(), true, np.arange(10) < 3)
    assert s["r2_ahead"] == 1.0 and s["r2_sides"] == 1.0 and s["mae_m"] == 0.0 and s["mae_junction_m"] == 0.0


def test_bench_state_smoke(tmp_path, capsys):
    out = tmp_path / "state"
    assert main(["bench", "state", "--preset", "smoke", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert [r["state"] for r in summary["rows"]] == [c.name for c in CANDIDATES]
    assert summary["config"]["poses"] == 300 and (out / "results.csv").is_file()
    for row in summary["rows"]:
        assert len(row["r2"]) == len(TARGET_ANGLES_DEG) and row["mae_m"] >= 0
    assert "R² ahead" in printed and CANDIDATES[-1].name[:20] in printed
