"""A step's named reward terms φ_t from its info, the env's feature names, an episode's ending, info scalars."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from prefnav.named_weights import align, check_names, mismatch
from prefnav.policies.generic import sample_action

# info keys that are not state: reward bookkeeping, Gymnasium / SB3 wrappers' keys, the action taken
INFO_NOT_STATE = frozenset({"rewards", "phi", "features", "env_reward", "reward", "weighted_rewards", "outcome",
                            "action", "episode", "TimeLimit.truncated", "terminal_observation", "_final_info",
                            "final_info", "final_observation", "_final_observation"})


def info_feature_names(info: Mapping[str, Any]) -> tuple[str, ...] | None:
    """The names of info["rewards"] (in the env's order), or None when the info has no such mapping."""
    rewards = info.get("rewards")
    return check_names(tuple(rewards), "info['rewards']") if isinstance(rewards, Mapping) else None


def env_attr(env, name: str) -> Any:
    """An attribute the env (or one of its wrappers) offers, or None."""
    try:
        return env.get_wrapper_attr(name)
    except AttributeError:
        return None


def env_feature_names(env) -> tuple[str, ...] | None:
    """The env's own `feature_names` attribute (through its wrappers), or None."""
    names = env_attr(env, "feature_names")
    return None if names is None else check_names(tuple(names), "the env's feature_names")


def probe_feature_names(env, seed: int = 0) -> tuple[str, ...]:
    """The names of an env's reward terms: its `feature_names`, else info["rewards"] after reset or one seeded
    random step. Steps the env: use one made for the purpose. ValueError when the env names none."""

    names = env_feature_names(env)
    if names is not None:
        return names
    _, info = env.reset(seed=seed)
    names = info_feature_names(info)
    if names is None:
        *_, info = env.step(sample_action(env.action_space, np.random.default_rng([seed, 17])))
        names = info_feature_names(info)
    if names is None:
        raise ValueError(f"{type(env.unwrapped).__name__} names no reward terms: its step info has no 'rewards' "
                         "(name → value), and the env has no feature_names for an info['phi']")
    return names


class FeatureReader:
    """φ_t in the order `names` from a step's info: info["rewards"] by name, else info["phi"] in `env_names` order."""

    def __init__(self, names: Sequence[str], env_names: Sequence[str] | None = None):
        self.names = check_names(tuple(names))
        self._index: np.ndarray | None = None
        if env_names is not None:
            env_names = check_names(tuple(env_names), "the env's feature_names")
            align(np.arange(len(env_names)), env_names, self.names, what="the env's reward terms")  # names check
            self._index = np.array([env_names.index(n) for n in self.names])

    def __call__(self, info: Mapping[str, Any]) -> np.ndarray:
        rewards = info.get("rewards")
        if isinstance(rewards, Mapping):
            try:
                if len(rewards) != len(self.names):
                    raise KeyError
                return np.array([float(rewards[n]) for n in self.names])
            except KeyError:
                raise ValueError(f"the env's reward terms {list(rewards)} are not the features {list(self.names)}: "
                                 f"{mismatch(list(rewards), self.names)}") from None
        phi = info.get("phi")
        if phi is not None:
            if self._index is None:
                raise ValueError("info['phi'] has no names: give the env a feature_names attribute, or name its terms "
                                 "in info['rewards']")
            v = np.asarray(phi, dtype=np.float64).reshape(-1)
            if len(v) != len(self._index):
                raise ValueError(f"info['phi'] has {len(v)} values for the features {list(self.names)}")
            return v[self._index]
        raise ValueError("this step's info names no reward terms: it has neither 'rewards' (name → value) nor 'phi'")


def episode_outcome(info: Mapping[str, Any], terminated: bool, truncated: bool) -> str:
    """The env's own info["outcome"]; else "" while running, then collision (info["crashed"]), success
    (info["is_success"]), terminated or truncated."""
    own = info.get("outcome")
    if isinstance(own, str):
        return own
    if not (terminated or truncated):
        return ""
    if info.get("crashed"):
        return "collision"
    if info.get("is_success"):
        return "success"
    return "terminated" if terminated else "truncated"


def info_scalars(info: Mapping[str, Any]) -> dict[str, float]:
    """The info's finite real scalars (bools as 0/1) by key, without reward bookkeeping and the action."""
    out = {}
    for key, value in info.items():
        if key in INFO_NOT_STATE or not isinstance(key, str):
            continue
        if isinstance(value, bool | int | float | np.bool_ | np.integer | np.floating):
            v = float(value)
            if math.isfinite(v):
                out[key] = v
    return out
