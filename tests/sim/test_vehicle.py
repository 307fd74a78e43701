"""Closed-form checks of the kinematic bicycle model."""

import math

import numpy as np
import pytest

from prefnav.sim.vehicle import VehicleParams, footprint_offsets, step, step_scalar

P = VehicleParams()


def roll(state, action, n):
    for _ in range(n):
        state = step_scalar(*state, *action, P)
    return state


def test_straight_line_at_constant_speed():
    x, y, yaw, v = roll((1.0, 2.0, 0.3, 8.0), (0.0, 0.0), 50)
    t = 50 * P.dt_s
    assert (x, y) == pytest.approx((1.0 + 8.0 * t * math.cos(0.3), 2.0 + 8.0 * t * math.sin(0.3)), abs=1e-9)
    assert yaw == pytest.approx(0.3) and v == pytest.approx(8.0)


@pytest.mark.parametrize("steer", [0.3, -0.7, 1.0])
def test_constant_radius_turn(steer):
    radius = P.wheelbase_m / math.tan(abs(steer) * P.max_steer_rad)
    v = 5.0
    pts = [(0.0, 0.0, 0.0, v)]
    for _ in range(200):
        pts.append(step_scalar(*pts[-1], steer, 0.0, P))
    xy = np.array([p[:2] for p in pts])
    center = np.array([0.0, math.copysign(radius, steer)])
    assert np.allclose(np.linalg.norm(xy - center, axis=1), radius, atol=1e-9)
    # yaw advances by arc length / R per step
    dyaw = (pts[1][2] - pts[0][2])
    assert dyaw == pytest.approx(math.copysign(v * P.dt_s / radius, steer))


@pytest.mark.parametrize("v0", [3.0, 10.0, 17.3])
def test_braking_distance(v0):
    state = roll((0.0, 0.0, 0.0, v0), (0.0, -1.0), 100)
    assert state[3] == 0.0
    assert state[0] == pytest.approx(v0**2 / (2 * P.max_brake_mps2), rel=1e-9)


def test_speed_cap_and_no_reverse():
    assert roll((0.0, 0.0, 0.0, 0.0), (0.0, 1.0), 300)[3] == pytest.approx(P.max_speed_mps)
    assert roll((0.0, 0.0, 0.0, 0.0), (0.0, -1.0), 5)[3] == 0.0


def test_batched_step_matches_scalar():
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-50, 50, (500, 2)), rng.uniform(-3, 3, 500), rng.uniform(0, 26, 500)])
    actions = rng.uniform(-1.3, 1.3, (500, 2))
    batched = step(states, actions, P)
    scalar = np.array([step_scalar(*s, *a, P) for s, a in zip(states, actions, strict=True)])
    assert np.allclose(batched, scalar, atol=1e-9)


def test_footprint_outline():
    fp = footprint_offsets(P)
    assert fp[:, 0].min() == pytest.approx(-P.rear_overhang_m)
    assert fp[:, 0].max() == pytest.approx(P.length_m - P.rear_overhang_m)
    assert np.abs(fp[:, 1]).max() == pytest.approx(P.width_m / 2)


def test_params_validated():
    with pytest.raises(ValueError):
        VehicleParams(max_steer_rad=2.0)
    with pytest.raises(ValueError):
        VehicleParams(dt_s=0.0)
