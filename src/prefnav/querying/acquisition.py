"""Query scores over all C(N, 2) pairs at once, from belief samples W (M, d) and pair differences X (Q, d).

mutual_information (Eq. 3):  MI(q) = H(mean_m P(·|w_m, q)) − mean_m H(P(·|w_m, q))   [bits]
  which equals (1/M) Σ_m Σ_r P_r log2(M · P_r / Σ_m' P_r) of the paper.
volume_removal: −Σ_r (mean_m P_r)², i.e. minimising the expected remaining volume (higher score is better).
information_rate (beyond the paper): MI(q) / seconds(q), bits per modelled second of a person's time
  (querying.human_time): a short, clear pair beats a long one that is barely more informative.
random: uniform scores. thompson: the pair of argmax trajectories under two posterior draws.
expected_cosine (beyond the paper): E_answer ‖E[w | data, answer]‖, the expected cosine similarity between the
  posterior-mean estimate and w after the answer, under the current belief — one-step Bayes-optimal for the
  Fig. 6 measure: with unit w, E[cos(ŵ, w)] = ‖E[w]‖ when ŵ is the normalised posterior mean.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from prefnav.learning import jaxcache
from prefnav.learning.likelihood import answer_logprobs

jaxcache.enable()

OPTIMIZERS = ("random", "mutual_information", "volume_removal", "thompson", "expected_cosine", "information_rate")

_LOG2 = float(np.log(2.0))


def all_pairs(n: int) -> np.ndarray:
    """(C(n, 2), 2) int index pairs (a < b) in lexicographic order."""
    a, b = np.triu_indices(n, k=1)
    return np.stack([a, b], axis=1)


def pair_differences(phi_scaled: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    return np.asarray(phi_scaled[pairs[:, 0]] - phi_scaled[pairs[:, 1]], np.float32)


def _binary(r):
    """p = σ(r), log p, log q for q = 1 − p, with one exp and one log1p per element: e = exp(−|r|)."""
    e = jnp.exp(-jnp.abs(r))
    lp = jnp.minimum(r, 0.0) - jnp.log1p(e)
    p = jnp.where(r >= 0, 1.0, e) / (1.0 + e)
    return p, lp, lp - r  # log q = log p − r


def _entropy_terms(w, x, beta: float, delta: float):
    """(H of the mean prediction, mean over samples of H of each sample's prediction), both (Q,) in nats."""
    r = beta * (w @ x.T)  # (M, Q)
    if delta == 0.0:
        p, lp, lq = _binary(r)
        h_user = -jnp.mean(p * lp + (1.0 - p) * lq, axis=0)
        pbar = jnp.mean(p, axis=0)
        qbar = 1.0 - pbar
        h_pred = -(pbar * jnp.log(pbar) + qbar * jnp.log(qbar))
        return h_pred, h_user, jnp.stack([pbar, qbar], axis=-1)
    logs = answer_logprobs(r, delta)  # (M, Q, 3)
    p = jnp.exp(logs)
    pbar = jnp.mean(p, axis=0)
    h_pred = -jnp.sum(jnp.where(pbar > 0, pbar * jnp.log(pbar), 0.0), axis=-1)
    h_user = -jnp.mean(jnp.sum(jnp.where(p > 0, p * logs, 0.0), axis=-1), axis=0)
    return h_pred, h_user, pbar


QUERY_BLOCK = 64  # queries per block: keeps the (M, block) intermediates in cache (5x faster at M = 3000)


def _by_blocks(fn, x: jax.Array, block: int = QUERY_BLOCK) -> jax.Array:
    """fn over x (Q, d) in blocks of queries (zero-padded), concatenated back to (Q,)."""
    q = x.shape[0]
    nb = -(-q // block)
    xb = jnp.pad(x, ((0, nb * block - q), (0, 0))).reshape(nb, block, x.shape[1])
    return jax.lax.map(fn, xb).reshape(-1)[:q]


@functools.partial(jax.jit, static_argnames=("beta", "delta"))
def mutual_information(w: jax.Array, x: jax.Array, beta: float = 1.0, delta: float = 0.0) -> jax.Array:
    """MI in bits for every query: w (M, d) float32 samples, x (Q, d) differences → (Q,)."""
    def block(xk):
        h_pred, h_user, _ = _entropy_terms(w, xk, beta, delta)
        return h_pred - h_user

    return _by_blocks(block, x) / _LOG2


@functools.partial(jax.jit, static_argnames=("beta", "delta"))
def volume_removal(w: jax.Array, x: jax.Array, beta: float = 1.0, delta: float = 0.0) -> jax.Array:
    """Negative expected remaining volume Σ_r (mean_m P_r)² (higher = removes more volume)."""
    return _by_blocks(lambda xk: -jnp.sum(_entropy_terms(w, xk, beta, delta)[2] ** 2, axis=-1), x)


@functools.partial(jax.jit, static_argnames=("beta", "delta"))
def expected_cosine(w: jax.Array, x: jax.Array, beta: float = 1.0, delta: float = 0.0) -> jax.Array:
    """Σ_answers ‖(1/M) Σ_m P(answer | w_m, q) w_m‖ for every query q → (Q,)."""
    def block(xk):
        r = beta * (w @ xk.T)
        if delta == 0.0:
            p, _, _ = _binary(r)
            probs = (p, 1.0 - p)
        else:
            lps = answer_logprobs(r, delta)
            probs = tuple(jnp.exp(lps[..., k]) for k in range(3))
        return sum(jnp.linalg.norm(pk.T @ w, axis=-1) for pk in probs) / w.shape[0]

    return _by_blocks(block, x)


def mutual_information_reference(w: np.ndarray, x: np.ndarray, beta: float = 1.0) -> np.ndarray:
    """Eq. 3 literally, as a slow loop over queries and answers (for tests)."""
    m = w.shape[0]
    out = np.zeros(x.shape[0])
    for q in range(x.shape[0]):
        pa = 1.0 / (1.0 + np.exp(-beta * (w @ x[q])))
        total = 0.0
        for pr in (pa, 1.0 - pa):
            s = pr.sum()
            total += np.sum(pr * np.log2(m * pr / s))
        out[q] = total / m
    return out


SCORE_BUDGET = 1_250_000  # samples × pairs per score evaluation: 1000 samples over C(50, 2) pairs fit in it


def selection_samples(w: np.ndarray, n_pairs: int, budget: int = SCORE_BUDGET, min_samples: int = 200) -> np.ndarray:
    """The belief samples a score uses: all of them, or an evenly spaced subset when samples × pairs would exceed
    the budget (a 200-drive pool has 19,900 pairs: 250 of 1000 samples keep one selection near 25 ms)."""
    m = max(min_samples, budget // max(n_pairs, 1))
    if len(w) <= m:
        return w
    return w[np.linspace(0, len(w) - 1, m).astype(int)]


def scores(optimizer: str, w: np.ndarray, x: np.ndarray, beta: float, delta: float,
           rng: np.random.Generator, cost_s: np.ndarray | None = None) -> np.ndarray:
    """Scores (Q,) for the score-based optimizers (higher is better); cost_s (Q,) > 0 is information_rate's cost."""
    if optimizer == "random":
        return rng.random(x.shape[0])
    wj = jnp.asarray(w, jnp.float32)
    xj = jnp.asarray(x, jnp.float32)
    if optimizer == "mutual_information":
        return np.asarray(mutual_information(wj, xj, float(beta), float(delta)), np.float64)
    if optimizer == "information_rate":
        mi = np.asarray(mutual_information(wj, xj, float(beta), float(delta)), np.float64)
        return mi / (np.ones_like(mi) if cost_s is None else np.asarray(cost_s, np.float64))
    if optimizer == "volume_removal":
        return np.asarray(volume_removal(wj, xj, float(beta), float(delta)), np.float64)
    if optimizer == "expected_cosine":
        return np.asarray(expected_cosine(wj, xj, float(beta), float(delta)), np.float64)
    raise ValueError(f"unknown optimizer {optimizer!r}; choose from {OPTIMIZERS}")


def thompson_pair(w: np.ndarray, phi_scaled: np.ndarray, rng: np.random.Generator,
                  exclude: set[tuple[int, int]] = frozenset()) -> tuple[int, int]:
    """The best trajectories under two independent posterior draws (second best if they coincide)."""
    for _ in range(16):
        i, j = rng.choice(len(w), size=2, replace=False)
        ra, rb = phi_scaled @ w[i], phi_scaled @ w[j]
        a = int(np.argmax(ra))
        order = np.argsort(-rb)
        b = int(order[0] if order[0] != a else order[1])
        pair = (min(a, b), max(a, b))
        if pair not in exclude:
            return pair
    free = [tuple(p) for p in all_pairs(len(phi_scaled)) if tuple(p) not in exclude]
    return free[int(rng.integers(len(free)))]
