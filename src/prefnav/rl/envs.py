"""Build the RL env stack. kind "drive" (the town, CARLA): camera recorder → [latent, ego] state → w_raw·φ reward
→ Monitor → history. kind "gym" (any Gymnasium env naming its reward terms): flat observation → w_raw·φ reward by
name (or the env's own) → outcome → Monitor → history."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np

from prefnav.features import FEATURE_NAMES
from prefnav.gymenv.factory import make_gym_env, resolve
from prefnav.gymenv.features import env_feature_names
from prefnav.named_weights import check_names
from prefnav.rl.curriculum import CurriculumConfig, CurriculumPairs
from prefnav.rl.route_guidance import check_ahead_m
from prefnav.rl.vae import FrozenEncoder, load_vae
from prefnav.rl.wrappers import (
    BoundedPairs,
    EpisodeOutcome,
    HistoryObservation,
    LinearReward,
    PixelEncoder,
    PoseInfo,
    RangeObservation,
    RouteObservation,
    StateObservation,
    ThrottleRange,
)
from prefnav.sim.towns import make_town_env

KINDS: tuple[str, ...] = ("drive", "gym")

DEFAULT_FACTORY = "prefnav.rl.envs:make_town"


def make_town(town: Mapping[str, Any], render_mode: str | None = None) -> gym.Env:
    """The embedded town simulator (prefnav.sim.env.TownEnv) built from TownConfig keyword arguments."""

    return make_town_env("town", town, render_mode)


def make_town10hd(town: Mapping[str, Any], render_mode: str | None = None) -> gym.Env:
    """The embedded Town10HD (prefnav.sim.town10hd.Town10HDEnv) built from Town10HDConfig keyword arguments."""

    return make_town_env("town10hd", town, render_mode)


def ego_names(env: gym.Env) -> tuple[str, ...]:
    """The env's ego vector names: its `ego_names` attribute or its module's EGO_NAMES."""
    base = env.unwrapped
    names = getattr(base, "ego_names", None) or getattr(sys.modules[type(base).__module__], "EGO_NAMES", None)
    if names is None:
        raise ValueError(f"{type(base).__name__} names no ego vector (ego_names / EGO_NAMES)")
    return tuple(names)


class RecordCamera(gym.Wrapper):
    """Keep the latest raw camera frame (for episode videos) before the state wrapper encodes it away."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.last_frame: np.ndarray | None = None

    def _keep(self, obs):
        if isinstance(obs, dict) and "camera" in obs:
            self.last_frame = np.asarray(obs["camera"])
        return obs

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._keep(obs), info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return self._keep(obs), r, term, trunc, info


@dataclass(frozen=True)
class EnvConfig:
    """Which env a run trains in and how it is wrapped (the `env` part of a TrainConfig).

    kind "drive": the town or CARLA, `factory(town, render_mode=)` and the driving options below; kind "gym":
    `factory(**env_kwargs)`, any Gymnasium env naming its reward terms."""

    kind: str = "drive"
    factory: str = DEFAULT_FACTORY
    town: Mapping[str, Any] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    vae_path: str | None = None
    pixels: int = 0  # > 0 (and no VAE): the camera as a pixels x pixels grayscale grid (PixelEncoder)
    ranges: int = 0  # > 0: that many range beams over the half plane ahead join the state (RangeObservation)
    route_ahead_m: tuple[float, ...] = ()  # the route's points this far ahead join the state (RouteObservation)
    max_route_m: float | None = None  # bound the start-goal route length (BoundedPairs); None: the env's draw
    min_route_m: float = 0.0
    min_throttle: float = -1.0  # the env throttle_brake at agent action -1 (ThrottleRange); -1: identity
    curriculum: CurriculumConfig | None = None  # training envs: stages of route bound and goal radius (rl.curriculum)

    def __post_init__(self) -> None:
        if isinstance(self.curriculum, Mapping):
            object.__setattr__(self, "curriculum", CurriculumConfig.from_dict(self.curriculum))
        if self.curriculum is not None and self.max_route_m is not None:
            raise ValueError("a curriculum bounds the routes itself, stage by stage: leave max_route_m unset")
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if self.pixels < 0 or (self.pixels and self.vae_path is not None):
            raise ValueError("pixels must be >= 0 and cannot be combined with a VAE")
        if self.ranges < 0:
            raise ValueError(f"ranges must be >= 0, got {self.ranges}")
        object.__setattr__(self, "route_ahead_m", check_ahead_m(self.route_ahead_m))
        if self.kind == "gym":
            drive_only = {"town": bool(self.town), "vae_path": self.vae_path is not None, "pixels": self.pixels > 0,
                          "ranges": self.ranges > 0, "route_ahead_m": bool(self.route_ahead_m),
                          "max_route_m": self.max_route_m is not None, "min_route_m": self.min_route_m != 0.0,
                          "min_throttle": self.min_throttle != -1.0, "curriculum": self.curriculum is not None}
            used = [k for k, v in drive_only.items() if v]
            if used:
                raise ValueError(f"{', '.join(used)}: town / CARLA options, not for a Gymnasium env (kind 'gym')")
        elif self.env_kwargs:
            raise ValueError("env_kwargs are for a Gymnasium env (kind 'gym'); the town's settings go in town")
        object.__setattr__(self, "town", dict(self.town))
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))

    @property
    def one_world(self) -> bool:
        """True when the factory declares `one_world = True`: its envs share one world per server (CARLA), so never
        two of them may be open at once."""
        return bool(getattr(resolve(self.factory), "one_world", False))


@dataclass(frozen=True)
class EnvSpec:
    """Everything a (sub)process needs to rebuild one training or evaluation env: the env and its reward.

    w_raw: reward weights over `feature_names` (None: the env's own reward, kind "gym" only), multiplied by
    `reward_scale`; history_len 0: the flat [latent, ego] state for SAC, n > 0: DRLNDT's window of n frames."""

    env: EnvConfig
    w_raw: tuple[float, ...] | None
    feature_names: tuple[str, ...] = FEATURE_NAMES
    reward_scale: float = 1.0
    history_len: int = 0

    def with_env(self, **changes: Any) -> EnvSpec:
        """The same reward on the env with some settings changed (e.g. max_route_m=None)."""
        return replace(self, env=replace(self.env, **changes))

    def with_town(self, **overrides: Any) -> EnvSpec:
        """The same spec with some town settings changed (e.g. success_radius_m)."""
        return self.with_env(town={**dict(self.env.town), **overrides})

    def __post_init__(self) -> None:
        if isinstance(self.env, Mapping):
            object.__setattr__(self, "env", EnvConfig(**self.env))
        names = check_names(tuple(self.feature_names))
        object.__setattr__(self, "feature_names", names)
        if self.w_raw is None:
            if self.env.kind == "drive":
                raise ValueError("w_raw is required for the town / CARLA (their own reward is the hand weights)")
        else:
            w = tuple(float(x) for x in self.w_raw)
            if len(w) != len(names) or not np.all(np.isfinite(w)):
                raise ValueError(f"w_raw must be finite numbers, one per feature of {list(names)}, got {self.w_raw}")
            object.__setattr__(self, "w_raw", w)
        if not self.reward_scale > 0:
            raise ValueError(f"reward_scale must be > 0, got {self.reward_scale}")
        if self.history_len < 0:
            raise ValueError(f"history_len must be >= 0, got {self.history_len}")


def make_env(spec: EnvSpec, monitor: bool = True, render_mode: str | None = None,
             training: bool = False) -> gym.Env:
    """One wrapped env (`training`: with the curriculum, if any); in a subprocess it loads its own frozen VAE
    encoder (one torch thread)."""
    env = _gym_stack(spec, render_mode) if spec.env.kind == "gym" else _drive_stack(spec, render_mode, training)
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, info_keywords=("outcome",))
    if spec.history_len > 0:
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ValueError(f"a history window (DRLNDT) needs a continuous (Box) action space, not {env.action_space}")
        env = HistoryObservation(env, spec.history_len)
    return env


def _gym_stack(spec: EnvSpec, render_mode: str | None) -> gym.Env:
    """factory(**env_kwargs) → flat float32 observation → reward by name → outcome."""
    from gymnasium.wrappers import FlattenObservation

    env = make_gym_env(spec.env.factory, spec.env.env_kwargs, render_mode)
    space = env.observation_space
    if not (isinstance(space, gym.spaces.Box) and len(space.shape) == 1):
        env = FlattenObservation(env)
    env = LinearReward(env, None if spec.w_raw is None else np.asarray(spec.w_raw), spec.reward_scale,
                       spec.feature_names, env_feature_names(env))
    return EpisodeOutcome(env)


def _drive_stack(spec: EnvSpec, render_mode: str | None, training: bool = False) -> gym.Env:
    """The town / CARLA: route bound, throttle range, camera recorder, [encoder(camera), ego] state, w_raw·φ."""
    import cv2

    cv2.setNumThreads(1)
    cfg = spec.env
    town = {**cfg.town, "camera": cfg.vae_path is not None or cfg.pixels > 0}
    env: gym.Env = PoseInfo(resolve(cfg.factory)(town, render_mode=render_mode))  # poses for goal relabelling
    if cfg.max_route_m is not None:
        env = BoundedPairs(env, cfg.max_route_m, cfg.min_route_m)
    if cfg.curriculum is not None and training:  # evaluation envs measure the town's own task from the start
        env = CurriculumPairs(env, cfg.curriculum)
    if cfg.min_throttle != -1.0:
        env = ThrottleRange(env, cfg.min_throttle)
    env = RecordCamera(env)
    encoder, latent_dim = None, 0
    if cfg.pixels > 0:
        encoder = PixelEncoder(cfg.pixels)
        latent_dim = encoder.latent_dim
    if cfg.vae_path is not None:
        import torch

        torch.set_num_threads(1)
        encoder = FrozenEncoder(load_vae(cfg.vae_path)[0])
        latent_dim = encoder.latent_dim
    names = ego_names(env)
    env = StateObservation(env, names, encoder, latent_dim)
    if cfg.ranges > 0:
        env = RangeObservation(env, cfg.ranges, len(names))
    if cfg.route_ahead_m:
        env = RouteObservation(env, cfg.route_ahead_m, len(names))
    return LinearReward(env, np.asarray(spec.w_raw), spec.reward_scale, spec.feature_names, FEATURE_NAMES)


def make_vec_env(spec: EnvSpec, n_envs: int):
    """DummyVecEnv for one env, SubprocVecEnv (forkserver) for several; seeds come from the SB3 model's seed."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [lambda: make_env(spec, training=True) for _ in range(n_envs)]
    return DummyVecEnv(fns) if n_envs == 1 else SubprocVecEnv(fns)
