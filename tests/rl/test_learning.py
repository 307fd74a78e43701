"""SAC actually learns (slow): the cpu preset's machinery on its easiest start/goal band, the learned-type reward."""

from __future__ import annotations

import json

import pytest

from prefnav.rl.envs import EnvConfig
from prefnav.rl.train import train
from prefnav.rl.train_config import AgentConfig, EvalConfig, TrainConfig

# A sparse learned-type reward (as `prefnav learn` gives with 40 queries): success dominates, tiny shaping.
LEARNED_LIKE = (1.58, 0.17, 0.87, 0.44, 0.0013, 0.00012)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sb3", "sbx"])
def test_sac_learns_to_reach_goals_ahead(tmp_path, backend):
    town = {"blocks": (2, 2), "success_radius_m": 2.0, "max_steps": 100, "camera_hw": (32, 32)}
    cfg = TrainConfig(AgentConfig(steps=4_000, learning_starts=1_000, reward_scale=10.0, seed=3, backend=backend),
                      EnvConfig(town=town, pixels=12, max_route_m=30.0, min_throttle=-0.5),
                      EvalConfig(eval_freq=2_000, eval_episodes=10, checkpoint_freq=10_000))
    train(cfg, LEARNED_LIKE, tmp_path)
    rows = [json.loads(line) for line in (tmp_path / "eval.jsonl").read_text().splitlines()]
    assert max(r["success_rate"] for r in rows) >= 0.8


@pytest.mark.slow
def test_without_the_throttle_range_random_warmup_never_succeeds(tmp_path):
    town = {"blocks": (2, 2), "success_radius_m": 2.0, "max_steps": 100, "camera": False}
    cfg = TrainConfig(AgentConfig(steps=1_000, learning_starts=1_000, reward_scale=10.0, seed=3),
                      EnvConfig(town=town, max_route_m=30.0),
                      EvalConfig(eval_freq=10_000, eval_episodes=1, checkpoint_freq=10_000))
    train(cfg, LEARNED_LIKE, tmp_path)
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert rows and all(r["outcome"] != "success" for r in rows)
