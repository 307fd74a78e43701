"""The time model of a person's seconds per query (prefnav.querying.human_time), with closed-form answers."""

import numpy as np
import pytest

from prefnav.querying.human_time import TimeModel, crawl_intervals_s, pair_seconds
from prefnav.trajectory import TrajectorySet


def _set(speeds_kmh: list[list[float]], dt_s: float = 0.1) -> TrajectorySet:
    lengths = [len(v) for v in speeds_kmh]
    off = np.concatenate([[0], np.cumsum(lengths)])
    states = np.zeros((off[-1], 2), np.float32)
    states[:, 1] = np.concatenate(speeds_kmh)
    return TrajectorySet(phi=np.random.default_rng(0).standard_normal((len(lengths), 3)),
                         feature_names=("a", "b", "c"), offsets=off, states=states,
                         meta={"state_names": ["x_m", "speed_kmh"], "dt_s": dt_s})


def test_moving_drives_cost_their_longer_clip_at_the_playback_speed_plus_the_decision():
    ts = _set([[30.0] * 100, [30.0] * 40])
    m = TimeModel(playback_speed=2.0, decision_s=4.0, fast_forward=8.0)
    # the pair plays 100 steps (the longer drive; the shorter one has ended and counts as standing still)
    # 40 steps both moving + 60 steps where one moves: nothing is fast-forwarded
    assert pair_seconds(ts, np.array([[0, 1]]), m)[0] == pytest.approx(100 * 0.1 / 2.0 + 4.0)


def test_stretches_where_both_crawl_are_fast_forwarded():
    still = [0.0] * 200
    ts = _set([still, still, [30.0] * 50 + [0.0] * 150])
    m = TimeModel(playback_speed=2.0, decision_s=4.0, fast_forward=8.0)
    s = pair_seconds(ts, np.array([[0, 1], [0, 2], [1, 2]]), m)
    assert s[0] == pytest.approx(200 * 0.1 / 8.0 / 2.0 + 4.0)  # both stand still throughout
    assert s[1] == pytest.approx((50 * 0.1 + 150 * 0.1 / 8.0) / 2.0 + 4.0) == pytest.approx(s[2])


def test_without_speeds_every_pair_costs_the_decision_time():
    ts = TrajectorySet(phi=np.zeros((3, 2)) + np.arange(3)[:, None], feature_names=("a", "b"))
    np.testing.assert_allclose(pair_seconds(ts, np.array([[0, 1], [1, 2]]), TimeModel(decision_s=3.0)), [3.0, 3.0])


def test_crawl_intervals_and_model_validation():
    assert crawl_intervals_s(np.array([1, 1, 0, 0, 1], bool), 0.1) == [[0.0, 0.2], [0.4, 0.5]]
    assert crawl_intervals_s(np.zeros(3, bool), 0.1) == []
    for bad in ({"playback_speed": 0.0}, {"decision_s": -1.0}, {"fast_forward": float("nan")},
                {"crawl_speed_kmh": -2.0}):
        with pytest.raises(ValueError):
            TimeModel(**bad)
