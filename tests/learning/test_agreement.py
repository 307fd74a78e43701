"""Who disagrees (learning.agreement): the three models' evidence against deterministic quadrature (the known
answer), and simulated participants of known kind (shared w, a w of their own, coin flips) over seeded Generators."""

import math

import numpy as np
import pytest

from prefnav.learning import agreement
from prefnav.learning.agreement import FLAG_AT, FLAG_BELOW, PRIOR_ODDS, PersonEvidence, flags, person_evidence

D = 4
SCALE = 1.5  # differences of scaled features: each feature has sd 1, a difference of two about √2
SEEDS = range(20)


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# ---------------------------------------------------------------------------------------------------------------
# the known answer: d = 2 quadrature over the angle of w, log β and ε


def _answer_prob(r, y, delta):
    """The person's P_β(y | w) written out from likelihood's formulas (independent of agreement's)."""
    def sig(z):
        with np.errstate(over="ignore"):
            return 1.0 / (1.0 + np.exp(-z))

    if delta == 0.0:
        return sig(y * r)
    return np.where(y > 0, sig(r - delta), np.where(y < 0, sig(-r - delta), sig(delta - r) - sig(-delta - r)))


def _quadrature(x, y, delta, ws, beta_prior, lapse_prior, floor, weights=None):
    """log ∫∫ mean_w p(y | w, β, ε) p(log β | β ≥ floor) p(ε): ws (G, 2) with optional weights (G,) (trapezoid in
    the angle, or the pooled samples), Gauss–Legendre in log β and in ε (the Beta(1, b) density is a polynomial
    in ε, and so is the likelihood: exact with enough nodes)."""
    mu, sd = beta_prior
    a, b = lapse_prior
    lo = math.log(floor) if floor > 0 else mu - 8 * sd
    s_nodes, s_w = np.polynomial.legendre.leggauss(96)
    s = lo + (mu + 6 * sd - lo) * (s_nodes + 1) / 2
    s_w = s_w * (mu + 6 * sd - lo) / 2 * np.exp(-0.5 * ((s - mu) / sd) ** 2) / (sd * math.sqrt(2 * math.pi))
    s_w /= 0.5 * math.erfc((lo - mu) / (sd * math.sqrt(2))) if floor > 0 else 1.0
    e_nodes, e_w = np.polynomial.legendre.leggauss(32)
    e = (e_nodes + 1) / 2
    log_beta_pdf = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
    e_w = e_w / 2 * np.exp(log_beta_pdf + (a - 1) * np.log(e) + (b - 1) * np.log1p(-e))
    k = 3.0 if delta > 0 else 2.0
    g = np.full(len(ws), 1.0 / len(ws)) if weights is None else weights
    p = _answer_prob(np.exp(s)[None, :, None] * (ws @ x.T)[:, None, :], y, delta)  # (G, S, n)
    total = 0.0
    for ei, ewi in zip(e, e_w, strict=True):
        lik = np.prod(ei / k + (1 - ei) * p, axis=-1)  # (G, S)
        total += ewi * float(g @ lik @ s_w)
    return math.log(total)


def _small_problem(seed, n, delta):
    rng = np.random.default_rng(seed)
    w = _unit([0.8, -0.6])
    x = rng.standard_normal((n, 2)) * SCALE
    y = np.where(rng.random(n) < 1 / (1 + np.exp(-2.0 * x @ w)), 1.0, -1.0)
    if delta > 0:
        y[np.abs(x @ w) < 0.5] = 0.0
    return x, y, rng


@pytest.mark.parametrize(("delta", "floor"), [(0.0, agreement.BETA_FLOOR), (0.0, 0.0), (0.4, agreement.BETA_FLOOR)])
def test_the_evidence_is_the_quadrature_answer(delta, floor):
    x, y, rng = _small_problem(1, 12, delta)
    theta = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    pooled = _unit(np.array([0.8, -0.6]) + 0.3 * rng.standard_normal((7, 2)))
    prior = ((0.0, 1.5), (1.0, 19.0))
    ev = person_evidence(x, y, pooled, rng, delta=delta, n_draws=7 * 10_000, beta_floor=floor)
    assert ev.log_own == pytest.approx(_quadrature(x, y, delta, circle, *prior, floor), abs=0.03)
    assert ev.log_shared == pytest.approx(_quadrature(x, y, delta, pooled, *prior, floor), abs=0.03)
    assert ev.log_random == pytest.approx(12 * math.log(1 / (3 if delta > 0 else 2)))
    # and with other priors: a decisive person who rarely slips
    prior = ((1.0, 0.5), (2.0, 40.0))
    ev = person_evidence(x, y, pooled, rng, delta=delta, n_draws=7 * 10_000, beta_prior=prior[0],
                         lapse_prior=prior[1], beta_floor=floor)
    assert ev.log_own == pytest.approx(_quadrature(x, y, delta, circle, *prior, floor), abs=0.03)
    assert ev.log_shared == pytest.approx(_quadrature(x, y, delta, pooled, *prior, floor), abs=0.03)


def test_the_weak_answer_model_is_likelihoods():
    jnp = pytest.importorskip("jax.numpy")
    from prefnav.learning.likelihood import answer_logprobs

    r = np.linspace(-30, 30, 121)[:, None] * np.ones((1, 3))
    for delta in (0.0, 0.3, 2.0):
        lps = np.asarray(answer_logprobs(jnp.asarray(r), delta), np.float64)
        for col, y in enumerate((1.0, -1.0, 0.0)):
            if delta == 0.0 and y == 0.0:
                continue
            got = agreement.answer_prob(r, np.full(3, y), delta)
            np.testing.assert_allclose(got, np.exp(lps[..., col]), rtol=1e-4, atol=1e-7)
    # far out, P(0) = σ(δ − r) − σ(−δ − r) ≈ e^(−|r|) · 2 sinh δ, without cancellation
    far = np.array([[-40.0, 40.0, -300.0]])
    np.testing.assert_allclose(np.log(agreement.answer_prob(far, np.zeros(3), 0.3)),
                               -np.abs(far) + np.log(2 * np.sinh(0.3)), rtol=1e-9)


def test_chunking_does_not_change_the_answer(monkeypatch):
    x, y, _ = _small_problem(2, 30, 0.0)
    pooled = _unit(np.random.default_rng(3).standard_normal((50, 2)))
    whole = person_evidence(x, y, pooled, np.random.default_rng(4), n_draws=5000, settle=(0,))
    monkeypatch.setattr(agreement, "MAX_FLOATS", 301)  # 10 draws a chunk
    chunked = person_evidence(x, y, pooled, np.random.default_rng(4), n_draws=5000, settle=(0,))
    for a, b in zip(whole, chunked, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10)


# ---------------------------------------------------------------------------------------------------------------
# simulated participants


def _study(seed, n, kind, beta=2.0, n_draws=20_000, **kw):
    """A pooled posterior around w* and one person's n answers: kind "shared" (w*), "differs" (w* with its two
    largest coordinates negated), "random" (coin flips)."""
    rng = np.random.default_rng(seed)
    w_star = _unit(rng.standard_normal(D))
    pooled = _unit(w_star + 0.1 * rng.standard_normal((1000, D)))
    top2 = tuple(int(i) for i in np.argsort(-np.abs(w_star))[:2])
    x = rng.standard_normal((n, D)) * SCALE
    if kind == "random":
        y = np.where(rng.random(n) < 0.5, 1.0, -1.0)
    else:
        w = w_star.copy()
        if kind == "differs":
            w[list(top2)] *= -1
        y = np.where(rng.random(n) < 1 / (1 + np.exp(-beta * x @ w)), 1.0, -1.0)
    return person_evidence(x, y, pooled, rng, settle=top2, n_draws=n_draws, **kw)


def _top(ev):
    return max(("shared", "own", "random"), key=lambda m: getattr(ev, f"p_{m}"))


@pytest.mark.parametrize("beta", [2.0, 1.0])
def test_a_person_who_shares_the_reward_is_not_flagged(beta):
    evs = [_study(seed, 30, "shared", beta) for seed in SEEDS]
    assert sum(_top(ev) == "shared" and flags(ev) == () for ev in evs) >= 18  # seen: 20 (β = 2), 20 (β = 1)
    cos = np.array([ev.cosine for ev in evs])
    assert np.median(cos) > (0.8 if beta == 2 else 0.6) and cos.min() > 0.3  # seen: median 0.91 / 0.76
    assert all(-1 <= ev.cosine_90[0] <= ev.cosine <= ev.cosine_90[1] <= 1 for ev in evs)
    assert np.median([ev.sign_match for ev in evs]) > (0.9 if beta == 2 else 0.65)  # seen: 0.98 / 0.80
    assert min(ev.ess for ev in evs) > 300  # of the last 10 000 draws; seen: ≥ 1000


def test_a_person_with_their_own_reward_is_flagged_as_differing():
    evs = [_study(seed, 30, "differs") for seed in SEEDS]
    assert sum(flags(ev) == ("differs",) for ev in evs) >= 17  # seen: 20 of 20
    assert sum(ev.p_own > ev.p_shared for ev in evs) >= 18  # seen: 20
    assert all(flags(ev) != ("random",) for ev in evs)
    assert np.median([ev.cosine for ev in evs]) < 0  # the truth: about −0.5
    assert np.median([ev.sign_match for ev in evs]) < 0.05


def test_a_coin_flipping_person_is_flagged_as_random():
    # 20 coin flips: the pooled reward is the less probable explanation and coin flips the likelier alternative in
    # most seeds (a posterior of 0.9 for coin flips alone would need a Bayes factor of ~72 against prior odds of
    # 0.1 : 0.8, which 20 answers give only rarely against a β ≥ BETA_FLOOR person); 100 do
    short = [_study(seed, 20, "random") for seed in SEEDS]
    assert sum(ev.p_random > ev.p_shared for ev in short) >= 15  # seen: 18
    assert sum(flags(ev) == ("random",) for ev in short) >= 12  # seen: 15 (and 3 "differs")
    long = [_study(seed, 100, "random", n_draws=10_000) for seed in SEEDS]
    assert sum(flags(ev) == ("random",) for ev in long) >= 15  # seen: 19
    assert sum(flags(ev) == ("differs",) for ev in long) <= 3  # seen: 1


def test_without_the_beta_floor_coin_flips_pass_as_shared():
    # why BETA_FLOOR: with the full β prior "shared" at β ≈ 0 is a coin flip too: after 100 flips the pooled reward
    # stays the likelier explanation in most seeds (seen: p_shared ≥ 0.5 in 4 of 8, flagged 3 of 8; with the
    # floor 7 of 8)
    evs = [_study(seed, 100, "random", n_draws=5000, beta_floor=0.0) for seed in range(8)]
    floored = [_study(seed, 100, "random", n_draws=5000) for seed in range(8)]
    assert sum(flags(ev) == ("random",) for ev in evs) < sum(flags(ev) == ("random",) for ev in floored)
    assert np.median([ev.p_shared for ev in evs]) > 5 * np.median([ev.p_shared for ev in floored])


# ---------------------------------------------------------------------------------------------------------------
# edge cases and the API


def test_no_answers_give_the_prior_odds():
    pooled = _unit(np.random.default_rng(0).standard_normal((100, D)))
    ev = person_evidence(np.zeros((0, D)), np.zeros(0), pooled, np.random.default_rng(1), settle=(0, 1))
    assert (ev.n, ev.log_shared, ev.log_own, ev.log_random) == (0, 0.0, 0.0, 0.0)
    assert (ev.p_shared, ev.p_own, ev.p_random) == pytest.approx(
        (PRIOR_ODDS["shared"], PRIOR_ODDS["own"], PRIOR_ODDS["random"]))
    assert math.isnan(ev.cosine) and math.isnan(ev.sign_match) and all(math.isnan(c) for c in ev.cosine_90)
    assert flags(ev) == ()


def test_weak_answers_run_and_use_three_answers():
    rng = np.random.default_rng(5)
    w = _unit(rng.standard_normal(D))
    pooled = _unit(w + 0.1 * rng.standard_normal((500, D)))
    x = rng.standard_normal((25, D)) * SCALE
    y = np.sign(x @ w)
    y[np.abs(x @ w) < 0.6] = 0.0
    assert (y == 0).any()
    ev = person_evidence(x, y, pooled, rng, delta=0.5, settle=(0, 1, 2), n_draws=20_000)
    assert ev.log_random == pytest.approx(25 * math.log(1 / 3))
    assert np.isfinite([ev.log_shared, ev.log_own, ev.cosine, ev.sign_match, ev.ess]).all()
    assert ev.p_shared + ev.p_own + ev.p_random == pytest.approx(1.0)
    assert ev.p_shared > 0.9 and ev.cosine > 0.7
    with pytest.raises(ValueError, match="delta"):
        person_evidence(x, y, pooled, rng)  # a 0 answer needs delta > 0


def test_the_posterior_follows_the_prior_odds_and_settle_may_be_empty():
    rng = np.random.default_rng(6)
    pooled = _unit(rng.standard_normal((200, D)) + 2.0)
    x = rng.standard_normal((10, D))
    y = np.where(rng.random(10) < 0.5, 1.0, -1.0)
    ev = person_evidence(x, y, pooled, np.random.default_rng(7), n_draws=2000)
    assert math.isnan(ev.sign_match)
    odds = {"shared": 2.0, "own": 1.0, "random": 1.0}  # unnormalised odds are normalised
    ev2 = person_evidence(x, y, pooled, np.random.default_rng(7), n_draws=2000, prior_odds=odds)
    ratio = lambda e: e.p_shared / e.p_random  # noqa: E731
    assert ratio(ev2) / ratio(ev) == pytest.approx((2.0 / 1.0) / (PRIOR_ODDS["shared"] / PRIOR_ODDS["random"]))
    with pytest.raises(ValueError):
        person_evidence(x, y[:5], pooled, rng)
    with pytest.raises(ValueError):
        person_evidence(x, y, pooled, rng, prior_odds={"shared": 1.0})


def test_flags():
    def ev(p_shared, p_own, p_random):
        return PersonEvidence(10, 0.0, 0.0, 0.0, p_shared, p_own, p_random, 1.0, (0.9, 1.0), 1.0, 100.0)

    assert flags(ev(0.05, 0.02, 0.93)) == ("random",)
    assert flags(ev(0.05, 0.93, 0.02)) == ("differs",)
    assert flags(ev(0.4, 0.35, 0.25)) == ("differs",)  # the pooled reward is the less probable explanation
    assert flags(ev(0.4, 0.25, 0.35)) == ("random",)
    assert flags(ev(0.4, 0.35, 0.25), ev(0.3, 0.1, 0.6)) == ("random",)  # the newest answers lean to coin flips
    assert flags(ev(0.5, 0.3, 0.2)) == ()
    assert flags(ev(0.8, 0.1, 0.1), ev(0.05, 0.03, 0.92)) == ("random",)  # attention that lapsed lately
    assert flags(ev(0.8, 0.1, 0.1), ev(0.3, 0.2, 0.5)) == ()
    assert flags(ev(0.5, 0.3, 0.2), below=0.6) == ("differs",)
    assert FLAG_AT == 0.9 and FLAG_BELOW == 0.5 and sum(PRIOR_ODDS.values()) == pytest.approx(1.0)
