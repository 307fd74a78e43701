"""The prior as a belief state: exact draws uniform on the sphere, optionally times the sign prior (with the inferred
person model, each of P people's (log β, logit ε) from their priors; resize_people adds or drops people)."""

from __future__ import annotations

import jax
import numpy as np

from prefnav.learning import person
from prefnav.learning.types import BeliefConfig, BeliefState, Diagnostics


def draw(d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None, m: int, chains: int,
         n_people: int = 1) -> BeliefState:
    """m prior draws and the first `chains` of them as chain positions. With config.prior_kappa > 0 and `sign`, by
    rejection: a uniform draw w is kept with probability Π_i σ(κ s_i w_i). With the inferred person model each draw
    also has its (log β, logit ε) from their priors (learning.person), the directions being the fixed model's; for
    each of n_people people (person 0's draws those of one person; the fixed model ignores n_people)."""
    if n_people < 1:
        raise ValueError(f"n_people must be >= 1, got {n_people}")
    z = np.asarray(jax.random.normal(key, (m, d)), dtype=np.float64)
    if config.prior_kappa > 0 and sign is not None and np.any(sign):
        s = np.asarray(sign, np.float64)
        kept: list[np.ndarray] = []
        k = key
        while sum(len(b) for b in kept) < m:
            k, k_z, k_u = jax.random.split(k, 3)
            cand = np.asarray(jax.random.normal(k_z, (8 * m, d)), dtype=np.float64)
            w = cand / np.linalg.norm(cand, axis=1, keepdims=True)
            p_keep = np.prod(1.0 / (1.0 + np.exp(-config.prior_kappa * s * w)), axis=1)
            kept.append(cand[np.asarray(jax.random.uniform(k_u, (8 * m,))) < p_keep])
        z = np.concatenate(kept)[:m]
    if config.inferred and n_people > 1:
        theta = np.concatenate([z, person.draw_people(jax.random.fold_in(key, 1), m, config, range(n_people))], axis=1)
        w, betas, lapses = person.split(theta, d, n_people)
        return BeliefState(samples=w, z=theta, positions=theta[:chains].copy(), step_size=0.5,
                           inv_mass=np.eye(theta.shape[1]),
                           diagnostics=Diagnostics("prior", float(m), float("nan"), 0, float("nan"), 0, False),
                           n_data=0, betas=betas, lapses=lapses)
    if config.inferred:
        theta = np.concatenate([z, person.draw_extra(jax.random.fold_in(key, 1), m, config)], axis=1)
        w, betas, lapses = person.split(theta, d)
        return BeliefState(samples=w, z=theta, positions=theta[:chains].copy(), step_size=0.5,
                           inv_mass=np.eye(theta.shape[1]),
                           diagnostics=Diagnostics("prior", float(m), float("nan"), 0, float("nan"), 0, False),
                           n_data=0, betas=betas, lapses=lapses)
    return BeliefState(
        samples=z / np.linalg.norm(z, axis=1, keepdims=True),
        z=z,
        positions=z[:chains].copy(),
        step_size=0.5,
        inv_mass=np.eye(d),
        diagnostics=Diagnostics("prior", float(m), float("nan"), 0, float("nan"), 0, False),
        n_data=0,
    )


def resize_people(state: BeliefState, d: int, n_people: int, key: jax.Array, config: BeliefConfig) -> BeliefState:
    """An inferred-model state of P people as one of n_people (a warm start, not a posterior): u and the first
    min(P, n_people) people's coordinates of z and positions kept, each new person's (log β, logit ε) drawn from
    their prior (person p's from `key` folded with p, z's and the positions' separately), and inv_mass cut to the
    kept coordinates, block-diagonal with the prior variances for the new ones."""
    if n_people < 1:
        raise ValueError(f"n_people must be >= 1, got {n_people}")
    held = person.people_in(state.z, d)
    new = range(held, n_people)
    m, c = len(state.z), len(state.positions)
    z = person.resize(state.z, d, n_people, person.draw_people(key, m, config, new))
    positions = person.resize(state.positions, d, n_people,
                              person.draw_people(jax.random.fold_in(key, 1_000_003), c, config, new))
    index = person.resize_index(d, held, n_people)
    old = index >= 0
    var_s, var_t = person.prior_variances(config)
    inv_mass = np.diag(np.concatenate([np.ones(d), np.full(n_people, var_s), np.full(n_people, var_t)]))
    before = np.asarray(state.inv_mass, np.float64)
    if before.shape == (state.z.shape[1],) * 2:  # else (a foreign state's) the prior's for all coordinates
        inv_mass[np.ix_(old, old)] = before[np.ix_(index[old], index[old])]
    w, betas, lapses = person.split(z, d, n_people)
    return state._replace(samples=w, z=z, positions=positions, inv_mass=inv_mass, betas=betas, lapses=lapses)
