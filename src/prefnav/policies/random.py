"""Random policies: uniform actions, smoothed noise, constant steering, noisy modular driving, random routes."""

from __future__ import annotations

import numpy as np

from prefnav.policies.modular import DriverParams, ModularDriver, extend_straight, is_town, lane_path, next_steps
from prefnav.sim.carla_route import random_route


class UniformRandom:
    """Independent uniform actions in [-1, 1]^2 every step."""

    kind = "random_uniform"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def reset(self, env) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=2).astype(np.float32)


class SmoothNoise:
    """AR(1) (Ornstein-Uhlenbeck-like) noise with a random throttle bias and random smoothness per episode."""

    kind = "random_smooth"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.state = np.zeros(2)
        self.rho, self.sigma, self.bias = 0.9, np.array([0.5, 0.5]), np.zeros(2)

    def reset(self, env) -> None:
        r = self.rng
        self.rho = float(r.uniform(0.8, 0.99))
        self.sigma = np.array([r.uniform(0.1, 0.8), r.uniform(0.1, 0.6)])
        self.bias = np.array([r.uniform(-0.1, 0.1), r.uniform(-0.1, 0.6)])
        self.state = np.zeros(2)

    def act(self, obs, env) -> np.ndarray:
        eps = self.rng.standard_normal(2)
        self.state = self.rho * self.state + np.sqrt(1 - self.rho**2) * self.sigma * eps
        return np.clip(self.bias + self.state, -1.0, 1.0).astype(np.float32)


class ConstantSteer:
    """One random steering angle for the whole episode, speed held near a random target."""

    kind = "random_constant_steer"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.steer, self.speed_mps = 0.0, 5.0

    def reset(self, env) -> None:
        self.steer = float(self.rng.uniform(-1.0, 1.0)) * float(self.rng.choice([0.05, 0.3, 1.0]))
        self.speed_mps = float(self.rng.uniform(1.0, 15.0))

    def act(self, obs, env) -> np.ndarray:
        v = env.car_state[3]
        return np.array([self.steer, np.clip(0.5 * (self.speed_mps - v), -1, 1)], dtype=np.float32)


class NoisyModular:
    """The modular driver at a random target speed, with AR(1) action noise of random size."""

    kind = "random_noisy_modular"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.driver = ModularDriver(rng)
        self.noise = SmoothNoise(rng)

    def reset(self, env) -> None:
        r = self.rng
        self.driver.params = DriverParams(target_speed_kmh=float(r.uniform(12.0, 60.0)))
        self.driver.reset(env)
        self.noise.reset(env)
        self.noise.bias = np.zeros(2)
        self.noise.sigma = np.array([r.uniform(0.05, 0.6), r.uniform(0.05, 0.6)])

    def act(self, obs, env) -> np.ndarray:
        a = self.driver.act(obs, env) + self.noise.act(obs, env)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


class RandomRoute(ModularDriver):
    """Drives well but along a random walk through the junctions, ignoring the goal (mostly long_time)."""

    kind = "random_route"

    def __init__(self, rng: np.random.Generator):
        super().__init__(rng)

    def plan(self, env):
        if not is_town(env):  # CARLA: a random walk over the map's lane graph, 40 lanes

            path = extend_straight(random_route(env, self.rng, n_lanes=40))
            self.params = DriverParams(target_speed_kmh=float(self.rng.uniform(20.0, 45.0)))
            return path, None
        town = env.town
        e, f = int(town.spawn_edge[env.start_index]), bool(town.spawn_forward[env.start_index])
        seq = [(e, f)]
        for _ in range(40):  # successors only: never a lane backwards on a town whose lanes have directions
            options = next_steps(town, *seq[-1])
            if not options:
                break
            seq.append(options[int(self.rng.choice(len(options)))])
        self.params = DriverParams(target_speed_kmh=float(self.rng.uniform(20.0, 45.0)))
        return lane_path(town, env.start_index, seq, goal=None), None
