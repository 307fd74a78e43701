"""Metropolis baseline with a public active-preference-learning library's settings: Gaussian proposal (σ = 0.05)
projected onto the sphere, burn-in 200, thin 20, 100 samples, one chain started at the current posterior mean.
Jitted as one scan.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from prefnav.learning import jaxcache, prior
from prefnav.learning.diagnostics import ess_single_chain
from prefnav.learning.likelihood import log_sign_prior, loglik
from prefnav.learning.types import BeliefConfig, BeliefState, Diagnostics, PreferenceData, signs_of

jaxcache.enable()


@functools.partial(jax.jit, static_argnames=("beta", "delta", "kappa", "sigma", "n_burnin", "thin", "n_samples"))
def _chain(key, w0, x, y, mask, sign, *, beta, delta, kappa, sigma, n_burnin, thin, n_samples):
    def ll(w):
        return loglik(w, x, y, mask, beta, delta) + log_sign_prior(w, sign, kappa)

    def step(carry, k):
        w, lw = carry
        k_prop, k_acc = jax.random.split(k)
        prop = w + sigma * jax.random.normal(k_prop, w.shape)
        prop = prop / jnp.linalg.norm(prop)
        lp = ll(prop)
        accept = jnp.log(jax.random.uniform(k_acc)) < lp - lw
        w = jnp.where(accept, prop, w)
        return (w, jnp.where(accept, lp, lw)), (w, accept)

    n_steps = n_burnin + thin * n_samples
    _, (ws, acc) = jax.lax.scan(step, (w0, ll(w0)), jax.random.split(key, n_steps))
    kept = ws[n_burnin + thin - 1 :: thin]
    return kept, jnp.mean(acc)


def init(d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None = None) -> BeliefState:
    """The prior: mh_samples draws; one chain, started at the posterior mean of the previous state."""
    return prior.draw(d, key, config, sign, config.mh_samples, 1)


def warm_up(data: PreferenceData, config: BeliefConfig) -> None:
    """Compile the chain for data of this capacity (one update from the prior; the result is dropped)."""
    update(init(data.d, jax.random.key(0), config), data, jax.random.key(1), config)


def update(state: BeliefState, data: PreferenceData, key: jax.Array, config: BeliefConfig) -> BeliefState:
    m = state.samples.mean(axis=0)
    w0 = (m / np.linalg.norm(m)).astype(np.float32)
    kept, acc = jax.device_get(_chain(key, w0, data.x, data.y, data.mask, signs_of(data), beta=float(config.beta),
                                      delta=float(config.delta), kappa=float(config.prior_kappa),
                                      sigma=float(config.mh_sigma),
                                      n_burnin=config.mh_burnin, thin=config.mh_thin, n_samples=config.mh_samples))
    w = np.asarray(kept, np.float64)
    n_steps = config.mh_burnin + config.mh_thin * config.mh_samples
    return BeliefState(
        samples=w, z=w, positions=w[-1:].copy(), step_size=config.mh_sigma, inv_mass=np.eye(data.d),
        diagnostics=Diagnostics("metropolis", ess_single_chain(w), float("nan"), 0, float(acc), n_steps, False),
        n_data=data.n,
    )
