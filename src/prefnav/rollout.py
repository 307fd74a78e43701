"""The one rollout loop: roll_steps steps any Gymnasium env under an action function; run_episode rolls a town or
CARLA episode of a policy (policies.Policy) from its reset to its end, into an Episode."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np


class Policy(Protocol):
    """What run_episode drives: told each new episode by `reset(env)`, then asked `act(obs, env)` every step."""

    kind: str

    def reset(self, env: Any) -> None: ...

    def act(self, obs: Any, env: Any) -> np.ndarray: ...


class Episode(NamedTuple):
    """One rolled episode: per step the action, the step's info and the ego vector after it; how it ended."""

    actions: np.ndarray  # (T, 2) float32
    infos: list[dict]
    outcome: str
    start: int  # spawn indices of the start and the goal
    goal: int
    ego: np.ndarray  # (T, k) float32: obs["ego"] after each step
    reset_info: dict  # the info of the reset (the start pose)


class StepsEnd(NamedTuple):
    """Where roll_steps stopped: the last observation and info (None before any step), whether the episode ended,
    how many steps were taken and the sum of the rewards env.step returned."""

    obs: Any
    info: dict | None
    terminated: Any  # as env.step returned them
    truncated: Any
    steps: int
    reward: float = 0.0  # Σ float(r), in step order


def roll_steps(env: Any, obs: Any, act: Callable[[Any], Any], *,
               after_step: Callable[[Any, Any, dict], bool | None] | None = None,
               max_steps: int | None = None) -> StepsEnd:
    """The one rollout loop: from `obs`, step `env` with act(obs) (passed to env.step as it is) until the episode
    is terminated or truncated, max_steps steps were taken or after_step(action, obs, info) (the step's) returns
    True. Any Gymnasium env; the caller resets it."""
    info, terminated, truncated, t, total = None, False, False, 0, 0.0
    while max_steps is None or t < max_steps:
        action = act(obs)
        obs, r, terminated, truncated, info = env.step(action)
        t += 1
        total += float(r)
        stop = after_step is not None and after_step(action, obs, info)
        if terminated or truncated or stop:
            break
    return StepsEnd(obs, info, terminated, truncated, t, total)


def run_episode(env: Any, policy: Policy, *, seed: int | None = None, options: dict | None = None,
                on_step: Callable[[Any, Any, dict], bool | None] | None = None, max_steps: int | None = None,
                dtype: Any = np.float32) -> Episode:
    """Roll one episode of `policy` in a town / CARLA env from reset(seed, options) to its end.

    Each action is np.asarray(policy.act(obs, env), dtype) (dtype None: as the policy returns it). on_step(env, obs,
    info) is called after the reset (with its obs and info) and after each step; True ends the episode there.
    max_steps: at most so many steps (the episode may then not have ended: outcome "")."""
    obs, reset_info = env.reset(seed=seed, options=options)
    policy.reset(env)
    actions, infos, egos = [], [], []

    def record(a: Any, obs: Any, info: dict) -> bool:
        actions.append(a)
        infos.append(info)
        egos.append(obs["ego"])
        return on_step is not None and bool(on_step(env, obs, info))

    if on_step is not None and on_step(env, obs, reset_info):
        max_steps = 0
    end = roll_steps(env, obs, lambda o: np.asarray(policy.act(o, env), dtype=dtype), after_step=record,
                     max_steps=max_steps)
    return Episode(np.array(actions, dtype=np.float32).reshape(-1, 2), infos,
                   end.info["outcome"] if end.info is not None else "", int(env.start_index),
                   int(env.goal_index), np.array(egos, dtype=np.float32), reset_info)
