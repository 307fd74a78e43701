"""Importance-sampling reference posterior: many proposals uniform on the sphere, weighted by the likelihood (and
the sign prior when the config has one).

Exact in the limit of many proposals for d ≤ ~8 and moderate data; used by tests and benchmarks as the known answer.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from prefnav.learning import prior
from prefnav.learning.likelihood import log_sign_prior, loglik
from prefnav.learning.types import BeliefConfig, BeliefState, Diagnostics, PreferenceData, signs_of


@functools.partial(jax.jit, static_argnames=("beta", "delta", "kappa", "n_proposals", "d"))
def _weighted(key, x, y, mask, sign, *, beta, delta, kappa, n_proposals, d):
    z = jax.random.normal(key, (n_proposals, d))
    w = z / jnp.linalg.norm(z, axis=1, keepdims=True)
    logw = jax.vmap(lambda wi: loglik(wi, x, y, mask, beta, delta) + log_sign_prior(wi, sign, kappa))(w)
    return w, logw - jax.scipy.special.logsumexp(logw)


def weighted_posterior(data: PreferenceData, key: jax.Array, config: BeliefConfig) -> tuple[np.ndarray, np.ndarray]:
    """(W (P, d), normalised log-weights (P,))."""
    w, logw = _weighted(key, data.x, data.y, data.mask, signs_of(data), beta=float(config.beta),
                        delta=float(config.delta), kappa=float(config.prior_kappa), n_proposals=config.ref_proposals,
                        d=data.d)
    return np.asarray(w, np.float64), np.asarray(logw, np.float64)


def posterior_moments(data: PreferenceData, key: jax.Array, config: BeliefConfig) -> tuple[np.ndarray, float]:
    """(E[w] (d,), effective number of proposals) under the reference posterior."""
    w, logw = weighted_posterior(data, key, config)
    p = np.exp(logw)
    return p @ w, float(1.0 / np.sum(p**2))


def init(d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None = None) -> BeliefState:
    """The prior: n_samples draws (the reference keeps no chains)."""
    return prior.draw(d, key, config, sign, config.n_samples, 1)


def warm_up(data: PreferenceData, config: BeliefConfig) -> None:
    """Compile the weighting for data of this capacity (one update from the prior; the result is dropped)."""
    update(init(data.d, jax.random.key(0), config), data, jax.random.key(1), config)


def update(state: BeliefState, data: PreferenceData, key: jax.Array, config: BeliefConfig) -> BeliefState:
    k_w, k_r = jax.random.split(key)
    w, logw = weighted_posterior(data, k_w, config)
    p = np.exp(logw)
    # systematic resampling to n_samples equally weighted draws
    u = (np.asarray(jax.random.uniform(k_r)) + np.arange(config.n_samples)) / config.n_samples
    idx = np.minimum(np.searchsorted(np.cumsum(p), u), len(p) - 1)
    samples = w[idx]
    ess = float(1.0 / np.sum(p**2))
    return BeliefState(samples=samples, z=samples, positions=samples[:1].copy(), step_size=0.0,
                       inv_mass=np.eye(data.d), diagnostics=Diagnostics("reference", ess, float("nan"), 0,
                                                                        float("nan"), config.ref_proposals, False),
                       n_data=data.n)
