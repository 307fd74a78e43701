"""Env factories by name: 'module:function', called with keyword arguments (and render_mode when one is asked)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def resolve(factory: str) -> Callable[..., Any]:
    """'module:function' → the function (so that subprocesses can rebuild an env by name); ValueError otherwise."""
    if not isinstance(factory, str):
        raise ValueError(f"env factory must be a 'module:function' string, got {factory!r}")
    module, _, attr = factory.partition(":")
    if not module or not attr:
        raise ValueError(f"env factory must look like 'module:function', got {factory!r}")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"env factory {factory!r}: cannot import {module!r} ({exc})") from exc
    fn = getattr(mod, attr, None)
    if not callable(fn):
        raise ValueError(f"env factory {factory!r}: {module} has no function {attr!r}")
    return fn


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
