"""`prefnav generate`: roll the policies into a query-trajectory set (trajectories.npz, config, summary, PNG)
in the embedded town, in the embedded Town10HD (`--sim town10hd`), with `--sim carla` on a CARLA server, or with
`--env MODULE:FACTORY` in any Gymnasium env that names its per-step reward terms (random, SB3-model or callable
policies; no PNG)."""

from __future__ import annotations

import argparse

from prefnav.commands.common import refuse_file_in_the_way
from prefnav.commands.simargs import (
    add_env_arguments,
    add_sim_arguments,
    carla_config,
    env_kwargs,
    refuse_town_flags,
    uses_carla,
)
from prefnav.errors import CliError
from prefnav.fsio import atomic_write_bytes, atomic_write_csv
from prefnav.gymenv.rollout import GymGenerationConfig, generate_gym_set
from prefnav.sim.carla_session import CarlaError

HELP = ("generate a query-trajectory set in the town or on CARLA (designed route variants, or the paper's modular, "
        "special and random policies), or in any Gymnasium env (--env)")

# town / CARLA flags and their defaults: refused with --env
TOWN_ONLY = {"protocol": "designed", "town_seed": 0, "sim": "town", "carla_host": None, "carla_port": None,
             "carla_town": None, "carla_timeout_s": None, "preset": None}

PRESETS = {"smoke": {"n": 6, "max_steps": 150}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--n", type=int, default=None, help="number of trajectories (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the policies and start/goal draws")
    parser.add_argument("--protocol", choices=["designed", "paper"], default="designed",
                        help="designed (default): groups of counterfactual variants of one modular route sharing "
                             "start and goal (arrive inside/below/above the speed band, crash, stop short, run out "
                             "of steps) plus the paper's kinds; paper: 20%% modular, 5%% special, the rest random")
    parser.add_argument("--town-seed", type=int, default=0, help="seed of the procedural town (town only)")
    parser.add_argument("--max-steps", type=int, default=None, help="episode length n (long_time); default 1000")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None, help="smoke: a tiny, quick set")
    parser.add_argument("--png-trajectories", type=int, default=8, help="how many paths to draw in the PNG")
    parser.add_argument("--force", action="store_true", help="replace a trajectory set already in --out")
    parser.add_argument("--workers", type=int, default=None, metavar="K",
                        help="roll the drives in K processes, chunk by chunk; each chunk is kept in OUT/.chunks as "
                             "it finishes, so the same command run again after a cut goes on where it stopped (the "
                             "same set as one process makes; town and town10hd only)")
    parser.add_argument("--chunk", type=int, default=None, metavar="N",
                        help="with --workers: drives per chunk (default 600)")
    add_sim_arguments(parser)
    add_env_arguments(parser)
    parser.add_argument("--policy", action="append", default=None, metavar="SPEC",
                        help="with --env, repeatable, taken in turn over the drives: random (default), "
                             "random:p0,p1,... (a Discrete space's action probabilities), ALGO:PATH.zip (an SB3 model, "
                             "e.g. dqn:runs/hw/best_model.zip), call:MODULE:FUNCTION (FUNCTION(rng) → a policy or "
                             "obs → action)")
    parser.add_argument("--feature-names", default=None, metavar="A,B,...",
                        help="with --env: the names of info['phi']'s values, for an env that does not name them")


def _resolve(args: argparse.Namespace) -> tuple[int, int]:
    preset = PRESETS.get(args.preset or "", {})
    n = args.n if args.n is not None else preset.get("n", 50)
    max_steps = args.max_steps if args.max_steps is not None else preset.get("max_steps", 1000)
    if n < 2:
        raise CliError(f"--n must be at least 2, got {n}")
    if max_steps < 1:
        raise CliError(f"--max-steps must be at least 1, got {max_steps}")
    if args.seed < 0 or args.town_seed < 0:
        raise CliError("--seed and --town-seed must be >= 0")
    if args.png_trajectories < 0:
        raise CliError("--png-trajectories must be >= 0")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers must be at least 1, got {args.workers}")
    if args.chunk is not None and (args.workers is None or args.chunk < 1):
        raise CliError("--chunk needs --workers and must be at least 1")
    if args.workers is not None and args.env is not None:
        raise CliError("--workers rolls drives of the town or Town10HD in parallel; a --env generates in one process")
    return n, max_steps


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np
    from rich.console import Console
    from rich.progress import Progress

    from prefnav.generation import GenerationConfig, modular_success_rate  # cv2 (the simulator): off prefnav --help
    from prefnav.set_folder import write_set_folder  # cv2, imageio (renders): off prefnav --help

    n, max_steps = _resolve(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out} exists and is not a folder")
    refuse_file_in_the_way(out)  # e.g. --out FILE/x
    if (out / "trajectories.npz").exists() and not args.force:
        raise CliError(f"{out} already holds a trajectory set (studies may refer to it): choose another --out, "
                       "or pass --force to replace it")
    if args.env is not None:
        return _run_gym(args, out, n, max_steps)
    if args.policy is not None or args.feature_names is not None or args.env_kwargs is not None:
        raise CliError("--policy, --feature-names and --env-kwargs are for a Gymnasium env: give --env")
    if args.sim != "town" and args.town_seed != 0:
        raise CliError(f"--town-seed seeds the procedural town; --sim {args.sim} has a fixed map")
    if args.workers is not None and uses_carla(args):
        raise CliError("--workers rolls drives of the town or Town10HD in parallel; a CARLA server generates in one "
                       "process")
    if uses_carla(args):
        carla = carla_config(args, max_steps=max_steps, camera=False).to_dict()
        cfg = GenerationConfig(n=n, sim="carla", carla=carla, protocol=args.protocol)
    elif args.sim == "town10hd":
        cfg = GenerationConfig(n=n, sim="town10hd", town={"max_steps": max_steps}, protocol=args.protocol)
    else:
        cfg = GenerationConfig(n=n, town={"town_seed": args.town_seed, "max_steps": max_steps},
                               protocol=args.protocol)
    console = Console()
    extra = {"command": "generate", "n": n, "seed": args.seed, "max_steps": max_steps, "preset": args.preset,
             "town_seed": args.town_seed if cfg.sim == "town" else None}
    try:
        with Progress(console=console, transient=True) as bar:
            task = bar.add_task("rolling trajectories", total=n)
            ts, rows = write_set_folder(out, cfg, args.seed, extra, args.png_trajectories,
                                        progress=lambda i, total: bar.update(task, completed=i),
                                        workers=args.workers, chunk=args.chunk)
    except (CarlaError, ImportError) as exc:  # server unreachable or failing, no `carla` client installed
        raise CliError(str(exc)) from exc
    _print_summary(console, rows, f"{n} trajectories -> {out}")
    rate = modular_success_rate(ts)
    console.print(f"modular success rate: {rate:.0%}" if np.isfinite(rate) else "no modular trajectories")
    study = f"runs/study-{out.name}"
    console.print(f"next: a person answers in a web page:  prefnav learn --trajectories {out} --user web "
                  f"--out {study}\n      or a simulated person:        prefnav learn --trajectories {out} "
                  f"--out {study}-sim", highlight=False)
    return 0


def _run_gym(args: argparse.Namespace, out, n: int, max_steps: int) -> int:
    """--env: roll the --policy specs in the env; trajectories.npz, config.json, summary.csv."""
    import json

    from rich.console import Console
    from rich.progress import Progress

    from prefnav.generation import summary_rows  # cv2 (the simulator): off prefnav --help

    refuse_town_flags(args, TOWN_ONLY, tuple(TOWN_ONLY))
    names = None if args.feature_names is None else tuple(v.strip() for v in args.feature_names.split(","))
    try:
        cfg = GymGenerationConfig(env=args.env, n=n, policies=tuple(args.policy or ("random",)),
                                  env_kwargs=env_kwargs(args), max_steps=max_steps, feature_names=names)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    console = Console()
    try:
        with Progress(console=console, transient=True) as bar:
            task = bar.add_task("rolling trajectories", total=n)
            ts = generate_gym_set(cfg, seed=args.seed, progress=lambda i, total: bar.update(task, completed=i))
    except (ValueError, TypeError, ImportError) as exc:  # a bad factory, policy or env; a missing extra
        raise CliError(f"--env {args.env}: {exc}") from exc
    out.mkdir(parents=True, exist_ok=True)
    ts.save(out / "trajectories.npz")
    config = {"command": "generate", "sim": "gym", "n": n, "seed": args.seed, "max_steps": max_steps,
              "generation": cfg.to_dict(), "feature_names": list(ts.feature_names), "fingerprint": ts.fingerprint()}
    atomic_write_bytes(out / "config.json", (json.dumps(config, indent=2) + "\n").encode())
    rows = summary_rows(ts)
    atomic_write_csv(out / "summary.csv", rows)
    _print_summary(console, rows, f"{n} drives in {args.env} -> {out}")
    console.print(f"features: {', '.join(ts.feature_names)}", highlight=False)
    console.print(f"next: a simulated person:  prefnav learn --trajectories {out} --out runs/study-{out.name} "
                  "--true-weights NAME=W,...", highlight=False)
    return 0


def _print_summary(console, rows: list[dict], title: str) -> None:
    """The summary rows as a table: kind, count, each outcome, mean length."""
    from rich.table import Table

    outcomes = [k for k in rows[0] if k not in ("kind", "n", "success_rate", "mean_length")
                and not k.startswith("mean_")]
    table = Table(title=title)
    for col in ("kind", "n", *outcomes, "mean_length"):
        table.add_column(col, justify="right" if col != "kind" else "left")
    for r in rows:
        table.add_row(r["kind"], str(r["n"]), *(str(r[o]) for o in outcomes), f"{r['mean_length']:.0f}")
    console.print(table)
