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
from prefnav.gymenv.factory import make_gym_env
from prefnav.gymenv.features import (
    FeatureReader,
    env_attr,
    env_feature_names,
    episode_outcome,
    info_feature_names,
    info_scalars,
)
from prefnav.named_weights import check_names
from prefnav.policies.generic import check_spec, policy_factory
from prefnav.rollout import roll_steps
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
    obs_size = int(np.prod(env.observation_space.shape or (0,))) if record_obs else 0
    rec = _StepRecorder(feature_names or env_feature_names(env), record_obs and 0 < obs_size <= MAX_OBS_COLUMNS)
    drives: dict[str, list] = {"outcome": [], "episode_seed": [], "length": [], "kind": []}
    for i, (make_policy, ss) in enumerate(zip(policies, children, strict=True)):
        rng = np.random.default_rng(ss)
        ep_seed = int(rng.integers(2**31))
        policy = make_policy(rng)
        outcome, t = _roll_drive(env, policy, ep_seed, rec, max_steps)
        rec.offsets.append(len(rec.actions))
        drives["outcome"].append(outcome)
        drives["episode_seed"].append(ep_seed)
        drives["length"].append(t)
        drives["kind"].append(kinds[i] if kinds is not None else str(getattr(policy, "kind", "policy")))
        if progress is not None:
            progress(i + 1, n)
    return _as_set(env, rec, drives, obs_size, seed, meta)


class _StepRecorder:
    """What roll_set keeps of each step over all drives: φ_t (its terms read by name), the action, the info's
    scalars and, when kept, the observation after the step."""

    def __init__(self, names: Sequence[str] | None, keep_obs: bool):
        self.names = names
        self.reader = FeatureReader(names, names) if names is not None else None
        self.keep_obs = keep_obs
        self.rows: list[dict[str, float]] = []
        self.obs_rows: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.step_phi: list[np.ndarray] = []
        self.offsets = [0]

    def reset(self, info: Mapping[str, Any]) -> None:
        if self.reader is None:
            self.names = info_feature_names(info)

    def step(self, env, action: Any, obs: Any, info: Mapping[str, Any]) -> None:
        if self.reader is None:  # the names come from the first step that has them
            self.names = self.names or info_feature_names(info)
            if self.names is None:
                raise ValueError(f"{type(env.unwrapped).__name__} names no reward terms in its step info "
                                 "('rewards', or 'phi' with feature_names)")
            self.reader = FeatureReader(self.names, self.names)
        self.step_phi.append(self.reader(info))
        self.actions.append(np.asarray(action, dtype=np.float32).reshape(-1))
        self.rows.append(info_scalars(info))
        if self.keep_obs:
            self.obs_rows.append(np.asarray(obs, dtype=np.float32).reshape(-1))


def _roll_drive(env, policy, ep_seed: int, rec: _StepRecorder, max_steps: int) -> tuple[str, int]:
    """One drive from env.reset(seed=ep_seed), at most max_steps steps (then "truncated"); (outcome, steps)."""
    obs, info = env.reset(seed=ep_seed)
    rec.reset(info)
    policy.reset(env)
    end = roll_steps(env, obs, lambda o: policy.act(o, env), max_steps=max_steps,
                     after_step=lambda action, o, info: rec.step(env, action, o, info))
    if end.terminated or end.truncated:
        return episode_outcome(end.info, end.terminated, end.truncated), end.steps
    return "truncated", end.steps


def _as_set(env, rec: _StepRecorder, drives: Mapping[str, list], obs_size: int, seed: int,
            meta: Mapping[str, Any] | None) -> TrajectorySet:
    """The recorded steps and drives as a TrajectorySet: states are the info's scalars (then the observation)."""
    rows = rec.rows
    info_names = sorted({k for r in rows for k in r})
    states = np.array([[r.get(k, np.nan) for k in info_names] for r in rows], dtype=np.float32
                      ).reshape(len(rows), len(info_names))
    state_names = list(info_names)
    if rec.keep_obs:
        states = np.concatenate([states, np.stack(rec.obs_rows)], axis=1)
        state_names += [f"obs_{j}" for j in range(obs_size)]
    act = np.stack(rec.actions).astype(np.float32)
    phi_steps = np.stack(rec.step_phi)
    off = np.array(rec.offsets, dtype=np.int64)
    phi = np.stack([phi_steps[off[i]:off[i + 1]].sum(axis=0) for i in range(len(off) - 1)])
    reader = rec.reader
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
        "episode_seed": drives["episode_seed"],
        "length": drives["length"],
        "resimulate": None,
    }
    if isinstance(dt_s, int | float) and dt_s > 0:
        full_meta["dt_s"] = float(dt_s)  # the env's seconds per step (the time model's clip length)
    for key in ("implied_signs", "wrong_sign_means", "feature_notes"):  # what the env's reward terms mean
        table = env_attr(env, key)
        if isinstance(table, Mapping):
            full_meta[key] = {str(k): v for k, v in table.items() if k in reader.names}
    return TrajectorySet(phi=phi, feature_names=reader.names, kinds=tuple(drives["kind"]),
                         outcomes=tuple(drives["outcome"]), offsets=off, states=states, actions=act,
                         step_phi=phi_steps, meta=full_meta)
