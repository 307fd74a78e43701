"""Importance-sampling reference posterior: many proposals uniform on the sphere, weighted by the likelihood (and
the sign prior when the config has one).

Exact in the limit of many proposals for d ≤ ~8 and moderate data; used by tests and benchmarks as the known answer.
With the inferred person model (learning.person) each proposal also draws (log β, logit ε) from their priors and is
weighted by the lapse likelihood: the known answer for the joint posterior of w, β and ε (small problems only: the
proposals then cover d + 2 dimensions). With P people (PreferenceData.person), each person's (log β, logit ε): d + 2P
dimensions, for very small problems.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from prefnav.learning import person, prior
from prefnav.learning.likelihood import log_sign_prior, loglik, loglik_person
from prefnav.learning.types import BeliefConfig, BeliefState, Diagnostics, PreferenceData, person_index, signs_of


@functools.partial(jax.jit, static_argnames=("beta", "delta", "kappa", "n_proposals", "d"))
def _weighted(key, x, y, mask, sign, *, beta, delta, kappa, n_proposals, d):
    z = jax.random.normal(key, (n_proposals, d))
    w = z / jnp.linalg.norm(z, axis=1, keepdims=True)
    logw = jax.vmap(lambda wi: loglik(wi, x, y, mask, beta, delta) + log_sign_prior(wi, sign, kappa))(w)
    return w, logw - jax.scipy.special.logsumexp(logw)


@functools.partial(jax.jit, static_argnames=("delta", "kappa", "n_proposals", "d"))
def _weighted_person(key, extra, x, y, mask, sign, *, delta, kappa, n_proposals, d):
    z = jax.random.normal(key, (n_proposals, d))
    w = z / jnp.linalg.norm(z, axis=1, keepdims=True)
    logw = jax.vmap(lambda wi, ei: loglik_person(wi, jnp.exp(ei[0]), ei[1], x, y, mask, delta)
                    + log_sign_prior(wi, sign, kappa))(w, extra)
    return w, logw - jax.scipy.special.logsumexp(logw)


@functools.partial(jax.jit, static_argnames=("delta", "kappa", "n_proposals", "d"))
def _weighted_people(key, extra, who, x, y, mask, sign, *, delta, kappa, n_proposals, d):
    z = jax.random.normal(key, (n_proposals, d))
    w = z / jnp.linalg.norm(z, axis=1, keepdims=True)
    n_people = extra.shape[1] // person.N_EXTRA
    logw = jax.vmap(lambda wi, ei: loglik_person(wi, jnp.exp(ei[:n_people])[who], ei[n_people:][who], x, y, mask,
                                                 delta) + log_sign_prior(wi, sign, kappa))(w, extra)
    return w, logw - jax.scipy.special.logsumexp(logw)


def weighted_person_posterior(data: PreferenceData, key: jax.Array, config: BeliefConfig
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The inferred person model's N proposals: (W (N, d), β (N,), ε (N,), normalised log-weights (N,)); with
    several people β and ε are (N, n_people)."""
    if data.n_people > 1:
        return _weighted_people_posterior(data, key, config)
    k_w, k_e = jax.random.split(key)
    extra = person.draw_extra(k_e, config.ref_proposals, config)
    w, logw = _weighted_person(k_w, extra.astype(np.float32), data.x, data.y, data.mask, signs_of(data),
                               delta=float(config.delta), kappa=float(config.prior_kappa),
                               n_proposals=config.ref_proposals, d=data.d)
    betas, lapses = np.exp(extra[:, 0]), 1.0 / (1.0 + np.exp(-extra[:, 1]))
    return np.asarray(w, np.float64), betas, lapses, np.asarray(logw, np.float64)


def _weighted_people_posterior(data: PreferenceData, key: jax.Array, config: BeliefConfig
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    k_w, k_e = jax.random.split(key)
    n_people = data.n_people
    extra = person.draw_people(k_e, config.ref_proposals, config, range(n_people))
    w, logw = _weighted_people(k_w, extra.astype(np.float32), person_index(data), data.x, data.y, data.mask,
                               signs_of(data), delta=float(config.delta), kappa=float(config.prior_kappa),
                               n_proposals=config.ref_proposals, d=data.d)
    betas, lapses = np.exp(extra[:, :n_people]), 1.0 / (1.0 + np.exp(-extra[:, n_people:]))
    return np.asarray(w, np.float64), betas, lapses, np.asarray(logw, np.float64)


def weighted_posterior(data: PreferenceData, key: jax.Array, config: BeliefConfig) -> tuple[np.ndarray, np.ndarray]:
    """(W (P, d), normalised log-weights (P,)); with the inferred person model, the joint proposals' directions."""
    if config.inferred:
        w, _, _, logw = weighted_person_posterior(data, key, config)
        return w, logw
    w, logw = _weighted(key, data.x, data.y, data.mask, signs_of(data), beta=float(config.beta),
                        delta=float(config.delta), kappa=float(config.prior_kappa), n_proposals=config.ref_proposals,
                        d=data.d)
    return np.asarray(w, np.float64), np.asarray(logw, np.float64)


def posterior_moments(data: PreferenceData, key: jax.Array, config: BeliefConfig) -> tuple[np.ndarray, float]:
    """(E[w] (d,), effective number of proposals) under the reference posterior."""
    w, logw = weighted_posterior(data, key, config)
    p = np.exp(logw)
    return p @ w, float(1.0 / np.sum(p**2))


def init(d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None = None,
         n_people: int = 1) -> BeliefState:
    """The prior: n_samples draws (the reference keeps no chains), of n_people people with the inferred model."""
    if n_people == 1:
        return prior.draw(d, key, config, sign, config.n_samples, 1)
    return prior.draw(d, key, config, sign, config.n_samples, 1, n_people)


def warm_up(data: PreferenceData, config: BeliefConfig) -> None:
    """Compile the weighting for data of this capacity (one update from the prior; the result is dropped)."""
    n_people = data.n_people if config.inferred else 1
    update(init(data.d, jax.random.key(0), config, None, n_people), data, jax.random.key(1), config)


def update(state: BeliefState, data: PreferenceData, key: jax.Array, config: BeliefConfig) -> BeliefState:
    k_w, k_r = jax.random.split(key)
    if config.inferred:
        w, betas, lapses, logw = weighted_person_posterior(data, k_w, config)
    else:
        w, logw = weighted_posterior(data, k_w, config)
    p = np.exp(logw)
    # systematic resampling to n_samples equally weighted draws
    u = (np.asarray(jax.random.uniform(k_r)) + np.arange(config.n_samples)) / config.n_samples
    idx = np.minimum(np.searchsorted(np.cumsum(p), u), len(p) - 1)
    samples = w[idx]
    ess = float(1.0 / np.sum(p**2))
    diagnostics = Diagnostics("reference", ess, float("nan"), 0, float("nan"), config.ref_proposals, False)
    if config.inferred:  # z: the draws as NUTS positions θ = (w, log β, logit ε), (w, log β_1..P, logit ε_1..P)
        b, e = betas[idx], lapses[idx]
        b2, e2 = b.reshape(len(idx), -1), e.reshape(len(idx), -1)
        theta = np.concatenate([samples, np.log(b2), np.log(e2) - np.log1p(-e2)], axis=1)
        return BeliefState(samples=samples, z=theta, positions=theta[:1].copy(), step_size=0.0,
                           inv_mass=np.eye(theta.shape[1]), diagnostics=diagnostics, n_data=data.n, betas=b,
                           lapses=e)
    return BeliefState(samples=samples, z=samples, positions=samples[:1].copy(), step_size=0.0,
                       inv_mass=np.eye(data.d), diagnostics=diagnostics, n_data=data.n)
