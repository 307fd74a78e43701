"""Who disagrees: per participant of a multi-person study, does this person answer like the pooled reward, with a
taste of their own, or at random?

Three models of one person's answers y (n of them, differences x):
- "shared": the person answers with the study's pooled w (a draw of the pooled posterior samples), with a
  rationality β and a lapse rate ε of their own, from the priors;
- "own": with a w of their own, uniform on the unit sphere, and β, ε from the priors;
- "random": coin flips, P(y) = 1/K per answer (K = 2 strict, 3 weak): log p(y) = n log(1/K).
The answer model is learning.person's: P(y | w, β, ε) = ε/K + (1 − ε) · P_β(y | w), with P_β Eq. 7 (strict) or the
weak model of likelihood.answer_logprobs (δ > 0), reimplemented here in numpy.

Evidence. Each engaged model's marginal likelihood p(y | model) = E_prior[p(y | θ)] is estimated by importance
sampling (logsumexp of the log weights − log N), over θ = (u, log β, logit ε) for "own" (w = u/‖u‖, uniform on the
sphere: _Prior) and θ = (log β, logit ε) for "shared", whose draws each take a pooled sample (the pooled samples
cycled in a random order, so each is used about equally often). Plain prior draws fail once the person's posterior
is a small part of the prior (d = 8 and 150 answers: a Kish ESS of 1–3 of 10⁶ prior draws), so the proposal adapts,
population Monte Carlo style: a quarter of the n_draws come from the prior, then two rounds of an eighth each and a
last half from a Student-t (ν = NU) fitted to all the weighted draws so far (its covariance shrunk toward a tenth of
the prior's variances while their ESS is small), mixed with the prior (DEFENSIVE of the draws) so that no weight
exceeds 1/DEFENSIVE times a prior draw's. The last half gives the estimate, the own model's posterior summaries
(cosine, cosine_90, sign_match: self-normalised) and `ess`. Each stage's estimate is unbiased for p(y | model)
whatever its proposal; the adaptation only lowers the variance (d = 8, 150 answers, n_draws = 50 000: ESS in the
hundreds to thousands, log evidence repeatable to ~0.1). The tests check the estimates against quadrature (d = 2).

The posterior model probabilities are PRIOR_ODDS × evidence, normalised in log space; `flags` names a person for
whom the pooled reward is the less probable explanation (p_shared < FLAG_BELOW), as "random" or "differs" by the
likelier alternative, and as "random" one whose newest answers alone reach p_random ≥ FLAG_AT.

The engaged models' β prior and the floor. The random model is nested in the other two: β → 0 makes any w a coin
flip. With the study's β prior (log β ~ Normal(0, 1.5): P(β < 0.2) ≈ 0.14) the engaged models keep enough mass at
β ≈ 0 to explain coin flips almost as well as the random model does, so their Bayes factor against "random" can
never exceed about 1 / P(β ≈ 0) (≈ 5–10 for 20 answers; it grows only like the prior's lower tail as answers
accumulate), and a coin-flipping person is never flagged. The engaged models therefore take the β prior
conditioned on β ≥ `beta_floor` (default BETA_FLOOR = 0.5), which makes the hypotheses disjoint: a person
with β below the floor is, for this question, answering at random: on a typical pair of a scaled study (features of
unit sd, |w·x| ≈ 1) they agree with their own w 62% of the time, against 73% at β = 1 and 88% at β = 2. A floor
much higher would call attentive but noisy people (β ≈ 1) random; lower, and coin flips need many more answers to be
told apart (tests/learning/test_agreement.py). beta_floor=0 gives the untruncated prior.

Caveat: `pooled` should be the posterior of the other participants (leave this person out); a pooled posterior that
includes this person's answers favours "shared" for them, mildly for one person among many.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

# Prior model probabilities. Most participants of a study share the task's reward (that is why it is pooled), so
# "shared" gets 0.8; a taste of one's own and inattentive answering are the exceptions, 0.1 each. To be flagged
# (p_shared < FLAG_BELOW = 0.5) the mean evidence of the two alternatives must then exceed that of "shared" four
# times (one alternative alone: eight times): a participant is not flagged on a few unlucky answers. In
# tests/learning/test_agreement.py (d = 4, random pairs of scaled features) a person with their own w at β = 2 is
# flagged after 30 answers in 20 of 20 cases, a coin flipper after 20 answers in 15 of 20, a person who shares the
# reward at β = 1 or 2 in none; bench people measures the same in simulated studies.
PRIOR_ODDS = {"shared": 0.8, "own": 0.1, "random": 0.1}
FLAG_BELOW = 0.5  # `flags`: the pooled reward is less probable than the alternatives together
FLAG_AT = 0.9  # `flags`: the newest answers' posterior probability of coin flips that names the person "random"
BETA_FLOOR = 0.5  # the engaged models' smallest rationality (see the module docstring)
INTERVAL = (0.05, 0.95)  # cosine_90's quantiles
MAX_FLOATS = 4_000_000  # chunk × n of one block of the likelihood
DEFENSIVE = 0.2  # the prior's share of each adapted proposal
NU = 5.0  # the adapted proposal's Student-t degrees of freedom
RADIAL = 2  # j: the auxiliary radius ‖u‖ ~ χ_(d+2j) (_Prior)
MODELS = ("shared", "own", "random")


class PersonEvidence(NamedTuple):
    """One person's evidence for the three models and where their own w points."""

    n: int  # answers used
    log_shared: float  # log p(y | the pooled w, β ≥ floor and ε from the priors)
    log_own: float  # log p(y | a w of their own, uniform on the sphere; β, ε as above)
    log_random: float  # n log(1/K)
    p_shared: float  # posterior model probabilities under the prior odds
    p_own: float
    p_random: float
    cosine: float  # posterior median of cos(w_own, pooled mean direction) under the "own" posterior
    cosine_90: tuple[float, float]  # its 90% interval
    sign_match: float  # P(sign w_own_i == sign pooled mean_i for every i in settle) under the "own" posterior
    ess: float  # Kish effective sample size of the own model's importance sample
    own_mean: np.ndarray | None = None  # (d,) their own w: the "own" posterior's mean direction (None: no answers)


def _sigmoid(z: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):  # exp(−z) = inf for z < −709 gives σ = 0, as it should
        return 1.0 / (1.0 + np.exp(-z))


def _logsumexp(a: np.ndarray) -> float:
    m = float(np.max(a))
    if not np.isfinite(m):
        return m
    return m + float(np.log(np.sum(np.exp(a - m))))


def answer_prob(r: np.ndarray, y: np.ndarray, delta: float) -> np.ndarray:
    """P_β(y | w) per answer for r = β·w·x (draws × answers) and answers y (answers,): Eq. 7 when delta == 0, else
    the weak model of likelihood.answer_logprobs: P(+1) = σ(r − δ), P(−1) = σ(−r − δ) and
    P(0) = σ(δ − r) − σ(−δ − r), computed without cancellation as σ(δ − r) · σ(δ + r) · (1 − e^(−2δ))."""
    if delta == 0.0:
        return _sigmoid(y * r)
    signed = _sigmoid(np.where(y >= 0, r, -r) - delta)  # P(+1) or P(−1)
    return np.where(y == 0, _sigmoid(delta - r) * _sigmoid(delta + r) * -np.expm1(-2.0 * delta), signed)


def loglik_per_draw(w: np.ndarray, beta: np.ndarray, lapse: np.ndarray, x: np.ndarray, y: np.ndarray, delta: float,
                    pair: np.ndarray | None = None) -> np.ndarray:
    """Σ_i log P(y_i | w, β, ε) per draw, P = ε/K + (1 − ε) · P_β, chunked so that chunk × n stays ≤ MAX_FLOATS.
    w (N, d), or (M, d) with pair (N,) the row of w for each draw; beta, lapse (N,). P ≥ ε/K > 0, so the sum is
    finite; computed in probability space (a log per answer) because numpy's logaddexp is several times slower."""
    n_draws, n = beta.shape[0], x.shape[0]
    k = 3.0 if delta > 0 else 2.0
    chunk = max(1, MAX_FLOATS // max(n, 1))
    out = np.empty(n_draws)
    for lo in range(0, n_draws, chunk):
        hi = min(lo + chunk, n_draws)
        wc = w[lo:hi] if pair is None else w[pair[lo:hi]]
        r = beta[lo:hi, None] * (wc @ x.T)
        eps = lapse[lo:hi, None]
        out[lo:hi] = np.log(eps / k + (1.0 - eps) * answer_prob(r, y, delta)).sum(axis=1)
    return out


class _Prior:
    """The engaged models' prior on θ = (u, s = log β, t = logit ε), w = u/‖u‖ (k coordinates; none for "shared"):
    draws and the normalised log density, so that importance weights estimate the evidence.

    u is w times an auxiliary radius r ~ χ_(k+2j) independent of it, j = RADIAL (density ∝ ‖u‖^(2j) e^(−‖u‖²/2)):
    w is uniform on the sphere and the likelihood ignores r, so any radius law gives the same evidence. This one
    makes the posterior of u a thick shell, zero at the origin, that a Student-t fits: with u ~ N(0, I) (j = 0, the
    sampler's parametrisation) the posterior's density is highest at the apex u = 0 of its cone, where a t centred
    on the cone has little mass, and a few draws there take all the weight (j = 2 gave the steadiest ESS of j ≤ 3
    on the tests' simulated people)."""

    def __init__(self, k: int, beta_prior, lapse_prior, beta_floor: float):
        self.k = k
        self.mu, self.sd = float(beta_prior[0]), float(beta_prior[1])
        self.a, self.b = float(lapse_prior[0]), float(lapse_prior[1])
        if not (self.sd > 0 and np.isfinite(self.sd) and np.isfinite(self.mu)):
            raise ValueError(f"beta_prior must be (finite mean, sd > 0), got {beta_prior}")
        if not (self.a > 0 and self.b > 0 and np.isfinite(self.a) and np.isfinite(self.b)):
            raise ValueError(f"lapse_prior must be (a > 0, b > 0), got {lapse_prior}")
        if not (beta_floor >= 0 and np.isfinite(beta_floor)):
            raise ValueError(f"beta_floor must be >= 0, got {beta_floor}")
        self.log_floor = math.log(beta_floor) if beta_floor > 0 else -np.inf
        z_floor = (self.log_floor - self.mu) / (self.sd * math.sqrt(2.0))
        self.accept = 0.5 * math.erfc(z_floor) if beta_floor > 0 else 1.0
        if self.accept < 1e-3:
            raise ValueError(f"beta_floor {beta_floor} leaves only {self.accept:.1e} of the β prior")
        self.log_norm = (-math.log(self.sd * math.sqrt(2 * math.pi) * self.accept)
                         - (math.lgamma(self.a) + math.lgamma(self.b) - math.lgamma(self.a + self.b)))
        if k:
            # ‖u‖^(2j) N(u; 0, I) / E‖u‖^(2j), E‖u‖^(2j) = 2^j Γ(k/2 + j) / Γ(k/2) for u ~ N(0, I)
            self.log_norm -= (0.5 * k * math.log(2 * math.pi) + RADIAL * math.log(2.0)
                              + math.lgamma(0.5 * k + RADIAL) - math.lgamma(0.5 * k))
        # the scale an adapted proposal shrinks toward: a tenth of the prior's variances (that of logit ε about
        # trigamma(a) + trigamma(b); u's about 1 per coordinate)
        var_t = 1 / self.a + 1 / self.b + 0.5 / self.a**2 + 0.5 / self.b**2
        self.var = 0.1 * np.concatenate([np.ones(k), [self.sd**2, var_t]])

    def draw(self, rng: np.random.Generator, size: int) -> np.ndarray:
        u = rng.standard_normal((size, self.k))
        if self.k:
            u *= np.sqrt(rng.chisquare(self.k + 2 * RADIAL, size) / np.sum(u**2, axis=1))[:, None]
        s = np.empty(0)
        while s.size < size:  # log β by rejection below the floor
            more = self.mu + self.sd * rng.standard_normal(int(1.2 * (size - s.size) / self.accept) + 16)
            s = np.concatenate([s, more[more >= self.log_floor]])
        eps = np.clip(rng.beta(self.a, self.b, size), 1e-12, 1 - 1e-12)
        return np.column_stack([u, s[:size], np.log(eps) - np.log1p(-eps)])

    def logpdf(self, theta: np.ndarray) -> np.ndarray:
        s, t = theta[:, self.k], theta[:, self.k + 1]
        lp = (self.log_norm - 0.5 * ((s - self.mu) / self.sd) ** 2
              - self.a * np.logaddexp(0.0, -t) - self.b * np.logaddexp(0.0, t))
        if self.k:
            r2 = np.sum(theta[:, : self.k] ** 2, axis=1)
            with np.errstate(divide="ignore"):
                lp = lp + RADIAL * np.log(r2) - 0.5 * r2
        return np.where(s >= self.log_floor, lp, -np.inf)


def _normalised(logw: np.ndarray) -> tuple[np.ndarray, float]:
    """Self-normalised weights and their Kish ESS."""
    w = np.exp(logw - np.max(logw))
    w /= w.sum()
    return w, 1.0 / float(np.sum(w**2))


class _StudentT:
    """A multivariate Student-t (ν = NU) fitted to weighted points, its covariance shrunk toward diag(shrink_to)
    with the weight of dim + 2 points (so that a fit to a handful of effective points is a broad search around
    them)."""

    def __init__(self, v: np.ndarray, logw: np.ndarray, shrink_to: np.ndarray):
        w, ess = _normalised(logw)
        self.mean = w @ v
        c = v - self.mean
        k0 = v.shape[1] + 2.0
        cov = (ess * ((w[:, None] * c).T @ c) + k0 * np.diag(shrink_to)) / (ess + k0)
        self.chol = np.linalg.cholesky(cov + 1e-12 * np.eye(v.shape[1]))
        dim = v.shape[1]
        self.log_norm = (math.lgamma((NU + dim) / 2) - math.lgamma(NU / 2) - 0.5 * dim * math.log(NU * math.pi)
                         - float(np.sum(np.log(np.diag(self.chol)))))

    def draw(self, rng: np.random.Generator, size: int) -> np.ndarray:
        z = rng.standard_normal((size, self.mean.size))
        g = rng.chisquare(NU, size) / NU
        return self.mean + (z @ self.chol.T) / np.sqrt(g)[:, None]

    def logpdf(self, v: np.ndarray) -> np.ndarray:
        z = np.linalg.solve(self.chol, (v - self.mean).T)
        return self.log_norm - 0.5 * (NU + self.mean.size) * np.log1p(np.sum(z**2, axis=0) / NU)


def _evidence(prior: _Prior, loglik, rng: np.random.Generator, n_draws: int):
    """log p(y) by adaptive importance sampling (the module docstring): (log evidence, the last stage's draws θ and
    their log weights)."""
    pilot = max(1, n_draws // 4)
    rounds = [max(1, n_draws // 8)] * 2 if n_draws >= 16 else []
    last = max(1, n_draws - pilot - sum(rounds))
    theta = prior.draw(rng, pilot)
    logw = loglik(theta)  # prior draws: the weight is the likelihood
    seen_theta, seen_logw = theta, logw
    for size in [*rounds, last]:
        # fit to every draw so far: each stage's weights are unbiased for the same posterior, and the union makes
        # one unlucky round's fit harmless
        fit = _StudentT(seen_theta, seen_logw, prior.var)
        theta = fit.draw(rng, size)
        n_prior = rng.binomial(size, DEFENSIVE)
        theta[:n_prior] = prior.draw(rng, n_prior)
        lp = prior.logpdf(theta)
        lq = np.logaddexp(math.log(DEFENSIVE) + lp, math.log(1 - DEFENSIVE) + fit.logpdf(theta))
        ok = np.isfinite(lp)  # a t draw below the β floor has weight 0
        logw = np.full(size, -np.inf)
        logw[ok] = loglik(theta[ok]) + lp[ok] - lq[ok]
        seen_theta, seen_logw = np.concatenate([seen_theta, theta]), np.concatenate([seen_logw, logw])
    return _logsumexp(logw) - math.log(logw.size), theta, logw


def _weighted_quantiles(v: np.ndarray, logw: np.ndarray, qs: Sequence[float]) -> np.ndarray:
    order = np.argsort(v)
    w = np.exp(logw[order] - np.max(logw))
    cdf = np.cumsum(w)
    cdf /= cdf[-1]
    idx = np.minimum(np.searchsorted(cdf, qs), v.size - 1)
    return v[order][idx]


def _posterior(log_ev: dict[str, float], prior_odds: dict[str, float]) -> dict[str, float]:
    total = sum(prior_odds[m] for m in MODELS)
    lp = np.array([np.log(prior_odds[m] / total) + log_ev[m] if prior_odds[m] > 0 else -np.inf for m in MODELS])
    p = np.exp(lp - _logsumexp(lp))
    return dict(zip(MODELS, (float(v) for v in p), strict=True))


def person_evidence(x: np.ndarray, y: np.ndarray, pooled: np.ndarray, rng: np.random.Generator, *,
                    delta: float = 0.0, settle: Sequence[int] = (), n_draws: int = 50_000,
                    beta_prior=(0.0, 1.5), lapse_prior=(1.0, 19.0), prior_odds=PRIOR_ODDS,
                    beta_floor: float = BETA_FLOOR) -> PersonEvidence:
    """The evidence of one person's answers y (n,) to differences x (n, d) for "shared" (the pooled w, given as the
    pooled posterior's unit samples `pooled` (M, d)), "own" and "random", and their posterior probabilities.

    settle: the coordinates whose sign `sign_match` checks against the pooled mean's. beta_prior: (mean, sd) of
    log β; lapse_prior: (a, b) of the lapse rate's Beta prior (BeliefConfig's beta_prior_* and lapse_prior_*);
    beta_floor: the engaged models' smallest β (the module docstring). n_draws: per engaged model, all stages.
    With no answers the evidence is 0, the probabilities are the prior odds and the own-posterior summaries nan.
    """
    pooled = np.asarray(pooled, np.float64)
    if pooled.ndim != 2 or pooled.shape[0] == 0:
        raise ValueError(f"pooled must be (M, d) samples, got shape {pooled.shape}")
    d = pooled.shape[1]
    x = np.asarray(x, np.float64)
    x = x.reshape(0, d) if x.size == 0 else x
    y = np.asarray(y, np.float64).reshape(-1)
    if x.ndim != 2 or x.shape[1] != d:
        raise ValueError(f"x must be (n, {d}) differences like the pooled samples, got shape {x.shape}")
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"{x.shape[0]} differences but {y.shape[0]} answers")
    if not (delta >= 0 and np.isfinite(delta)):
        raise ValueError(f"delta must be >= 0, got {delta}")
    allowed = (-1.0, 0.0, 1.0) if delta > 0 else (-1.0, 1.0)
    if not np.all(np.isin(y, allowed)):
        raise ValueError(f"answers must be in {allowed} (0 needs delta > 0)")
    if set(prior_odds) != set(MODELS) or min(prior_odds.values()) < 0 or sum(prior_odds.values()) <= 0:
        raise ValueError(f"prior_odds needs non-negative weights for {MODELS}, got {prior_odds}")
    if n_draws < 100:
        raise ValueError(f"n_draws must be >= 100, got {n_draws}")
    settle = [int(i) for i in settle]
    if any(not -d <= i < d for i in settle):
        raise ValueError(f"settle {settle} has a coordinate outside 0..{d - 1}")
    own_prior = _Prior(d, beta_prior, lapse_prior, beta_floor)  # validates the priors
    n = y.shape[0]
    nan2 = (float("nan"), float("nan"))
    if n == 0:
        p = _posterior(dict.fromkeys(MODELS, 0.0), prior_odds)
        return PersonEvidence(0, 0.0, 0.0, 0.0, p["shared"], p["own"], p["random"], float("nan"), nan2,
                              float("nan"), float("nan"))

    def person(theta: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        return np.exp(np.minimum(theta[:, k], 50.0)), np.clip(_sigmoid(theta[:, k + 1]), 1e-12, 1 - 1e-12)

    # shared: θ = (log β, logit ε); draw j uses the pooled sample order[j mod M], the order a random permutation
    order, used = rng.permutation(pooled.shape[0]), [0]

    def loglik_shared(theta):
        pair = order[(used[0] + np.arange(theta.shape[0])) % order.size]
        used[0] += theta.shape[0]
        return loglik_per_draw(pooled, *person(theta, 0), x, y, delta, pair)

    log_shared, _, _ = _evidence(_Prior(0, beta_prior, lapse_prior, beta_floor), loglik_shared, rng, n_draws)

    # own: θ = (u, log β, logit ε), w = u/‖u‖ uniform on the sphere under the prior
    def loglik_own(theta):
        u = theta[:, :d]
        return loglik_per_draw(u / np.linalg.norm(u, axis=1, keepdims=True), *person(theta, d), x, y, delta)

    log_own, theta, logw = _evidence(own_prior, loglik_own, rng, n_draws)
    w = theta[:, :d] / np.linalg.norm(theta[:, :d], axis=1, keepdims=True)
    ess = _normalised(logw)[1]

    log_random = -n * math.log(3.0 if delta > 0 else 2.0)
    p = _posterior({"shared": log_shared, "own": log_own, "random": log_random}, prior_odds)

    mean = pooled.mean(axis=0)
    norm = np.linalg.norm(mean)
    if norm < 1e-12:  # the pooled posterior has no mean direction
        cosine, cosine_90, sign_match = float("nan"), nan2, float("nan")
    else:
        mean = mean / norm
        q = _weighted_quantiles(w @ mean, logw, (0.5, *INTERVAL))
        cosine, cosine_90 = float(q[0]), (float(q[1]), float(q[2]))
        if settle:
            match = np.all(np.sign(w[:, settle]) == np.sign(mean[settle]), axis=1)
            norm_w = np.exp(logw - np.max(logw))
            sign_match = float(np.sum(norm_w * match) / np.sum(norm_w))
        else:
            sign_match = float("nan")
    wt = np.exp(logw - np.max(logw))
    own_mean = (wt[:, None] * w).sum(axis=0)
    own_mean = own_mean / max(float(np.linalg.norm(own_mean)), 1e-300)
    return PersonEvidence(n, float(log_shared), float(log_own), float(log_random), p["shared"], p["own"],
                          p["random"], cosine, cosine_90, sign_match, ess, own_mean)


def flags(ev: PersonEvidence, recent: PersonEvidence | None = None, below: float = FLAG_BELOW,
          threshold: float = FLAG_AT) -> tuple[str, ...]:
    """Who the person's answers say they are, from their evidence `ev` (all their answers) and `recent` (their
    newest ones alone, or None):
    - ("random",) or ("differs",) when the pooled reward explains their answers less well than the other two
      together (p_shared < below): "random" when coin flips explain them at least as well as a reward of their own,
      or the newest answers lean to coin flips (recent p_random ≥ 0.5), else "differs";
    - ("random",) also when the newest answers alone reach p_random ≥ threshold (attention that lapsed lately);
    - else ()."""
    lately = recent is not None and recent.n > 0
    if ev.n and ev.p_shared < below:
        random = ev.p_random >= ev.p_own or (lately and recent.p_random >= 0.5)
        return ("random",) if random else ("differs",)
    if lately and recent.p_random >= threshold:
        return ("random",)
    return ()
