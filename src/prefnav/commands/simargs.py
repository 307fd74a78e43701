"""Simulator selection flags shared by the commands that drive a simulator: `--sim town|town10hd|carla` and the
CARLA server, or
`--env MODULE:FACTORY` (any Gymnasium env naming its reward terms) with `--env-kwargs`.

Precedence for the CARLA server settings: a flag on the command line > its environment variable (CARLA_HOST,
CARLA_PORT, CARLA_TOWN, CARLA_TIMEOUT_S) > CarlaConfig's default.
"""

from __future__ import annotations

import argparse
from typing import Any

SIMS: tuple[str, ...] = ("town", "town10hd", "carla")


def add_sim_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --sim and the --carla-* flags (all default None, so unset flags fall back to the env vars)."""
    g = parser.add_argument_group("simulator")
    g.add_argument("--sim", choices=SIMS, default="town",
                   help="town: the embedded procedural town (default); town10hd: CARLA's Town10HD, embedded (no "
                        "server); carla: a CARLA server")
    g.add_argument("--carla-host", default=None, help="CARLA server host (env CARLA_HOST, default localhost)")
    g.add_argument("--carla-port", type=int, default=None, help="CARLA RPC port (env CARLA_PORT, default 2000)")
    g.add_argument("--carla-town", default=None, help="CARLA map to load (env CARLA_TOWN, default Town10HD_Opt)")
    g.add_argument("--carla-timeout-s", type=float, default=None,
                   help="seconds before an RPC counts as failed (env CARLA_TIMEOUT_S, default 10)")


def carla_config(args: argparse.Namespace, environ: Any = None, **overrides: Any):
    """The CarlaConfig for parsed args: defaults < env vars < `overrides` (command settings) < the flags.

    Bad values (flags or env vars) become a CliError naming them.
    """
    from prefnav.cli import CliError
    from prefnav.sim.carla_env import CarlaConfig

    flags = {"host": getattr(args, "carla_host", None), "port": getattr(args, "carla_port", None),
             "town": getattr(args, "carla_town", None), "timeout_s": getattr(args, "carla_timeout_s", None)}
    merged = {**overrides, **{k: v for k, v in flags.items() if v is not None}}
    try:
        return CarlaConfig.from_env(environ, **merged)
    except (TypeError, ValueError) as exc:
        raise CliError(f"bad CARLA settings: {exc}") from exc


def uses_carla(args: argparse.Namespace) -> bool:
    return getattr(args, "sim", "town") == "carla"


def embedded_town(args: argparse.Namespace) -> str | None:
    """The embedded town --sim names ("town", "town10hd"), or None for a CARLA server."""
    sim = getattr(args, "sim", "town")
    return None if sim == "carla" else sim


CARLA_FACTORY = "prefnav.sim.carla_env:make_carla"
TOWN10HD_FACTORY = "prefnav.rl.envs:make_town10hd"
# episode settings of an RL preset's town that mean the same on a CARLA server
CARLA_SHARED_KEYS = ("success_radius_m", "max_steps", "camera_hw", "timeout_steps", "timeout_speed_kmh")


def rl_env_overrides(args: argparse.Namespace, town: dict[str, Any]) -> dict[str, Any]:
    """EnvConfig fields that move an RL preset onto Town10HD or a CARLA server (empty for the procedural town).

    The preset's episode settings (goal radius, step limit, camera size) carry over; the procedural town's own
    settings (blocks, town seed) do not. On Town10HD the route-length bound stays (its road graph bounds it as the
    town's does); on a CARLA server it goes (it needs a road graph the server does not give).
    """
    if getattr(args, "sim", "town") == "town10hd":
        from prefnav.sim.towns import config_keys

        keys = config_keys("town10hd")
        return {"town": {k: v for k, v in town.items() if k in keys}, "factory": TOWN10HD_FACTORY}
    if not uses_carla(args):
        return {}
    shared = {k: v for k, v in town.items() if k in CARLA_SHARED_KEYS}
    return {"town": carla_config(args, **shared).to_dict(), "factory": CARLA_FACTORY, "max_route_m": None,
            "min_route_m": 0.0}


def sim_argv(args: argparse.Namespace) -> list[str]:
    """The simulator flags of parsed args as a command line (for a driver that calls other commands)."""
    if getattr(args, "sim", "town") == "town10hd":
        return ["--sim", "town10hd"]
    if not uses_carla(args):
        return []
    argv = ["--sim", "carla"]
    for flag, name in (("--carla-host", "carla_host"), ("--carla-port", "carla_port"), ("--carla-town", "carla_town"),
                       ("--carla-timeout-s", "carla_timeout_s")):
        if getattr(args, name, None) is not None:
            argv += [flag, str(getattr(args, name))]
    return argv


def add_env_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --env and --env-kwargs (a Gymnasium env instead of the town)."""
    g = parser.add_argument_group("any Gymnasium env (instead of the town)")
    g.add_argument("--env", metavar="MODULE:FACTORY", default=None,
                   help="an env factory, e.g. prefnav.gymenv.highway:make_highway; the env must name its per-step "
                        "reward terms in info['rewards'] (or info['phi'] with a feature_names attribute)")
    g.add_argument("--env-kwargs", metavar="JSON", default=None,
                   help="keyword arguments of the factory as a JSON object, e.g. "
                        "'{\"config\": {\"vehicles_count\": 10}}'")


def env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """--env-kwargs as a dict (CliError for bad JSON, something not an object, or kwargs without --env)."""
    import json

    from prefnav.cli import CliError

    text = getattr(args, "env_kwargs", None)
    if text is None:
        return {}
    if getattr(args, "env", None) is None:
        raise CliError("--env-kwargs are the keyword arguments of --env's factory: give --env")
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliError(f"--env-kwargs is not JSON: {exc}") from exc
    if not isinstance(value, dict):
        raise CliError(f"--env-kwargs must be a JSON object, got {text!r}")
    return value


def refuse_town_flags(args: argparse.Namespace, parser_defaults: dict[str, Any], town_only: tuple[str, ...]) -> None:
    """With --env, a town / CARLA flag that was given is an error (CliError naming it)."""
    from prefnav.cli import CliError

    given = [f"--{name.replace('_', '-')}" for name in town_only
             if getattr(args, name, None) != parser_defaults.get(name)]
    if given:
        raise CliError(f"{', '.join(given)}: town / CARLA options, not for --env {args.env}")
