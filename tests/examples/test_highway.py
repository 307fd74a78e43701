"""examples/highway/highway_study.py at its tiny size: drives → study → DQN on both rewards → results."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("highway_env")

SCRIPT = Path(__file__).parents[2] / "examples" / "highway" / "highway_study.py"


def _example():
    import sys

    spec = importlib.util.spec_from_file_location("highway_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


def test_the_example_trains_and_reports_quickly(tmp_path):
    """The fast part of the example (no study: the weights are the person's own): drives, both agents, the report."""
    from prefnav.named_weights import PRESETS
    from prefnav.weights_file import RewardWeights

    example = _example()
    size = example.Size(drives=3, queries=1, samples=10, steps=30, eval_episodes=1, seeds=(0,),
                        env_config={"vehicles_count": 3, "duration": 5})
    ts = example.drives(tmp_path, size, seed=0)
    assert ts.n == 3 and ts.meta["dt_s"] == 1.0
    person = PRESETS["highway"]
    weights = RewardWeights(person.values, "the person's", person.feature_names)
    results = example.agents(tmp_path, size, weights)
    assert [r["seed"] for r in results["default"]] == [0]
    named = dict(zip(person.feature_names, person.values, strict=True))
    study = {"feature_names": list(person.feature_names), "w_raw": list(person.values),
             "w_scaled": list(person.values), "person_w_raw": named, "cosine_with_person": 1.0, "n_answers": 0,
             "expected_cosine": 1.0}
    summary = example.report(tmp_path, size, study, results, example.random_baseline(size))
    assert set(summary["agents"]) == {"learned", "default"}
    assert "uniform random" in (tmp_path / "results.md").read_text()


@pytest.mark.slow
def test_the_example_runs_end_to_end_and_continues(tmp_path, capsys):
    example = _example()
    out = tmp_path / "hw"
    assert example.main(["--out", str(out), "--size", "tiny"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["feature_names"] == ["collision_reward", "right_lane_reward", "high_speed_reward",
                                        "on_road_reward"]
    assert results["n_answers"] == example.SIZES["tiny"].queries and -1 <= results["cosine_with_person"] <= 1
    for agent in ("learned", "default"):
        stats = results["agents"][agent]
        assert 0 <= stats["collision_rate"][0] <= 1 and np.isfinite(stats["mean_env_return"][0])
        assert stats["mean_speed"][0] > 0
        assert (out / "train" / agent / "seed_0" / "final_model.zip").is_file()
    learned = json.loads((out / "train" / "learned" / "seed_0" / "config.json").read_text())
    assert learned["w_raw"] == pytest.approx(results["learned_w_raw"]) and learned["train"]["agent"]["algo"] == "dqn"
    assert json.loads((out / "train" / "default" / "seed_0" / "config.json").read_text())["w_raw"] is None
    assert "DQN, learned reward" in (out / "results.md").read_text()
    capsys.readouterr()
    assert example.main(["--out", str(out), "--size", "tiny"]) == 0  # a rerun keeps every stage
    assert "training" not in capsys.readouterr().out
    assert json.loads((out / "results.json").read_text())["agents"] == results["agents"]
