import csv
import json

import numpy as np
import pytest

from prefnav.cli import main
from prefnav.trajectory import synthetic_set


def test_learn_synthetic_writes_everything(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["learn", "--out", str(out), "--synthetic", "15", "--queries", "4", "--samples", "200"]) == 0
    w = json.loads((out / "weights.json").read_text())
    assert w["n_answers"] == 4 and len(w["w_scaled"]) == 6
    assert np.linalg.norm(w["w_scaled"]) == pytest.approx(1.0)
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["n_answers"]) for r in rows] == [1, 2, 3, 4]
    assert (out / "cosine.png").stat().st_size > 1000
    assert json.loads((out / "config.json").read_text())["session"]["n_queries"] == 4


def test_learn_on_saved_set_with_batches(tmp_path):
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    ts.save(tmp_path / "set.npz")
    out = tmp_path / "run"
    assert main(["learn", "--trajectories", str(tmp_path / "set.npz"), "--out", str(out), "--queries", "4",
                 "--batch-size", "2", "--batch-method", "medoids", "--belief", "metropolis", "--true-weights",
                 "hand", "--true-units", "raw"]) == 0
    assert json.loads((out / "weights.json").read_text())["belief"] == "metropolis"


@pytest.mark.parametrize("argv,msg", [
    (["--true-weights", "1,2"], "has 2 numbers"),
    (["--true-weights", "a,b"], "not a list of numbers"),
    (["--true-weights", "0,0,0,0,0,0"], "not all zero"),
    (["--trajectories", "/nonexistent.npz"], "no trajectory set"),
    (["--batch-size", "0"], "batch_size"),
    (["--resume"], "not a prefnav run folder"),
])
def test_learn_bad_input(tmp_path, capsys, argv, msg):
    out = tmp_path / "run"
    assert main(["learn", "--out", str(out), "--queries", "2"] + argv) == 2
    assert msg in capsys.readouterr().err
    assert not (out / "answers.jsonl").exists()


def test_true_weights_presets_and_units(tmp_path):
    """navigator / paper w* are unit vectors in scaled units; --true-units raw rescales by the set's feature spread."""
    from prefnav.features import NAVIGATOR_WEIGHTS, PAPER_LEARNED_WEIGHTS, unit
    from prefnav.trajectory import TrajectorySet

    phi = synthetic_set(12, 6, np.random.default_rng(1)).phi * np.array([1.0, 3.0, 1.0, 1.0, 50.0, 4000.0])
    TrajectorySet(phi=phi).save(tmp_path / "set.npz")
    studies = {}
    for spec, units in (("navigator", "scaled"), ("paper", "raw")):
        out = tmp_path / f"{spec}-{units}"
        assert main(["learn", "--trajectories", str(tmp_path / "set.npz"), "--out", str(out), "--queries", "2",
                     "--samples", "200", "--true-weights", spec, "--true-units", units]) == 0
        studies[spec] = json.loads((out / "study.json").read_text())
        assert studies[spec]["true_units"] == units
    assert np.allclose(studies["navigator"]["w_true_scaled"], unit(NAVIGATOR_WEIGHTS))
    scale = np.asarray(json.loads((tmp_path / "paper-raw" / "weights.json").read_text())["scale"])
    assert np.allclose(studies["paper"]["w_true_scaled"], unit(PAPER_LEARNED_WEIGHTS * scale))
    assert not np.allclose(studies["paper"]["w_true_scaled"], unit(PAPER_LEARNED_WEIGHTS))
