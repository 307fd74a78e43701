"""Special policies: standing still, circling, full throttle straight ahead."""

from __future__ import annotations

import numpy as np


class StandStill:
    """Never moves (ends in timeout)."""

    kind = "special_still"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def reset(self, env) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return np.array([0.0, -1.0], dtype=np.float32)


class Circling:
    """Full lock to one side at a slow, held speed (drives in circles until something ends the episode)."""

    kind = "special_circle"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.side = 1.0
        self.speed_mps = 3.0

    def reset(self, env) -> None:
        self.side = float(self.rng.choice([-1.0, 1.0]))
        self.speed_mps = float(self.rng.uniform(2.0, 5.0))

    def act(self, obs, env) -> np.ndarray:
        v = env.car_state[3]
        return np.array([self.side, np.clip(0.5 * (self.speed_mps - v), -1, 1)], dtype=np.float32)


class FullThrottle:
    """Wheel straight, pedal to the floor."""

    kind = "special_full_throttle"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def reset(self, env) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return np.array([0.0, 1.0], dtype=np.float32)
