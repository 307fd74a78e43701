"""prefnav.identify: the unidentifiable directions of a trajectory set and the reference gauge."""

import numpy as np
import pytest

from prefnav.features import FEATURE_NAMES
from prefnav.identify import find_gauge


def _driving_phi(n=40, seed=0):
    """Φ with the driving set's structure: exactly one ending per drive, two continuous features."""
    rng = np.random.default_rng(seed)
    end = rng.integers(0, 4, n)
    phi = np.zeros((n, 6))
    phi[:, 0] = (end == 0) * 1.0
    phi[:, 1] = (end == 1) * -3.0
    phi[:, 2] = (end == 2) * -1.0
    phi[:, 3] = (end == 3) * -1.0
    phi[:, 4:] = rng.standard_normal((n, 2))
    return phi


def test_one_ending_per_drive_is_one_unidentifiable_direction():
    phi = _driving_phi()
    g = find_gauge(phi, FEATURE_NAMES)
    assert g.null.shape == (6, 1) and list(g.keep) == [True, True, False, True, True, True]
    v = g.null[:, 0] / g.null[0, 0]
    np.testing.assert_allclose(v, [1.0, -1.0 / 3.0, -1.0, -1.0, 0.0, 0.0], atol=1e-9)


def test_fix_keeps_every_preference_and_zeroes_the_reference():
    phi = _driving_phi(seed=1)
    g = find_gauge(phi, FEATURE_NAMES)
    w = np.random.default_rng(2).standard_normal((50, 6))
    f = g.fix(w)
    assert np.allclose(f[:, 2], 0.0)
    r, rf = phi @ w.T, phi @ f.T  # every trajectory's reward changes by the same amount per w
    np.testing.assert_allclose(r - r[0], rf - rf[0], atol=1e-9)
    np.testing.assert_allclose(g.fix(f), f, atol=1e-12)  # a fixed w stays fixed
    np.testing.assert_allclose(g.fix(w[0]), f[0])  # one vector or a batch


def test_full_rank_set_is_trivial_and_a_missing_ending_adds_a_direction():
    rng = np.random.default_rng(0)
    g = find_gauge(rng.standard_normal((30, 6)), FEATURE_NAMES)
    assert g.trivial and g.null.shape == (6, 0)
    w = rng.standard_normal(6)
    assert g.fix(w) is not None and np.array_equal(g.fix(w), w)
    phi = _driving_phi(seed=3)
    phi = phi[phi[:, 2] == 0]  # no drive ran out of steps: long_time is constant too
    g2 = find_gauge(phi, FEATURE_NAMES)
    assert g2.null.shape[1] == 2 and not g2.keep[2] and not g2.keep[3]  # long_time then timeout


@pytest.mark.parametrize("seed", range(3))
def test_session_learns_the_identifiable_weights_and_reports_them_in_the_reference_gauge(tmp_path, seed):
    from prefnav.learning.users import SoftmaxUser
    from prefnav.session import PreferenceSession, SessionConfig
    from prefnav.simulated_person import run_simulated
    from prefnav.trajectory import TrajectorySet

    ts = TrajectorySet(phi=_driving_phi(seed=seed))
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=6, n_samples=200))
    assert s.d_learned == 5 and s.belief.samples.shape[1] == 5
    rows = run_simulated(s, SoftmaxUser(np.array([0.5, 0.3, 0.2, 0.3, 0.6, 0.4])), seed=seed)
    est = s.estimate()
    assert est.mean[2] == 0.0 and np.isnan(est.sign_probability[2]) and len(est.mean) == 6
    assert s.weights_json()["reference_features"] == ["long_time"]
    assert 0 < rows[-1]["expected_cosine"] <= 1
    old = PreferenceSession.create(tmp_path / "o", ts, SessionConfig(n_queries=2, n_samples=200, identify=False))
    assert old.d_learned == 6 and old.estimate().mean[2] == pytest.approx(0.0, abs=1e-12)
