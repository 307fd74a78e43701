"""SoftmaxUser: the simulated human of Eq. 7, answering with P(+1) = σ(β w*·x) (and the weak model when δ > 0), and
with probability `lapse` a coin flip instead (uniform over the answers: 2 strict, 3 weak)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SoftmaxUser:
    w_true: np.ndarray  # (d,) in scaled-feature units, unit norm
    beta: float = 1.0
    delta: float = 0.0
    lapse: float = 0.0  # the share of answers that are coin flips (the inferred person model's ε)

    def __post_init__(self) -> None:
        if not 0 <= self.lapse <= 1:
            raise ValueError(f"lapse must be in [0, 1], got {self.lapse}")
        w = np.asarray(self.w_true, np.float64)
        if w.ndim != 1 or not np.all(np.isfinite(w)) or np.linalg.norm(w) == 0:
            raise ValueError("true weights must be a finite, non-zero vector")
        object.__setattr__(self, "w_true", w / np.linalg.norm(w))

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        """(..., 3): P(+1), P(−1), P(0) for feature differences x (..., d)."""
        r = self.beta * (np.asarray(x, np.float64) @ self.w_true)
        sig = lambda t: 0.5 * (1 + np.tanh(t / 2))  # noqa: E731  (stable σ)
        pos, neg = sig(r - self.delta), sig(-r - self.delta)
        p = np.stack([pos, neg, np.clip(1 - pos - neg, 0, 1)], axis=-1)
        if self.lapse:
            flip = np.array([1 / 2, 1 / 2, 0.0]) if self.delta == 0 else np.full(3, 1 / 3)
            p = self.lapse * flip + (1 - self.lapse) * p
        return p

    def answer(self, x: np.ndarray, rng: np.random.Generator) -> int:
        """One answer in {+1, −1, 0} to the query with feature difference x = Φ(a) − Φ(b)."""
        p = self.probabilities(x)
        k = rng.choice(3, p=p / p.sum())
        return (1, -1, 0)[k]
