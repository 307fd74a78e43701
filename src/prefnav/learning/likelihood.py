"""Preference log-likelihoods in JAX: pairwise softmax (Eq. 7, rationality β) and the weak "about equal" model.

With r = β · w·x and x = Φ(a) − Φ(b):
  strict (δ = 0):  P(+1) = σ(r),        P(−1) = σ(−r)                       (Eq. 7)
  weak   (δ > 0):  P(+1) = σ(r − δ),    P(−1) = σ(−r − δ),   P(0) = 1 − P(+1) − P(−1)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _log_diff_sigmoid(hi: jax.Array, lo: jax.Array) -> jax.Array:
    """log(σ(hi) − σ(lo)) for hi > lo, stably."""
    lhi = jax.nn.log_sigmoid(hi)
    llo = jax.nn.log_sigmoid(lo)
    return lhi + jnp.log1p(-jnp.exp(jnp.minimum(llo - lhi, -1e-12)))


def answer_logprobs(r: jax.Array, delta: float) -> jax.Array:
    """Log-probabilities of the answers (+1, −1, 0) stacked on a new last axis; r = β·w·x (any shape).

    With delta == 0 the third entry is −inf (no weak answers).
    """
    if delta == 0.0:
        lp = jax.nn.log_sigmoid(r)
        return jnp.stack([lp, lp - r, jnp.full_like(r, -jnp.inf)], axis=-1)
    lp_pos = jax.nn.log_sigmoid(r - delta)
    lp_neg = jax.nn.log_sigmoid(-r - delta)
    lp_eq = _log_diff_sigmoid(delta - r, -delta - r)
    return jnp.stack([lp_pos, lp_neg, lp_eq], axis=-1)


def answer_index(y: jax.Array) -> jax.Array:
    """+1 → 0, −1 → 1, 0 → 2 (the columns of answer_logprobs)."""
    return jnp.where(y > 0, 0, jnp.where(y < 0, 1, 2))


def loglik(w: jax.Array, x: jax.Array, y: jax.Array, mask: jax.Array, beta: float, delta: float) -> jax.Array:
    """Σ_i mask_i · log P(y_i | w) for one weight vector w (d,), padded data x (n, d), y (n,), mask (n,)."""
    r = beta * (x @ w)
    if delta == 0.0:
        # Eq. 7 directly: log σ(β · y · w·x)
        ll = jax.nn.log_sigmoid(y * r)
    else:
        lps = answer_logprobs(r, delta)
        ll = jnp.take_along_axis(lps, answer_index(y)[:, None], axis=-1)[:, 0]
    return jnp.sum(jnp.where(mask, ll, 0.0))


def loglik_person(w: jax.Array, beta: jax.Array, lapse_logit: jax.Array, x: jax.Array, y: jax.Array,
                  mask: jax.Array, delta: float) -> jax.Array:
    """Σ_i mask_i · log P(y_i | w, β, ε) for the person model with lapses: with probability ε = σ(lapse_logit) the
    answer is uniform over the K answers the study allows (K = 2 strict, 3 weak), else it follows Eq. 7 (or the weak
    model) with rationality β:  P(y) = ε/K + (1 − ε) · P_β(y | w). Computed in log space (logaddexp)."""
    r = beta * (x @ w)
    if delta == 0.0:
        ll, n_answers = jax.nn.log_sigmoid(y * r), 2.0
    else:
        lps = answer_logprobs(r, delta)
        ll, n_answers = jnp.take_along_axis(lps, answer_index(y)[:, None], axis=-1)[:, 0], 3.0
    ll = jnp.logaddexp(jax.nn.log_sigmoid(lapse_logit) - jnp.log(n_answers), jax.nn.log_sigmoid(-lapse_logit) + ll)
    return jnp.sum(jnp.where(mask, ll, 0.0))


def log_sign_prior(w: jax.Array, sign: jax.Array, kappa: float) -> jax.Array:
    """Σ_i log σ(κ · s_i · w_i): a soft preference for the expected signs s (s_i = 0: none); 0 when κ = 0."""
    if kappa == 0.0:
        return jnp.zeros(())
    return jnp.sum(jax.nn.log_sigmoid(kappa * sign * w))
