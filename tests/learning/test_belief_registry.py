"""BELIEFS: one sampler per BeliefConfig.method, and belief.init / update / warm_up dispatch through it."""

import jax
import numpy as np
import pytest

from prefnav.learning import belief, metropolis, nuts, reference
from prefnav.learning.types import METHODS, BeliefConfig


def test_registry_names_are_the_config_methods():
    assert belief.BELIEFS.names == METHODS
    assert belief.BELIEFS["nuts"] is nuts and belief.BELIEFS["metropolis"] is metropolis
    assert belief.BELIEFS["reference"] is reference
    for name in METHODS:
        assert BeliefConfig(method=name).method == name
    with pytest.raises(ValueError, match="unknown belief method 'gibbs'"):
        BeliefConfig(method="gibbs")


@pytest.mark.parametrize("method,draws,chains", [("nuts", 300, 8), ("metropolis", 40, 1), ("reference", 300, 1)])
def test_each_sampler_draws_its_own_prior(method, draws, chains):
    cfg = BeliefConfig(method=method, n_samples=300, n_chains=8, mh_samples=40)
    state = belief.init(4, jax.random.key(3), cfg)
    assert state.samples.shape == (draws, 4) and state.positions.shape == (chains, 4) and state.n_data == 0
    np.testing.assert_allclose(np.linalg.norm(state.samples, axis=1), 1.0)
    direct = belief.BELIEFS[method].init(4, jax.random.key(3), cfg)
    np.testing.assert_array_equal(state.samples, direct.samples)


def test_update_dispatches_to_the_configured_sampler():
    x = np.random.default_rng(0).standard_normal((6, 3))
    data = belief.make_data(x, np.sign(x[:, 0]))
    cfg = BeliefConfig(method="reference", n_samples=200, ref_proposals=5000)
    prior = belief.init(3, jax.random.key(0), cfg)
    via = belief.update(prior, data, jax.random.key(1), cfg)
    np.testing.assert_array_equal(via.samples, reference.update(prior, data, jax.random.key(1), cfg).samples)
    assert via.diagnostics.method == "reference" and via.n_data == 6
    none = belief.update(via, belief.make_data(np.zeros((0, 3)), np.zeros(0), 3), jax.random.key(2), cfg)
    assert none.diagnostics.method == "prior" and none.n_data == 0  # no answers: the prior again
    belief.warm_up(3, 6, cfg)  # through the registry too (compiles; returns nothing)


def test_registry_is_read_only_and_names_its_choices():
    from prefnav.learning.registry import Registry

    r = Registry("colour", {"red": 1, "blue": 2})
    assert list(r) == ["red", "blue"] and str(r) == "('red', 'blue')" and r.lookup("blue") == 2
    with pytest.raises(ValueError, match=r"unknown colour 'green'; choose from \('red', 'blue'\)"):
        r.lookup("green")
    with pytest.raises(TypeError):
        r["green"] = 3  # a Mapping, not a dict: registries change only in their module
