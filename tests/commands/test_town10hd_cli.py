"""`--sim town10hd`: CARLA's Town10HD, embedded, through generate, the page's media, train, evaluate, experiment."""

import json

import numpy as np
import pytest

from prefnav.cli import main
from prefnav.trajectory import TrajectorySet


@pytest.fixture(scope="module")
def town10hd_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("g10")
    assert main(["generate", "--sim", "town10hd", "--preset", "smoke", "--seed", "3", "--out", str(out)]) == 0
    return out


def test_generate_drives_on_town10hd_and_the_drives_replay(town10hd_set):
    from prefnav.sim.replay import render_trajectory_frames
    from prefnav.sim.town10hd import load_town10hd

    ts = TrajectorySet.load(town10hd_set / "trajectories.npz")
    cfg = json.loads((town10hd_set / "config.json").read_text())
    assert ts.meta["source"] == cfg["sim"] == "town10hd" and cfg["town_seed"] is None
    assert "town_seed" not in ts.meta["town_config"] and ts.meta["dt_s"] == 0.1
    spawn = load_town10hd().spawn
    for i in range(ts.n):
        assert ts.meta["start_xy"][i] == pytest.approx(spawn[ts.meta["start"][i], :2])
        assert ts.meta["goal_xy"][i] == pytest.approx(spawn[ts.meta["goal"][i], :2])
    i = int(np.argmax([ts.length(k) for k in range(ts.n)]))
    top, cam = render_trajectory_frames(ts.meta["town_config"], ts.meta["start"][i], ts.meta["goal"][i],
                                        ts.actions[ts.steps(i)], width_px=96, camera_hw=(32, 32), source="town10hd")
    assert len(top) == ts.length(i) + 1 and cam[0].shape == (32, 32, 3)
    assert (town10hd_set / "trajectories.png").stat().st_size > 1000


def test_the_page_draws_town10hd_drives_over_town10hd(town10hd_set):
    from prefnav.sim.town10hd import load_town10hd
    from prefnav.ui.media import MediaCache

    ts = TrajectorySet.load(town10hd_set / "trajectories.npz")
    cache = MediaCache(ts, None)
    info = cache.town_info()
    assert info is not None and tuple(info["extent_m"]) == pytest.approx(load_town10hd().extent_m)
    m = cache.manifest(0)
    assert m["start_m"] == pytest.approx(ts.meta["start_xy"][0], abs=0.006)
    assert "camera" in m["views"] and len(m["track"]["x_m"]) >= ts.length(0)


def test_town_seed_is_the_procedural_towns(tmp_path, capsys):
    assert main(["generate", "--sim", "town10hd", "--town-seed", "2", "--out", str(tmp_path / "x")]) == 2
    assert "fixed map" in capsys.readouterr().err


def test_train_and_evaluate_on_town10hd(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--sim", "town10hd", "--weights", "navigator", "--preset", "smoke", "--steps", "80",
                 "--out", str(out)]) == 0
    record = json.loads((out / "config.json").read_text())
    assert "make_town10hd" in json.dumps(record) and "blocks" not in json.dumps(record["train"])
    assert main(["evaluate", "--model", str(out / "final_model.zip"), "--episodes", "2", "--out",
                 str(tmp_path / "ev")]) == 0
    ev = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert len(ev["episodes"]) == 2 and all(e["length"] >= 1 for e in ev["episodes"])


@pytest.mark.slow  # ~40 s: a VAE and four runs; the procedural town's experiment covers the same code by default
def test_experiment_on_town10hd(tmp_path):
    out = tmp_path / "ex"
    assert main(["experiment", "--sim", "town10hd", "--preset", "smoke", "--weights", "paper", "--seeds", "1",
                 "--out", str(out)]) == 0
    runs = sorted(out.glob("runs/*/seed_0/config.json"))
    assert len(runs) == 4 and all("make_town10hd" in p.read_text() for p in runs)
    assert "make_town10hd" in (out / "vae" / "config.json").read_text()  # the VAE saw Town10HD's frames
    assert (out / "table4_evaluation.md").is_file() and (out / "fig8.png").is_file()
