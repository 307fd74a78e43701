"""The stopping rule: when a study ends (target, budget, fixed count, the person, exhausted) and how far it has to go.

The target is the posterior's own expected cosine ‖E[w]‖ reaching `stop_at` with the sign of every weight the study
must settle (SessionConfig.settle_signs: by default arriving's and a crash's) fixed to SIGN_CONFIDENCE, and with a
cosine floor (SessionConfig.stop_floor) its posterior probability P(cos(ŵ, w) ≥ floor) at SIGN_CONFIDENCE, once the
study has an answer and, after a growth of its pool, `min_answers` answers since that growth. Without `stop_at` a study
ends after exactly `budget` answers (`"fixed_count"`); with it the budget still ends it (`"budget"`). A person may go
on past the target (a continue record: the target no longer ends the study, the budget still does) and then finish
(`"person"`). A study whose every pair was skipped is `"exhausted"`. The expected cosine, the settled signs and
exhaustion are given as callables, computed only when the rule needs them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

__all__ = ["MORE_AFTER", "STOP_REASONS", "StoppingRule", "can_continue", "can_finish", "finish_refusal",
           "go_on_refusal", "more_answers", "stopped_because", "target_met"]

# target: the expected cosine reached stop_at; budget / fixed_count: n_queries answers; person: the person finished
# after choosing to go on past the target; exhausted: every pair was skipped
STOP_REASONS = ("target", "budget", "fixed_count", "person", "exhausted")
MORE_AFTER = 5  # answers before "about N more answers" is estimated


@dataclass(frozen=True)
class StoppingRule:
    """The rule in force: stop_at (None: no target), the answer budget, and the newest growth of the pool (the
    answers given before it, and the answers that must follow it before the target counts)."""

    stop_at: float | None
    budget: int  # the study ends at this many answers (the fixed count without stop_at)
    min_answers: int = 1  # answers since the newest growth before the target may end the study
    answered_before: int = 0  # answers given before the newest growth (0: the pool never grew)

    def __post_init__(self) -> None:
        if self.stop_at is not None and not 0 < self.stop_at < 1:
            raise ValueError(f"stop_at must be in (0, 1), got {self.stop_at}")

    @classmethod
    def of(cls, stop_at: float | None, n_queries: int, pool: Sequence[Mapping[str, Any]]) -> StoppingRule:
        """The rule of a study with this stop_at and n_queries after the growths `pool` (pool.jsonl records): the
        newest growth sets the budget and min_answers."""
        if not pool:
            return cls(stop_at, n_queries)
        last = pool[-1]
        return cls(stop_at, int(last["budget"]), int(last["min_answers"]), int(last["n_answered"]))


def _always() -> bool:
    return True


def target_met(rule: StoppingRule, n_answered: int, expected_cosine: Callable[[], float],
               settled: Callable[[], bool] = _always) -> bool:
    """Whether the target holds now: an answer, min_answers since the newest growth, ‖E[w]‖ ≥ stop_at and the
    rest settled (the signs the study must settle, its cosine floor) (False without stop_at; each callable is
    computed only when the rest holds)."""
    since = n_answered - rule.answered_before
    return (rule.stop_at is not None and n_answered > 0 and since >= rule.min_answers
            and expected_cosine() >= rule.stop_at and settled())


def stopped_because(rule: StoppingRule, n_answered: int, *, continued: bool, finished: bool,
                    expected_cosine: Callable[[], float], exhausted: Callable[[], bool],
                    settled: Callable[[], bool] = _always) -> str | None:
    """Why the study is over (one of STOP_REASONS), or None while it goes on. continued / finished: whether the
    person went on past the target / ended the study; exhausted(): whether every pair was skipped."""
    if finished:
        return "person"
    if not continued and target_met(rule, n_answered, expected_cosine, settled):
        return "target"
    if n_answered >= rule.budget:
        return "fixed_count" if rule.stop_at is None else "budget"
    if exhausted():
        return "exhausted"
    return None


def go_on_refusal(rule: StoppingRule, stopped: str | None, n_answered: int) -> str | None:
    """Why the person cannot go on past the target now, or None when they can."""
    if stopped != "target":
        return "going on is only possible when the study stopped at its target"
    if n_answered >= rule.budget:
        return "the budget of answers is spent"
    return None


def can_continue(rule: StoppingRule, stopped: str | None, n_answered: int) -> bool:
    """Whether the person may go on answering past the target: it stopped the study, and budget is left."""
    return go_on_refusal(rule, stopped, n_answered) is None


def finish_refusal(continued: bool, done: bool) -> str | None:
    """Why the person cannot finish the study now, or None when they can."""
    if not continued or done:
        return "only a study that went on past its target, and is not over, can be finished early"
    return None


def can_finish(continued: bool, done: bool) -> bool:
    """Whether the person may end the study: they went on past its target and it is not over."""
    return finish_refusal(continued, done) is None


def more_answers(n: int, expected_cosine: float, stop_at: float | None, budget: int,
                 sign_probabilities: Sequence[float] = (), sign_confidence: float = 0.95) -> int | None:
    """About how many more answers the stopping rule needs, with a posterior whose covariance shrinks like 1/n:
    1 − E[cos] shrinks like 1/n, so n·(1 − e)/(1 − stop_at) answers reach stop_at; a probability p that must reach
    sign_confidence = Φ(z*) (a sign to settle, the larger side; the cosine floor's) is Φ(z) with z growing like
    √n, so n·(z*/z)² answers reach it. The largest; None without a rule or before MORE_AFTER answers; at most the
    budget left."""
    if stop_at is None or n < MORE_AFTER:
        return None
    need = math.ceil(n * (1.0 - expected_cosine) / (1.0 - stop_at)) if expected_cosine < stop_at else n
    z_need = float(NormalDist().inv_cdf(sign_confidence))
    for p in sign_probabilities:
        p = max(p, 1.0 - p)
        if p < sign_confidence:
            z = float(NormalDist().inv_cdf(min(max(p, 0.5 + 1e-6), 1.0 - 1e-9)))
            need = max(need, math.ceil(n * min((z_need / z) ** 2, 1e6)))
    if need <= n:
        return 0
    return int(min(need - n, budget - n))
