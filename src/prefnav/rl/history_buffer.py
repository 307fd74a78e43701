"""A replay buffer for history observations that stores each step's newest frame once and gathers windows on sampling.

A DRLNDT observation is an (n, d) window of frames [state, previous action, valid]. Storing windows costs n times
the memory (n = 50 in the paper); this buffer keeps one frame per step plus the number of valid frames in the
window, and rebuilds both windows (obs and next obs) by indexing back in time when a batch is drawn.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples


class HistoryReplayBuffer(ReplayBuffer):
    """SB3 ReplayBuffer over single frames; `observation_space` is the (n, d) window space the policy sees."""

    def __init__(self, buffer_size: int, observation_space: spaces.Box, action_space: spaces.Space,
                 device: Any = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, seed: int = 0):
        if optimize_memory_usage:
            raise ValueError("HistoryReplayBuffer already stores each frame once; optimize_memory_usage must be off")
        if len(observation_space.shape) != 2:
            raise ValueError(f"need an (n, d) window observation space, got {observation_space.shape}")
        self.history_len, d_frame = observation_space.shape
        self.window_space = observation_space
        frame_space = spaces.Box(-np.inf, np.inf, shape=(d_frame,), dtype=observation_space.dtype)
        super().__init__(buffer_size, frame_space, action_space, device=device, n_envs=n_envs,
                         handle_timeout_termination=handle_timeout_termination)
        if self.buffer_size <= self.history_len:
            raise ValueError(f"buffer_size per env ({self.buffer_size}) must exceed history_len {self.history_len}")
        self.valid_count = np.zeros((self.buffer_size, self.n_envs), dtype=np.int32)
        self.rng = np.random.default_rng(seed)

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
            done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        obs = np.asarray(obs).reshape(self.n_envs, self.history_len, -1)
        next_obs = np.asarray(next_obs).reshape(self.n_envs, self.history_len, -1)
        self.valid_count[self.pos] = np.rint(obs[:, :, -1].sum(axis=1)).astype(np.int32)
        super().add(obs[:, -1], next_obs[:, -1], action, reward, done, infos)

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        if self.full:  # skip the oldest n−1 entries: their history was overwritten by the newest steps
            offsets = self.rng.integers(self.history_len - 1, self.buffer_size, size=batch_size)
            batch_inds = (self.pos + offsets) % self.buffer_size
        else:
            batch_inds = self.rng.integers(0, self.pos, size=batch_size)
        return self._get_samples(batch_inds, env=env)

    def windows(self, batch_inds: np.ndarray, env_indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(obs window, next obs window), each (B, n, d), padding zeroed as the env wrapper does."""
        n = self.history_len
        back = np.arange(n - 1, -1, -1)  # n−1 … 0 steps back, oldest first
        idx = (batch_inds[:, None] - back[None, :]) % self.buffer_size
        frames = self.observations[idx, env_indices[:, None]]  # (B, n, d)
        count = self.valid_count[batch_inds, env_indices]
        valid = back[None, :] < count[:, None]
        obs = np.where(valid[..., None], frames, 0.0).astype(self.observations.dtype)
        nxt = np.concatenate([obs[:, 1:], self.next_observations[batch_inds, env_indices][:, None]], axis=1)
        return obs, nxt

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> ReplayBufferSamples:
        env_indices = self.rng.integers(0, self.n_envs, size=len(batch_inds))
        obs, next_obs = self.windows(batch_inds, env_indices)
        data = (
            self._normalize_obs(obs, env),
            self.actions[batch_inds, env_indices, :],
            self._normalize_obs(next_obs, env),
            (self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))
