"""The inferred person model (BeliefConfig.person_model = "inferred"): the person's rationality β and lapse rate ε are
sampled jointly with the weights w instead of being assumed (β = 1, no lapses); with several people, one shared w and
each person's own β_p and ε_p.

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

Several people. When P ≥ 2 people answer for one w (PreferenceData.person says who gave each answer), each has a β_p
and an ε_p of their own, with the priors above, independent: θ = (u, s_1..s_P, t_1..t_P) ∈ R^(d+2P), and answer i
is weighed with β and ε of its person. A person who has not answered yet keeps their prior. BeliefState.betas and
.lapses are then (M, P); with one person the arrays, the jitted calls and the numbers are exactly those above. A new
participant widens a warm-started belief by their prior coordinates (`resize`, prior.resize_people); their answers
pull on the shared w with the weight their own β gives them, so a careless person's answers count for less.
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


def dim(d: int, config: BeliefConfig, n_people: int = 1) -> int:
    """The sampler's position dimension for d weights: d, or d + 2 per person with the inferred model."""
    return d + N_EXTRA * n_people if config.inferred else d


def log_prior_person(s: jax.Array, t: jax.Array, person: tuple[float, float, float, float]) -> jax.Array:
    """log p(s) + log p(t) up to constants: s = log β ~ Normal(μ, σ); t = logit ε with ε ~ Beta(a, b)."""
    mu, sd, a, b = person
    return -0.5 * ((s - mu) / sd) ** 2 + a * jax.nn.log_sigmoid(t) + b * jax.nn.log_sigmoid(-t)


def logdensity_fn(x, y, mask, sign, delta: float, kappa: float, person: tuple[float, float, float, float],
                  who=None):
    """The joint log density of θ = (u, log β, logit ε) given padded data (up to a constant). With `who` (capacity,)
    int, the person of each answer, that of θ = (u, log β_1..P, logit ε_1..P), P implied by θ's length."""
    if who is not None:
        return _people_logdensity_fn(x, y, mask, sign, delta, kappa, person, who)

    def logdensity(theta):
        u, s, t = theta[:-N_EXTRA], theta[-2], theta[-1]
        r2 = u @ u
        w = u * jax.lax.rsqrt(r2)
        return (-0.5 * r2 + log_prior_person(s, t, person) + loglik_person(w, jnp.exp(s), t, x, y, mask, delta)
                + log_sign_prior(w, sign, kappa))

    return logdensity


def _people_logdensity_fn(x, y, mask, sign, delta: float, kappa: float, person: tuple[float, float, float, float],
                          who):
    d = x.shape[-1]

    def logdensity(theta):
        n_people = (theta.shape[0] - d) // N_EXTRA
        u, s, t = theta[:d], theta[d:d + n_people], theta[d + n_people:]
        r2 = u @ u
        w = u * jax.lax.rsqrt(r2)
        # each answer with its person's β and ε: loglik_person is elementwise in them
        return (-0.5 * r2 + jnp.sum(log_prior_person(s, t, person))
                + loglik_person(w, jnp.exp(s)[who], t[who], x, y, mask, delta) + log_sign_prior(w, sign, kappa))

    return logdensity


def draw_extra(key: jax.Array, m: int, config: BeliefConfig) -> np.ndarray:
    """(m, 2) prior draws of (log β, logit ε)."""
    k_s, k_e = jax.random.split(key)
    s = config.beta_prior_mean + config.beta_prior_sd * np.asarray(jax.random.normal(k_s, (m,)), np.float64)
    eps = np.asarray(jax.random.beta(k_e, config.lapse_prior_a, config.lapse_prior_b, (m,)), np.float64)
    eps = np.clip(eps, 1e-9, 1 - 1e-9)
    return np.stack([s, np.log(eps) - np.log1p(-eps)], axis=1)


def draw_people(key: jax.Array, m: int, config: BeliefConfig, people: range) -> np.ndarray:
    """(m, 2k) prior draws of (log β_p for p in people, then logit ε_p for p in people), k = len(people). Person p's
    draws come from `key` folded with p (person 0: `key` itself), so range(1) is draw_extra's and a person's draws
    do not depend on how many others there are."""
    cols = [draw_extra(key if p == 0 else jax.random.fold_in(key, p), m, config) for p in people]
    if not cols:
        return np.zeros((m, 0))
    return np.concatenate([np.stack([c[:, 0] for c in cols], axis=1), np.stack([c[:, 1] for c in cols], axis=1)],
                          axis=1)


def prior_variances(config: BeliefConfig) -> tuple[float, float]:
    """The prior variances of s = log β (σ²) and of t = logit ε (ψ₁(a) + ψ₁(b), ε ~ Beta(a, b))."""
    trigamma = jax.scipy.special.polygamma
    return (float(config.beta_prior_sd) ** 2,
            float(trigamma(1, float(config.lapse_prior_a)) + trigamma(1, float(config.lapse_prior_b))))


def split(theta: np.ndarray, d: int, n_people: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(unit w (M, d), β (M,), ε (M,)) of positions θ (M, d + 2); for P = n_people ≥ 2, of θ (M, d + 2P) with β and
    ε (M, P)."""
    theta = np.asarray(theta, np.float64)
    u = theta[:, :d]
    if n_people == 1:
        return (u / np.linalg.norm(u, axis=1, keepdims=True), np.exp(theta[:, d]),
                1.0 / (1.0 + np.exp(-theta[:, d + 1])))
    if theta.shape[1] != d + N_EXTRA * n_people:
        raise ValueError(f"positions of {theta.shape[1]} coordinates are not d + 2P = {d + N_EXTRA * n_people}")
    s, t = theta[:, d:d + n_people], theta[:, d + n_people:]
    return u / np.linalg.norm(u, axis=1, keepdims=True), np.exp(s), 1.0 / (1.0 + np.exp(-t))


def people_in(theta: np.ndarray, d: int) -> int:
    """The number of people P of positions θ (M, d + 2P)."""
    extra = np.shape(theta)[-1] - d
    if extra < N_EXTRA or extra % N_EXTRA:
        raise ValueError(f"{np.shape(theta)[-1]} coordinates are not d + 2P for d = {d}")
    return extra // N_EXTRA


def resize_index(d: int, held: int, n_people: int) -> np.ndarray:
    """For θ of n_people resized from `held` people, each coordinate's index in the old θ (−1: a new person's)."""
    keep = min(held, n_people)
    new = [-1] * (n_people - keep)
    return np.array([*range(d), *range(d, d + keep), *new, *range(d + held, d + held + keep), *new], int)


def resize(theta: np.ndarray, d: int, n_people: int, new: np.ndarray | None = None) -> np.ndarray:
    """Positions θ (M, d + 2P) of P people as those of n_people: u and the first min(P, n_people) people's
    (log β, logit ε) kept, the people after P given by `new` (M, 2(n_people − P)), laid out as draw_people's."""
    theta = np.asarray(theta, np.float64)
    index = resize_index(d, people_in(theta, d), n_people)
    fresh = index < 0
    new = np.zeros((theta.shape[0], 0)) if new is None else np.asarray(new, np.float64)
    if new.shape != (theta.shape[0], int(fresh.sum())):
        raise ValueError(f"{fresh.sum() // N_EXTRA} new people need ({theta.shape[0]}, {fresh.sum()}) coordinates, "
                         f"got {new.shape}")
    out = theta[:, np.maximum(index, 0)]
    out[:, fresh] = new  # (log β of each new person, then their logit ε): the order of the −1s in index
    return out


class PersonEstimate(NamedTuple):
    """The posterior of the person's answer model: rationality β and lapse rate ε, each its mean and 90% interval."""

    beta: float
    beta_90: tuple[float, float]
    lapse: float
    lapse_90: tuple[float, float]


def estimate(betas: np.ndarray, lapses: np.ndarray) -> PersonEstimate:
    """Posterior means and 90% intervals of per-sample β and ε (M,) of one person (several: `estimates`)."""
    b, e = np.asarray(betas, np.float64), np.asarray(lapses, np.float64)
    if b.ndim != 1 or e.ndim != 1:
        raise ValueError(f"estimate is of one person's (M,) draws, got {b.shape}; use estimates for several people")
    bq, eq = np.quantile(b, INTERVAL), np.quantile(e, INTERVAL)
    return PersonEstimate(float(b.mean()), (float(bq[0]), float(bq[1])), float(e.mean()),
                          (float(eq[0]), float(eq[1])))


def estimates(betas: np.ndarray, lapses: np.ndarray) -> list[PersonEstimate]:
    """One PersonEstimate per person: of (M,) draws (one person) or of each column of (M, P) draws."""
    b, e = np.asarray(betas, np.float64), np.asarray(lapses, np.float64)
    if b.ndim == 1:
        return [estimate(b, e)]
    return [estimate(b[:, p], e[:, p]) for p in range(b.shape[1])]
