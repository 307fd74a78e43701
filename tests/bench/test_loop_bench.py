import json
from dataclasses import replace

import numpy as np
import pytest

from prefnav.bench.loop import arm_config, gauge_weights
from prefnav.cli import main
from prefnav.features import PERSONAS_RAW
from prefnav.trajectory import TrajectorySet


def test_loop_bench_smoke(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "| one_shot |" in err and "| loop |" in err and "One round of the loop" in err and " s CPU" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["round_cpu_s_median"] > 0
    answers = summary["loop"]["answers"]
    assert summary["one_shot"]["answers"] == answers and 5 <= answers[0] <= 6  # the loop's count in both arms
    assert summary["one_shot_long"]["answers"] == answers and "loop - one_shot_long mean success" in err
    steps = [json.loads((out / "seed_0" / arm / "final" / "policy" / "config.json").read_text())["train"]["agent"]
             ["steps"] for arm in ("one_shot", "loop", "one_shot_long")]
    assert steps == [200, 200, 400]  # the loop's final policy continues its round's 200 steps: the long arm's 400
    assert (out / "seed_0" / "pool" / "trajectories.npz").is_file()
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--only-seeds", "3", "--out", str(out)]) == 2
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--arms", "loop,bogus", "--out", str(out)]) == 2
    # a cap below a round's minimum answers is refused before anything runs; another cap needs another folder
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--max-answers-per-round", "1",
                 "--out", str(tmp_path / "none")]) == 2 and not (tmp_path / "none").exists()
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--max-answers-per-round", "4",
                 "--out", str(out)]) == 2


@pytest.mark.slow  # ≈ 12 s; the smoke test above covers the default arms
def test_loop_bench_ablation_and_oracle_arms(tmp_path):
    out = tmp_path / "bench"
    # the ablation arm: the loop's answer count, every query chosen by the loop's ask-on optimizer
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--arms",
                 "loop,one_shot_signs,oracle,loop_fresh", "--out", str(out)]) == 0
    answers = json.loads((out / "seed_0" / "loop" / "result.json").read_text())["answers"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["one_shot_signs"]["answers"] == [answers] and summary["oracle"]["answers"] == [0]
    oracle = json.loads((out / "seed_0" / "oracle" / "result.json").read_text())
    assert oracle["w_raw"] == gauge_weights(PERSONAS_RAW["navigator"]) and not oracle["wrong_signed"]
    study = json.loads((out / "seed_0" / "one_shot_signs" / "study" / "config.json").read_text())
    assert study["session"]["optimizer"] == "sign_information_rate"
    fresh = json.loads((out / "seed_0" / "loop_fresh" / "final" / "policy" / "config.json").read_text())
    assert fresh["train"]["agent"]["steps"] == 200 and fresh.get("warm_start") is None  # from scratch
    assert len(summary["loop_fresh"]["answers"]) == 1


def test_the_fresh_loop_arm_differs_from_the_loop_only_in_its_policies():
    loop, fresh = arm_config("cpu", 7, "loop"), arm_config("cpu", 7, "loop_fresh")
    assert loop.carry_policy and not fresh.carry_policy and replace(fresh, carry_policy=True) == loop


def test_the_cap_changes_only_the_loops_rounds():
    loop, capped = arm_config("cpu", 7, "loop"), arm_config("cpu", 7, "loop", cap=40)
    assert capped.max_answers_per_round == 40 and replace(capped, max_answers_per_round=15) == loop
    one = arm_config("cpu", 7, "one_shot", answers=90, cap=40)
    assert one.rounds == 0 and one.first_answers == 90  # the one-shot study asks the loop's count, whatever the cap


def test_the_oracles_gauge_keeps_every_preference(tmp_path):
    assert main(["generate", "--out", str(tmp_path / "pool"), "--n", "12", "--preset", "smoke"]) == 0
    phi = TrajectorySet.load(tmp_path / "pool" / "trajectories.npz").phi
    for w in PERSONAS_RAW.values():
        shift = phi @ w - phi @ np.array(gauge_weights(w))
        np.testing.assert_allclose(shift, shift[0], atol=1e-9)  # the same for every drive: no preference changes
        assert gauge_weights(w)[2] == 0.0
