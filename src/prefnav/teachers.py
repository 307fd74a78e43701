"""Simulated teachers after B-Pref (Lee et al. 2021): people who answer a query (a, b) of a TrajectorySet in
different ways, to test a learner's person model against answers it does not assume.

Every teacher has a w* in the study's scaled units with unit norm (the w `simulated_person.person_w` gives: β = 1
in the weights the study learns) and judges a drive by its return R = w*·Φ/scale, or with `gamma` < 1 by the
return discounted from the drive's end, Σ_t γ^(T−1−t) w*·φ_t/scale over its steps (TrajectorySet.step_phi). With
u = R(a) − R(b), an answer is, in this order:

- `skip_below` > 0 and |u| < skip_below: "can't tell" (None; PreferenceSession.skip);
- `equal_below` > 0 and |u| < equal_below: "about the same" (0) in a weak study, a coin flip in a strict one;
- else +1 (a) with probability σ(β u) (`beta`; β = inf: the better drive, a coin flip on a tie), and then with
  probability `mistake` the other answer.

SUITE: oracle (β = inf), noisy_0.3 / noisy_1 / noisy_4 (β in scaled units; noisy_1 is the fixed person model's own
person), mistake (an oracle that flips 10% of its answers: B-Pref's ε = 0.1), myopic (an oracle on the return
discounted by γ = 0.9 from the end: the ending and the last few steps), skip (an oracle that skips a pair whose
returns differ by less than 0.3) and equal (an oracle that finds such a pair "about the same"). Any `noisy_B` names
a softmax teacher of rationality B.

In the inferred person model's terms (learning.person: with probability ε a coin flip, else σ(β w·x)), a teacher
that flips a share m of its answers has ε = 2m and β its own; `model_beta` / `model_lapse` say so, None where the
teacher is not of that form (myopic, equal). Each answer's randomness is seeded as the simulated person's:
default_rng([seed, 11, query id]) (`run_teacher`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefnav.trajectory import TrajectorySet

SKIP_BELOW = 0.3  # |w*·(Φa − Φb)| in scaled units: P(agree) ≈ 0.57 for the β = 1 person
EQUAL_BELOW = 0.3


@dataclass(frozen=True)
class Teacher:
    name: str
    beta: float = math.inf  # rationality on u (inf: always the better drive)
    mistake: float = 0.0  # share of answers flipped after the choice (B-Pref's ε)
    gamma: float = 1.0  # discount from the drive's end (1: the whole return)
    skip_below: float = 0.0  # "can't tell" when |u| is below this
    equal_below: float = 0.0  # "about the same" (weak) or a coin flip (strict) when |u| is below this

    def __post_init__(self) -> None:
        if not self.beta > 0 or not 0 <= self.mistake <= 1 or not 0 < self.gamma <= 1:
            raise ValueError(f"teacher {self.name}: beta > 0, mistake in [0, 1], gamma in (0, 1]")
        if self.skip_below < 0 or self.equal_below < 0:
            raise ValueError(f"teacher {self.name}: thresholds must be >= 0")

    @property
    def model_beta(self) -> float | None:
        """β in the inferred person model's terms (inf: deterministic); None where the teacher is not of its form."""
        return None if self.gamma < 1 or self.equal_below > 0 else self.beta

    @property
    def model_lapse(self) -> float | None:
        """ε in the inferred person model's terms (a coin flip with probability ε = 2 × the flipped share)."""
        return None if self.gamma < 1 or self.equal_below > 0 else 2 * self.mistake

    def returns(self, trajset: TrajectorySet, scale: np.ndarray, w: np.ndarray) -> np.ndarray:
        """(N,) each drive's return w·Φ/scale, discounted from its end when gamma < 1 (needs step_phi)."""
        w = np.asarray(w, np.float64) / np.asarray(scale, np.float64)
        if self.gamma == 1:
            return np.asarray(trajset.phi, np.float64) @ w
        if trajset.step_phi is None or trajset.offsets is None:
            raise ValueError(f"teacher {self.name} discounts per step: the set has no step_phi")
        per_step = np.asarray(trajset.step_phi, np.float64) @ w
        out = np.empty(trajset.n)
        for i in range(trajset.n):
            r = per_step[trajset.steps(i)]
            out[i] = float(r @ self.gamma ** np.arange(len(r) - 1, -1, -1, dtype=np.float64))
        return out

    def answer(self, u: float, rng: np.random.Generator, weak: bool = False) -> int | None:
        """The answer to a query whose drives' returns differ by u = R(a) − R(b): +1 (a), −1 (b), 0 (about the same,
        weak studies only) or None (can't tell)."""
        if abs(u) < self.skip_below:
            return None
        coin = rng.random()
        if abs(u) < self.equal_below:
            return 0 if weak else (1 if coin < 0.5 else -1)
        if math.isinf(self.beta):
            y = (1 if u > 0 else -1) if u != 0 else (1 if coin < 0.5 else -1)
        else:
            y = 1 if coin < 0.5 * (1 + math.tanh(self.beta * u / 2)) else -1
        if self.mistake and rng.random() < self.mistake:
            y = -y
        return y


SUITE: dict[str, Teacher] = {t.name: t for t in (
    Teacher("oracle"),
    Teacher("noisy_0.3", beta=0.3),
    Teacher("noisy_1", beta=1.0),
    Teacher("noisy_4", beta=4.0),
    Teacher("mistake", mistake=0.1),
    Teacher("myopic", gamma=0.9),
    Teacher("skip", skip_below=SKIP_BELOW),
    Teacher("equal", equal_below=EQUAL_BELOW),
)}


def teacher(name: str) -> Teacher:
    """A teacher of SUITE, or `noisy_B` for a softmax teacher of rationality B. ValueError for another name."""
    if name in SUITE:
        return SUITE[name]
    if name.startswith("noisy_"):
        try:
            return Teacher(name, beta=float(name[len("noisy_"):]))
        except ValueError:
            pass
    raise ValueError(f"unknown teacher {name!r}; choose from {list(SUITE)} or noisy_B (B > 0)")


def run_teacher(session: Any, t: Teacher, w_true: np.ndarray, seed: int,
                on_answer: Callable[[int], None] | None = None) -> int:
    """Answer (or skip) every remaining query of a PreferenceSession as teacher `t` with w* = w_true (scaled units,
    unit norm, the gauge the study learns in); each query's randomness from default_rng([seed, 11, query id]).
    on_answer(n_answers) after each answer. Returns the number of queries skipped."""
    R = t.returns(session.trajset, session.scaling.scale, w_true)
    weak = bool(session.config.weak)
    skipped = 0
    while (q := session.ask()) is not None:
        y = t.answer(float(R[q.a] - R[q.b]), np.random.default_rng([seed, 11, q.id]), weak)
        if y is None:
            session.skip(q.id)
            skipped += 1
            continue
        session.tell(q.id, y)
        if on_answer is not None:
            on_answer(session.n_answered)
    return skipped
