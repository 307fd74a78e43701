import numpy as np
import pytest

from prefnav.features import (
    FEATURE_NAMES,
    FeatureConfig,
    fit_scaling,
    step_features,
    trajectory_features,
    unit,
    velocity_reward,
)


def test_velocity_band_eq9():
    v = np.array([0.0, 10.0, 25.0, 37.0, 50.0, 60.0])
    np.testing.assert_allclose(velocity_reward(v), [-25.0, -15.0, 0.0, 0.0, 0.0, -10.0])


def test_step_features_signs_and_names():
    phi = step_features(prev_dist_m=10.0, dist_m=9.0, speed_kmh=30.0, success=True, collision=False,
                        long_time=False, timeout=False)
    assert phi.shape == (len(FEATURE_NAMES),)
    np.testing.assert_allclose(phi, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    phi = step_features(prev_dist_m=5.0, dist_m=6.0, speed_kmh=0.0, success=False, collision=True,
                        long_time=True, timeout=True)
    np.testing.assert_allclose(phi, [0.0, -3.0, -1.0, -1.0, -1.0, -25.0])


def test_step_features_broadcast_and_sum():
    d = np.array([10.0, 9.0, 7.5])
    phi = step_features(prev_dist_m=d[:-1], dist_m=d[1:], speed_kmh=np.array([30.0, 20.0]), success=False,
                        collision=False, long_time=False, timeout=False)
    assert phi.shape == (2, 6)
    total = trajectory_features(phi)
    assert total[4] == pytest.approx(2.5)  # potential telescopes to d0 - dT
    assert total[5] == pytest.approx(-5.0)


def test_scaling_roundtrip():
    rng = np.random.default_rng(0)
    phi = rng.standard_normal((30, 6)) * np.array([1, 10, 100, 0.1, 5, 1000])
    sc = fit_scaling(phi)
    np.testing.assert_allclose(sc.apply(phi).std(axis=0), 1.0)
    w = unit(rng.standard_normal(6))
    np.testing.assert_allclose(sc.to_raw(w) @ phi.T, w @ sc.apply(phi).T)
    np.testing.assert_allclose(sc.to_scaled(sc.to_raw(w)), w)


def test_constant_feature_gets_unit_scale():
    phi = np.zeros((5, 3))
    phi[:, 0] = np.arange(5)
    assert list(fit_scaling(phi).scale[1:]) == [1.0, 1.0]


def test_feature_config_validates():
    with pytest.raises(ValueError):
        FeatureConfig(success_radius_m=0)
    with pytest.raises(ValueError):
        FeatureConfig(v_low_kmh=60, v_high_kmh=50)
