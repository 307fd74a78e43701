"""`prefnav generate`: roll the town's policies into a query-trajectory set (trajectories.npz, config, summary)."""

from __future__ import annotations

import argparse

HELP = "generate a query-trajectory set in the town (modular, special and random policies)"

PRESETS = {"smoke": {"n": 6, "max_steps": 150}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--n", type=int, default=None, help="number of trajectories (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the policies and start/goal draws")
    parser.add_argument("--town-seed", type=int, default=0, help="seed of the procedural town")
    parser.add_argument("--max-steps", type=int, default=None, help="episode length n (long_time); default 1000")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None, help="smoke: a tiny, quick set")
    parser.add_argument("--png-trajectories", type=int, default=8, help="how many paths to draw in the PNG")


def _resolve(args: argparse.Namespace) -> tuple[int, int]:
    from prefnav.cli import CliError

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
    return n, max_steps


def run(args: argparse.Namespace) -> int:
    import csv
    import json
    from pathlib import Path

    import cv2
    import numpy as np
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from prefnav.cli import CliError
    from prefnav.fsio import atomic_write_bytes
    from prefnav.generation import GenerationConfig, generate_set, modular_success_rate, summary_rows
    from prefnav.sim.render import trajectories_image
    from prefnav.sim.town import build_town

    n, max_steps = _resolve(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out} exists and is not a folder")
    town = {"town_seed": args.town_seed, "max_steps": max_steps}
    cfg = GenerationConfig(n=n, town=town)
    console = Console()
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("rolling trajectories", total=n)
        ts = generate_set(cfg, seed=args.seed, progress=lambda i, total: bar.update(task, completed=i))
    out.mkdir(parents=True, exist_ok=True)
    ts.save(out / "trajectories.npz")
    config = {"command": "generate", "n": n, "seed": args.seed, "town_seed": args.town_seed, "max_steps": max_steps,
              "preset": args.preset, "generation": ts.meta["generation"], "town_config": ts.meta["town_config"],
              "fingerprint": ts.fingerprint()}
    atomic_write_bytes(out / "config.json", (json.dumps(config, indent=2) + "\n").encode())
    rows = summary_rows(ts)
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    from prefnav.sim.env import TownConfig

    town_obj = build_town(TownConfig.from_dict(ts.meta["town_config"]).town_spec)
    picks = list(range(min(args.png_trajectories, ts.n)))
    paths = [ts.states[ts.steps(i), :2] for i in picks]
    starts = [town_obj.spawn[ts.meta["start"][i], :2] for i in picks]
    goals = [town_obj.spawn[ts.meta["goal"][i], :2] for i in picks]
    img = trajectories_image(town_obj, paths, starts, goals)
    cv2.imwrite(str(out / "trajectories.png"), img[:, :, ::-1])

    table = Table(title=f"{n} trajectories -> {out}")
    for col in ("kind", "n", "success", "collision", "long_time", "timeout", "mean_length"):
        table.add_column(col, justify="right" if col != "kind" else "left")
    for r in rows:
        table.add_row(r["kind"], str(r["n"]), str(r["success"]), str(r["collision"]), str(r["long_time"]),
                      str(r["timeout"]), f"{r['mean_length']:.0f}")
    console.print(table)
    rate = modular_success_rate(ts)
    console.print(f"modular success rate: {rate:.0%}" if np.isfinite(rate) else "no modular trajectories")
    return 0
