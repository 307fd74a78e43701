"""The study's stopping rule, measured seconds, appearance bound, information rate and verdict (prefnav.session)."""

import json

import numpy as np
import pytest

from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import AnswerError, PreferenceSession, SessionConfig
from prefnav.simulated_person import run_simulated
from prefnav.trajectory import TrajectorySet, synthetic_set

# settle_signs=(): the target is the expected cosine alone (these studies' targets are reached in a few answers)
FAST = dict(n_samples=200, scale_features=False, settle_signs=())


def _strong_set(n=16, seed=0):
    """Large feature differences: a few answers pin w down, so the expected cosine rises fast."""
    return TrajectorySet(phi=8.0 * np.random.default_rng(seed).standard_normal((n, 6)))


def test_stop_at_ends_the_study_once_the_expected_cosine_reaches_it(tmp_path):
    s = PreferenceSession.create(tmp_path / "r", _strong_set(), SessionConfig(n_queries=60, stop_at=0.8, **FAST))
    run_simulated(s, SoftmaxUser(unit(np.arange(1.0, 7.0))), seed=1)
    assert s.done and s.stopped_because == "target"
    assert s.expected_cosine >= 0.8 and s.n_answered < 60
    w = s.weights_json()
    assert w["stopped_because"] == "target" and w["expected_cosine"] >= 0.8 and w["n_answers"] == s.n_answered
    again = PreferenceSession.open(tmp_path / "r")  # the rule is part of the study: a resumed study is done too
    assert again.done and again.ask() is None


def test_budget_and_fixed_count(tmp_path):
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    user = SoftmaxUser(unit(np.ones(6)))
    s = PreferenceSession.create(tmp_path / "a", ts, SessionConfig(n_queries=3, stop_at=0.99, **FAST))
    run_simulated(s, user, seed=0)
    assert s.stopped_because == "budget" and s.n_answered == 3
    f = PreferenceSession.create(tmp_path / "b", ts, SessionConfig(n_queries=3, **FAST))
    assert f.stopped_because is None
    run_simulated(f, user, seed=0)
    assert f.stopped_because == "fixed_count"
    assert "fixed count" in f.weights_json()["verdict"]["lines"][0]
    assert "budget" in s.weights_json()["verdict"]["lines"][0]


def test_expected_cosine_is_the_norm_of_the_sample_mean(tmp_path):
    s = PreferenceSession.create(tmp_path / "r", _strong_set(), SessionConfig(n_queries=5, **FAST))
    run_simulated(s, SoftmaxUser(unit(np.ones(6))), seed=0)
    assert s.expected_cosine == pytest.approx(np.linalg.norm(s.belief.samples.mean(axis=0)))
    est = s.estimate()
    np.testing.assert_allclose(est.sign_probability, np.mean(np.sign(s.belief.samples) == np.sign(est.mean), 0))


def test_measured_seconds_are_stored_replayed_and_validated(tmp_path):
    ts = synthetic_set(8, 6, np.random.default_rng(0))
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=4, **FAST))
    q = s.ask()
    before = (tmp_path / "r" / "answers.jsonl").read_bytes() if (tmp_path / "r" / "answers.jsonl").exists() else b""
    for bad in (-1.0, float("nan"), 1e9, "3", True):
        with pytest.raises(AnswerError):
            s.tell(q.id, 1, seconds=bad)
    after = (tmp_path / "r" / "answers.jsonl").read_bytes() if (tmp_path / "r" / "answers.jsonl").exists() else b""
    assert before == after and s.n_answered == 0
    s.tell(q.id, 1, seconds=7.25)
    q2 = s.ask()
    s.tell(q2.id, -1)  # not measured: modelled
    rec = [json.loads(line) for line in (tmp_path / "r" / "answers.jsonl").read_text().splitlines()]
    assert rec[0]["seconds"] == 7.25 and "seconds" not in rec[1]
    hs = PreferenceSession.open(tmp_path / "r").human_seconds()
    assert hs["measured_s"] == 7.25 and hs["n_measured"] == 1 and hs["n_modelled"] == 1
    assert hs["total_s"] == pytest.approx(7.25 + s.modelled_seconds(q2))


def test_modelled_seconds_index_matches_pair_order(tmp_path):
    from prefnav.querying.acquisition import all_pairs

    ts = synthetic_set(7, 6, np.random.default_rng(0))
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=2, decision_s=4.0, **FAST))
    s._pair_s = np.arange(len(all_pairs(7)), dtype=float)  # a distinct cost per pair: the index must be exact
    from prefnav.session import Query

    for k, (a, b) in enumerate(all_pairs(7)):
        assert s.modelled_seconds(Query(0, int(a), int(b))) == k == s.modelled_seconds(Query(0, int(b), int(a)))


def test_max_appearances_bounds_how_often_a_drive_is_shown(tmp_path):
    ts = synthetic_set(12, 6, np.random.default_rng(2))
    # 10 queries: 20 of the 24 showings the bound allows, so pairs within it remain to the end (with 12, the last
    # drives under the bound may all have been paired already, and the bound then gives way)
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=10, max_appearances=2, **FAST))
    run_simulated(s, SoftmaxUser(unit(np.ones(6))), seed=0)
    shown = np.bincount([i for q, _ in s.answers for i in (q.a, q.b)], minlength=12)
    assert shown.max() <= 2 and shown.sum() == 20  # 10 queries x 2 drives, none shown a third time
    free = PreferenceSession.create(tmp_path / "f", ts, SessionConfig(n_queries=12, **FAST))
    run_simulated(free, SoftmaxUser(unit(np.ones(6))), seed=0)
    assert np.bincount([i for q, _ in free.answers for i in (q.a, q.b)]).max() > 2  # the bound did something


def test_information_rate_is_mutual_information_per_second():
    from prefnav.querying import acquisition

    rng = np.random.default_rng(0)
    w = unit(rng.standard_normal((300, 4)))
    x = rng.standard_normal((20, 4)).astype(np.float32)
    cost = rng.uniform(5, 30, 20)
    mi = acquisition.scores("mutual_information", w, x, 1.0, 0.0, rng)
    rate = acquisition.scores("information_rate", w, x, 1.0, 0.0, rng, cost_s=cost)
    np.testing.assert_allclose(rate, mi / cost, rtol=1e-6)
    x2 = np.vstack([x[:1], x[:1]])  # the same question twice: the cheaper one wins
    r2 = acquisition.scores("information_rate", w, x2, 1.0, 0.0, rng, cost_s=np.array([20.0, 8.0]))
    assert int(np.argmax(r2)) == 1


def test_config_validates_study_rules():
    for bad in ({"stop_at": 1.0}, {"stop_at": 0.0}, {"max_appearances": -1}, {"decision_s": -1.0},
                {"playback_speed": 0.0}, {"scaling": "minmax"}):
        with pytest.raises(ValueError):
            SessionConfig(**bad)
    with pytest.raises(ValueError, match="unknown"):
        SessionConfig.from_dict({"stop_after": 0.9})
