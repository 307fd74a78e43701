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
    from prefnav.simulated_person import run_simulated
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


def test_pays_for_crash_reads_the_sets_signs():
    from prefnav.verdict import pays_for_crash

    names = ["success", "collision", "potential"]
    assert pays_for_crash(names, [1.0, -0.1, 0.01], {})
    assert not pays_for_crash(names, [1.0, 0.2, 0.01], {})
    assert not pays_for_crash(names, [1.0, -0.1, 0.01], {"implied_signs": {"collision": 0}})


def test_wrong_signed_names_every_weight_against_its_implied_sign():
    from prefnav.verdict import wrong_signed

    names = ["success", "collision", "timeout", "long_time"]
    assert wrong_signed(names, [1.0, -0.1, -0.2, 0.0], {}) == ["collision", "timeout"]  # 0: a reference weight


def test_sign_tests_share_the_verdicts_confidence():
    import prefnav.closed_loop as closed_loop
    from prefnav.verdict import SIGN_CONFIDENCE, probably_wrong_signed, sign_determined

    assert closed_loop.SIGN_CONFIDENCE is SIGN_CONFIDENCE  # one confidence: the loop's settled signs are the verdict's
    assert sign_determined(SIGN_CONFIDENCE) and not sign_determined(SIGN_CONFIDENCE - 1e-9)
    assert not sign_determined(float("nan")) and sign_determined(0.9, confidence=0.9)
    assert probably_wrong_signed(0.49) and not probably_wrong_signed(0.5) and not probably_wrong_signed(float("nan"))


# ------------------------------------------------------------------- how consistent the person was (inferred model)


class _PersonEst(NamedTuple):
    names: tuple
    n_answers: int
    expected_cosine: float
    sign_probability: np.ndarray
    implied_sign_probability: np.ndarray
    person: object = None


def test_the_verdict_says_how_consistent_the_person_was():
    from prefnav.learning.person import PersonEstimate
    from prefnav.verdict import person_line

    p = np.array([0.99] * 6)
    consistent = PersonEstimate(3.2, (2.1, 4.8), 0.02, (0.0, 0.06))
    assert person_line(consistent) == "Answers were consistent (β ≈ 3.2, 90% 2.1–4.8; lapses ≈ 2%)."
    lines = verdict(_PersonEst(NAMES, 30, 0.96, p, p, consistent), "target", 0.95).lines
    assert person_line(consistent) in lines
    fixed = verdict(_PersonEst(NAMES, 30, 0.96, p, p), "target", 0.95).lines  # the fixed model: no such line
    assert not any(ln.startswith("Answers were") for ln in fixed)
    random_ = person_line(PersonEstimate(0.2, (0.05, 0.42), 0.05, (0.0, 0.15)))
    assert random_.startswith("Answers were close to random (β ≈ 0.20, 90% 0.05–0.42; lapses ≈ 5%)")
    assert "however many answers" in random_
    slips = person_line(PersonEstimate(0.7, (0.3, 1.4), 0.15, (0.05, 0.3)))
    assert slips.startswith("Answers were not very consistent") and "about 15% of the answers look like slips" in slips
    # a few answers: the interval spans a nearly random person and a decisive one; the verdict does not guess
    early = person_line(PersonEstimate(1.9, (0.04, 6.7), 0.05, (0.0, 0.15)))
    assert early.startswith("How consistent the answers are is not clear yet (β ≈ 1.9, 90% 0.04–6.7")
