"""Shared fixtures for the RL tests: one torch thread, a small real town, tiny training configs."""

from __future__ import annotations

import pytest
import torch

from prefnav.rl.drlndt import TransformerConfig
from prefnav.rl.envs import EnvConfig
from prefnav.rl.train_config import AgentConfig, EvalConfig, TrainConfig

SMALL_TOWN = {"blocks": (2, 2), "camera_hw": (32, 32), "max_steps": 40}


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture
def small_town() -> dict:
    return dict(SMALL_TOWN)


@pytest.fixture
def tiny_config() -> TrainConfig:
    return TrainConfig(AgentConfig(steps=240, learning_starts=60, batch_size=16, buffer_size=500, net_arch=(16, 16),
                                   transformer=TransformerConfig(history_len=4, n_heads=2, head_dim=8, mlp_dim=16)),
                       EnvConfig(town=SMALL_TOWN), EvalConfig(eval_freq=120, eval_episodes=1, checkpoint_freq=80))
