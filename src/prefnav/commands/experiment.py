"""`prefnav experiment`: Tables 3-4 and Fig. 8 — DRLNDT and SAC on learned and hand weights, same seeds."""

from __future__ import annotations

import argparse

from prefnav.commands.simargs import add_sim_arguments

HELP = "the Tables 3-4 experiment: four policies on the same seeds and budget (resumable)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="cpu", choices=("smoke", "cpu", "paper"))
    parser.add_argument("--weights", required=True, help="the learned weights.json (or 'paper')")
    parser.add_argument("--seeds", type=int, default=3, help="number of seeds (0 .. N-1)")
    parser.add_argument("--out", required=True, help="experiment folder (rerun the same command to resume)")
    add_sim_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    from pathlib import Path

    from rich.console import Console
    from rich.progress import Progress

    from prefnav.cli import CliError
    from prefnav.commands.simargs import rl_env_overrides
    from prefnav.rl.experiment import get_preset, run_experiment
    from prefnav.rl.weights_io import load_weights

    if args.seeds < 1:
        raise CliError("--seeds must be >= 1")
    try:
        weights = load_weights(args.weights)
        preset = get_preset(args.preset)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    over = rl_env_overrides(args, dict(preset.town))
    if over:
        if preset.vae is not None:
            raise CliError(f"the {args.preset} preset trains a VAE on frames from the town; on CARLA use --preset cpu "
                           "(camera as a pixel grid) or smoke")
        town = over.pop("town")
        preset = replace(preset, town=town, train=replace(preset.train, **over))
    console = Console()
    with Progress(console=console) as bar:
        task = bar.add_task("steps", total=preset.train.steps)
        tables = run_experiment(preset, weights.array, weights.source, list(range(args.seeds)), Path(args.out),
                                log=lambda s: (console.log(s), bar.reset(task)),
                                progress=lambda n, total: bar.update(task, completed=n))
    for name in ("table3", "table4"):
        console.print(name)
        for row in tables[name]:
            console.print("  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                           for k, v in row.items() if not k.endswith("_std")))
    console.print(f"wrote {args.out}/table3_training.md, table4_evaluation.md, fig8.png")
    return 0
