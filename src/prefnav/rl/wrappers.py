"""Gymnasium wrappers: reward r_t = w_raw·φ_t, [VAE latent, ego] state, and the DRLNDT history window."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# Divisors that bring the ego vector near unit scale for the networks (names not listed are left as they are).
EGO_SCALE: dict[str, float] = {
    "speed_kmh": 50.0,
    "displacement_m": 2.5,
    "accel_mps2": 7.0,
    "dist_to_goal_m": 100.0,
}


class LinearReward(gym.Wrapper):
    """Replace the env reward with `scale · w_raw·info["phi"]`; φ_t and the features stay in info."""

    def __init__(self, env: gym.Env, w_raw: np.ndarray, scale: float = 1.0):
        super().__init__(env)
        self.w_raw = np.asarray(w_raw, dtype=np.float64)
        self.scale = float(scale)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["env_reward"] = float(reward)
        r = self.scale * float(self.w_raw @ np.asarray(info["phi"], dtype=np.float64))
        return obs, r, terminated, truncated, info


class StateObservation(gym.ObservationWrapper):
    """Dict(camera, ego) → flat float32 [encoder(camera), ego / EGO_SCALE]; ego only when `encoder` is None."""

    def __init__(self, env: gym.Env, ego_names: Sequence[str], encoder: Callable[[np.ndarray], np.ndarray] | None,
                 latent_dim: int = 0, ego_scale: Mapping[str, float] = EGO_SCALE):
        super().__init__(env)
        ego_space = env.observation_space["ego"]
        if ego_space.shape != (len(ego_names),):
            raise ValueError(f"ego has shape {ego_space.shape}, expected {len(ego_names)} names")
        if encoder is not None and "camera" not in env.observation_space.spaces:
            raise ValueError("a VAE encoder needs the camera; build the town with camera=True")
        self.encoder = encoder
        self.latent_dim = latent_dim if encoder is not None else 0
        self._ego_div = np.array([ego_scale.get(n, 1.0) for n in ego_names], dtype=np.float32)
        d = self.latent_dim + len(ego_names)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(d,), dtype=np.float32)

    def observation(self, observation):
        ego = np.asarray(observation["ego"], dtype=np.float32) / self._ego_div
        if self.encoder is None:
            return ego
        z = np.asarray(self.encoder(observation["camera"]), dtype=np.float32).reshape(-1)
        return np.concatenate([z, ego])


class HistoryObservation(gym.Wrapper):
    """Observation = the last n frames [state, previous action, valid], oldest first, zero-padded before reset.

    The last column is 1 for real frames and 0 for padding; the transformer masks padding out and the history
    replay buffer stores only the newest frame of each step.
    """

    def __init__(self, env: gym.Env, history_len: int):
        super().__init__(env)
        if history_len < 1:
            raise ValueError(f"history_len must be >= 1, got {history_len}")
        (d_state,) = env.observation_space.shape
        (d_action,) = env.action_space.shape
        self.n = history_len
        self.d_state, self.d_action = d_state, d_action
        self.d_frame = d_state + d_action + 1
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.n, self.d_frame), dtype=np.float32)
        self._window = np.zeros((self.n, self.d_frame), dtype=np.float32)

    def _push(self, state: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
        self._window[:-1] = self._window[1:]
        self._window[-1, : self.d_state] = state
        self._window[-1, self.d_state: -1] = prev_action
        self._window[-1, -1] = 1.0
        return self._window.copy()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._window[:] = 0.0
        return self._push(obs, np.zeros(self.d_action, dtype=np.float32)), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        a = np.clip(np.asarray(action, dtype=np.float32), self.action_space.low, self.action_space.high)
        return self._push(obs, a), reward, terminated, truncated, info
