"""Kinematic bicycle model (rear-axle reference), exact over a step for constant steer and acceleration.

State is (x_m, y_m, yaw_rad, speed_mps) with yaw measured from +x toward +y; action is
(steer, throttle_brake) in [-1, 1]^2: steer +1 is a full left turn, throttle_brake > 0 accelerates and < 0
brakes. The car never reverses. Within a step the path is an arc of radius L / tan(δ) travelled with constant
acceleration (stopping mid-step when braking), so straight runs, turns and braking distances are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STATE_NAMES: tuple[str, ...] = ("x_m", "y_m", "yaw_rad", "speed_mps")


@dataclass(frozen=True)
class VehicleParams:
    """Car geometry and limits (a mid-size car, roughly CARLA's Tesla Model 3)."""

    wheelbase_m: float = 2.9
    max_steer_rad: float = 0.6
    max_accel_mps2: float = 3.5
    max_brake_mps2: float = 7.0
    max_speed_mps: float = 25.0
    dt_s: float = 0.1
    length_m: float = 4.6
    width_m: float = 1.9
    rear_overhang_m: float = 0.85

    def __post_init__(self) -> None:
        for name in ("wheelbase_m", "max_accel_mps2", "max_brake_mps2", "max_speed_mps", "dt_s", "length_m",
                     "width_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.max_steer_rad < math.pi / 2:
            raise ValueError(f"max_steer_rad must be in (0, pi/2), got {self.max_steer_rad}")
        if not 0 <= self.rear_overhang_m <= self.length_m - self.wheelbase_m:
            raise ValueError(f"rear_overhang_m must be in [0, length_m - wheelbase_m], got {self.rear_overhang_m}")

    @property
    def min_turn_radius_m(self) -> float:
        return self.wheelbase_m / math.tan(self.max_steer_rad)


DEFAULT_VEHICLE = VehicleParams()


def _accel(throttle_brake: float, p: VehicleParams) -> float:
    if throttle_brake >= 0.0:
        return throttle_brake * p.max_accel_mps2
    return throttle_brake * p.max_brake_mps2


def step_scalar(x_m: float, y_m: float, yaw_rad: float, speed_mps: float, steer: float, throttle_brake: float,
                p: VehicleParams) -> tuple[float, float, float, float]:
    """One step of the model on Python floats (the env's fast path); same maths as `step`."""
    steer = -1.0 if steer < -1.0 else (1.0 if steer > 1.0 else steer)
    throttle_brake = -1.0 if throttle_brake < -1.0 else (1.0 if throttle_brake > 1.0 else throttle_brake)
    dt = p.dt_s
    a = _accel(throttle_brake, p)
    v_end = speed_mps + a * dt
    if v_end < 0.0:  # stops within the step
        ds = speed_mps * speed_mps / (-2.0 * a) if a < 0.0 else 0.0
        v_end = 0.0
    elif v_end > p.max_speed_mps:  # accelerate to the cap, then cruise
        t_cap = (p.max_speed_mps - speed_mps) / a if a > 0.0 else 0.0
        t_cap = min(max(t_cap, 0.0), dt)
        ds = speed_mps * t_cap + 0.5 * a * t_cap * t_cap + p.max_speed_mps * (dt - t_cap)
        v_end = p.max_speed_mps
    else:
        ds = speed_mps * dt + 0.5 * a * dt * dt
    curvature = math.tan(steer * p.max_steer_rad) / p.wheelbase_m
    dyaw = ds * curvature
    if abs(dyaw) < 1e-9:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        return x_m + ds * c, y_m + ds * s, yaw_rad, v_end
    r = 1.0 / curvature
    yaw_end = yaw_rad + dyaw
    x_end = x_m + r * (math.sin(yaw_end) - math.sin(yaw_rad))
    y_end = y_m - r * (math.cos(yaw_end) - math.cos(yaw_rad))
    yaw_end = (yaw_end + math.pi) % (2.0 * math.pi) - math.pi
    return x_end, y_end, yaw_end, v_end


def step(state: np.ndarray, action: np.ndarray, p: VehicleParams) -> np.ndarray:
    """One step for a batch: state (..., 4), action (..., 2) -> new state (..., 4), float64."""
    state = np.asarray(state, dtype=np.float64)
    action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    x, y, yaw, v = np.moveaxis(state, -1, 0)
    steer, tb = np.moveaxis(action, -1, 0)
    dt = p.dt_s
    a = np.where(tb >= 0.0, tb * p.max_accel_mps2, tb * p.max_brake_mps2)
    v_lin = v + a * dt
    with np.errstate(divide="ignore", invalid="ignore"):
        ds_stop = np.where(a < 0.0, v * v / (-2.0 * np.where(a < 0.0, a, -1.0)), 0.0)
        t_cap = np.clip(np.where(a > 0.0, (p.max_speed_mps - v) / np.where(a > 0.0, a, 1.0), 0.0), 0.0, dt)
    ds_cap = v * t_cap + 0.5 * a * t_cap**2 + p.max_speed_mps * (dt - t_cap)
    ds_lin = v * dt + 0.5 * a * dt * dt
    ds = np.where(v_lin < 0.0, ds_stop, np.where(v_lin > p.max_speed_mps, ds_cap, ds_lin))
    v_end = np.clip(v_lin, 0.0, p.max_speed_mps)
    curvature = np.tan(steer * p.max_steer_rad) / p.wheelbase_m
    dyaw = ds * curvature
    straight = np.abs(dyaw) < 1e-9
    safe_k = np.where(straight, 1.0, curvature)
    yaw_end = yaw + dyaw
    x_arc = x + (np.sin(yaw_end) - np.sin(yaw)) / safe_k
    y_arc = y - (np.cos(yaw_end) - np.cos(yaw)) / safe_k
    x_end = np.where(straight, x + ds * np.cos(yaw), x_arc)
    y_end = np.where(straight, y + ds * np.sin(yaw), y_arc)
    yaw_end = (yaw_end + np.pi) % (2.0 * np.pi) - np.pi
    return np.stack([x_end, y_end, yaw_end, v_end], axis=-1)


def footprint_offsets(p: VehicleParams, n_long: int = 5, n_lat: int = 3) -> np.ndarray:
    """Sample points on the car's outline in the car frame (x forward from the rear axle, y left), (K, 2)."""
    xs = np.linspace(-p.rear_overhang_m, p.length_m - p.rear_overhang_m, n_long)
    ys = np.linspace(-p.width_m / 2, p.width_m / 2, n_lat)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    on_edge = (np.arange(n_long)[:, None] % (n_long - 1) == 0) | (np.arange(n_lat)[None, :] % (n_lat - 1) == 0)
    return np.stack([gx[on_edge], gy[on_edge]], axis=-1)
