"""Query optimizers (the OPTIMIZERS registry) and their scores over all C(N, 2) pairs at once, from belief samples
W (M, d) and pair differences X (Q, d). Every optimizer chooses pairs through one interface,
`OPTIMIZERS[name].choose(candidates, b, available, batch_method, rng)`; all but thompson score every pair
(`scores(name, ...)`) and leave the round's b pairs to a batch method.

mutual_information (Eq. 3):  MI(q) = H(mean_m P(·|w_m, q)) − mean_m H(P(·|w_m, q))   [bits]
  which equals (1/M) Σ_m Σ_r P_r log2(M · P_r / Σ_m' P_r) of the paper.
volume_removal: −Σ_r (mean_m P_r)², i.e. minimising the expected remaining volume (higher score is better).
information_rate (beyond the paper): MI(q) / seconds(q), bits per modelled second of a person's time
  (querying.human_time): a short, clear pair beats a long one that is barely more informative.
random: uniform scores. thompson (no scores): the pair of argmax trajectories under two posterior draws.
sign_information (beyond the paper): I(answer; sign pattern of w) in bits, the information an answer carries about
  which signs the weights have (samples grouped by their sign vector): H(mean P) − Σ_g π_g H(mean_{m∈g} P). A
  wrong-signed weight is the error RL exploits (a reward paying for a crash); plain MI also spends answers on
  magnitudes. sign_information_rate: the same per modelled second of the person's time.
expected_cosine (beyond the paper): E_answer ‖E[w | data, answer]‖, the expected cosine similarity between the
  posterior-mean estimate and w after the answer, under the current belief — one-step Bayes-optimal for the
  Fig. 6 measure: with unit w, E[cos(ŵ, w)] = ‖E[w]‖ when ŵ is the normalised posterior mean.

Every score takes the answer model's rationality `beta` as one number (the fixed person model) or one per sample
(M,), with an optional lapse rate per sample (M,) (the inferred person model, learning.person): then
P(r | w_m, q) = ε_m/K + (1 − ε_m) P_βm(r | w_m, q), K the number of answers, so every score marginalises over the
person's β and ε through the joint posterior draws. A scalar beta and no lapses take exactly the original path.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from prefnav.learning import jaxcache
from prefnav.learning.likelihood import answer_logprobs
from prefnav.learning.registry import Registry
from prefnav.querying import batch

jaxcache.enable()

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


def _person_probs(w, x, beta, lapse, delta: float):
    """(probabilities, log-probabilities) of the answers, each (M, Q, R) (R = 2 strict, 3 weak), for per-sample β (M,)
    and lapse rates ε (M,): P = ε/R + (1 − ε) P_β. Strict answers: one exp and two logs per element (a log of 0, for
    ε = 0 and P_β rounded to 0, is -inf, which callers weigh by P = 0 through _plogp)."""
    r = beta[:, None] * (w @ x.T)  # (M, Q)
    if delta == 0.0:
        e = jnp.exp(-jnp.abs(r))
        p_soft = jnp.where(r >= 0, 1.0, e) / (1.0 + e)
        slip, keep = (0.5 * lapse)[:, None], (1.0 - lapse)[:, None]
        p = slip + keep * p_soft
        q = slip + keep * (1.0 - p_soft)
        probs = jnp.stack([p, q], axis=-1)
        return probs, jnp.log(probs)
    logs = answer_logprobs(r, delta)
    log_slip = (jnp.log(lapse) - jnp.log(3.0))[:, None, None]
    logs = jnp.logaddexp(log_slip, jnp.log1p(-lapse)[:, None, None] + logs)
    return jnp.exp(logs), logs


def _plogp(p, logs):
    return jnp.where(p > 0, p * logs, 0.0)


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


@functools.partial(jax.jit, static_argnames=("beta", "delta"))
def sign_information(w: jax.Array, groups: jax.Array, x: jax.Array, beta: float = 1.0, delta: float = 0.0
                     ) -> jax.Array:
    """I(answer; sign group) in bits for every query: w (M, d) samples, groups (K, M) the averaging matrix of the
    samples' sign groups (row k: 1/n_k on group k's samples, empty rows 0), x (Q, d) → (Q,)."""
    weight = jnp.sum(groups > 0, axis=1) / w.shape[0]  # π_k

    def entropy(p):  # (..., R) probabilities → (...,) nats
        return -jnp.sum(jnp.where(p > 0, p * jnp.log(jnp.where(p > 0, p, 1.0)), 0.0), axis=-1)

    def block(xk):
        r = beta * (w @ xk.T)  # (M, Q)
        if delta == 0.0:
            p, _, _ = _binary(r)
            probs = jnp.stack([p, 1.0 - p], axis=-1)  # (M, Q, 2)
        else:
            probs = jnp.exp(answer_logprobs(r, delta))  # (M, Q, 3)
        h_pred = entropy(jnp.mean(probs, axis=0))
        by_group = jnp.einsum("km,mqr->kqr", groups, probs)  # (K, Q, R)
        return h_pred - jnp.einsum("k,kq->q", weight, entropy(by_group))

    return _by_blocks(block, x) / _LOG2


@functools.partial(jax.jit, static_argnames=("delta",))
def mutual_information_person(w: jax.Array, x: jax.Array, beta: jax.Array, lapse: jax.Array, delta: float = 0.0
                              ) -> jax.Array:
    """mutual_information with per-sample β (M,) and lapse rates ε (M,)."""
    def block(xk):
        if delta == 0.0:  # the two answers without stacking them (a third faster)
            r = beta[:, None] * (w @ xk.T)
            e = jnp.exp(-jnp.abs(r))
            p_soft = jnp.where(r >= 0, 1.0, e) / (1.0 + e)
            slip, keep = (0.5 * lapse)[:, None], (1.0 - lapse)[:, None]
            p, q = slip + keep * p_soft, slip + keep * (1.0 - p_soft)
            h_user = -jnp.mean(_plogp(p, jnp.log(p)) + _plogp(q, jnp.log(q)), axis=0)
            pbar = jnp.mean(p, axis=0)
            qbar = 1.0 - pbar
            return -(_plogp(pbar, jnp.log(pbar)) + _plogp(qbar, jnp.log(qbar))) - h_user
        p, logs = _person_probs(w, xk, beta, lapse, delta)
        pbar = jnp.mean(p, axis=0)
        h_pred = -jnp.sum(_plogp(pbar, jnp.log(jnp.where(pbar > 0, pbar, 1.0))), axis=-1)
        return h_pred + jnp.mean(jnp.sum(_plogp(p, logs), axis=-1), axis=0)

    return _by_blocks(block, x) / _LOG2


@functools.partial(jax.jit, static_argnames=("delta",))
def volume_removal_person(w: jax.Array, x: jax.Array, beta: jax.Array, lapse: jax.Array, delta: float = 0.0
                          ) -> jax.Array:
    """volume_removal with per-sample β (M,) and lapse rates ε (M,)."""
    return _by_blocks(lambda xk: -jnp.sum(jnp.mean(_person_probs(w, xk, beta, lapse, delta)[0], axis=0) ** 2,
                                          axis=-1), x)


@functools.partial(jax.jit, static_argnames=("delta",))
def expected_cosine_person(w: jax.Array, x: jax.Array, beta: jax.Array, lapse: jax.Array, delta: float = 0.0
                           ) -> jax.Array:
    """expected_cosine with per-sample β (M,) and lapse rates ε (M,)."""
    def block(xk):
        p, _ = _person_probs(w, xk, beta, lapse, delta)  # (M, Q, R)
        return jnp.sum(jnp.linalg.norm(jnp.einsum("mqr,md->qrd", p, w), axis=-1), axis=-1) / w.shape[0]

    return _by_blocks(block, x)


@functools.partial(jax.jit, static_argnames=("delta",))
def sign_information_person(w: jax.Array, groups: jax.Array, x: jax.Array, beta: jax.Array, lapse: jax.Array,
                            delta: float = 0.0) -> jax.Array:
    """sign_information with per-sample β (M,) and lapse rates ε (M,)."""
    weight = jnp.sum(groups > 0, axis=1) / w.shape[0]

    def entropy(p):
        return -jnp.sum(jnp.where(p > 0, p * jnp.log(jnp.where(p > 0, p, 1.0)), 0.0), axis=-1)

    def block(xk):
        probs, _ = _person_probs(w, xk, beta, lapse, delta)
        by_group = jnp.einsum("km,mqr->kqr", groups, probs)
        return entropy(jnp.mean(probs, axis=0)) - jnp.einsum("k,kq->q", weight, entropy(by_group))

    return _by_blocks(block, x) / _LOG2


def sign_groups(w: np.ndarray) -> np.ndarray:
    """(2**d, M) float32 averaging matrix of the samples' sign vectors (w > 0 per feature; a weight fixed at 0 puts
    every sample in one group for it): row k holds 1/n_k on the samples of sign pattern k, 0 elsewhere."""
    m, d = w.shape
    ids = (np.asarray(w) > 0).astype(np.int64) @ (1 << np.arange(d, dtype=np.int64))
    groups = np.zeros((1 << d, m), np.float32)
    groups[ids, np.arange(m)] = 1.0
    return groups / np.maximum(groups.sum(axis=1, keepdims=True), 1.0)


def sign_information_reference(w: np.ndarray, x: np.ndarray, beta: float | np.ndarray = 1.0,
                               lapse: np.ndarray | None = None) -> np.ndarray:
    """I(answer; sign pattern) by its definition, a slow loop over queries and groups (for tests); beta one number or
    one per sample, lapse None or one per sample."""
    keys = [tuple(row) for row in (w > 0)]
    out = np.zeros(x.shape[0])
    for q in range(x.shape[0]):
        pa = 1.0 / (1.0 + np.exp(-beta * (w @ x[q])))
        if lapse is not None:
            pa = lapse / 2 + (1 - lapse) * pa
        h = lambda p: -sum(v * np.log2(v) for v in (p, 1.0 - p) if v > 0)  # noqa: E731
        cond = 0.0
        for key in set(keys):
            idx = [i for i, k in enumerate(keys) if k == key]
            cond += len(idx) / len(w) * h(pa[idx].mean())
        out[q] = h(pa.mean()) - cond
    return out


def mutual_information_reference(w: np.ndarray, x: np.ndarray, beta: float | np.ndarray = 1.0,
                                 lapse: np.ndarray | None = None) -> np.ndarray:
    """Eq. 3 literally, as a slow loop over queries and answers (for tests); beta one number or one per sample, lapse
    None or one per sample (a strict answer is then a coin flip with probability lapse)."""
    m = w.shape[0]
    out = np.zeros(x.shape[0])
    for q in range(x.shape[0]):
        pa = 1.0 / (1.0 + np.exp(-beta * (w @ x[q])))
        if lapse is not None:
            pa = lapse / 2 + (1 - lapse) * pa
        total = 0.0
        for pr in (pa, 1.0 - pa):
            s = pr.sum()
            total += np.sum(pr * np.log2(m * pr / s))
        out[q] = total / m
    return out


SCORE_BUDGET = 1_250_000  # samples × pairs per score evaluation: 1000 samples over C(50, 2) pairs fit in it


def selection_index(n_samples: int, n_pairs: int, budget: int = SCORE_BUDGET, min_samples: int = 200
                    ) -> np.ndarray | None:
    """Which belief samples a score uses: None for all of them, else the indices of an evenly spaced subset when
    samples × pairs would exceed the budget (a 200-drive pool has 19,900 pairs: 250 of 1000 samples keep one
    selection near 25 ms)."""
    m = max(min_samples, budget // max(n_pairs, 1))
    if n_samples <= m:
        return None
    return np.linspace(0, n_samples - 1, m).astype(int)


def selection_samples(w: np.ndarray, n_pairs: int, budget: int = SCORE_BUDGET, min_samples: int = 200) -> np.ndarray:
    """The belief samples a score uses (selection_index): all of them, or an evenly spaced subset."""
    idx = selection_index(len(w), n_pairs, budget, min_samples)
    return w if idx is None else w[idx]


class Candidates(NamedTuple):
    """What an optimizer chooses from: the belief's samples and every pair of the pool."""

    w: np.ndarray  # (M, d) belief samples, all of them (a score thins them with selection_samples)
    phi: np.ndarray  # (N, d) the drives' features in learning units
    pairs: np.ndarray  # (Q, 2) all_pairs(N)
    x: np.ndarray  # (Q, d) pair_differences(phi, pairs)
    beta: float | np.ndarray  # the fixed model's β, or (M,) each sample's β (the inferred person model)
    delta: float  # the weak-answer threshold (0: strict answers)
    cost_s: np.ndarray | None = None  # (Q,) > 0: modelled seconds per pair (information_rate's cost)
    lapse: np.ndarray | None = None  # (M,) each sample's lapse rate (the inferred person model); None: no lapses

    def selected(self) -> tuple[np.ndarray, float | np.ndarray, np.ndarray | None]:
        """(w, beta, lapse) of the samples a score uses (selection_index), per-sample arrays thinned alike."""
        idx = selection_index(len(self.w), len(self.x))
        if idx is None:
            return self.w, self.beta, self.lapse
        beta = self.beta if np.ndim(self.beta) == 0 else np.asarray(self.beta)[idx]
        return self.w[idx], beta, None if self.lapse is None else np.asarray(self.lapse)[idx]


class Optimizer(Protocol):
    def choose(self, c: Candidates, b: int, available: np.ndarray, batch_method: str,
               rng: np.random.Generator) -> np.ndarray:
        """Indices into c.pairs of at most b distinct pairs, all of them available ((Q,) bool)."""
        ...


# a score: (w (M, d), x (Q, d), beta (a number or (M,)), delta, rng, cost_s, lapse ((M,) or None)) → (Q,) float64,
# higher is better
Score = Callable[[np.ndarray, np.ndarray, float | np.ndarray, float, np.random.Generator, np.ndarray | None,
                  np.ndarray | None], np.ndarray]


@dataclass(frozen=True)
class Scored:
    """An optimizer that scores every pair; the batch method picks the round's b pairs from the scores."""

    score: Score

    def choose(self, c: Candidates, b: int, available: np.ndarray, batch_method: str,
               rng: np.random.Generator) -> np.ndarray:
        w, beta, lapse = c.selected()
        s = self.score(w, c.x, beta, c.delta, rng, c.cost_s, lapse)
        return batch.select(batch_method, s, c.x, b, available, rng)


@dataclass(frozen=True)
class Thompson:
    """Thompson sampling: each of the round's b pairs is a fresh thompson_pair (no scores; no batch method)."""

    def choose(self, c: Candidates, b: int, available: np.ndarray, batch_method: str,
               rng: np.random.Generator) -> np.ndarray:
        n = len(c.phi)
        flat = c.pairs[:, 0] * n + c.pairs[:, 1]  # increasing: c.pairs is all_pairs(n)
        exclude = {(int(p), int(q)) for p, q in c.pairs[~available]}
        chosen = []
        for _ in range(min(b, int(np.count_nonzero(available)))):
            pair = thompson_pair(c.w, c.phi, rng, exclude)
            exclude.add(pair)
            chosen.append(int(np.searchsorted(flat, pair[0] * n + pair[1])))
        return np.array(chosen, dtype=np.int64)


def _jnp(a: np.ndarray) -> jax.Array:
    return jnp.asarray(a, jnp.float32)


def _per_sample(w: np.ndarray, beta: float | np.ndarray, lapse: np.ndarray | None
                ) -> tuple[jax.Array, jax.Array] | None:
    """(β (M,), ε (M,)) as float32 when the person model is per sample (beta an array or lapses given); None for
    one scalar beta and no lapses (the original path)."""
    if np.ndim(beta) == 0 and lapse is None:
        return None
    m = len(w)
    b = np.broadcast_to(np.asarray(beta, np.float64), (m,))
    e = np.zeros(m) if lapse is None else np.asarray(lapse, np.float64).reshape(m)
    return _jnp(b), _jnp(e)


def _random(w, x, beta, delta, rng, cost_s, lapse=None):
    return rng.random(x.shape[0])


def _mutual_information(w, x, beta, delta, rng, cost_s, lapse=None):
    person = _per_sample(w, beta, lapse)
    if person is not None:
        return np.asarray(mutual_information_person(_jnp(w), _jnp(x), *person, float(delta)), np.float64)
    return np.asarray(mutual_information(_jnp(w), _jnp(x), float(beta), float(delta)), np.float64)


def _volume_removal(w, x, beta, delta, rng, cost_s, lapse=None):
    person = _per_sample(w, beta, lapse)
    if person is not None:
        return np.asarray(volume_removal_person(_jnp(w), _jnp(x), *person, float(delta)), np.float64)
    return np.asarray(volume_removal(_jnp(w), _jnp(x), float(beta), float(delta)), np.float64)


def _expected_cosine(w, x, beta, delta, rng, cost_s, lapse=None):
    person = _per_sample(w, beta, lapse)
    if person is not None:
        return np.asarray(expected_cosine_person(_jnp(w), _jnp(x), *person, float(delta)), np.float64)
    return np.asarray(expected_cosine(_jnp(w), _jnp(x), float(beta), float(delta)), np.float64)


def _per_second(bits: np.ndarray, cost_s: np.ndarray | None) -> np.ndarray:
    """Bits per modelled second of the person's time (cost_s None: per query)."""
    return bits if cost_s is None else bits / np.asarray(cost_s, np.float64)


def _information_rate(w, x, beta, delta, rng, cost_s, lapse=None):
    return _per_second(_mutual_information(w, x, beta, delta, rng, cost_s, lapse), cost_s)


def _sign_information(w, x, beta, delta, rng, cost_s, lapse=None):
    person = _per_sample(w, beta, lapse)
    if person is not None:
        return np.asarray(sign_information_person(_jnp(w), _jnp(sign_groups(w)), _jnp(x), *person, float(delta)),
                          np.float64)
    return np.asarray(sign_information(_jnp(w), _jnp(sign_groups(w)), _jnp(x), float(beta), float(delta)),
                      np.float64)


def _sign_information_rate(w, x, beta, delta, rng, cost_s, lapse=None):
    return _per_second(_sign_information(w, x, beta, delta, rng, cost_s, lapse), cost_s)


OPTIMIZERS: Registry[Optimizer] = Registry("optimizer", {
    "random": Scored(_random),
    "mutual_information": Scored(_mutual_information),
    "volume_removal": Scored(_volume_removal),
    "thompson": Thompson(),
    "expected_cosine": Scored(_expected_cosine),
    "information_rate": Scored(_information_rate),
    "sign_information": Scored(_sign_information),
    "sign_information_rate": Scored(_sign_information_rate),
})
SCORED = tuple(name for name, opt in OPTIMIZERS.items() if isinstance(opt, Scored))  # the names scores() takes


def scores(optimizer: str, w: np.ndarray, x: np.ndarray, beta: float | np.ndarray, delta: float,
           rng: np.random.Generator, cost_s: np.ndarray | None = None, lapse: np.ndarray | None = None) -> np.ndarray:
    """Scores (Q,) of a score-based optimizer (one of SCORED; higher is better) for every pair difference in x, from
    the samples w as given; cost_s (Q,) > 0 is information_rate's cost; beta one number or one per sample (M,),
    lapse None or one lapse rate per sample (M,)."""
    opt = OPTIMIZERS.get(optimizer)
    if not isinstance(opt, Scored):
        if opt is not None:
            raise ValueError(f"{optimizer!r} chooses pairs without scoring them (OPTIMIZERS[{optimizer!r}].choose); "
                             f"optimizers with scores: {SCORED}")
        raise ValueError(f"unknown optimizer {optimizer!r}; choose from {SCORED}")
    return opt.score(w, x, beta, delta, rng, cost_s, lapse)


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
    free = [(int(p), int(q)) for p, q in all_pairs(len(phi_scaled)) if (p, q) not in exclude]
    return free[int(rng.integers(len(free)))]
