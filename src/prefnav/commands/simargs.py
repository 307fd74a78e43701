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
