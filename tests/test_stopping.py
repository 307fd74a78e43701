"""The stopping rule: target, budget / fixed count, going on and finishing, exhaustion, and "about N more"."""

import numpy as np
import pytest

from prefnav import stopping
from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.simulated_person import run_simulated
from prefnav.stopping import StoppingRule
from prefnav.trajectory import synthetic_set


def _never():
    raise AssertionError("the rule computed what it did not need")


def _stopped(rule, n, ecos=0.5, continued=False, finished=False, exhausted=False):
    return stopping.stopped_because(rule, n, continued=continued, finished=finished, expected_cosine=lambda: ecos,
                                    exhausted=lambda: exhausted)


def test_the_rule_refuses_a_target_outside_zero_one():
    for bad in (0.0, 1.0, 1.5, -0.2):
        with pytest.raises(ValueError, match="stop_at"):
            StoppingRule(bad, 10)
    assert StoppingRule(None, 10).stop_at is None


def test_target_budget_and_fixed_count():
    rule = StoppingRule(0.9, 10)
    assert _stopped(rule, 3, ecos=0.95) == "target"
    assert _stopped(rule, 3, ecos=0.85) is None
    assert _stopped(rule, 10, ecos=0.85) == "budget"
    assert _stopped(StoppingRule(None, 10), 10, ecos=0.99) == "fixed_count"
    assert _stopped(StoppingRule(None, 10), 9, ecos=0.99) is None
    assert _stopped(rule, 0, ecos=0.99) is None  # no answer yet: the prior never meets the target
    assert _stopped(rule, 4, exhausted=True) == "exhausted"


def test_the_expected_cosine_is_computed_only_when_needed():
    assert not stopping.target_met(StoppingRule(None, 5), 3, _never)
    assert not stopping.target_met(StoppingRule(0.5, 5), 0, _never)
    assert not stopping.target_met(StoppingRule(0.5, 5, min_answers=3, answered_before=2), 4, _never)
    assert stopping.stopped_because(StoppingRule(0.5, 5), 2, continued=False, finished=True,
                                    expected_cosine=_never, exhausted=_never) == "person"


def test_after_a_growth_the_target_waits_for_min_answers():
    rule = StoppingRule.of(0.9, 4, [{"budget": 12, "min_answers": 3, "n_answered": 4}])
    assert rule == StoppingRule(0.9, 12, 3, 4)
    assert [_stopped(rule, n, ecos=0.99) for n in (4, 5, 6, 7)] == [None, None, None, "target"]
    assert StoppingRule.of(0.9, 4, []) == StoppingRule(0.9, 4, 1, 0)


def test_going_on_past_the_target_and_finishing():
    rule = StoppingRule(0.9, 10)
    assert stopping.can_continue(rule, "target", 5)
    assert not stopping.can_continue(rule, "target", 10) and not stopping.can_continue(rule, "budget", 5)
    assert stopping.go_on_refusal(rule, None, 5) == "going on is only possible when the study stopped at its target"
    assert stopping.go_on_refusal(rule, "target", 10) == "the budget of answers is spent"
    assert _stopped(rule, 5, ecos=0.99, continued=True) is None  # the target no longer ends it
    assert _stopped(rule, 10, ecos=0.99, continued=True) == "budget"  # the budget still does
    assert stopping.can_finish(continued=True, done=False)
    assert not stopping.can_finish(continued=False, done=False) and not stopping.can_finish(True, True)
    assert _stopped(rule, 6, ecos=0.99, continued=True, finished=True) == "person"


def test_about_n_more_answers():
    assert stopping.more_answers(stopping.MORE_AFTER - 1, 0.5, 0.95, 100) is None  # too few answers to say
    assert stopping.more_answers(10, 0.5, None, 100) is None  # no target
    assert stopping.more_answers(10, 0.95, 0.95, 100) == 0
    assert stopping.more_answers(10, 0.9, 0.95, 100) == 10  # 1 − e must halve: twice the answers
    assert stopping.more_answers(20, 0.8, 0.9, 100) == 20
    assert stopping.more_answers(10, 0.949, 0.95, 100) == 1  # at least one
    assert stopping.more_answers(10, 0.5, 0.95, 40) == 30  # at most the budget left


def test_a_session_reads_its_stopping_from_the_rule():
    ts = synthetic_set(8, 6, np.random.default_rng(0))
    s = PreferenceSession.in_memory(ts, SessionConfig(n_queries=12, stop_at=0.3, n_samples=200, seed=1,
                                                                  settle_signs=()))
    assert s.more_answers is None and not s.can_continue and not s.can_finish
    run_simulated(s, SoftmaxUser(unit(np.arange(1.0, 7.0))), seed=2)
    assert s.stopped_because == "target" and s.can_continue and not s.can_finish
    assert s.stopping_rule == StoppingRule(0.3, 12)
    assert s.more_answers == (0 if s.n_answered >= stopping.MORE_AFTER else None)
    assert [q for q, _ in s.answers] == list(s.queries)
    np.testing.assert_array_equal(s.belief_after(s.n_answered).samples, s.belief.samples)
    with pytest.raises(ValueError, match="answer count"):
        s.belief_after(s.n_answered + 1)
    s.go_on()
    assert not s.done and not s.can_continue and s.can_finish
    s.finish()
    assert s.stopped_because == "person" and not s.can_finish


# ------------------------------------------------------------------------------- the signs the target must settle


def test_the_target_waits_for_the_signs_to_settle():
    rule = StoppingRule(0.9, 50)
    assert stopping.target_met(rule, 10, lambda: 0.95, lambda: True)
    assert not stopping.target_met(rule, 10, lambda: 0.95, lambda: False)
    assert stopping.stopped_because(rule, 10, continued=False, finished=False, expected_cosine=lambda: 0.95,
                                    exhausted=lambda: False, settled=lambda: False) is None
    assert stopping.stopped_because(rule, 50, continued=False, finished=False, expected_cosine=lambda: 0.95,
                                    exhausted=lambda: False, settled=lambda: False) == "budget"


def test_about_n_more_answers_counts_an_unsettled_sign():
    # the cosine is there; a sign at 0.9 needs z to grow from Φ⁻¹(0.9) = 1.28 to Φ⁻¹(0.95) = 1.64: (1.64/1.28)² n
    assert stopping.more_answers(10, 0.96, 0.95, 100, [0.9]) == 7
    assert stopping.more_answers(10, 0.96, 0.95, 100, [0.1]) == 7  # the more probable sign, either way
    assert stopping.more_answers(10, 0.96, 0.95, 100, [0.97, 0.99]) == 0  # settled
    assert stopping.more_answers(10, 0.9, 0.95, 100, [0.97]) == 10  # the cosine's need is the larger
    assert stopping.more_answers(10, 0.96, 0.95, 30, [0.5]) == 20  # a coin-flip sign: at most the budget left


def test_a_study_stops_at_its_target_only_with_arriving_and_a_crash_settled():
    ts = synthetic_set(30, 6, np.random.default_rng(3))  # the driving features' names: success, collision, ...
    user = SoftmaxUser(unit(np.array([1.0, 0.3, 0.5, 0.6, 0.8, 0.2])))
    fast = dict(n_queries=80, stop_at=0.6, n_samples=300, seed=4, person_model="fixed", scale_features=False)
    cosine_only = PreferenceSession.in_memory(ts, SessionConfig(**fast, settle_signs=()))
    run_simulated(cosine_only, user, seed=5)
    settled = PreferenceSession.in_memory(ts, SessionConfig(**fast))
    assert settled.settle_names == ("success", "collision")
    run_simulated(settled, user, seed=5)
    assert cosine_only.stopped_because == settled.stopped_because == "target"
    assert settled.n_answered > cosine_only.n_answered  # the cosine alone stops while a sign is open
    assert min(cosine_only.estimate().sign_probability[:2]) < 0.95  # success's or collision's sign still open
    assert min(settled.settle_probabilities()) >= 0.95 and settled.signs_settled()
    np.testing.assert_allclose(settled.settle_probabilities(), settled.estimate().sign_probability[:2])


def test_settle_signs_names_the_sets_features():
    ts = synthetic_set(8, 6, np.random.default_rng(0))
    with pytest.raises(ValueError, match="not features of the set"):
        PreferenceSession.in_memory(ts, SessionConfig(settle_signs=("arrival",)))
    with pytest.raises(ValueError, match="settle_signs"):
        SessionConfig(settle_signs="success")
    assert SessionConfig(settle_signs=["success"]).settle_signs == ("success",)  # a config.json's list
    other = synthetic_set(8, 3, np.random.default_rng(0))  # f0, f1, f2: no sign to settle unless the set names one
    assert PreferenceSession.in_memory(other, SessionConfig()).settle_names == ()
    other.meta["settle_signs"] = ["f1"]
    assert PreferenceSession.in_memory(other, SessionConfig()).settle_names == ("f1",)


def test_a_cosine_floor_holds_the_target_until_a_low_cosine_is_improbable():
    ts = synthetic_set(30, 6, np.random.default_rng(3))
    user = SoftmaxUser(unit(np.array([1.0, 0.3, 0.5, 0.6, 0.8, 0.2])))
    fast = dict(n_queries=120, stop_at=0.7, n_samples=300, seed=4, person_model="fixed", scale_features=False,
                settle_signs=())
    mean_only = PreferenceSession.in_memory(ts, SessionConfig(**fast))
    run_simulated(mean_only, user, seed=5)
    floored = PreferenceSession.in_memory(ts, SessionConfig(**fast, stop_floor=0.7))
    run_simulated(floored, user, seed=5)
    assert mean_only.floor_probability() is None
    assert mean_only.stopped_because == floored.stopped_because == "target"
    assert floored.n_answered > mean_only.n_answered and floored.floor_probability() >= 0.95
    # the floor's probability is the posterior share of samples within it of the normalised mean
    r = floored.reference_samples()
    m = r.mean(axis=0) / np.linalg.norm(r.mean(axis=0))
    assert floored.floor_probability() == np.mean(r @ m / np.linalg.norm(r, axis=1) >= 0.7)
    with pytest.raises(ValueError, match="stop_floor"):
        SessionConfig(stop_floor=1.0)
