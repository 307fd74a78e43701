"""A study whose pool is too large to hold all its pairs: nothing of size C(N, 2) is built, end to end."""

import time

import numpy as np
import pytest

from prefnav import query_planner
from prefnav.folder_check import check_folder
from prefnav.query_planner import PlannerSettings
from prefnav.querying import acquisition, candidates, human_time
from prefnav.querying.human_time import CrawlBits, TimeModel, pair_watch_seconds
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.study_log import Query, Skip
from prefnav.trajectory import TrajectorySet, synthetic_set

FAST = dict(n_samples=200, settle_signs=())


@pytest.fixture
def no_all_pairs(monkeypatch):
    """Any all-pairs array (or the (N, N) watch product) is a failure."""

    def refuse(*args, **kwargs):
        raise AssertionError("a large pool built all its pairs")

    monkeypatch.setattr(acquisition, "all_pairs", refuse)
    monkeypatch.setattr(human_time, "pair_watch_seconds", refuse)
    monkeypatch.setattr("prefnav.session.pair_watch_seconds", refuse)


def _speed_set(n: int, seed: int = 0) -> TrajectorySet:
    """n drives of 5–60 steps whose speeds cross the crawl speed, with per-step records."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(5, 60, size=n)
    off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    states = np.zeros((off[-1], 2), np.float32)
    states[:, 1] = rng.choice([0.0, 2.0, 30.0], size=off[-1])
    return TrajectorySet(phi=rng.standard_normal((n, 3)), feature_names=("a", "b", "c"), offsets=off,
                         states=states, meta={"state_names": ["x_m", "speed_kmh"], "dt_s": 0.1})


def test_packed_crawl_masks_give_pair_watch_seconds_exactly():
    ts = _speed_set(40)
    model = TimeModel(fast_forward=5.0)
    pairs = acquisition.all_pairs(ts.n)
    bits = CrawlBits.of(ts, model)
    np.testing.assert_array_equal(bits.watch_seconds(pairs, model), pair_watch_seconds(ts, pairs, model))
    assert CrawlBits.of(synthetic_set(5, 3, np.random.default_rng(0)), model) is None  # no speeds


def test_the_threshold_is_a_validated_planner_setting():
    assert PlannerSettings(seed=0).exact_below == candidates.EXACT_BELOW
    assert PlannerSettings(seed=0).all_pairs_fit(200) and not PlannerSettings(seed=0).all_pairs_fit(201)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="exact_below"):
            PlannerSettings(seed=0, exact_below=bad)


def test_plan_large_round_keeps_the_planner_rules():
    rng = np.random.default_rng(1)
    phi, w = rng.standard_normal((300, 4)), rng.standard_normal((100, 4))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    settings = PlannerSettings(seed=2, batch_size=3, max_appearances=1)
    asked = {0: Query(0, 5, 7), 1: Query(1, 9, 8)}
    skips = [Skip(1, 1, None)]
    r = query_planner.plan_large_round(phi, w, 1.0, 0.0, None, None, "mutual_information", settings, asked, [],
                                       skips, 3)
    again = query_planner.plan_large_round(phi, w, 1.0, 0.0, None, None, "mutual_information", settings, asked,
                                           [], skips, 3)
    assert r == again and [q.id for q in r.queries] == [2, 3, 4] and not r.checks
    pairs = {(min(q.a, q.b), max(q.a, q.b)) for q in r.queries}
    assert len(pairs) == 3 and not pairs & {(5, 7), (8, 9)}
    shown = [i for q in r.queries for i in (q.a, q.b)]
    assert not set(shown) & {5, 7, 8, 9}  # shown once already (max_appearances 1)
    # attention checks: the check slot holds a check pair never asked, the optimizer fills the others
    checked = PlannerSettings(seed=2, batch_size=2, check_every=3)
    r = query_planner.plan_large_round(phi, w, 1.0, 0.0, None, None, "mutual_information", checked, asked, [],
                                       skips, 2, {(5, 7): 5, (20, 30): 30})
    assert r.checks == {2} and (min(r.queries[0].a, r.queries[0].b), max(r.queries[0].a, r.queries[0].b)) == (20, 30)


def test_a_large_pool_study_asks_answers_skips_undoes_resumes_and_checks_clean(tmp_path, no_all_pairs):
    ts = synthetic_set(300, 6, np.random.default_rng(0))  # 44,850 pairs: above the planner's threshold
    run = tmp_path / "r"
    s = PreferenceSession.create(run, ts, SessionConfig(n_queries=6, seed=3, optimizer="information_rate",
                                                        batch_size=2, max_appearances=2, **FAST))
    assert s._pairs is None and s._pair_s is None
    asked = []
    for k in range(4):
        q = s.ask()
        asked.append(q)
        if k == 1:
            s.skip(q.id, seconds=3.0)
        else:
            s.tell(q.id, 1 if k % 2 else -1, seconds=5.0 + k)
    assert s.undo() == asked[-1] and s.ask() == asked[-1]
    pairs = [(min(q.a, q.b), max(q.a, q.b)) for q in s.queries]
    assert len(set(pairs)) == len(pairs)  # no pair asked twice
    assert s.modelled_seconds(asked[0]) == pytest.approx(4.0)  # no speeds: the decision time
    assert s.human_seconds()["n_measured"] == 3 and s.time_model_fitted() != s.time_model
    pending = s.ask()
    s.close()
    s = PreferenceSession.open(run)
    assert s.ask() == pending and s.n_answered == 2 and s.n_skipped == 1
    while (q := s.ask()) is not None:
        s.tell(q.id, 1)
    assert s.stopped_because == "fixed_count" and s.n_answered == 6
    s.write_weights()
    s.close()
    result = check_folder(run)
    assert result.code == 0, result


def test_a_large_pool_with_speeds_prices_pairs_as_a_small_one_would(no_all_pairs):
    ts = _speed_set(250)
    s = PreferenceSession.in_memory(ts, SessionConfig(n_queries=3, seed=1, optimizer="information_rate", **FAST))
    q = s.ask()
    watch = CrawlBits.of(ts, s.time_model).watch_seconds(np.array([[q.a, q.b]]), s.time_model)
    assert s.modelled_seconds(q) == pytest.approx(float(watch[0]) / s.time_model.playback_speed + 4.0)
    s.tell(q.id, 1, seconds=9.0)
    assert s.ask() is not None and s.time_model_fitted() != s.time_model


def test_exhausted_counts_pairs_without_listing_them():
    s = PreferenceSession.in_memory(synthetic_set(3, 2, np.random.default_rng(0)), SessionConfig(n_queries=9, **FAST))
    for _ in range(3):
        s.skip(s.ask().id)
    assert s.stopped_because == "exhausted"


@pytest.mark.slow
def test_a_100000_drive_study_asks_its_first_query_within_seconds(tmp_path, no_all_pairs):
    ts = synthetic_set(100_000, 6, np.random.default_rng(0))
    t = time.perf_counter()
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=3, seed=1, **FAST))
    q = s.ask()
    assert time.perf_counter() - t < 30.0
    s.tell(q.id, 1)
    assert s.ask() is not None
    s.close()
    t = time.perf_counter()
    PreferenceSession.open(tmp_path / "r").close()
    assert time.perf_counter() - t < 30.0
