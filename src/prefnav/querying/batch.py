"""Batch selection of b queries per round (the paper's future work): greedy top-b, and medoids for diversity.

medoids: take the top-K scoring pairs (K = candidates_per_query · b), cluster their feature differences
(sign-invariant: a pair and its reverse are the same question) with k-medoids, keep the best-scoring pair of
each cluster. This avoids asking b near-duplicates of the single most informative question.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from prefnav.learning.registry import Registry

# a batch method: (scores (Q,), pair differences x (Q, d), b, available (Q,) bool, rng) → indices of the chosen pairs
BatchMethod = Callable[[np.ndarray, np.ndarray, int, np.ndarray, np.random.Generator], np.ndarray]


def greedy(scores: np.ndarray, b: int, available: np.ndarray) -> np.ndarray:
    """Indices of the b highest scores among available (bool mask)."""
    s = np.where(available, scores, -np.inf)
    b = min(b, int(available.sum()))
    idx = np.argpartition(-s, b - 1)[:b]
    return idx[np.argsort(-s[idx])]


def _direction(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.where(n > 0, n, 1.0)


def medoids(scores: np.ndarray, x: np.ndarray, b: int, available: np.ndarray, rng: np.random.Generator,
            candidates_per_query: int = 5, iters: int = 20) -> np.ndarray:
    cand = greedy(scores, candidates_per_query * b, available)
    b = min(b, len(cand))
    if b <= 1:
        return cand[:b]
    u = _direction(x[cand])
    dist = 1.0 - np.abs(u @ u.T)  # sign-invariant cosine distance
    # k-medoids (alternating), seeded with the top candidate and farthest-point picks
    med = [0]
    for _ in range(1, b):
        med.append(int(np.argmax(dist[:, med].min(axis=1))))
    med = np.array(med)
    for _ in range(iters):
        assign = np.argmin(dist[:, med], axis=1)
        new = med.copy()
        for k in range(b):
            members = np.flatnonzero(assign == k)
            if len(members):
                new[k] = members[np.argmin(dist[np.ix_(members, members)].sum(axis=1))]
        if np.array_equal(new, med):
            break
        med = new
    assign = np.argmin(dist[:, med], axis=1)
    chosen = []
    for k in range(b):
        members = np.flatnonzero(assign == k)
        members = members if len(members) else np.array([med[k]])
        chosen.append(members[np.argmax(scores[cand[members]])])
    out = cand[np.unique(chosen)]
    if len(out) < b:  # clusters collapsed: top up greedily
        rest = np.setdiff1d(cand, out, assume_unique=False)
        out = np.concatenate([out, rest[np.argsort(-scores[rest])][: b - len(out)]])
    _ = rng  # deterministic given scores; kept in the signature for tie-breaking variants
    return out[np.argsort(-scores[out])]


def _greedy(scores: np.ndarray, x: np.ndarray, b: int, available: np.ndarray,
            rng: np.random.Generator) -> np.ndarray:
    return greedy(scores, b, available)


BATCH_METHODS: Registry[BatchMethod] = Registry("batch method", {"greedy": _greedy, "medoids": medoids})


def select(method: str, scores: np.ndarray, x: np.ndarray, b: int, available: np.ndarray,
           rng: np.random.Generator) -> np.ndarray:
    """Indices of the b pairs `method` (a name in BATCH_METHODS) picks among the available ones."""
    return BATCH_METHODS.lookup(method)(scores, x, b, available, rng)
