"""prefnav.verdict: plain-words verdicts and the sign warnings."""

from typing import NamedTuple

import numpy as np

from prefnav.verdict import verdict


class _Est(NamedTuple):
    names: tuple
    n_answers: int
    expected_cosine: float
    sign_probability: np.ndarray
    implied_sign_probability: np.ndarray


NAMES = ("success", "collision", "long_time", "timeout", "potential", "velocity")


def test_a_determined_study_is_trustworthy():
    est = _Est(NAMES, 30, 0.96, np.array([0.99, 0.98, np.nan, 0.97, 1.0, 0.99]),
               np.array([0.99, 0.98, np.nan, 0.97, 1.0, 0.99]))
    v = verdict(est, "target", 0.95)
    assert v.trustworthy and not v.warnings and not v.undetermined
    assert "reached the target" in v.lines[0] and any("Reference (weight 0): long_time" in ln for ln in v.lines)


def test_a_crash_paying_reward_is_warned_about_and_not_trusted():
    est = _Est(NAMES, 150, 0.9, np.array([0.99, 0.7, np.nan, 0.96, 1.0, 0.6]),
               np.array([0.99, 0.3, np.nan, 0.96, 1.0, 0.6]))
    v = verdict(est, "budget", 0.95)
    assert not v.trustworthy and "collision" in v.undetermined and "velocity" in v.undetermined
    assert any("pays for a crash with probability 0.70" in w for w in v.warnings)
    assert any("outside the 25-50 km/h band" in w for w in v.warnings)
    assert "short of the target" in v.lines[0]
    assert sum(ln.startswith("Warning") for ln in v.lines) == len(v.warnings) == 2


def test_unknown_features_have_no_implied_sign():
    est = _Est(("a", "b"), 5, 0.5, np.array([0.6, 0.99]), np.array([np.nan, np.nan]))
    v = verdict(est, None, None)
    assert v.warnings == [] and v.undetermined == ["a"] and not v.trustworthy  # not stopped yet


def test_verdict_names_a_person_who_went_on_and_a_pool_that_ran_out():
    import numpy as np

    from prefnav.session import Estimate
    from prefnav.verdict import verdict

    est = Estimate(("a", "b"), np.array([0.8, 0.6]), np.array([0.1, 0.1]), np.array([0.8, 0.6]), 12, 0.97,
                   np.array([1.0, 0.99]), np.array([np.nan, np.nan]))
    v = verdict(est, "person", 0.95)
    assert v.trustworthy and "Finished by the person after 12 answers" in v.lines[0]
    low = est._replace(expected_cosine=0.9)
    assert not verdict(low, "person", 0.95).trustworthy
    v = verdict(low, "exhausted", 0.95)
    assert not v.trustworthy and "skipped" in v.lines[0]


def test_a_set_says_what_its_own_features_signs_mean():
    """A set of another env's features declares its implied signs: the study warns in the set's words."""
    from prefnav.learning.users import SoftmaxUser
    from prefnav.session import PreferenceSession, SessionConfig
    from prefnav.simulate import run_simulated
    from prefnav.trajectory import TrajectorySet

    rng = np.random.default_rng(4)
    phi = np.c_[rng.integers(0, 2, 40), rng.uniform(0, 20, 40), rng.uniform(0, 1, 40)].astype(float)
    meta = {"implied_signs": {"crashed": -1, "progress_m": 1},
            "wrong_sign_means": {"crashed": "pays for crashing into the wall"}}
    ts = TrajectorySet(phi=phi, feature_names=("crashed", "progress_m", "comfort"), meta=meta)
    session = PreferenceSession.in_memory(ts, SessionConfig(n_queries=12, n_samples=200, seed=1))
    w_wrong = session.person_weights(np.array([0.8, 0.1, 0.1]))  # a person who likes crashes: the reward will too
    run_simulated(session, SoftmaxUser(w_wrong, beta=5.0), seed=1)
    v = session.weights_json()["verdict"]
    assert any("pays for crashing into the wall" in w and "(crashed weight)" in w for w in v["warnings"])
    assert not any("comfort" in w for w in v["warnings"])  # no implied sign: nothing to warn about
    est = session.estimate()
    assert np.isnan(est.implied_sign_probability[2]) and est.implied_sign_probability[0] < 0.05
