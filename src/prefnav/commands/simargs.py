"""Simulator selection flags shared by the commands that drive a simulator: `--sim town|town10hd|carla` and the
CARLA server, or
`--env MODULE:FACTORY` (any Gymnasium env naming its reward terms) with `--env-kwargs`.

Precedence for the CARLA server settings: a flag on the command line > its environment variable (CARLA_HOST,
CARLA_PORT, CARLA_TOWN, CARLA_TIMEOUT_S) > CarlaConfig's default.
"""

from __future__ import annotations

import argparse
from typing import Any

from prefnav.errors import CliError
from prefnav.sim.carla_env import CarlaConfig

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


def carla_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The --carla-* flags that were given, as CarlaConfig fields."""
    flags = {"host": getattr(args, "carla_host", None), "port": getattr(args, "carla_port", None),
             "town": getattr(args, "carla_town", None), "timeout_s": getattr(args, "carla_timeout_s", None)}
    return {k: v for k, v in flags.items() if v is not None}


def carla_config(args: argparse.Namespace, environ: Any = None, **overrides: Any):
    """The CarlaConfig for parsed args: defaults < env vars < `overrides` (command settings) < the flags.

    Bad values (flags or env vars) become a CliError naming them.
    """

    try:
        return CarlaConfig.from_env(environ, **{**overrides, **carla_flags(args)})
    except (TypeError, ValueError) as exc:
        raise CliError(f"bad CARLA settings: {exc}") from exc


def uses_carla(args: argparse.Namespace) -> bool:
    return getattr(args, "sim", "town") == "carla"


def rl_env_overrides(args: argparse.Namespace, town: dict[str, Any]) -> dict[str, Any]:
    """EnvConfig fields that move an RL preset onto --sim (rl.presets.simulator_env_fields; CliError for bad CARLA
    settings)."""
    from prefnav.rl.presets import simulator_env_fields  # torch, SB3: off prefnav --help

    try:
        return simulator_env_fields(getattr(args, "sim", "town"), town, carla_flags(args))
    except (TypeError, ValueError) as exc:
        raise CliError(f"bad CARLA settings: {exc}") from exc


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
    given = [f"--{name.replace('_', '-')}" for name in town_only
             if getattr(args, name, None) != parser_defaults.get(name)]
    if given:
        raise CliError(f"{', '.join(given)}: town / CARLA options, not for --env {args.env}")
