"""The time model of a person's seconds per query (prefnav.querying.human_time), with closed-form answers."""

import json
import shutil

import numpy as np
import pytest

from prefnav.querying import acquisition
from prefnav.querying.human_time import (
    DECISION_BOUNDS_S,
    PLAYBACK_BOUNDS,
    TimeModel,
    crawl_intervals_s,
    fit_time_model,
    pair_seconds,
    pair_watch_seconds,
)
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.trajectory import TrajectorySet
from prefnav.weights_file import PACE_KEYS, SECONDS_KEYS, WeightsFileError, parse_weights_json, read_weights_json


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


# ---------------------------------------------------------------------------------------------- the person's pace
def _clips() -> TrajectorySet:
    """Drives of 10 to 900 steps, some standing still a while (fast-forwarded where both crawl)."""
    rng = np.random.default_rng(4)
    speeds = [[30.0] * n + [0.0] * int(rng.integers(0, 200)) for n in (10, 40, 80, 150, 250, 400, 600, 900)]
    return _set(speeds)


def _pairs(n: int, k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.integers(0, n, k)
    return np.stack([a, (a + rng.integers(1, n, k)) % n], axis=1)


@pytest.mark.parametrize("pace", [TimeModel(playback_speed=0.8, decision_s=25.0),
                                  TimeModel(playback_speed=6.0, decision_s=1.5)])
def test_the_fit_recovers_a_persons_playback_speed_and_decision_time(pace):
    ts, prior = _clips(), TimeModel()
    pairs = _pairs(ts.n, 400)
    watch = pair_watch_seconds(ts, pairs, prior)
    noise = np.random.default_rng(1).normal(0.0, 1.0, len(pairs))
    seconds = pair_seconds(ts, pairs, pace) + noise
    ref = float(pair_watch_seconds(ts, acquisition.all_pairs(ts.n), prior).mean())
    fit = fit_time_model(watch, seconds, prior, ref)
    assert fit.playback_speed == pytest.approx(pace.playback_speed, rel=0.1)
    assert fit.decision_s == pytest.approx(pace.decision_s, abs=2.0)  # 4 pseudo-answers of the default: a small bias
    assert (fit.crawl_speed_kmh, fit.fast_forward) == (prior.crawl_speed_kmh, prior.fast_forward)
    assert fit_time_model(watch, seconds, prior, ref) == fit  # deterministic


def test_a_few_answers_stay_near_the_default_person():
    ts, prior = _clips(), TimeModel()
    pairs = _pairs(ts.n, 3, seed=5)
    watch = pair_watch_seconds(ts, pairs, prior)
    ref = float(pair_watch_seconds(ts, acquisition.all_pairs(ts.n), prior).mean())
    assert fit_time_model(watch, np.array([]), prior, ref) is prior

    def typical(m: TimeModel) -> float:  # the modelled seconds of a typical pair of the pool
        return ref / m.playback_speed + m.decision_s

    for pace in (TimeModel(playback_speed=0.5, decision_s=60.0), TimeModel(playback_speed=8.0, decision_s=1.0)):
        seconds = pair_seconds(ts, pairs, pace)
        for k, most in ((1, 0.4), (3, 0.7)):  # the share of the way from the default person to this one
            moved = (typical(fit_time_model(watch[:k], seconds[:k], prior, ref)) - typical(prior)) / (
                typical(pace) - typical(prior))
            assert 0 < moved < most, (pace, k, moved)
    # an answer left open for an hour is clipped to the box: the fit stays inside its bounds
    away = fit_time_model(watch, np.array([3600.0, 3600.0, 3600.0]), prior, ref)
    assert DECISION_BOUNDS_S[0] <= away.decision_s <= DECISION_BOUNDS_S[1]
    assert PLAYBACK_BOUNDS[0] <= away.playback_speed <= PLAYBACK_BOUNDS[1]


def test_without_speeds_only_the_decision_time_is_fitted():
    prior = TimeModel()
    fit = fit_time_model(None, np.full(20, 10.0), prior, 0.0)
    assert fit.playback_speed == prior.playback_speed
    assert fit.decision_s == pytest.approx((20 * 10.0 + 4 * prior.decision_s) / 24)  # 4: half the prior


def _study_set() -> TrajectorySet:
    """Ten drives of 5 to 700 steps (0.5 to 70 simulated seconds), features unrelated to their lengths."""
    lengths = (5, 8, 20, 40, 80, 120, 200, 300, 500, 700)
    return _set([[30.0] * n for n in lengths])


def _run_person(folder, ts, pace: TimeModel | None, n: int) -> PreferenceSession:
    """A study whose person prefers feature a and answers n queries, timed at `pace` (None: untimed)."""
    s = PreferenceSession.create(folder, ts, SessionConfig(n_queries=n + 1, optimizer="information_rate",
                                                           belief="reference", n_samples=300, scale_features=False,
                                                           person_model="fixed"))
    for _ in range(n):
        q = s.ask()
        sec = None if pace is None else float(pair_seconds(ts, np.array([[q.a, q.b]]), pace)[0])
        s.tell(q.id, 1 if ts.phi[q.a, 0] > ts.phi[q.b, 0] else -1, seconds=sec)
    return s


def test_a_study_fits_its_persons_pace_and_spends_their_time(tmp_path):
    ts, slow = _study_set(), TimeModel(playback_speed=2.0, decision_s=40.0)
    s = _run_person(tmp_path / "slow", ts, slow, 30)
    fit = s.time_model_fitted()
    # near the person (shrunk toward the default 4 s, 2x person by 4 pseudo-answers each), and the seconds
    # information_rate divides by within 25% of theirs on every pair, far nearer than the default person's
    assert fit.decision_s == pytest.approx(slow.decision_s, rel=0.3)
    assert fit.playback_speed == pytest.approx(slow.playback_speed, rel=0.3)
    person, default = pair_seconds(ts, s._pairs, slow), pair_seconds(ts, s._pairs, TimeModel())
    np.testing.assert_allclose(s._rate_pair_s(), person, rtol=0.25)
    assert np.all(np.abs(s._rate_pair_s() - person) < 0.5 * np.abs(default - person))
    assert s.time_model == TimeModel()  # the configured person stays as configured
    # replay: the reopened study fits the same model
    again = PreferenceSession.open(tmp_path / "slow")
    assert again.time_model_fitted() == fit
    # the same study with the seconds taken out of its log: the same belief, the default person's time
    untimed = tmp_path / "untimed"
    shutil.copytree(tmp_path / "slow", untimed)
    recs = [json.loads(line) for line in (untimed / "answers.jsonl").read_text().splitlines()]
    (untimed / "answers.jsonl").write_text("".join(
        json.dumps({k: v for k, v in r.items() if k != "seconds"}) + "\n" for r in recs))
    default = PreferenceSession.open(untimed)
    assert default.time_model_fitted() is default.time_model and default.pace_detail() == {}
    np.testing.assert_array_equal(default.belief.samples, again.belief.samples)
    q_slow, q_default = again.ask(), default.ask()
    watch = pair_watch_seconds(ts, np.array([[q_slow.a, q_slow.b], [q_default.a, q_default.b]]))
    # a person who decides slowly makes a short pair's few seconds of watching count for less: a longer pair wins
    assert {q_slow.a, q_slow.b} != {q_default.a, q_default.b} and watch[0] > watch[1]
    # weights.json: the fitted pace beside the measured seconds, read back; untimed: no pace keys
    rec = read_weights_json(again.write_weights(tmp_path / "w.json"))
    assert rec.human_seconds_detail["pace_decision_s"] == pytest.approx(fit.decision_s)
    assert rec.human_seconds_detail["pace_playback_speed"] == pytest.approx(fit.playback_speed)
    assert not set(PACE_KEYS) & set(default.weights_json()["human_seconds_detail"])


def test_an_untimed_study_keeps_the_configured_person(tmp_path):
    ts = _study_set()
    s = _run_person(tmp_path / "r", ts, None, 4)
    assert s.time_model_fitted() is s.time_model and s.pace_detail() == {}
    assert s._rate_pair_s() is s._pair_s  # information_rate divides by the configured model's seconds
    assert list(s.weights_json()["human_seconds_detail"]) == [*SECONDS_KEYS, "n_skipped"]
    # a pace is both keys or neither, its playback speed > 0 (files from before it have neither)
    rec = s.weights_json()
    for pace in ({"pace_decision_s": 3.0}, {"pace_decision_s": 3.0, "pace_playback_speed": 0.0}):
        with pytest.raises(WeightsFileError, match="human_seconds_detail"):
            parse_weights_json({**rec, "human_seconds_detail": {**rec["human_seconds_detail"], **pace}})
    both = {"pace_decision_s": 3.0, "pace_playback_speed": 1.5}
    assert parse_weights_json({**rec, "human_seconds_detail": {**rec["human_seconds_detail"], **both}})
