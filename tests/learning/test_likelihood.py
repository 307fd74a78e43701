import jax.numpy as jnp
import numpy as np
import pytest

from prefnav.learning.likelihood import answer_logprobs, loglik


def test_strict_matches_eq7():
    rng = np.random.default_rng(0)
    w = rng.standard_normal(6)
    x = rng.standard_normal((10, 6))
    y = np.where(rng.random(10) < 0.5, 1.0, -1.0)
    mask = np.ones(10, bool)
    mask[7:] = False
    want = np.sum(-np.log1p(np.exp(-2.0 * y[:7] * (x[:7] @ w))))
    got = float(loglik(jnp.asarray(w), jnp.asarray(x), jnp.asarray(y), jnp.asarray(mask), 2.0, 0.0))
    assert got == pytest.approx(want, rel=1e-5)


@pytest.mark.parametrize("delta", [0.1, 0.5, 2.0])
def test_weak_probabilities_sum_to_one(delta):
    r = jnp.linspace(-8, 8, 41)
    p = np.exp(np.asarray(answer_logprobs(r, delta)))
    np.testing.assert_allclose(p.sum(axis=-1), 1.0, atol=1e-5)
    assert np.all(p[:, 2] > 0)
    # "about the same" is most likely when the rewards are equal
    assert np.argmax(p[:, 2]) == 20
