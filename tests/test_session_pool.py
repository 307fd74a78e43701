"""A study whose pool grows: drives added by `grow` are asked about, persisted, replayed and checked on open."""

import json

import numpy as np
import pytest

from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, RunFolderError, SessionConfig
from prefnav.simulated_person import run_simulated
from prefnav.trajectory import synthetic_set

# settle_signs=(): the target is the expected cosine alone (these studies' targets are reached in a few answers)
FAST = dict(n_samples=200, scale_features=False, settle_signs=())
W = unit(np.arange(1.0, 7.0))


def _sets():
    rng = np.random.default_rng(0)
    return synthetic_set(10, 6, rng), synthetic_set(4, 6, rng), synthetic_set(3, 6, rng)


def _answer(s, seed=3):
    return run_simulated(s, SoftmaxUser(W), seed=seed)


def test_grow_adds_drives_queries_can_pair_and_raises_the_budget(tmp_path):
    base, more, _ = _sets()
    s = PreferenceSession.create(tmp_path / "r", base, SessionConfig(n_queries=4, stop_at=0.5, **FAST))
    _answer(s)
    assert s.done and s.stopped_because in ("target", "budget")
    belief = s.belief
    rec = s.grow(more, budget=s.n_answered + 5, min_answers=5, note={"by": "test"})
    assert rec["round"] == 1 and rec["n_before"] == 10 and s.trajset.n == 14
    assert not s.done and s.n_queries == s.n_answered + 5 and s.belief is belief  # the answers still hold
    # the target does not end the round before its min_answers, even though the belief already meets it
    assert not s.target_met
    _answer(s)
    assert s.n_answered == rec["n_answered"] + 5 and s.done
    assert any(q.a >= 10 or q.b >= 10 for q, _ in s.answers[rec["n_answered"]:])  # new drives were asked about
    assert (tmp_path / "r" / "pool" / "round-001.npz").is_file()
    w = s.weights_json()
    assert w["n_trajectories"] == 14 and w["pool_rounds"] == 1


def test_a_grown_study_resumes_exactly_and_keeps_the_first_pools_scaling(tmp_path):
    base, more, extra = _sets()
    cfg = SessionConfig(n_queries=3, seed=1, n_samples=200)  # features scaled: the first pool's scale is kept
    full = PreferenceSession.create(tmp_path / "full", base, cfg)
    _answer(full)
    scale = full.scaling.scale.copy()
    full.grow(more, budget=6, min_answers=3)
    _answer(full)
    full.grow(extra, budget=8, min_answers=2)
    _answer(full)
    expected = [(q, a) for q, a in full.answers]
    est = full.estimate()
    full.close()

    part = PreferenceSession.create(tmp_path / "part", base, cfg)
    _answer(part)
    part.grow(more, budget=6, min_answers=3)
    q = part.ask()
    part.tell(q.id, expected[part.n_answered][1])
    part.close()
    again = PreferenceSession.open(tmp_path / "part")
    assert again.trajset.n == 14 and again.n_queries == 6 and not again.done
    np.testing.assert_array_equal(again.scaling.scale, scale)
    _answer(again)
    again.grow(extra, budget=8, min_answers=2)
    _answer(again)
    assert [(q, a) for q, a in again.answers] == expected
    np.testing.assert_allclose(again.estimate().mean, est.mean)


def test_a_growth_cut_off_before_its_record_did_not_happen_and_a_torn_record_is_dropped(tmp_path):
    base, more, _ = _sets()
    s = PreferenceSession.create(tmp_path / "r", base, SessionConfig(n_queries=2, **FAST))
    _answer(s)
    s.folder.write_pool_set("round-001.npz", more)  # killed after the file, before the record
    s.close()
    with open(tmp_path / "r" / "pool.jsonl", "a") as f:
        f.write('{"round": 1, "fi')  # and a torn record
    again = PreferenceSession.open(tmp_path / "r")
    assert again.trajset.n == 10 and again.pool_rounds == ()
    assert (tmp_path / "r" / "pool.jsonl").read_text() == ""
    again.grow(more, budget=4, min_answers=2)  # the same growth, done whole this time
    again.close()
    assert PreferenceSession.open(tmp_path / "r").trajset.n == 14


def test_a_pool_file_changed_on_disk_or_a_hostile_record_is_refused(tmp_path):
    base, more, extra = _sets()
    s = PreferenceSession.create(tmp_path / "r", base, SessionConfig(n_queries=2, **FAST))
    _answer(s)
    s.grow(more, budget=4, min_answers=2)
    s.close()
    extra.save(tmp_path / "r" / "pool" / "round-001.npz")  # other drives under the recorded name
    with pytest.raises(RunFolderError, match="does not fit"):
        PreferenceSession.open(tmp_path / "r")
    more.save(tmp_path / "r" / "pool" / "round-001.npz")
    log = tmp_path / "r" / "pool.jsonl"
    rec = json.loads(log.read_text())
    log.write_text(json.dumps({**rec, "file": "../trajectories.npz"}) + "\n")
    with pytest.raises(RunFolderError, match="growth 1"):
        PreferenceSession.open(tmp_path / "r")
    log.write_text(json.dumps(rec) + "\n")
    assert PreferenceSession.open(tmp_path / "r").trajset.n == 14


def test_grow_refuses_drives_of_another_world_or_a_budget_without_room(tmp_path):
    base, more, _ = _sets()
    s = PreferenceSession.in_memory(base, SessionConfig(n_queries=2, **FAST))
    _answer(s)
    with pytest.raises(ValueError, match="min_answers"):
        s.grow(more, budget=s.n_answered + 1, min_answers=2)
    other = synthetic_set(3, 6, np.random.default_rng(1), names=tuple("abcdef"))
    with pytest.raises(ValueError, match="features"):
        s.grow(other, budget=5)
    assert s.trajset.n == 10 and s.pool_rounds == ()
    s.grow(more, budget=4, min_answers=2)  # in memory too
    _answer(s)
    assert s.n_answered == 4 and s.trajset.n == 14


def test_a_continue_before_a_growth_does_not_carry_over(tmp_path):
    base, more, _ = _sets()
    s = PreferenceSession.create(tmp_path / "r", base, SessionConfig(n_queries=30, stop_at=0.3, **FAST))
    _answer(s)
    assert s.stopped_because == "target"
    s.go_on()
    s.grow(more, budget=s.n_answered + 3, min_answers=3)
    _answer(s)
    assert s.stopped_because == "target" and not s.continued
    s.close()
    again = PreferenceSession.open(tmp_path / "r")
    assert again.stopped_because == "target" and not again.continued


def test_a_growth_without_drives_raises_the_budget_only(tmp_path):
    base, more, _ = _sets()
    s = PreferenceSession.create(tmp_path / "r", base, SessionConfig(n_queries=2, **FAST))
    _answer(s)
    s.grow(None, budget=3, min_answers=1)
    assert s.trajset.n == 10 and not s.done
    _answer(s)
    s.grow(more, budget=5, min_answers=2)
    _answer(s)
    s.close()
    again = PreferenceSession.open(tmp_path / "r")
    assert again.n_answered == 5 and again.trajset.n == 14 and [r["n_added"] for r in again.pool_rounds] == [0, 4]
    assert not (tmp_path / "r" / "pool" / "round-001.npz").exists()


def test_a_growth_can_change_the_query_optimizer_and_a_reopened_study_keeps_it(tmp_path):
    base, more, _ = _sets()
    s = PreferenceSession.create(tmp_path / "r", base, SessionConfig(n_queries=2, optimizer="random", **FAST))
    _answer(s)
    with pytest.raises(ValueError, match="unknown optimizer"):
        s.grow(more, budget=4, optimizer="oracle")
    assert s.pool_rounds == () and s.optimizer == "random"
    s.grow(more, budget=4, min_answers=2, optimizer="sign_information")
    s.grow(None, budget=5, min_answers=1)  # None keeps the one in use
    assert s.optimizer == "sign_information" and s.weights_json()["optimizer"] == "sign_information"
    _answer(s)
    asked = [(q.a, q.b) for q, _ in s.answers]
    s.close()
    again = PreferenceSession.open(tmp_path / "r")
    assert again.optimizer == "sign_information" and [(q.a, q.b) for q, _ in again.answers] == asked
    again.close()
    log = tmp_path / "r" / "pool.jsonl"
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    log.write_text("".join(json.dumps({**r, "optimizer": "oracle"}) + "\n" for r in recs))
    with pytest.raises(RunFolderError, match="growth 1"):
        PreferenceSession.open(tmp_path / "r")
