"""Simulator selection flags shared by the commands that drive a simulator: `--sim town|carla` and the server.

Precedence for the CARLA server settings: a flag on the command line > its environment variable (CARLA_HOST,
CARLA_PORT, CARLA_TOWN, CARLA_TIMEOUT_S) > CarlaConfig's default.
"""

from __future__ import annotations

import argparse
from typing import Any

SIMS: tuple[str, ...] = ("town", "carla")


def add_sim_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --sim and the --carla-* flags (all default None, so unset flags fall back to the env vars)."""
    g = parser.add_argument_group("simulator")
    g.add_argument("--sim", choices=SIMS, default="town", help="embedded town (default) or a CARLA server")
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


CARLA_FACTORY = "prefnav.sim.carla_env:make_carla"
# episode settings of an RL preset's town that mean the same on a CARLA server
CARLA_SHARED_KEYS = ("success_radius_m", "max_steps", "camera_hw", "timeout_steps", "timeout_speed_kmh")


def rl_env_overrides(args: argparse.Namespace, town: dict[str, Any]) -> dict[str, Any]:
    """TrainConfig fields that move an RL preset onto a CARLA server (empty for the town).

    The preset's episode settings (goal radius, step limit, camera size) carry over; town-only settings (blocks,
    the route-length bound, which needs the town's road graph) do not.
    """
    if not uses_carla(args):
        return {}
    shared = {k: v for k, v in town.items() if k in CARLA_SHARED_KEYS}
    return {"town": carla_config(args, **shared).to_dict(), "env_factory": CARLA_FACTORY, "max_route_m": None,
            "min_route_m": 0.0}


def sim_argv(args: argparse.Namespace) -> list[str]:
    """The simulator flags of parsed args as a command line (for a driver that calls other commands)."""
    if not uses_carla(args):
        return []
    argv = ["--sim", "carla"]
    for flag, name in (("--carla-host", "carla_host"), ("--carla-port", "carla_port"), ("--carla-town", "carla_town"),
                       ("--carla-timeout-s", "carla_timeout_s")):
        if getattr(args, name, None) is not None:
            argv += [flag, str(getattr(args, name))]
    return argv
