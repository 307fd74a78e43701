"""Roll policies in any Gymnasium env that names its reward terms into a TrajectorySet a study can use as is.

Per step it records φ_t (the named terms), the action, and the state: the info's real scalars (e.g. highway-env's
speed, crashed) and, while small enough, the observation flattened. Φ(ξ) = Σ_t φ_t. The outcome per drive is the
env's own info["outcome"], else collision / success / terminated / truncated (gymenv.features.episode_outcome).
An env may offer `dt_s` (seconds per step, for the time model) and `feature_names` (names for an info["phi"]).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prefnav import set_meta
from prefnav.gymenv.features import (
    FeatureReader,
    env_attr,
    env_feature_names,
    episode_outcome,
    info_feature_names,
    info_scalars,
)
from prefnav.named_weights import check_names
from prefnav.trajectory import TrajectorySet

MAX_OBS_COLUMNS = 256  # a larger observation (an image) is not kept per step


@dataclass(frozen=True)
class GymGenerationConfig:
    """Which env (a 'module:function' factory and its keyword arguments), how many drives, which policies."""

    env: str
    n: int = 30
    policies: tuple[str, ...] = ("random",)  # policies.generic specs, taken in turn over the drives
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    max_steps: int = 1000  # a drive that has not ended by then is cut (outcome "truncated")
    feature_names: tuple[str, ...] | None = None  # only for an env that reports info["phi"] without names
    record_obs: bool = True

    def __post_init__(self) -> None:
        from prefnav.policies.generic import check_spec

        if not isinstance(self.env, str) or ":" not in self.env:
            raise ValueError(f"env must be a 'module:function' factory, got {self.env!r}")
        if self.n < 2:
            raise ValueError(f"n must be >= 2, got {self.n}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if isinstance(self.policies, str) or not self.policies:
            raise ValueError(f"policies must be a non-empty list of specs, got {self.policies!r}")
        object.__setattr__(self, "policies", tuple(check_spec(p) for p in self.policies))
        if not isinstance(self.env_kwargs, Mapping):
            raise ValueError(f"env_kwargs must be a mapping, got {self.env_kwargs!r}")
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))
        if self.feature_names is not None:
            object.__setattr__(self, "feature_names", check_names(tuple(self.feature_names)))

    def to_dict(self) -> dict[str, Any]:
        return {"env": self.env, "n": self.n, "policies": list(self.policies), "env_kwargs": dict(self.env_kwargs),
                "max_steps": self.max_steps, "record_obs": self.record_obs,
                "feature_names": None if self.feature_names is None else list(self.feature_names)}


def generate_gym_set(config: GymGenerationConfig, seed: int = 0,
                     progress: Callable[[int, int], None] | None = None) -> TrajectorySet:
    """config.n drives (deterministic under seed), policies taken in turn, as a TrajectorySet."""
    from prefnav.gymenv.factory import make_gym_env
    from prefnav.policies.generic import policy_factory

    factories = [policy_factory(spec) for spec in config.policies]
    kinds = [config.policies[i % len(factories)] for i in range(config.n)]
    env = make_gym_env(config.env, config.env_kwargs)
    try:
        meta = {"source": "gym", "env": config.env, "env_kwargs": dict(config.env_kwargs),
                "generation": config.to_dict()}
        return roll_set(env, [factories[i % len(factories)] for i in range(config.n)], seed, kinds=kinds,
                        max_steps=config.max_steps, feature_names=config.feature_names,
                        record_obs=config.record_obs, meta=meta, progress=progress)
    finally:
        env.close()


def roll_set(env, policies: Sequence[Callable[[np.random.Generator], Any]], seed: int, *,
             kinds: Sequence[str] | None = None, max_steps: int = 1000, feature_names: Sequence[str] | None = None,
             record_obs: bool = True, meta: Mapping[str, Any] | None = None,
             progress: Callable[[int, int], None] | None = None) -> TrajectorySet:
    """One drive per policy factory (rng → policy), drive i seeded from SeedSequence(seed).spawn(n)[i]."""
    n = len(policies)
    children = np.random.SeedSequence(seed).spawn(n)
    names = feature_names or env_feature_names(env)
    reader = FeatureReader(names, names) if names is not None else None
    obs_size = int(np.prod(env.observation_space.shape or (0,))) if record_obs else 0
    keep_obs = record_obs and 0 < obs_size <= MAX_OBS_COLUMNS
    rows: list[dict[str, float]] = []
    obs_rows, actions, step_phi, offsets = [], [], [], [0]
    outcomes, ep_seeds, lengths, labels = [], [], [], []
    for i, (make_policy, ss) in enumerate(zip(policies, children, strict=True)):
        rng = np.random.default_rng(ss)
        ep_seed = int(rng.integers(2**31))
        policy = make_policy(rng)
        obs, info = env.reset(seed=ep_seed)
        if reader is None:
            names = info_feature_names(info)
        policy.reset(env)
        outcome, t = "truncated", 0
        while t < max_steps:
            action = policy.act(obs, env)
            next_obs, _, terminated, truncated, info = env.step(action)
            if reader is None:  # the names come from the first step that has them
                names = names or info_feature_names(info)
                if names is None:
                    raise ValueError(f"{type(env.unwrapped).__name__} names no reward terms in its step info "
                                     "('rewards', or 'phi' with feature_names)")
                reader = FeatureReader(names, names)
            step_phi.append(reader(info))
            actions.append(np.asarray(action, dtype=np.float32).reshape(-1))
            rows.append(info_scalars(info))
            if keep_obs:
                obs_rows.append(np.asarray(next_obs, dtype=np.float32).reshape(-1))
            obs, t = next_obs, t + 1
            if terminated or truncated:
                outcome = episode_outcome(info, terminated, truncated)
                break
        offsets.append(len(actions))
        outcomes.append(outcome)
        ep_seeds.append(ep_seed)
        lengths.append(t)
        labels.append(kinds[i] if kinds is not None else str(getattr(policy, "kind", "policy")))
        if progress is not None:
            progress(i + 1, n)
    info_names = sorted({k for r in rows for k in r})
    states = np.array([[r.get(k, np.nan) for k in info_names] for r in rows], dtype=np.float32
                      ).reshape(len(rows), len(info_names))
    state_names = list(info_names)
    if keep_obs:
        states = np.concatenate([states, np.stack(obs_rows)], axis=1)
        state_names += [f"obs_{j}" for j in range(obs_size)]
    act = np.stack(actions).astype(np.float32)
    phi_steps = np.stack(step_phi)
    off = np.array(offsets, dtype=np.int64)
    phi = np.stack([phi_steps[off[i]:off[i + 1]].sum(axis=0) for i in range(n)])
    dt_s = env_attr(env, "dt_s")
    full_meta = {
        "meta_version": set_meta.META_VERSION,
        "source": "gym",
        **(meta or {}),
        "seed": int(seed),
        "feature_names": list(reader.names),
        "state_names": state_names,
        "action_names": ["action"] if act.shape[1] == 1 else [f"action_{j}" for j in range(act.shape[1])],
        "action_space": str(env.action_space),
        "episode_seed": ep_seeds,
        "length": lengths,
        "resimulate": None,
    }
    if isinstance(dt_s, int | float) and dt_s > 0:
        full_meta["dt_s"] = float(dt_s)  # the env's seconds per step (the time model's clip length)
    for key in ("implied_signs", "wrong_sign_means", "feature_notes"):  # what the env's reward terms mean
        table = env_attr(env, key)
        if isinstance(table, Mapping):
            full_meta[key] = {str(k): v for k, v in table.items() if k in reader.names}
    return TrajectorySet(phi=phi, feature_names=reader.names, kinds=tuple(labels), outcomes=tuple(outcomes),
                         offsets=off, states=states, actions=act, step_phi=phi_steps, meta=full_meta)
