"""The prior as a belief state: exact draws uniform on the sphere, optionally times the sign prior."""

from __future__ import annotations

import jax
import numpy as np

from prefnav.learning import person
from prefnav.learning.types import BeliefConfig, BeliefState, Diagnostics


def draw(d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None, m: int, chains: int) -> BeliefState:
    """m prior draws and the first `chains` of them as chain positions. With config.prior_kappa > 0 and `sign`, by
    rejection: a uniform draw w is kept with probability Π_i σ(κ s_i w_i). With the inferred person model each draw
    also has its (log β, logit ε) from their priors (learning.person), the directions being the fixed model's."""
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
