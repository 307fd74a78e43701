"""Trajectory-generating policies: for the town, the modular driver, special and random policies (the kinds
below); for any Gymnasium env, seeded random actions, an SB3 model or a callable (`policies.generic`).

A policy is built with an explicit np.random.Generator, is told each new episode by `reset(env)` (after
`env.reset`) and returns `act(obs, env)` actions (the town's: float32 (2,)). Town policies may read privileged env
state (the town, the car pose, the goal): they generate query trajectories, they are not the RL agent.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np


class Policy(Protocol):
    kind: str

    def reset(self, env: Any) -> None: ...

    def act(self, obs: Any, env: Any) -> np.ndarray: ...


def _registry() -> dict[str, Callable[[np.random.Generator], Policy]]:
    from functools import partial

    from prefnav.policies import designed, modular, random, special

    return {
        **{kind: partial(designed.make_variant, kind) for kind in designed.DESIGNED_KINDS},
        "modular": modular.ModularDriver,
        "special_still": special.StandStill,
        "special_circle": special.Circling,
        "special_full_throttle": special.FullThrottle,
        "random_uniform": random.UniformRandom,
        "random_smooth": random.SmoothNoise,
        "random_constant_steer": random.ConstantSteer,
        "random_noisy_modular": random.NoisyModular,
        "random_route": random.RandomRoute,
    }


MODULAR_KINDS: tuple[str, ...] = ("modular",)
SPECIAL_KINDS: tuple[str, ...] = ("special_still", "special_circle", "special_full_throttle")
RANDOM_KINDS: tuple[str, ...] = ("random_uniform", "random_smooth", "random_constant_steer", "random_noisy_modular",
                                 "random_route")
DESIGNED_KINDS: tuple[str, ...] = ("designed_arrive", "designed_slow", "designed_fast", "designed_crash",
                                   "designed_stop_short", "designed_out_of_time")  # policies.designed.VARIANTS
ALL_KINDS: tuple[str, ...] = MODULAR_KINDS + SPECIAL_KINDS + RANDOM_KINDS + DESIGNED_KINDS


def make_policy(kind: str, rng: np.random.Generator) -> Policy:
    """Build the policy of a kind (one of ALL_KINDS) with its own random generator."""
    reg = _registry()
    if kind not in reg:
        raise ValueError(f"unknown policy kind {kind!r}; known: {sorted(reg)}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    return reg[kind](rng)


class Episode(NamedTuple):
    """One rolled episode: per step the action, the step's info and the ego vector after it; how it ended."""

    actions: np.ndarray  # (T, 2) float32
    infos: list[dict]
    outcome: str
    start: int  # spawn indices of the start and the goal
    goal: int
    ego: np.ndarray  # (T, k) float32: obs["ego"] after each step
    reset_info: dict  # the info of the reset (the start pose)


def run_episode(env: Any, policy: Policy, *, seed: int | None = None, options: dict | None = None) -> Episode:
    """Roll one episode of `policy` in a town / CARLA env from reset(seed, options) to its end."""
    obs, reset_info = env.reset(seed=seed, options=options)
    policy.reset(env)
    actions, infos, egos = [], [], []
    while True:
        a = np.asarray(policy.act(obs, env), dtype=np.float32)
        obs, _, terminated, truncated, info = env.step(a)
        actions.append(a)
        infos.append(info)
        egos.append(obs["ego"])
        if terminated or truncated:
            break
    return Episode(np.array(actions, dtype=np.float32).reshape(-1, 2), infos, info["outcome"], int(env.start_index),
                   int(env.goal_index), np.array(egos, dtype=np.float32), reset_info)
