"""`prefnav select`: choose a finished training run's model on validation episodes (its kept snapshots, its
periodic best and its final model) and install it as the run's best_model.zip."""

from __future__ import annotations

import argparse

from prefnav.errors import CliError

HELP = "choose a finished run's best_model.zip on fresh validation episodes (rl.select)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, help="a finished `prefnav train` run folder")
    parser.add_argument("--episodes", type=int, help="validation episodes (default: the run's select_episodes, "
                        "else 50)")
    parser.add_argument("--seed", type=int, help="validation episode k starts from reset(seed=seed + k) "
                        "(default: the run's select_seed, 20,000)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    folder = Path(args.run)
    if not (folder / "final.json").is_file() or not (folder / "final_model.zip").is_file():
        raise CliError(f"--run {folder}: not a finished training run (no final.json and final_model.zip)")

    from prefnav.rl.run_folder import read_run  # torch, SB3: off prefnav --help
    from prefnav.rl.select import final_step, select_model, selection_lines

    try:
        ev = read_run(folder).config.eval
        last_step = final_step(folder)
    except (ValueError, KeyError, TypeError) as exc:
        raise CliError(f"{folder}: not a readable training run ({exc})") from exc
    episodes = args.episodes if args.episodes is not None else (ev.select_episodes or 50)
    seed = args.seed if args.seed is not None else ev.select_seed
    if episodes < 1:
        raise CliError("need --episodes >= 1")
    try:
        record = select_model(folder, episodes, seed, last_step)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    print(f"{len(record['candidates'])} candidates on {episodes} validation episodes (seeds {seed} + k):")
    print("\n".join(selection_lines(record)))
    print(f"best_model.zip is now {record['chosen']} (step {record['step']:,}); wrote {folder / 'selection.csv'}")
    return 0
