"""The closed loop on the smoke task: the pool grows by the policies' drives, every round is kept, and a loop cut off
anywhere resumes without redoing finished work."""

import json

import pytest

from prefnav.closed_loop import LoopConfig, LoopFolderError, run_loop

TINY = LoopConfig(rounds=1, first_answers=3, answers_per_round=2, max_answers_per_round=None, drives=2,
                  sample_policies=1, sample_drives=2, train_preset="smoke", round_steps=150, final_steps=150,
                  eval_episodes=2, pool_size=8, n_samples=200, backend="sb3")


def test_the_loop_grows_the_pool_keeps_each_round_and_resumes_after_a_crash(tmp_path, monkeypatch):
    import prefnav.closed_loop as loop_module
    from prefnav.features import FEATURE_NAMES
    from prefnav.session import PreferenceSession
    from prefnav.weights_file import load_weights

    real = loop_module.policy_drives
    calls = []

    def crash_once(*a, **k):
        calls.append(1)
        if len(calls) == 2:  # after the round's policy drove, while the sample's policy is about to
            raise KeyboardInterrupt("killed")
        return real(*a, **k)

    monkeypatch.setattr(loop_module, "policy_drives", crash_once)
    out = tmp_path / "loop"
    with pytest.raises(KeyboardInterrupt):
        run_loop(out, TINY, "navigator")
    trained = (out / "rounds" / "round-1" / "policy" / "final.json").stat().st_mtime_ns
    assert not (out / "study" / "pool.jsonl").exists() or (out / "study" / "pool.jsonl").read_text() == ""
    result = run_loop(out, TINY, "navigator")  # resumes: the round's policy is not trained again
    assert (out / "rounds" / "round-1" / "policy" / "final.json").stat().st_mtime_ns == trained
    assert result["answers"] == TINY.total_answers == 5
    assert result["pool"] == 8 + TINY.drives + TINY.sample_drives
    session = PreferenceSession.open(out / "study")
    assert session.trajset.n == 12 and len(session.pool_rounds) == 1
    assert session.trajset.kinds[8:] == ("loop_policy_r1",) * 2 + ("loop_sample_r1",) * 2
    session.close()
    rounds = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rounds] == [1] and rounds[0]["line"].startswith("round 1: the policy ")
    assert rounds[0]["answers"] == 2 and rounds[0]["new_drives"] == 4
    # any round's reward trains again: `prefnav train --weights rounds/round-1/weights.json`
    assert len(load_weights(out / "rounds" / "round-1" / "weights.json", feature_names=FEATURE_NAMES).w_raw) == 6
    assert (out / "rounds" / "round-1" / "sample-1" / "policy" / "best_model.zip").is_file()
    # one policy goes on learning: round 1's starts afresh (round 0 trains none), the final one continues it
    def warm(folder):
        return json.loads((out / folder / "config.json").read_text()).get("warm_start")

    assert warm("rounds/round-1/policy") is None and warm("rounds/round-1/sample-1/policy") is None
    assert warm("final/policy") == str(out / "rounds" / "round-1" / "policy")
    report = (out / "report.md").read_text()
    assert "round 1:" in report and "The final policy" in report
    before = (out / "result.json").read_bytes()
    assert run_loop(out, TINY, "navigator") == result and (out / "result.json").read_bytes() == before
    from dataclasses import replace

    with pytest.raises(LoopFolderError, match="another configuration"):
        run_loop(out, replace(TINY, rounds=2), "navigator")


def test_loop_config_is_validated_and_strict():
    with pytest.raises(ValueError, match="drives"):
        LoopConfig(drives=1)
    with pytest.raises(ValueError, match="max_answers_per_round"):
        LoopConfig(answers_per_round=5, max_answers_per_round=4)
    with pytest.raises(ValueError, match="stop_at"):
        LoopConfig(stop_at=1.5)
    with pytest.raises(ValueError, match="unknown preset"):
        LoopConfig(train_preset="huge")
    with pytest.raises(ValueError, match="carry_policy"):
        LoopConfig(relabel=0.0)
    assert not LoopConfig(relabel=0.0, carry_policy=False).carry_policy
    with pytest.raises(ValueError):
        LoopConfig.from_dict({**TINY.to_dict(), "colour": 1})
    assert LoopConfig.from_dict(TINY.to_dict()) == TINY and TINY.total_answers == 5


def test_a_round_is_unsettled_while_a_sign_is_wrong_or_less_sure_than_at_its_start():
    from prefnav.closed_loop import round_unsettled

    nan = float("nan")
    names = ["success", "collision", "long_time", "timeout"]
    assert round_unsettled(names, [0.71, 0.99, nan, 0.47], [0.45, 0.97, nan, 0.90]) == ["success"]
    assert round_unsettled(names, [0.71, 0.99, nan, 0.60], [0.68, 0.93, nan, 0.56]) == []  # within the slack
    assert round_unsettled(names, [0.71, 0.99, nan, 0.60], [0.70, 0.88, nan, 0.58]) == ["collision"]
    assert round_unsettled(names, [0.71, 0.99, nan, 0.52], [0.75, 0.99, nan, 0.49]) == ["timeout"]  # turned wrong
    assert round_unsettled(names, [0.71, 0.30, nan, 0.6], [0.72, 0.35, nan, 0.6]) == ["collision"]  # still wrong
    assert round_unsettled(names, [nan] * 4, [0.55, 0.2, nan, 0.5]) == ["collision"]  # nothing to fall from


def test_a_round_asks_on_one_query_at_a_time_up_to_its_cap(tmp_path):
    """_ask_on, with the simulated person, on a study without RL: a start that was surer of every sign than the
    answers leave it keeps the round asking until max_answers_per_round, with the ask-on optimizer; a resumed round
    asks no more; the next round's drives bring the study's optimizer back."""
    from dataclasses import replace

    import numpy as np

    from prefnav.closed_loop import SimulatedPerson, _ask_on, _snapshot, loop_growth
    from prefnav.session import SessionConfig
    from prefnav.simulated_person import answer_study, create_study
    from prefnav.trajectory import synthetic_set

    rng = np.random.default_rng(0)
    base, more = synthetic_set(10, 6, rng), synthetic_set(4, 6, rng)
    config = LoopConfig(answers_per_round=2, max_answers_per_round=4)
    session, study = create_study(tmp_path / "study", base, SessionConfig(n_queries=3, n_samples=200), "navigator")
    answer_study(session, tmp_path / "study", study)
    person = SimulatedPerson()
    before = replace(_snapshot(session, tmp_path / "before.json"),  # the round's start, kept as the loop keeps it
                     implied_sign_probability=(1.0,) * 6)  # no posterior is this sure after a few answers
    person.grow(session, more, 2, 2, {"loop_round": 1})
    answer_study(session, tmp_path / "study", study)
    _ask_on(config, session, 1, before, person, tmp_path / "study", study, lambda row: None)
    assert session.n_answered - loop_growth(session, 1)["n_answered"] == 4
    more_recs = [r for r in session.pool_rounds if r["note"].get("loop_round_more") == 1]
    assert len(more_recs) == 2 and all(r["n_added"] == 0 and r["note"]["unsettled"] for r in more_recs)
    assert session.optimizer == config.ask_on_optimizer == "sign_information_rate"
    _ask_on(config, session, 1, before, person, tmp_path / "study", study, lambda row: None)
    assert session.n_answered == 3 + 4
    person.grow(session, synthetic_set(3, 6, rng), 2, 2, {"loop_round": 2}, config.optimizer)
    assert session.optimizer == "information_rate"
    session.close()


def test_a_loop_folder_from_before_carried_policies_resumes_as_fresh_policies(tmp_path):
    from dataclasses import replace

    from prefnav.closed_loop import _check_or_write_config

    old = {k: v for k, v in TINY.to_dict().items() if k != "carry_policy"}
    (tmp_path / "loop.json").write_text(json.dumps({"kind": "closed_loop", "config": old, "true_weights": "navigator",
                                                    "user": "sim"}))
    _check_or_write_config(tmp_path, replace(TINY, carry_policy=False), "navigator")  # what that folder did
    with pytest.raises(LoopFolderError, match="another configuration"):
        _check_or_write_config(tmp_path, TINY, "navigator")
