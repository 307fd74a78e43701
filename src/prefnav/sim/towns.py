"""The embedded towns by name ("town": the procedural town, "town10hd": CARLA's Town10HD): their config and env
classes, so a trajectory set, a command or a renderer rebuilds the town a drive was driven in from its name."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from prefnav.sim.env import TownConfig, TownEnv
from prefnav.sim.episode_config import EpisodeConfig
from prefnav.sim.town import Town, build_town
from prefnav.sim.town10hd import Town10HDConfig, Town10HDEnv, load_town10hd

TOWNS: dict[str, tuple[type[EpisodeConfig], type[TownEnv]]] = {
    "town": (TownConfig, TownEnv),
    "town10hd": (Town10HDConfig, Town10HDEnv),
}


def _entry(name: str) -> tuple[type[EpisodeConfig], type[TownEnv]]:
    try:
        return TOWNS[name]
    except KeyError:
        raise ValueError(f"no embedded town {name!r}; the towns are {tuple(TOWNS)}") from None


def town_config(name: str, fields: Mapping[str, Any]) -> EpisodeConfig:
    """The named town's config from its flat dict (unknown keys are an error)."""
    return _entry(name)[0].from_dict(dict(fields))


def config_keys(name: str) -> tuple[str, ...]:
    """The fields the named town's config takes."""
    import dataclasses

    return tuple(f.name for f in dataclasses.fields(_entry(name)[0]))


def make_town_env(name: str, config: EpisodeConfig | Mapping[str, Any], render_mode: str | None = None) -> TownEnv:
    """An env of the named town from its config (or the config's dict)."""
    cfg = config if isinstance(config, EpisodeConfig) else town_config(name, config)
    return _entry(name)[1](cfg, render_mode=render_mode)


def load_town(name: str, config: EpisodeConfig) -> Town:
    """The named town's road network and rasters, without an env (what the env's `make_town` builds)."""
    _entry(name)
    if name == "town10hd":
        return load_town10hd()  # the packaged map: its config has no town fields
    return build_town(config.town_spec)
