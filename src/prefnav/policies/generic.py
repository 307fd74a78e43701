"""Trajectory-generating policies for any Gymnasium env: seeded random actions, an SB3 model, a callable.

Specs (`prefnav generate --env ... --policy SPEC`): `random`; `random:p0,p1,...` (a Discrete space's action
probabilities); `ALGO:PATH` (an SB3 model .zip, ALGO one of SB3_ALGOS); `call:MODULE:FUNCTION` (FUNCTION(rng)
returns a policy with reset(env) / act(obs, env), or a function obs → action).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from prefnav.callables import resolve

SB3_ALGOS: tuple[str, ...] = ("a2c", "ddpg", "dqn", "ppo", "sac", "td3")


def sample_action(space, rng: np.random.Generator, p: np.ndarray | None = None):
    """One action drawn from a Discrete, bounded Box, MultiDiscrete or MultiBinary space with `rng`."""
    from gymnasium import spaces

    if isinstance(space, spaces.Discrete):
        return int(space.start + (rng.choice(int(space.n), p=p) if p is not None else rng.integers(int(space.n))))
    if p is not None:
        raise ValueError("action probabilities need a Discrete action space")
    if isinstance(space, spaces.Box):
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError(f"a random policy needs a bounded Box action space, got {space}")
        return rng.uniform(space.low, space.high).astype(space.dtype)
    if isinstance(space, spaces.MultiDiscrete):
        return (space.start + rng.integers(space.nvec)).astype(space.dtype)
    if isinstance(space, spaces.MultiBinary):
        return rng.integers(0, 2, size=space.shape).astype(space.dtype)
    raise ValueError(f"a random policy cannot sample a {type(space).__name__} action space")


class ActionSpaceRandom:
    """Independent random actions from the env's action space (uniform, or a Discrete space's probabilities p)."""

    def __init__(self, rng: np.random.Generator, p: tuple[float, ...] | None = None, kind: str = "random"):
        self.rng, self.kind = rng, kind
        self.p = None if p is None else np.asarray(p, dtype=np.float64) / float(np.sum(p))

    def reset(self, env) -> None:
        if self.p is not None and getattr(env.action_space, "n", None) != len(self.p):
            raise ValueError(f"{self.kind}: {len(self.p)} action probabilities for {env.action_space}")

    def act(self, obs, env):
        return sample_action(env.action_space, self.rng, self.p)


class ModelPolicy:
    """An SB3 model's actions (`predict`, deterministic by default); an observation is reshaped to the model's
    observation shape when only its shape differs (a model trained on a flattened observation)."""

    def __init__(self, model: Any, kind: str = "model", deterministic: bool = True):
        self.model, self.kind, self.deterministic = model, kind, deterministic

    def reset(self, env) -> None:
        pass

    def act(self, obs, env):
        space = getattr(self.model, "observation_space", None)
        x = np.asarray(obs)
        if space is not None and space.shape and x.shape != space.shape and x.size == int(np.prod(space.shape)):
            x = x.reshape(space.shape)
        action, _ = self.model.predict(x, deterministic=self.deterministic)
        return action


class CallablePolicy:
    """A plain function obs → action as a policy."""

    def __init__(self, fn: Callable[[Any], Any], kind: str = "callable"):
        self.fn, self.kind = fn, kind

    def reset(self, env) -> None:
        pass

    def act(self, obs, env):
        return self.fn(obs)


def load_sb3(algo: str, path: str):
    """An SB3 model of algorithm `algo` from its .zip, on the CPU; ValueError for an unknown algo or a bad file."""
    import importlib
    from pathlib import Path

    if algo not in SB3_ALGOS:
        raise ValueError(f"unknown SB3 algorithm {algo!r}; known: {', '.join(SB3_ALGOS)}")
    if not Path(path).is_file():
        raise ValueError(f"policy {algo}:{path}: no such file")
    cls = getattr(importlib.import_module("stable_baselines3"), algo.upper())
    try:
        return cls.load(path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a file of another algorithm or a corrupt zip
        raise ValueError(f"policy {algo}:{path}: not a loadable {algo.upper()} model ({exc})") from exc


def check_spec(spec: str) -> str:
    """A policy spec as given, if its form is valid (nothing is loaded); ValueError otherwise."""
    head, _, rest = spec.partition(":")
    if spec == "random":
        return spec
    if head == "random":
        p = _probabilities(rest)
        if p is None:
            raise ValueError(f"policy {spec!r}: random:p0,p1,... needs non-negative numbers with a positive sum")
        return spec
    if head in SB3_ALGOS and rest:
        return spec
    if head == "call" and ":" in rest:
        return spec
    raise ValueError(f"unknown policy {spec!r}: use random, random:p0,p1,..., ALGO:PATH.zip (ALGO one of "
                     f"{', '.join(SB3_ALGOS)}) or call:MODULE:FUNCTION")


def _probabilities(text: str) -> tuple[float, ...] | None:
    try:
        p = tuple(float(v) for v in text.split(","))
    except ValueError:
        return None
    return p if p and all(np.isfinite(v) and v >= 0 for v in p) and sum(p) > 0 else None


def policy_factory(spec: str) -> Callable[[np.random.Generator], Any]:
    """spec → a function rng → policy (an SB3 model is loaded once, here)."""
    head, _, rest = check_spec(spec).partition(":")
    if spec == "random":
        return lambda rng: ActionSpaceRandom(rng, kind=spec)
    if head == "random":
        p = _probabilities(rest)
        return lambda rng: ActionSpaceRandom(rng, p, kind=spec)
    if head in SB3_ALGOS:
        model = load_sb3(head, rest)
        return lambda rng: ModelPolicy(model, kind=spec)
    fn = resolve(rest)

    def build(rng: np.random.Generator):
        made = fn(rng)
        if hasattr(made, "act") and hasattr(made, "reset"):
            if not getattr(made, "kind", None):
                made.kind = spec
            return made
        if callable(made):
            return CallablePolicy(made, kind=spec)
        raise ValueError(f"policy {spec!r}: {rest}(rng) returned {type(made).__name__}, not a policy or a function")

    return build
