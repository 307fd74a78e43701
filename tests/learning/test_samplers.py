"""Statistical tests: NUTS and Metropolis posteriors against the importance-sampling reference (known answer)."""

import jax
import numpy as np
import pytest

from prefnav.features import unit
from prefnav.learning import belief, reference


def _problem(seed: int, n: int, d: int = 6, beta: float = 1.0):
    rng = np.random.default_rng(seed)
    w_true = unit(rng.standard_normal(d))
    x = rng.standard_normal((n, d)) * 1.5
    y = np.where(rng.random(n) < 1 / (1 + np.exp(-beta * x @ w_true)), 1.0, -1.0)
    return belief.make_data(x, y)


@pytest.fixture(scope="module")
def ref_moments():
    out = {}
    for seed, n in ((0, 12), (1, 30)):
        data = _problem(seed, n)
        w, logw = reference.weighted_posterior(data, jax.random.key(7), belief.BeliefConfig(ref_proposals=400_000))
        p = np.exp(logw)
        mean = p @ w
        sd = np.sqrt(p @ (w - mean) ** 2)
        out[(seed, n)] = (data, mean, sd, 1 / np.sum(p**2))
    return out


@pytest.mark.parametrize("key", [(0, 12), (1, 30)])
def test_nuts_mean_within_monte_carlo_error(ref_moments, key):
    data, mean, sd, n_eff = ref_moments[key]
    assert n_eff > 2000  # the reference itself is accurate
    cfg = belief.BeliefConfig(n_samples=2000)
    state = belief.init(data.d, jax.random.key(1), cfg)
    state = belief.update(state, data, jax.random.key(2), cfg)  # from the prior
    state = belief.update(state, data, jax.random.key(3), cfg)  # warm-started, as in a study
    diag = state.diagnostics
    assert diag.divergences == 0 and diag.rhat < 1.05 and diag.ess > 400
    m = state.samples.mean(axis=0)
    mc_se = sd / np.sqrt(diag.ess)
    ref_se = sd / np.sqrt(n_eff)
    assert np.all(np.abs(m - mean) < 4.5 * np.sqrt(mc_se**2 + ref_se**2)), (m, mean, mc_se)
    np.testing.assert_allclose(state.samples.std(axis=0), sd, rtol=0.15)


def test_metropolis_is_the_weaker_baseline(ref_moments):
    data, mean, sd, _ = ref_moments[(1, 30)]
    cfg = belief.BeliefConfig(method="metropolis")
    state = belief.init(data.d, jax.random.key(1), cfg)
    state = belief.update(state, data, jax.random.key(2), cfg)
    assert state.samples.shape == (100, data.d)
    np.testing.assert_allclose(np.linalg.norm(state.samples, axis=1), 1.0, atol=1e-5)
    # its mean points the right way, with far fewer effective samples than NUTS
    assert np.dot(unit(state.samples.mean(0)), unit(mean)) > 0.9
    assert state.diagnostics.ess < 50


def test_reference_resampled_update():
    data = _problem(2, 10)
    cfg = belief.BeliefConfig(method="reference", ref_proposals=50_000, n_samples=500)
    state = belief.update(belief.init(data.d, jax.random.key(0), cfg), data, jax.random.key(1), cfg)
    assert state.samples.shape == (500, data.d)
    mean, _ = reference.posterior_moments(data, jax.random.key(1), cfg)
    assert np.dot(unit(state.samples.mean(0)), unit(mean)) > 0.97


def test_padding_does_not_change_the_posterior():
    data = _problem(3, 10)
    x, y = data.x[: data.n], data.y[: data.n]
    small = belief.make_data(x, y)
    big = belief.PreferenceData(np.concatenate([small.x, np.ones_like(small.x)]),
                                np.concatenate([small.y, np.ones_like(small.y)]),
                                np.concatenate([small.mask, np.zeros_like(small.mask)]), small.n)
    cfg = belief.BeliefConfig(method="reference", ref_proposals=20_000)
    a, _ = reference.posterior_moments(small, jax.random.key(4), cfg)
    b, _ = reference.posterior_moments(big, jax.random.key(4), cfg)
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_nuts_any_sample_count():
    data = _problem(4, 8)
    cfg = belief.BeliefConfig(n_samples=301, n_chains=8)
    state = belief.update(belief.init(data.d, jax.random.key(0), cfg), data, jax.random.key(1), cfg)
    assert state.samples.shape == (301, data.d)


def test_capacity_doubles():
    assert belief.capacity_for(1) == 64 and belief.capacity_for(64) == 64
    assert belief.capacity_for(65) == 128 and belief.capacity_for(200) == 256


def test_config_validation():
    with pytest.raises(ValueError, match="unknown belief"):
        belief.BeliefConfig(method="gibbs")
    with pytest.raises(ValueError, match="n_samples"):
        belief.BeliefConfig(n_samples=0)
    with pytest.raises(ValueError, match="beta"):
        belief.BeliefConfig(beta=0)


def test_sign_prior_nuts_and_prior_draws_match_the_reference():
    """With prior_kappa > 0 the NUTS posterior matches the importance-sampled one under the same prior, and init's
    rejection draws match the prior (Π σ(κ s w) on the sphere) reweighted from uniform draws."""
    sign = np.array([1, 1, 0, 1, 1, 1], np.float32)
    data = belief.make_data(_problem(3, 8).x[:8], _problem(3, 8).y[:8], sign=sign)
    cfg = belief.BeliefConfig(n_samples=1000, prior_kappa=4.0, ref_proposals=200_000)
    w, logw = reference.weighted_posterior(data, jax.random.key(7), cfg)
    p = np.exp(logw)
    mean, sd = p @ w, np.sqrt(p @ (w - p @ w) ** 2)
    state = belief.update(belief.init(6, jax.random.key(1), cfg, sign), data, jax.random.key(2), cfg)
    state = belief.update(state, data, jax.random.key(3), cfg)
    se = sd / np.sqrt(state.diagnostics.ess)
    assert np.all(np.abs(state.samples.mean(0) - mean) < 4.5 * se + 0.01), (state.samples.mean(0), mean)
    flat_cfg = belief.BeliefConfig(n_samples=1000)
    flat = belief.update(belief.init(6, jax.random.key(1), flat_cfg), belief.make_data(data.x[:8], data.y[:8]),
                         jax.random.key(2), flat_cfg)
    assert np.all(state.samples.mean(0)[sign > 0] > flat.samples.mean(0)[sign > 0] - 0.02)  # pulled toward +
    prior = belief.init(6, jax.random.key(4), cfg, sign).samples
    z = np.asarray(jax.random.normal(jax.random.key(5), (100_000, 6)))
    u = z / np.linalg.norm(z, axis=1, keepdims=True)
    q = np.prod(1 / (1 + np.exp(-4.0 * sign * u)), axis=1)
    expected = (q / q.sum()) @ u
    np.testing.assert_allclose(prior.mean(0), expected, atol=0.05)
    assert abs(prior.mean(0)[2]) < 0.05  # no sign expected: symmetric
