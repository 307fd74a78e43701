"""A small real Gymnasium env with four named reward terms (info["rewards"]), for the generic-env tests.

A car on a 1-D corridor: accelerate, coast or brake (Discrete(3), or a Box(-1, 1) throttle). It reaches the goal at
10 m; passing the hazard zone (4-6 m) faster than 2 m/s is a crash. Terms per step: progress (metres), energy
(−|throttle|), crash (−1 on a crash), goal (+1 on arrival).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

FEATURES = ("progress", "energy", "crash", "goal")
OWN_WEIGHTS = {"progress": 0.1, "energy": 0.05, "crash": 1.0, "goal": 1.0}
GOAL_M, HAZARD_M, SAFE_MPS, DT_S = 10.0, (4.0, 6.0), 2.0, 0.5


class Corridor(gym.Env):
    """The corridor; its own reward is OWN_WEIGHTS · φ_t."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, continuous: bool = False, max_steps: int = 60, render_mode: str | None = None):
        self.continuous, self.max_steps, self.render_mode = continuous, max_steps, render_mode
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32) if continuous else gym.spaces.Discrete(3)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.pos_m = self.vel_mps = 0.0
        self.t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.pos_m, self.vel_mps], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.pos_m, self.vel_mps, self.t = float(self.np_random.uniform(0.0, 1.0)), 0.0, 0
        return self._obs(), {"speed": self.vel_mps}

    def step(self, action):
        throttle = float(np.clip(np.asarray(action).reshape(-1)[0], -1, 1)) if self.continuous else float(action) - 1
        self.vel_mps = max(0.0, self.vel_mps + throttle)
        before = self.pos_m
        self.pos_m += self.vel_mps * DT_S
        self.t += 1
        crashed = HAZARD_M[0] <= self.pos_m <= HAZARD_M[1] and self.vel_mps > SAFE_MPS
        arrived = not crashed and self.pos_m >= GOAL_M
        rewards = {"progress": self.pos_m - before, "energy": -abs(throttle), "crash": -float(crashed),
                   "goal": float(arrived)}
        reward = sum(OWN_WEIGHTS[k] * v for k, v in rewards.items())
        info = {"rewards": rewards, "speed": self.vel_mps, "crashed": crashed, "is_success": arrived}
        return self._obs(), reward, crashed or arrived, self.t >= self.max_steps, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        img = np.full((16, 64, 3), 40, dtype=np.uint8)
        img[:, int(6.4 * HAZARD_M[0]):int(6.4 * HAZARD_M[1])] = (120, 40, 40)
        img[4:12, min(63, int(6.4 * self.pos_m))] = 255
        return img


def make_corridor(continuous: bool = False, max_steps: int = 60, render_mode: str | None = None) -> Corridor:
    """Env factory for `--env corridor_env:make_corridor`."""
    return Corridor(continuous, max_steps, render_mode)
