"""Training sizes for a Gymnasium env (EnvConfig kind "gym"): smoke, default, and highway-env's own DQN.

`prefnav train --algo auto` picks the algorithm from the action space (models.auto_algo): SAC for a Box, DQN for a
Discrete one (highway-env's meta-actions). DQN is the off-policy learner highway-env documents for them; PPO would
need far more env steps than a CPU budget allows on a simulator of ~50 steps per second.
"""

from __future__ import annotations

from prefnav.rl.envs import EnvConfig
from prefnav.rl.train_config import AgentConfig, DqnConfig, EvalConfig, TrainConfig

GYM_PRESETS: dict[str, TrainConfig] = {
    "smoke": TrainConfig(AgentConfig(steps=300, learning_starts=50, batch_size=16, buffer_size=1_000,
                                     net_arch=(32, 32)),
                         EnvConfig(kind="gym"), EvalConfig(eval_freq=150, eval_episodes=1, checkpoint_freq=150)),
    "default": TrainConfig(AgentConfig(steps=20_000, learning_starts=1_000), EnvConfig(kind="gym"),
                           EvalConfig(eval_freq=2_000, eval_episodes=5, checkpoint_freq=2_000)),
    # highway-env's scripts/sb3_highway_dqn.py: MlpPolicy [256, 256], lr 5e-4, buffer 15k, learning_starts 200,
    # batch 32, γ 0.8, train_freq 1, gradient_steps 1, target_update_interval 50 (SB3's exploration defaults)
    "highway": TrainConfig(AgentConfig(algo="dqn", steps=20_000, learning_rate=5e-4, buffer_size=15_000,
                                       learning_starts=200, batch_size=32, gamma=0.8, net_arch=(256, 256),
                                       dqn=DqnConfig(target_update_interval=50)),
                           EnvConfig(kind="gym"), EvalConfig(eval_freq=2_000, eval_episodes=5, checkpoint_freq=2_000)),
}


def get_gym_preset(name: str) -> TrainConfig:
    """The preset called `name`; ValueError naming the known ones."""
    if name not in GYM_PRESETS:
        raise ValueError(f"no preset {name!r} for a Gymnasium env; known: {', '.join(sorted(GYM_PRESETS))}")
    return GYM_PRESETS[name]
