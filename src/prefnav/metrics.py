"""Learning metrics: cosine similarity to the true w* (posterior mean and mean of per-sample cosines), and regret."""

from __future__ import annotations

import numpy as np


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))


def cosine_of_mean(samples: np.ndarray, w_true: np.ndarray) -> float:
    """cos(mean(w_m)/‖·‖, w*) — the Fig. 6 measure."""
    return cosine(samples.mean(axis=0), w_true)


def mean_cosine(samples: np.ndarray, w_true: np.ndarray) -> float:
    """(1/M) Σ_m cos(w_m, w*)."""
    u = samples / np.linalg.norm(samples, axis=1, keepdims=True)
    return float(np.mean(u @ (w_true / np.linalg.norm(w_true))))


def regret(w_hat: np.ndarray, w_true: np.ndarray, phi_scaled: np.ndarray) -> float:
    """True reward lost by choosing the trajectory best under w_hat instead of the best under w* (scaled units)."""
    true_r = phi_scaled @ (w_true / np.linalg.norm(w_true))
    return float(true_r.max() - true_r[int(np.argmax(phi_scaled @ w_hat))])

