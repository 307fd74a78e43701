"""Trajectory-generating policies: for the town, the modular driver, special and random policies (the kinds
below); for any Gymnasium env, seeded random actions, an SB3 model or a callable (`policies.generic`).

A policy is built with an explicit np.random.Generator, is told each new episode by `reset(env)` (after
`env.reset`) and returns `act(obs, env)` actions (the town's: float32 (2,)). Town policies may read privileged env
state (the town, the car pose, the goal): they generate query trajectories, they are not the RL agent.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from prefnav.rollout import Episode, Policy, StepsEnd, roll_steps, run_episode

__all__ = ["ALL_KINDS", "DESIGNED_KINDS", "MODULAR_KINDS", "RANDOM_KINDS", "SPECIAL_KINDS", "Episode", "Policy",
           "StepsEnd", "make_policy", "roll_steps", "run_episode"]


def _registry() -> dict[str, Callable[[np.random.Generator], Policy]]:
    from functools import partial

    from prefnav.policies import designed, modular, random, special  # cv2 (the town): off gymenv and --help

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


def outcome_counts(env, kind: str, episodes: int, seed: int = 0) -> dict[str, int]:
    """How often each outcome ended `episodes` episodes of a `kind` policy (its rng seeded with seed) in env, episode
    k from reset(seed=seed + k): the draws an evaluation with the same seed makes."""
    policy = make_policy(kind, np.random.default_rng(seed))
    counts: dict[str, int] = {}
    for k in range(episodes):
        outcome = run_episode(env, policy, seed=seed + k)[2]
        counts[outcome] = counts.get(outcome, 0) + 1
    return counts
