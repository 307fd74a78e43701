"""Counterfactual variants of the modular driver's route, for designed query pools.

Each variant drives the route the modular driver plans from the episode's start to its goal, with one or two
sub-rewards changed: arriving inside the 25-50 km/h band, below it or above it; the same route ending in a crash
off the road short of the goal; stopping short and timing out; crawling until the step limit. Variants of one
start/goal pair differ only where they are meant to, so a person compares like with like. They read privileged
env state through the modular driver (the town's road graph or the CARLA map), so they run on both simulators.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from prefnav.policies.modular import DriverParams, ModularDriver, PathFollower, vehicle_geometry


class RouteVariant:
    """The modular route with a speed, an ending (arrive | crash | stop_short | out_of_time) and where it happens."""

    kind = "designed"

    def __init__(self, rng: np.random.Generator, *, speed_kmh: float = 35.0, ending: str = "arrive",
                 at_frac: tuple[float, float] = (0.5, 0.85), brake_for_goal: bool = True):
        if ending not in ENDINGS:
            raise ValueError(f"unknown ending {ending!r}; choose from {ENDINGS}")
        self.rng, self.speed_kmh, self.ending, self.at_frac = rng, speed_kmh, ending, at_frac
        self.brake_for_goal = brake_for_goal  # False: drive through the goal at speed (the fast variant)
        self.driver = ModularDriver(rng)
        self.switch_s = np.inf  # arc length where the ending begins
        self.side = 1.0

    def reset(self, env) -> None:
        path, goal_s = self.driver.plan(env)  # the route and the goal's arc length along it
        wheelbase_m, max_steer_rad, dt_s = vehicle_geometry(env)
        speed_kmh = self.speed_kmh
        if self.ending == "out_of_time":  # slow enough to cover only part of the route before the step limit
            limit_s = env.config.max_steps * dt_s
            speed_kmh = max(3.6 * float(self.rng.uniform(0.3, 0.7)) * goal_s / max(limit_s, 1e-6), 1.0)
        params = replace(DriverParams(), target_speed_kmh=speed_kmh)
        self.driver.follower = PathFollower(path, wheelbase_m, max_steer_rad, dt_s, params,
                                            goal_s if self.brake_for_goal else None)
        lo, hi = self.at_frac
        self.switch_s = float(self.rng.uniform(lo, hi)) * goal_s if self.ending in ("crash", "stop_short") else np.inf
        self.side = float(self.rng.choice([-1.0, 1.0]))

    def act(self, obs, env) -> np.ndarray:
        f = self.driver.follower
        a = self.driver.act(obs, env)
        if f.s[f.i] < self.switch_s:
            return a
        if self.ending == "crash":  # swerve off the road at speed, into whatever stands beside it
            return np.array([self.side, 1.0], dtype=np.float32)
        return np.array([a[0], -1.0], dtype=np.float32)  # stop_short: brake on the lane and stand until the timeout


ENDINGS: tuple[str, ...] = ("arrive", "crash", "stop_short", "out_of_time")

# kind -> RouteVariant arguments. Speeds: inside the band (35), below it (15), above it (65 km/h).
VARIANTS: dict[str, dict] = {
    "designed_arrive": {"speed_kmh": 35.0, "ending": "arrive"},
    "designed_slow": {"speed_kmh": 15.0, "ending": "arrive"},
    "designed_fast": {"speed_kmh": 65.0, "ending": "arrive", "brake_for_goal": False},
    "designed_crash": {"speed_kmh": 35.0, "ending": "crash"},
    "designed_stop_short": {"speed_kmh": 35.0, "ending": "stop_short", "at_frac": (0.3, 0.8)},
    "designed_out_of_time": {"speed_kmh": 35.0, "ending": "out_of_time"},
}
DESIGNED_KINDS: tuple[str, ...] = tuple(VARIANTS)


def make_variant(kind: str, rng: np.random.Generator) -> RouteVariant:
    p = RouteVariant(rng, **VARIANTS[kind])
    p.kind = kind
    return p
