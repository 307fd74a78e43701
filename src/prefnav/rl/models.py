"""The learners: SAC, DRLNDT (SAC over the history transformer, with the single-frame history buffer) and DQN on
a backend — sb3 (Stable-Baselines3, torch) or sbx (SBX, JAX: rl/sbx_sac.py, rl/drlndt_jax.py) — built from an
AgentConfig, saved atomically, loaded with the backend they were trained with."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from stable_baselines3 import DQN, SAC

from prefnav.rl import drlndt, drlndt_jax
from prefnav.rl.history_buffer import HistoryReplayBuffer
from prefnav.rl.relabel import GoalLayout, GoalRelabelBuffer, GoalRelabelHistoryBuffer
from prefnav.rl.sbx_sac import SAC as SbxSAC
from prefnav.rl.train_config import ALGOS, BACKENDS, AgentConfig
from prefnav.sim.episode import EGO_NAMES
from prefnav.sim.episode_config import EpisodeConfig


def algo_class(algo: str, backend: str = "sb3") -> type:
    """The class that trains and loads `algo` on `backend` (DRLNDT is SAC with its own policy and buffer)."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "sbx":
        if algo == "dqn":
            raise ValueError("the sbx backend trains sac and drlndt; train dqn with the sb3 backend")

        return SbxSAC
    return DQN if algo == "dqn" else SAC


def auto_algo(action_space) -> str:
    """sac for a continuous (Box) action space, dqn for a Discrete one."""
    import gymnasium as gym

    if isinstance(action_space, gym.spaces.Box):
        return "sac"
    if isinstance(action_space, gym.spaces.Discrete):
        return "dqn"
    raise ValueError(f"no algorithm for the action space {action_space}: SAC needs a Box, DQN a Discrete space")


def check_action_space(agent: AgentConfig, action_space) -> None:
    """ValueError unless the algorithm can act in the space (DQN: Discrete; SAC, DRLNDT: Box)."""
    import gymnasium as gym

    discrete = isinstance(action_space, gym.spaces.Discrete)
    if discrete != (agent.algo == "dqn"):
        need = "DQN (--algo dqn)" if discrete else "SAC (--algo sac)"
        raise ValueError(f"{agent.algo} cannot act in the action space {action_space}: use {need}")


def _policy(agent: AgentConfig) -> tuple[Any, dict[str, Any]]:
    """(policy, policy_kwargs) of the agent on its backend."""
    if agent.algo != "drlndt":
        return "MlpPolicy", {"net_arch": list(agent.net_arch)}
    if agent.backend == "sbx":
        return drlndt_jax.DrlndtPolicy, drlndt_jax.policy_kwargs(agent.transformer, list(agent.net_arch))
    return "MlpPolicy", drlndt.policy_kwargs(agent.transformer, list(agent.net_arch))


def build_model(agent: AgentConfig, env, tensorboard_log: str | None = None, goal_layout: GoalLayout | None = None):
    """A fresh learner for `env` with the agent's hyperparameters and seed; with agent.relabel > 0 its replay
    buffer relabels that share of each batch with future goals (`goal_layout`: where the state keeps them)."""
    check_action_space(agent, env.action_space)
    cls = algo_class(agent.algo, agent.backend)
    policy, policy_kwargs = _policy(agent)
    common: dict[str, Any] = {
        "learning_rate": agent.learning_rate, "buffer_size": agent.buffer_size,
        "learning_starts": agent.learning_starts, "batch_size": agent.batch_size, "gamma": agent.gamma,
        "train_freq": agent.train_freq, "gradient_steps": agent.gradient_steps, "policy_kwargs": policy_kwargs,
        "tensorboard_log": tensorboard_log, "seed": agent.seed, "device": "cpu", "verbose": 0}
    if agent.algo == "dqn":
        d = agent.dqn
        return cls(policy, env, tau=d.tau, target_update_interval=d.target_update_interval,
                   exploration_fraction=d.exploration_fraction, exploration_initial_eps=d.exploration_initial_eps,
                   exploration_final_eps=d.exploration_final_eps, **common)
    relabel: dict[str, Any] = {}
    if agent.relabel > 0:
        if goal_layout is None:
            raise ValueError("goal relabelling needs the state's goal layout")
        relabel = {"layout": goal_layout, "fraction": agent.relabel, "seed": agent.seed}
    if agent.algo == "drlndt":
        buffer = GoalRelabelHistoryBuffer if relabel else HistoryReplayBuffer
        common.update(replay_buffer_class=buffer, replay_buffer_kwargs={"seed": agent.seed, **relabel})
    elif relabel:
        common.update(replay_buffer_class=GoalRelabelBuffer, replay_buffer_kwargs=relabel)
    return cls(policy, env, tau=agent.tau, **common)


def goal_layout(spec, observation_space) -> GoalLayout:
    """Where the states of `spec`'s env keep the ego vector (after the encoder's latent), and its reward."""

    shape = observation_space.shape
    d_state = shape[-1] - (2 + 1) if len(shape) == 2 else shape[0]  # a DRLNDT frame: [state, action (2), valid]
    radius = float(spec.env.town.get("success_radius_m", EpisodeConfig.success_radius_m))
    return GoalLayout(offset=d_state - len(EGO_NAMES), w_raw=tuple(spec.w_raw), reward_scale=spec.reward_scale,
                      success_radius_m=radius, feature_names=tuple(spec.feature_names),
                      route_ahead_m=spec.env.route_ahead_m)




def load_model(agent: AgentConfig, path: Path, env=None, tensorboard_log: str | None = None):
    """A saved learner of this agent's algorithm and backend (with `env`: ready to continue training)."""
    extra = {} if tensorboard_log is None else {"tensorboard_log": tensorboard_log}
    return algo_class(agent.algo, agent.backend).load(path, env=env, device="cpu", **extra)


def save_model(model, path: Path) -> None:
    """model.save to path through a temporary name (a reader never sees half a zip)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(tmp)
    os.replace(tmp, path)
