"""A tiny stand-in for prefnav.sim.env.TownEnv with the same contract (used only until the real town runs here)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from prefnav.features import FEATURE_NAMES, features_dict, step_features

EGO_NAMES = ("speed_kmh", "displacement_m", "accel_mps2", "dist_to_goal_m", "goal_cos", "goal_sin")


class FakeTownEnv(gym.Env):
    """A point car in a 60 m square: goal within reach, leaving the square is a collision."""

    def __init__(self, camera: bool = True, image_size: int = 32, max_steps: int = 60, dt: float = 0.2):
        self.camera, self.image_size, self.max_steps, self.dt = camera, image_size, max_steps, dt
        obs = {"ego": spaces.Box(-np.inf, np.inf, shape=(len(EGO_NAMES),), dtype=np.float32)}
        if camera:
            obs["camera"] = spaces.Box(0, 255, shape=(image_size, image_size, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        d = self.goal - self.pos
        dist = float(np.linalg.norm(d))
        rel = math.atan2(d[1], d[0]) - self.yaw
        ego = np.array([self.speed * 3.6, self.travelled, self.accel, dist, math.cos(rel), math.sin(rel)],
                       dtype=np.float32)
        out = {"ego": ego}
        if self.camera:
            img = np.zeros((self.image_size, self.image_size, 3), dtype=np.uint8)
            img[:, :, 1] = 80
            col = int(np.clip((0.5 + math.sin(rel) / 2) * (self.image_size - 1), 0, self.image_size - 1))
            img[:, max(0, col - 2): col + 3, 0] = 255 if math.cos(rel) > 0 else 60
            out["camera"] = img
        return out

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self.pos = rng.uniform(-10, 10, size=2)
        self.goal = self.pos + rng.uniform(-15, 15, size=2)
        self.yaw = float(rng.uniform(-math.pi, math.pi))
        self.speed, self.accel, self.travelled, self.t, self.still = 0.0, 0.0, 0.0, 0, 0
        return self._obs(), {"outcome": ""}

    def step(self, action):
        steer, tb = np.clip(np.asarray(action, dtype=np.float64), -1, 1)
        prev_dist = float(np.linalg.norm(self.goal - self.pos))
        self.accel = 4.0 * tb
        self.speed = float(np.clip(self.speed + self.accel * self.dt, 0.0, 15.0))
        self.yaw += 0.5 * steer * self.dt * max(self.speed, 1.0) / 3.0
        step = self.speed * self.dt * np.array([math.cos(self.yaw), math.sin(self.yaw)])
        self.pos = self.pos + step
        self.travelled += float(np.linalg.norm(step))
        self.t += 1
        self.still = self.still + 1 if self.speed * 3.6 < 0.05 else 0
        dist = float(np.linalg.norm(self.goal - self.pos))
        success = dist < 1.5
        collision = bool(np.any(np.abs(self.pos) > 30))
        timeout = self.still >= 50
        long_time = self.t >= self.max_steps
        outcome = next((n for n, f in (("success", success), ("collision", collision), ("timeout", timeout),
                                       ("long_time", long_time)) if f), "")
        phi = step_features(prev_dist_m=prev_dist, dist_m=dist, speed_kmh=self.speed * 3.6,
                            success=outcome == "success", collision=outcome == "collision",
                            long_time=outcome == "long_time", timeout=outcome == "timeout")
        info = {"phi": phi, "features": features_dict(phi), "outcome": outcome}
        return self._obs(), float(np.sum(phi)), bool(outcome), False, info


def make_fake_town(town: Mapping[str, Any]) -> FakeTownEnv:
    return FakeTownEnv(**town)


assert len(FEATURE_NAMES) == 6
