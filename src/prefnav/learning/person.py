"""The inferred person model (BeliefConfig.person_model = "inferred"): the person's rationality β and lapse rate ε are
sampled jointly with the weights w instead of being assumed (β = 1, no lapses).

Model. With probability ε an answer is a coin flip (uniform over the K answers the study allows), else it is the
softmax answer of Eq. 7 with rationality β on the unit w:  P(y | w, β, ε) = ε/K + (1 − ε) · σ(β · y · w·x)
(`likelihood.loglik_person`; the weak model likewise).

Priors.
- w uniform on the unit sphere, as in the fixed model (times the sign prior when prior_kappa > 0).
- log β ~ Normal(beta_prior_mean, beta_prior_sd), default Normal(0, 1.5) in the study's scaled units: weakly
  informative; its 90% range β ≈ 0.08–12 spans a person who is close to random (β = 0.3: P(agree) ≈ 0.57 on a typical
  pair) to a very decisive one (β = 4), centred on the paper's β = 1.
- ε ~ Beta(lapse_prior_a, lapse_prior_b), default Beta(1, 19): mean 5%, mode 0, P(ε > 0.1) ≈ 0.14, P(ε > 0.2) ≈ 0.01.
  An attentive person's slips are a few percent; the prior allows one in ten, and needs data to believe more. Its
  job is robustness: one answer against a clear preference is explained as a slip at the cost of a few percent of
  lapse probability, instead of a confident flip of a sign (with ε = 0 one such answer costs log σ(−β|w·x|),
  unbounded). A larger b would make a real slip rate harder to learn; a < 1 would put a spike at ε = 0.

Parametrisation (what NUTS moves). θ = (u, s, t) ∈ R^(d+2): w = u/‖u‖ with u ~ N(0, I) (exactly the fixed model's
direction geometry: the radius of u is an auxiliary χ_d coordinate the likelihood ignores), s = log β with its
Gaussian prior, t = logit ε with the Beta prior's density in t, a·log σ(t) + b·log σ(−t) (Jacobian included).
The alternative z = β·w (‖z‖ = β, p(z) ∝ p_logβ(log‖z‖)·‖z‖^(−d)) makes the likelihood a logistic regression in z,
but its density spikes at the origin: along a ray its log is −(log r − μ)²/(2σ²) − d·log r, highest at
log r = μ − dσ² ≈ −11 for d = 5, σ = 1.5. A person close to random leaves the likelihood flat in β below ~0.3, so
the posterior follows the prior's lower tail into that spike: a radial funnel in which NUTS diverges, at exactly
the people this model is for. With log β a coordinate of its own that tail is a plain Gaussian tail, and a
direction that is broad when β is small is broad in u as well (no funnel toward β → 0). The price is one more
coordinate (d + 2 rather than d + 1), a few percent of the update's cost.

Everything downstream marginalises over β and ε through the samples: `BeliefState.samples` are the joint draws'
directions (unit vectors), so the expected cosine ‖E[w]‖, the sign probabilities and the stopping rule are those
of the marginal posterior of w; the acquisition scores use each draw's own β and ε (acquisition.Candidates).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from prefnav.learning.likelihood import log_sign_prior, loglik_person
from prefnav.learning.types import BeliefConfig

N_EXTRA = 2  # coordinates after u in θ: s = log β, t = logit ε
INTERVAL = (0.05, 0.95)  # the reported 90% interval's quantiles


def static(config: BeliefConfig) -> tuple[float, float, float, float] | None:
    """The prior's constants as a jit-static tuple (μ, σ, a, b), or None for the fixed model."""
    if not config.inferred:
        return None
    return (float(config.beta_prior_mean), float(config.beta_prior_sd), float(config.lapse_prior_a),
            float(config.lapse_prior_b))


def dim(d: int, config: BeliefConfig) -> int:
    """The sampler's position dimension for d weights: d, or d + 2 with the inferred model."""
    return d + N_EXTRA if config.inferred else d


def log_prior_person(s: jax.Array, t: jax.Array, person: tuple[float, float, float, float]) -> jax.Array:
    """log p(s) + log p(t) up to constants: s = log β ~ Normal(μ, σ); t = logit ε with ε ~ Beta(a, b)."""
    mu, sd, a, b = person
    return -0.5 * ((s - mu) / sd) ** 2 + a * jax.nn.log_sigmoid(t) + b * jax.nn.log_sigmoid(-t)


def logdensity_fn(x, y, mask, sign, delta: float, kappa: float, person: tuple[float, float, float, float]):
    """The joint log density of θ = (u, log β, logit ε) given padded data (up to a constant)."""
    def logdensity(theta):
        u, s, t = theta[:-N_EXTRA], theta[-2], theta[-1]
        r2 = u @ u
        w = u * jax.lax.rsqrt(r2)
        return (-0.5 * r2 + log_prior_person(s, t, person) + loglik_person(w, jnp.exp(s), t, x, y, mask, delta)
                + log_sign_prior(w, sign, kappa))

    return logdensity


def draw_extra(key: jax.Array, m: int, config: BeliefConfig) -> np.ndarray:
    """(m, 2) prior draws of (log β, logit ε)."""
    k_s, k_e = jax.random.split(key)
    s = config.beta_prior_mean + config.beta_prior_sd * np.asarray(jax.random.normal(k_s, (m,)), np.float64)
    eps = np.asarray(jax.random.beta(k_e, config.lapse_prior_a, config.lapse_prior_b, (m,)), np.float64)
    eps = np.clip(eps, 1e-9, 1 - 1e-9)
    return np.stack([s, np.log(eps) - np.log1p(-eps)], axis=1)


def split(theta: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(unit w (M, d), β (M,), ε (M,)) of positions θ (M, d + 2)."""
    theta = np.asarray(theta, np.float64)
    u = theta[:, :d]
    return (u / np.linalg.norm(u, axis=1, keepdims=True), np.exp(theta[:, d]),
            1.0 / (1.0 + np.exp(-theta[:, d + 1])))


class PersonEstimate(NamedTuple):
    """The posterior of the person's answer model: rationality β and lapse rate ε, each its mean and 90% interval."""

    beta: float
    beta_90: tuple[float, float]
    lapse: float
    lapse_90: tuple[float, float]


def estimate(betas: np.ndarray, lapses: np.ndarray) -> PersonEstimate:
    """Posterior means and 90% intervals of per-sample β and ε."""
    b, e = np.asarray(betas, np.float64), np.asarray(lapses, np.float64)
    bq, eq = np.quantile(b, INTERVAL), np.quantile(e, INTERVAL)
    return PersonEstimate(float(b.mean()), (float(bq[0]), float(bq[1])), float(e.mean()),
                          (float(eq[0]), float(eq[1])))
