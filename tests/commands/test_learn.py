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
    """A person (navigator, cautious, hurried) is given in raw units by default, paper/hand in scaled units;
    --true-units overrides; raw weights are rescaled by the set's feature spread."""
    from prefnav.features import PAPER_LEARNED_WEIGHTS, PERSONAS_RAW, unit
    from prefnav.trajectory import TrajectorySet

    phi = synthetic_set(12, 6, np.random.default_rng(1)).phi * np.array([1.0, 3.0, 1.0, 1.0, 50.0, 4000.0])
    TrajectorySet(phi=phi).save(tmp_path / "set.npz")
    studies = {}
    for spec, units in (("navigator", None), ("cautious", "scaled"), ("paper", "raw"), ("hand", None)):
        out = tmp_path / f"{spec}-{units}"
        assert main(["learn", "--trajectories", str(tmp_path / "set.npz"), "--out", str(out), "--queries", "2",
                     "--samples", "200", "--true-weights", spec] + (["--true-units", units] if units else [])) == 0
        studies[spec] = json.loads((out / "study.json").read_text())
    assert studies["navigator"]["true_units"] == "raw" and studies["hand"]["true_units"] == "scaled"
    scale = np.asarray(json.loads((tmp_path / "paper-raw" / "weights.json").read_text())["scale"])
    assert np.allclose(studies["navigator"]["w_true_scaled"], unit(PERSONAS_RAW["navigator"] * scale))
    assert np.allclose(studies["cautious"]["w_true_scaled"], unit(PERSONAS_RAW["cautious"]))
    assert np.allclose(studies["paper"]["w_true_scaled"], unit(PAPER_LEARNED_WEIGHTS * scale))
    assert not np.allclose(studies["paper"]["w_true_scaled"], unit(PAPER_LEARNED_WEIGHTS))


@pytest.mark.parametrize("argv,msg", [
    (["--stop-at", "0.9", "--queries", "5"], "--queries is a fixed count"),
    (["--max-queries", "5"], "--max-queries is the budget of --stop-at"),
    (["--stop-at", "1.5"], "--stop-at must be in (0, 1)"),
    (["--user", "web"], "a person needs real drives"),
])
def test_learn_study_limits_are_validated(tmp_path, capsys, argv, msg):
    out = tmp_path / "run"
    assert main(["learn", "--out", str(out)] + argv) == 2
    assert msg in capsys.readouterr().err
    assert not out.exists()


def test_learn_stop_at_with_information_rate_writes_the_verdict(tmp_path, capsys):
    from prefnav.generation import GenerationConfig, generate_set

    generate_set(GenerationConfig(n=14, town={"max_steps": 150}), seed=1).save(tmp_path / "set.npz")
    out = tmp_path / "run"
    assert main(["learn", "--trajectories", str(tmp_path / "set.npz"), "--out", str(out), "--optimizer",
                 "information_rate", "--stop-at", "0.6", "--max-queries", "12", "--samples", "200",
                 "--true-weights", "navigator", "--max-appearances", "4"]) == 0
    w = json.loads((out / "weights.json").read_text())
    assert w["stopped_because"] in ("target", "budget") and w["n_answers"] <= 12
    assert w["reference_features"] == ["long_time"] and w["w_raw"][2] == 0.0
    assert 0 < w["expected_cosine"] <= 1 and w["human_seconds"] > 4.0 * w["n_answers"]
    err = capsys.readouterr().err
    assert "A person's time:" in err and "Reference (weight 0): long_time" in err
    cfg = json.loads((out / "config.json").read_text())["session"]
    assert cfg["stop_at"] == 0.6 and cfg["optimizer"] == "information_rate" and cfg["scaling"] == "terminal_max_std"


def test_learn_person_model_inferred_and_its_resume(tmp_path, capsys):
    """The inferred person model (the default) reaches the SessionConfig and weights.json (β, ε and their
    intervals); a resumed study refuses another person model."""
    out = tmp_path / "run"
    assert main(["learn", "--out", str(out), "--synthetic", "12", "--queries", "3", "--samples", "200"]) == 0
    assert json.loads((out / "config.json").read_text())["session"]["person_model"] == "inferred"
    w = json.loads((out / "weights.json").read_text())
    assert w["person_model"] == "inferred" and w["beta"] > 0 and 0 <= w["lapse"] <= 1
    assert len(w["beta_90"]) == 2 and len(w["lapse_90"]) == 2
    fixed = tmp_path / "fixed"
    assert main(["learn", "--out", str(fixed), "--synthetic", "12", "--queries", "2", "--samples", "200",
                 "--person-model", "fixed"]) == 0
    capsys.readouterr()
    assert main(["learn", "--out", str(fixed), "--resume", "--person-model", "inferred"]) == 2
    assert "--person-model inferred (the study has fixed)" in capsys.readouterr().err
