"""A study's verdict in plain words: which weights the answers determine, which they do not, and warnings where
the reward as learned may pay for what its feature definitions penalise."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from prefnav import set_meta
from prefnav.features import WRONG_SIGN_MEANS

SIGN_CONFIDENCE = 0.95  # a weight's sign is "determined" when the posterior puts at least this on it
RANDOM_BETA = 0.5  # the person's answers are "close to random" when β's 90% interval lies below this
# ... "consistent" when β's posterior mean is at least CONSISTENT_BETA and its interval above RANDOM_BETA; "not very
# consistent" when the mean is below it and the interval below twice it; else "not clear yet"
CONSISTENT_BETA = 1.0
SLIPS = 0.1  # a lapse rate at or above this is named as slips


class Verdict(NamedTuple):
    trustworthy: bool  # the stop target was met (or no target) and no warning stands
    determined: list[str]  # features whose sign the posterior fixes with >= SIGN_CONFIDENCE
    undetermined: list[str]  # the others, but for the reference features (weight 0 by convention)
    warnings: list[str]
    lines: list[str]  # the verdict as sentences, for terminals and reports


def verdict(est: Any, stopped_because: str | None, stop_at: float | None,
            confidence: float = SIGN_CONFIDENCE, wrong_sign_means: Mapping[str, str] = WRONG_SIGN_MEANS,
            attention_checks: Mapping[str, Any] | None = None) -> Verdict:
    """The verdict of an Estimate (session.Estimate) after a study that stopped for `stopped_because`;
    wrong_sign_means says what a wrong-signed weight does, per feature (the trajectory set's, set_meta);
    attention_checks: weights.json's record of them (None: checks off): a line, and a warning when any failed."""
    names = list(est.names)
    sign_p = np.asarray(est.sign_probability, dtype=np.float64)
    implied_p = np.asarray(est.implied_sign_probability, dtype=np.float64)
    reference = [n for n, p in zip(names, sign_p, strict=True) if np.isnan(p)]
    determined = [n for n, p in zip(names, sign_p, strict=True) if p >= confidence]
    undetermined = [n for n in names if n not in determined and n not in reference]
    warnings = []
    for n, p in zip(names, implied_p, strict=True):
        if np.isfinite(p) and 1.0 - p > 1.0 - confidence:
            warnings.append(f"the reward as learned {wrong_sign_means.get(n, f'has a wrong-signed {n} weight')} "
                            f"with probability {1.0 - p:.2f} ({n} weight)")
    lines = []
    ec = float(est.expected_cosine)
    if stopped_because == "target":
        lines.append(f"Stopped after {est.n_answers} answers: the expected cosine {ec:.3f} reached the target "
                     f"{stop_at:.2f}.")
    elif stopped_because == "budget":
        lines.append(f"Stopped after {est.n_answers} answers, the budget, with the expected cosine at {ec:.3f}, "
                     f"short of the target {stop_at:.2f}: a weight not determined below may be wrong.")
    elif stopped_because == "person":
        lines.append(f"Finished by the person after {est.n_answers} answers, going on past the target "
                     f"{stop_at:.2f}; expected cosine {ec:.3f}.")
    elif stopped_because == "exhausted":
        lines.append(f"Stopped after {est.n_answers} answers: every remaining pair was skipped (\"can't tell\"); "
                     f"expected cosine {ec:.3f}.")
    elif stopped_because == "fixed_count":
        lines.append(f"{est.n_answers} answers (a fixed count); expected cosine {ec:.3f}.")
    else:
        lines.append(f"{est.n_answers} answers so far; expected cosine {ec:.3f}.")
    if determined:
        lines.append(f"Determined (sign certain to >= {confidence:.0%}): "
                     + ", ".join(f"{n} ({p:.2f})" for n, p in zip(names, sign_p, strict=True) if n in determined)
                     + ".")
    if undetermined:
        lines.append("Not determined: " + ", ".join(f"{n} (sign probability {p:.2f})"
                                                    for n, p in zip(names, sign_p, strict=True)
                                                    if n in undetermined) + ".")
    if reference:
        lines.append(f"Reference (weight 0): {', '.join(reference)}. Every drive has exactly one ending, so "
                     "preferences fix the endings' rewards only relative to each other; the others are measured "
                     "against this one.")
    person = getattr(est, "person", None)
    if person is not None:  # the inferred person model only
        lines.append(person_line(person))
    if attention_checks is not None:
        line, warning = attention_line(attention_checks)
        lines.append(line)
        if warning:
            warnings.append(warning)
    lines += [f"Warning: {w}." for w in warnings]
    target_met = (stopped_because in ("target", "fixed_count") or stop_at is None
                  or (stopped_because == "person" and ec >= stop_at))
    return Verdict(bool(target_met and not warnings and stopped_because is not None), determined, undetermined,
                   warnings, lines)


def _num(x: float) -> str:
    return f"{x:.2f}" if x < 1 else f"{x:.1f}" if x < 10 else f"{x:.0f}"


def person_line(person: Any) -> str:
    """How consistent the person was, in plain words, from a learning.person.PersonEstimate (β, ε and intervals)."""
    lo, hi = person.beta_90
    numbers = f"β ≈ {_num(person.beta)}, 90% {_num(lo)}–{_num(hi)}; lapses ≈ {person.lapse:.0%}"
    slips = (f"; about {person.lapse:.0%} of the answers look like slips (against a clear preference)"
             if person.lapse >= SLIPS else "")
    if hi < RANDOM_BETA:
        return (f"Answers were close to random ({numbers}){slips}: each says little about the weights, which stay "
                "uncertain however many answers are given.")
    if lo >= RANDOM_BETA and person.beta >= CONSISTENT_BETA:
        return f"Answers were consistent ({numbers}){slips}."
    if person.beta < CONSISTENT_BETA and hi < 2 * CONSISTENT_BETA:
        return (f"Answers were not very consistent ({numbers}){slips}: each says little, so the weights need many "
                "answers.")
    return (f"How consistent the answers are is not clear yet ({numbers}){slips}: too few answers to tell a "
            "decisive person from a nearly random one.")


def attention_line(checks: Mapping[str, Any]) -> tuple[str, str | None]:
    """The verdict's line on the attention checks (weights.json's attention_checks), and a warning when the person
    failed any: they chose the drive every reward with the declared signs ranks lower."""
    asked, answered, failed = len(checks["asked"]), len(checks["answered"]), len(checks["failed"])
    passed = len(checks["passed"])
    line = (f"Attention checks (one query in {checks['every']}, a pair the features' signs decide): {asked} asked, "
            f"{answered} answered, {passed} passed, {failed} failed.")
    if not failed:
        return line, None
    which = "; ".join(checks.get("failures") or ())
    return line, (f"the person chose the worse drive in {failed} of {answered} attention checks"
                  f"{f' ({which})' if which else ''}: their answers may be careless")


def sign_determined(p: float, confidence: float = SIGN_CONFIDENCE) -> bool:
    """Whether a sign probability fixes the sign: at least `confidence` (NaN, a reference weight's: no)."""
    return bool(np.isfinite(p) and p >= confidence)


def probably_wrong_signed(implied_p: float) -> bool:
    """Whether an implied-sign probability says the reward more likely has the sign its feature definition forbids
    (below 1/2; NaN, no implied sign: no)."""
    return bool(np.isfinite(implied_p) and implied_p < 0.5)


def wrong_signed(names: Sequence[str], w_raw: Sequence[float], meta: Mapping[str, Any]) -> list[str]:
    """The features whose weight in w_raw has the other sign than the set implies (e.g. a reward paying for a
    crash has a negative collision weight); a weight of 0 (a reference feature) has no sign."""
    names = list(names)
    implied = set_meta.implied_signs(meta, names)
    return [n for n, w in zip(names, w_raw, strict=True) if implied.get(n, 0) and np.sign(w) == -implied[n]]


def pays_for_crash(names: Sequence[str], w_raw: Sequence[float], meta: Mapping[str, Any]) -> bool:
    """Whether a reward w_raw pays for a crash: the collision weight has the other sign than the set implies."""
    return "collision" in wrong_signed(names, w_raw, meta)
