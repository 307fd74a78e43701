"""The inferred person model (learning.person): β and the lapse rate sampled with w. Statistical tests check NUTS
against the importance-sampling reference (the known answer) and against simulated people of known β and ε."""

import jax
import numpy as np
import pytest

from prefnav.features import unit
from prefnav.learning import belief, person, reference
from prefnav.learning.likelihood import loglik, loglik_person

INFERRED = belief.BeliefConfig(person_model="inferred", n_samples=2000, ref_proposals=1_000_000)


def _problem(seed: int, n: int, d: int, beta: float, lapse: float):
    rng = np.random.default_rng(seed)
    w_true = unit(rng.standard_normal(d))
    x = rng.standard_normal((n, d)) * 1.5
    p = lapse / 2 + (1 - lapse) / (1 + np.exp(-beta * x @ w_true))
    return belief.make_data(x, np.where(rng.random(n) < p, 1.0, -1.0))


def test_the_lapse_likelihood_is_eq7_without_lapses_and_a_coin_with_them():
    data = _problem(0, 20, 3, 2.0, 0.0)
    w = unit(np.array([0.3, -0.5, 0.8]))
    args = (data.x, data.y, data.mask)
    never = float(loglik_person(w, 2.0, -40.0, *args, 0.0))  # ε = σ(−40) ≈ 4e-18
    assert never == pytest.approx(float(loglik(w, *args, 2.0, 0.0)), rel=1e-5)
    assert float(loglik_person(w, 2.0, 40.0, *args, 0.0)) == pytest.approx(20 * np.log(0.5), rel=1e-5)
    assert float(loglik_person(w, 2.0, 40.0, *args, 0.5)) == pytest.approx(20 * np.log(1 / 3), rel=1e-5)  # weak
    # one answer against a clear preference costs at most log(ε/2) with lapses, unboundedly much without
    x = np.array([[10.0, 0.0, 0.0]], np.float32)
    bad = belief.make_data(x, np.array([-1.0]))
    slip = float(loglik_person(np.eye(3)[0], 4.0, np.log(0.05 / 0.95), bad.x, bad.y, bad.mask, 0.0))
    assert slip > np.log(0.025) - 1e-4  # ε/2 with ε = 0.05
    assert float(loglik(np.eye(3)[0], bad.x, bad.y, bad.mask, 4.0, 0.0)) < -39


def test_the_prior_draws_follow_the_priors():
    st = belief.init(4, jax.random.key(0), belief.BeliefConfig(person_model="inferred", n_samples=20_000))
    assert st.z.shape == (20_000, 6) and st.positions.shape == (16, 6) and st.inv_mass.shape == (6, 6)
    np.testing.assert_allclose(np.linalg.norm(st.samples, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(st.samples.mean(0), 0.0, atol=0.02)  # uniform on the sphere
    log_beta = np.log(st.betas)
    assert log_beta.mean() == pytest.approx(0.0, abs=0.03) and log_beta.std() == pytest.approx(1.5, rel=0.02)
    assert st.lapses.mean() == pytest.approx(0.05, abs=0.002)  # Beta(1, 19)
    assert np.mean(st.lapses > 0.1) == pytest.approx(0.9**19, abs=0.01)
    fixed = belief.init(4, jax.random.key(0), belief.BeliefConfig(n_samples=20_000))
    np.testing.assert_array_equal(fixed.samples, st.samples)  # the same directions as the fixed model's prior
    assert fixed.betas is None and fixed.lapses is None


def test_config_validates_the_person_model():
    with pytest.raises(ValueError, match="unknown person model"):
        belief.BeliefConfig(person_model="learned")
    with pytest.raises(ValueError, match="metropolis belief has the fixed person model only"):
        belief.BeliefConfig(method="metropolis", person_model="inferred")
    with pytest.raises(ValueError, match="beta_prior_sd"):
        belief.BeliefConfig(person_model="inferred", beta_prior_sd=0)
    with pytest.raises(ValueError, match="lapse_prior_b"):
        belief.BeliefConfig(person_model="inferred", lapse_prior_b=-1)
    assert not belief.BeliefConfig().inferred and belief.BeliefConfig(person_model="inferred").inferred


@pytest.fixture(scope="module")
def known_answer():
    """A small problem (d = 3, 25 answers of a β = 2 person with two extra flips) and its importance-sampled joint
    posterior moments: E[w], E[β], E[ε], their sds and the reference's effective number of proposals."""
    data = _problem(0, 25, 3, 2.0, 0.0)
    y = data.y.copy()
    y[:2] *= -1  # two answers against the person's preference
    data = data._replace(y=y)
    w, b, e, logw = reference.weighted_person_posterior(data, jax.random.key(7), INFERRED)
    p = np.exp(logw)
    mom = {}
    for name, v in (("w", w), ("beta", b), ("lapse", e)):
        m = p @ v
        mom[name] = (m, np.sqrt(p @ (v - m) ** 2))
    return data, mom, 1 / np.sum(p**2)


def test_inferred_nuts_matches_the_reference_posterior(known_answer):
    """Posterior mean direction, mean β and mean ε of NUTS within 4.5 combined Monte-Carlo standard errors of the
    reference (NUTS: sd/√ESS with its reported ESS, the minimum over all coordinates; reference: sd/√n_eff), and
    the sds within 15%."""
    data, mom, n_eff = known_answer
    assert n_eff > 20_000
    state = belief.init(data.d, jax.random.key(1), INFERRED)
    state = belief.update(state, data, jax.random.key(2), INFERRED)  # from the prior
    state = belief.update(state, data, jax.random.key(3), INFERRED)  # warm-started, as in a study
    diag = state.diagnostics
    assert diag.divergences <= 2 and diag.rhat < 1.05 and diag.ess > 400
    assert state.z.shape == (2000, 5) and state.betas.shape == state.lapses.shape == (2000,)
    np.testing.assert_allclose(np.linalg.norm(state.samples, axis=1), 1.0, atol=1e-9)
    for name, got in (("w", state.samples), ("beta", state.betas), ("lapse", state.lapses)):
        mean, sd = mom[name]
        se = np.sqrt(sd**2 / diag.ess + sd**2 / n_eff)
        assert np.all(np.abs(got.mean(axis=0) - mean) < 4.5 * se), (name, got.mean(axis=0), mean, se)
        np.testing.assert_allclose(got.std(axis=0), sd, rtol=0.15, err_msg=name)


def test_the_reference_update_resamples_the_joint_posterior(known_answer):
    data, mom, _ = known_answer
    st = belief.update(belief.init(3, jax.random.key(0), INFERRED), data, jax.random.key(5),
                       belief.BeliefConfig(method="reference", person_model="inferred", n_samples=4000,
                                           ref_proposals=400_000))
    assert st.diagnostics.method == "reference" and st.z.shape == (4000, 5)
    w, b, e = person.split(st.z, 3)
    np.testing.assert_allclose(w, st.samples, atol=1e-6)  # float32 proposals, renormalised
    np.testing.assert_allclose(b, st.betas, rtol=1e-9)
    np.testing.assert_allclose(e, st.lapses, rtol=1e-9)
    assert st.betas.mean() == pytest.approx(mom["beta"][0], rel=0.1)
    assert st.lapses.mean() == pytest.approx(mom["lapse"][0], rel=0.1)


def test_the_person_estimate_reports_means_and_90_percent_intervals():
    est = person.estimate(np.arange(1, 101, dtype=float), np.linspace(0, 0.2, 101)[1:])
    assert est.beta == pytest.approx(50.5) and est.beta_90 == pytest.approx((5.95, 95.05))
    assert est.lapse == pytest.approx(0.101) and 0 < est.lapse_90[0] < est.lapse < est.lapse_90[1] < 0.2


# (β, lapse rate, optimizer): close to random, decisive, decisive with slips. A person who slips, asked the pairs
# mutual information picks (close calls under the current belief), is known to fail: a slip on a close call looks
# like a low β, and the clear pairs that would tell them apart are rarely asked (β ≈ 1.9, 4.5, 1.8 for seeds 0-2).
PEOPLE = [(0.3, 0.0, "mutual_information"), (4.0, 0.0, "mutual_information"), (4.0, 0.1, "random"),
          pytest.param(4.0, 0.1, "mutual_information", marks=pytest.mark.xfail(
              strict=True, reason="slips on close calls read as a low β (issue: attention checks)"))]


@pytest.mark.slow
@pytest.mark.parametrize("beta, lapse, optimizer", PEOPLE)
def test_a_simulated_persons_beta_is_recovered(beta, lapse, optimizer):
    """Three studies per person, 60 queries each on a 50-drive synthetic pool: the geometric mean of the posterior
    means of β is within a factor 1.5 of the person's β, and the 90% intervals hold it (one miss of three allowed).
    About 30-90 s each."""
    from prefnav import PreferenceSession, SessionConfig, SoftmaxUser, run_simulated, synthetic_set

    means, inside = [], 0
    for seed in range(3):
        ts = synthetic_set(50, 4, np.random.default_rng(seed))
        s = PreferenceSession.in_memory(ts, SessionConfig(n_queries=60, seed=seed, person_model="inferred",
                                                          optimizer=optimizer))
        w = np.random.default_rng(seed + 100).standard_normal(ts.d)
        run_simulated(s, SoftmaxUser(s.person_weights(unit(w)), beta=beta, lapse=lapse), seed)
        p = s.estimate().person
        means.append(p.beta)
        inside += p.beta_90[0] <= beta <= p.beta_90[1]
    g = float(np.exp(np.mean(np.log(means))))
    assert beta / 1.5 < g < beta * 1.5, (means, g)
    assert inside >= 2, means
