"""`prefnav demo`: the main job on the embedded town (prefnav.demo.run_demo) under progress bars, resumable."""

from __future__ import annotations

import argparse
from pathlib import Path

from prefnav.commands.common import Bars, log_to, print_verdict
from prefnav.commands.simargs import add_sim_arguments, carla_flags
from prefnav.demo_config import PRESETS, DemoConfig
from prefnav.errors import CliError

HELP = "the main job: generate trajectories, learn weights (MI + NUTS), train SAC, evaluate, write report.md"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, help="run folder (default runs/demo-TIMESTAMP); an existing one resumes")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS), help="sizes of the four stages")
    p.add_argument("--seed", type=int, default=0, help="seed of every stage")
    p.add_argument("--train-steps", type=int, help="override the SAC training budget (env steps)")
    p.add_argument("--true-weights", default="navigator",
                   help="the simulated person's w* (see `prefnav learn --help`); default navigator: a person who "
                        "wants to arrive (the paper's Table 2 weights reward a timeout: SAC learns to stand still)")
    p.add_argument("--protocol", default="designed", choices=["designed", "paper"],
                   help="query pool (see `prefnav generate --help`)")
    p.add_argument("--stop-at", type=float, default=None, metavar="COS",
                   help="stop the study once the expected cosine reaches COS (default: the preset's 0.95)")
    p.add_argument("--max-queries", type=int, default=None, help="the study's budget (default: the preset's)")
    p.add_argument("--rounds", type=int, default=0,
                   help="closed-loop rounds after the study (see `prefnav loop`): each trains a policy on the reward "
                        "so far and adds its drives to the pool for more answers; the pool is then generated in the "
                        "training task's town, and SAC trains on the last round's reward (default: 0, none)")
    p.add_argument("--backend", choices=("sb3", "sbx"), default=None,
                   help="SAC's training backend (default sbx: JAX, about twice the env steps per CPU-second of sb3, "
                        "see `prefnav bench rl`; a resumed training stage keeps its own)")
    add_sim_arguments(p)


def config_from_args(args: argparse.Namespace):
    """The DemoConfig of the flags (CliError for a bad combination)."""
    try:
        return DemoConfig(preset=args.preset, seed=args.seed, true_weights=args.true_weights, protocol=args.protocol,
                          stop_at=args.stop_at, max_queries=args.max_queries, train_steps=args.train_steps,
                          rounds=args.rounds, backend=args.backend, sim=args.sim, carla=carla_flags(args))
    except ValueError as exc:
        raise CliError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    import time

    from rich.console import Console

    from prefnav.demo import DemoHooks, run_demo  # the pipeline (JAX, torch, cv2): off prefnav --help

    config = config_from_args(args)
    out: Path = args.out or Path("runs") / time.strftime("demo-%Y%m%d-%H%M%S")
    console = Console(stderr=True)

    with Bars(console) as bars:
        def rule(title: str, done: bool) -> None:
            bars.clear()
            console.rule(f"[bold]{title}" + (" (done, skipped)" if done else ""))

        result = run_demo(out, config, DemoHooks(stage=rule, log=log_to(console), progress=bars,
                                                 studied=lambda session: print_verdict(console, session)))
    console.print(f"[bold green]report:[/] {result.report}")
    return 0
