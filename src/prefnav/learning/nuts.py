"""NUTS belief update (BlackJAX) in one jitted function, warm-started from the previous update.

Each update: C chains start from the previous update's last states, with a dense mass matrix from the previous
samples' covariance and the previous step size; a short burn-in nudges the shared step size toward the target
acceptance (Robbins–Monro on log ε), then M/C draws per chain. Data are jit arguments padded to a power-of-two
capacity, so a new answer never recompiles. ESS, R-hat, divergences and acceptance are computed in the same
jitted call; when they are bad, a full BlackJAX window adaptation is run and the draws are taken again.

With the inferred person model (learning.person) the chains move θ = (u, log β, logit ε) ∈ R^(d+2) under the joint
density; the same warm start, mass matrix (now (d+2)²) and diagnostics (ESS and R-hat over w, log β and logit ε).
With P ≥ 2 people (PreferenceData.person) θ = (u, log β_1..P, logit ε_1..P) ∈ R^(d+2P): the person index is a jit
argument and P is implied by the positions' shape; a warm start of fewer people is widened by the new people's prior
draws, one of more is cut to the data's (prior.resize_people).
"""

from __future__ import annotations

import functools

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from prefnav.learning import jaxcache, prior
from prefnav.learning import person as person_mod
from prefnav.learning.likelihood import log_sign_prior, loglik
from prefnav.learning.types import (
    BeliefConfig,
    BeliefState,
    Diagnostics,
    PreferenceData,
    people_of,
    person_index,
    signs_of,
)

jaxcache.enable()


def _logdensity_fn(x, y, mask, sign, beta: float, delta: float, kappa: float, person=None, who=None):
    if person is not None:
        return person_mod.logdensity_fn(x, y, mask, sign, delta, kappa, person, who)

    def logdensity(z):
        r2 = z @ z
        w = z * jax.lax.rsqrt(r2)
        return -0.5 * r2 + loglik(w, x, y, mask, beta, delta) + log_sign_prior(w, sign, kappa)

    return logdensity


def _draws(key, states, logdensity, step_size, inv_mass, n_draws: int, max_doublings: int):
    kernel = blackjax.nuts.build_kernel()
    n_chains = states.position.shape[0]

    def one(k, s):
        return kernel(k, s, logdensity, step_size, inv_mass, max_num_doublings=max_doublings)

    def step(states, k):
        states, info = jax.vmap(one)(jax.random.split(k, n_chains), states)
        return states, (states.position, info.acceptance_rate, info.is_divergent, info.num_integration_steps)

    return jax.lax.scan(step, states, jax.random.split(key, n_draws))


def _summarise(z_draws, acc, div, nsteps, person=None, d=None):
    if person is None:
        w = z_draws / jnp.linalg.norm(z_draws, axis=-1, keepdims=True)  # (n_draws, C, d)
    elif d is None:  # the directions, log β and logit ε
        u = z_draws[..., :-person_mod.N_EXTRA]
        w = jnp.concatenate([u / jnp.linalg.norm(u, axis=-1, keepdims=True), z_draws[..., -person_mod.N_EXTRA:]],
                            axis=-1)
    else:  # several people: the directions and every person's log β and logit ε
        u = z_draws[..., :d]
        w = jnp.concatenate([u / jnp.linalg.norm(u, axis=-1, keepdims=True), z_draws[..., d:]], axis=-1)
    wc = jnp.swapaxes(w, 0, 1)  # (C, n_draws, d)
    ess = jnp.min(blackjax.diagnostics.effective_sample_size(wc, chain_axis=0, sample_axis=1))
    rhat = jnp.max(blackjax.diagnostics.potential_scale_reduction(wc, chain_axis=0, sample_axis=1))
    return ess, rhat, jnp.sum(div), jnp.mean(acc), jnp.sum(nsteps)


@functools.partial(jax.jit, static_argnames=("beta", "delta", "kappa", "n_burnin", "n_draws", "max_doublings",
                                             "target", "person"))
def _warm_run(key, positions, log_step, inv_mass, x, y, mask, sign, *, beta, delta, kappa, n_burnin, n_draws,
              max_doublings, target, person=None, who=None):
    logdensity = _logdensity_fn(x, y, mask, sign, beta, delta, kappa, person, who)
    kernel = blackjax.nuts.build_kernel()
    states = jax.vmap(lambda p: blackjax.nuts.init(p, logdensity))(positions)
    n_chains = positions.shape[0]
    k_burn, k_draw = jax.random.split(key)

    def burn(carry, kt):
        states, log_eps, t = carry
        keys = jax.random.split(kt, n_chains)
        states, info = jax.vmap(
            lambda k, s: kernel(k, s, logdensity, jnp.exp(log_eps), inv_mass, max_num_doublings=max_doublings)
        )(keys, states)
        gain = 1.0 / (t + 3.0) ** 0.6
        log_eps = log_eps + gain * (jnp.mean(info.acceptance_rate) - target) * 2.0
        return (states, log_eps, t + 1.0), info.num_integration_steps

    (states, log_eps, _), burn_steps = jax.lax.scan(
        burn, (states, log_step, 0.0), jax.random.split(k_burn, n_burnin))
    states, (z, acc, div, nsteps) = _draws(k_draw, states, logdensity, jnp.exp(log_eps), inv_mass, n_draws,
                                           max_doublings)
    ess, rhat, ndiv, macc, ngrad = _summarise(z, acc, div, nsteps, person, None if who is None else x.shape[1])
    return z, states.position, log_eps, ess, rhat, ndiv, macc, ngrad + jnp.sum(burn_steps)


@functools.partial(jax.jit, static_argnames=("beta", "delta", "kappa", "n_adapt", "n_draws", "max_doublings",
                                             "target", "person"))
def _adapted_run(key, positions, x, y, mask, sign, *, beta, delta, kappa, n_adapt, n_draws, max_doublings, target,
                 person=None, who=None):
    """Fallback: Stan-style window adaptation (dense mass) on the first chain, then draws on all chains."""
    logdensity = _logdensity_fn(x, y, mask, sign, beta, delta, kappa, person, who)
    k_adapt, k_draw = jax.random.split(key)
    warmup = blackjax.window_adaptation(blackjax.nuts, logdensity, is_mass_matrix_diagonal=False,
                                        target_acceptance_rate=target, max_num_doublings=max_doublings)
    (_, params), _ = warmup.run(k_adapt, positions[0], num_steps=n_adapt)
    states = jax.vmap(lambda p: blackjax.nuts.init(p, logdensity))(positions)
    states, (z, acc, div, nsteps) = _draws(k_draw, states, logdensity, params["step_size"],
                                           params["inverse_mass_matrix"], n_draws, max_doublings)
    ess, rhat, ndiv, macc, ngrad = _summarise(z, acc, div, nsteps, person, None if who is None else x.shape[1])
    return z, states.position, jnp.log(params["step_size"]), params["inverse_mass_matrix"], ess, rhat, ndiv, \
        macc, ngrad


def _mass_from(z: np.ndarray, d: int) -> np.ndarray:
    cov = np.cov(z, rowvar=False) if len(z) > d + 1 else np.eye(d)
    return cov + 1e-3 * np.trace(cov) / d * np.eye(d)


def _bad(ess: float, rhat: float, ndiv: int, n_total: int, config: BeliefConfig) -> bool:
    return (not np.isfinite(ess)) or ess < config.ess_min or not (rhat <= config.rhat_max) or ndiv > 0.02 * n_total


def _static(config: BeliefConfig) -> dict:
    static = dict(beta=float(config.beta), delta=float(config.delta), kappa=float(config.prior_kappa),
                  n_draws=-(-config.n_samples // config.n_chains),
                  max_doublings=config.max_doublings, target=float(config.target_accept))
    if config.inferred:  # the fixed model's calls stay exactly as they were
        static["person"] = person_mod.static(config)
    return static


def _people(data: PreferenceData, config: BeliefConfig) -> tuple[int, dict]:
    """The number of people the chains move and the jit's extra argument: none for one person (the call as it was)
    and for the fixed model, which ignores who answered; the person index for several."""
    n_people = data.n_people if config.inferred else 1
    return n_people, ({} if n_people == 1 else {"who": person_index(data)})


def _held(state: BeliefState, d: int) -> int | None:
    """The number of people of an inferred-model state whose arrays agree on it; None for any other state."""
    if state.betas is None:
        return None
    held = people_of(state)
    k = d + person_mod.N_EXTRA * held
    return held if np.shape(state.z)[1] == k and np.shape(state.positions)[1] == k else None


def init(d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None = None,
         n_people: int = 1) -> BeliefState:
    """The prior: n_samples draws, the first n_chains of them as the chains' starting positions (of n_people people's
    β and ε with the inferred person model)."""
    if n_people == 1:
        return prior.draw(d, key, config, sign, config.n_samples, config.n_chains)
    return prior.draw(d, key, config, sign, config.n_samples, config.n_chains, n_people)


def warm_up(data: PreferenceData, config: BeliefConfig) -> None:
    """Compile both paths (warm-started run and the adaptive fallback) for this data capacity and number of people;
    results dropped."""
    n_people, who = _people(data, config)
    dim = person_mod.dim(data.d, config, n_people)
    positions = np.tile(np.eye(1, dim, dtype=np.float32), (config.n_chains, 1))
    key = jax.random.key(0)
    sign = signs_of(data)
    jax.block_until_ready(_warm_run(key, positions, jnp.float32(0.0), np.eye(dim, dtype=np.float32), data.x,
                                    data.y, data.mask, sign, n_burnin=config.n_burnin, **_static(config), **who))
    jax.block_until_ready(_adapted_run(key, positions, data.x, data.y, data.mask, sign,
                                       n_adapt=config.fallback_steps, **_static(config), **who))


def update(state: BeliefState, data: PreferenceData, key: jax.Array, config: BeliefConfig) -> BeliefState:
    d = data.d
    n_people, who = _people(data, config)
    dim = person_mod.dim(d, config, n_people)  # what the chains move: z (d), or θ = (u, log β, logit ε) (d + 2P)
    n_draws = -(-config.n_samples // config.n_chains)  # per chain; the total is cut to n_samples
    static = _static(config)
    if np.shape(state.z)[1] != dim:
        held = _held(state, d) if config.inferred else None
        if held is None:  # a state of the other person model: start from this model's prior
            state = prior.draw(d, key, config, signs_of(data), config.n_samples, config.n_chains, n_people)
        else:  # of other people (a new participant, or fewer after an undo): widen or cut it, u and the rest kept
            state = prior.resize_people(state, d, n_people, jax.random.fold_in(key, 0x9E0), config)
    positions = np.asarray(state.positions, np.float32)
    if positions.shape[0] != config.n_chains:  # e.g. a state from another sampler: spread chains over samples
        idx = np.linspace(0, len(state.z) - 1, config.n_chains).astype(int)
        positions = np.asarray(state.z[idx], np.float32)
    inv_mass = _mass_from(np.asarray(state.z), dim).astype(np.float32)
    k_warm, k_fallback = jax.random.split(key)
    sign = signs_of(data)
    out = _warm_run(k_warm, positions, jnp.float32(np.log(state.step_size)), inv_mass, data.x, data.y, data.mask,
                    sign, n_burnin=config.n_burnin, **static, **who)
    z, last, log_eps, ess, rhat, ndiv, macc, ngrad = jax.device_get(out)
    fallback = _bad(float(ess), float(rhat), int(ndiv), n_draws * config.n_chains, config)
    if fallback and config.inferred:
        # log β mixes slowest in the joint posterior and a chain in its tail can hold R-hat up: first go on from where
        # the chains are, with the mass matrix of the draws just taken (a fifth of the window adaptation's cost)
        k_retry, k_fallback = jax.random.split(k_fallback)
        retry_mass = _mass_from(np.asarray(z, np.float64).reshape(-1, dim), dim).astype(np.float32)
        out = _warm_run(k_retry, np.asarray(last), jnp.float32(log_eps), retry_mass, data.x, data.y, data.mask, sign,
                        n_burnin=config.n_burnin, **static, **who)
        z, last, log_eps, ess, rhat, ndiv, macc, ngrad2 = jax.device_get(out)
        inv_mass, ngrad = retry_mass, ngrad + ngrad2
        fallback = _bad(float(ess), float(rhat), int(ndiv), n_draws * config.n_chains, config)
    if fallback:
        out = _adapted_run(k_fallback, np.asarray(last), data.x, data.y, data.mask, sign,
                           n_adapt=config.fallback_steps, **static, **who)
        z, last, log_eps, inv_mass, ess2, rhat, ndiv, macc, ngrad2 = jax.device_get(out)
        ess, ngrad = ess2, ngrad + ngrad2
    z = np.asarray(z, np.float64).reshape(-1, dim)[: config.n_samples]  # draw-major: chains stay balanced
    diagnostics = Diagnostics("nuts", float(ess), float(rhat), int(ndiv), float(macc), int(ngrad), fallback)
    if config.inferred:
        w, betas, lapses = person_mod.split(z, d, n_people)
        return BeliefState(samples=w, z=z, positions=np.asarray(last, np.float64), step_size=float(np.exp(log_eps)),
                           inv_mass=np.asarray(inv_mass, np.float64), diagnostics=diagnostics, n_data=data.n,
                           betas=betas, lapses=lapses)
    return BeliefState(
        samples=z / np.linalg.norm(z, axis=1, keepdims=True),
        z=z,
        positions=np.asarray(last, np.float64),
        step_size=float(np.exp(log_eps)),
        inv_mass=np.asarray(inv_mass, np.float64),
        diagnostics=Diagnostics("nuts", float(ess), float(rhat), int(ndiv), float(macc), int(ngrad), fallback),
        n_data=data.n,
    )
