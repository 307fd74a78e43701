"""Env factories by name: 'module:function', called with keyword arguments (and render_mode when one is asked)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from prefnav.callables import resolve

__all__ = ["make_gym_env", "resolve"]


def make_gym_env(factory: str, env_kwargs: Mapping[str, Any] | None = None, render_mode: str | None = None):
    """factory(**env_kwargs[, render_mode=...]) → a gymnasium.Env (TypeError for anything else)."""
    import gymnasium as gym

    kwargs = dict(env_kwargs or {})
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    env = resolve(factory)(**kwargs)
    if not isinstance(env, gym.Env):
        raise TypeError(f"env factory {factory!r} returned {type(env).__name__}, not a gymnasium.Env")
    return env
