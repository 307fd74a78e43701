"""`prefnav check RUN`: verify a study folder (logs, ids, checkpoints, weights.json) or a training folder (config,
reward weights, the checkpoint latest.json points to, metrics and final.json) and, with --repair, fix only what is
safe (a torn tail, stale temporaries, unreadable study checkpoints, a stale weights.json); an answer is never
deleted.

Exit codes: 0 clean, 1 problems found (after --repair: problems left), 2 unreadable (not a study, or a log that
cannot be replayed: that needs a person's decision, not a repair).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "verify a study or training folder; --repair fixes only what is safe"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="RUN", help="a study's or a training run's folder")
    p.add_argument("--repair", action="store_true",
                   help="drop a torn final line, remove stale temporary files and unreadable checkpoints, rewrite a "
                        "weights.json that does not match the answers; never deletes an answer")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from prefnav.folder_check import check_folder  # JAX (the study's belief): off prefnav --help

    console = Console(highlight=False, soft_wrap=True)
    result = check_folder(args.run, args.repair)
    if result.unreadable is not None:
        console.print(f"[bold red]unreadable[/]: {result.unreadable}")
        return 2
    for line in result.repaired:
        console.print(f"  repaired: {line}")
    console.print(f"[bold]{args.run}[/] ({result.what}): " + "; ".join(result.facts))
    for line in result.found:
        console.print(f"  [yellow]problem[/]: {line}")
    if not result.found:
        console.print("  [green]clean[/]: every log parses, ids and sequence numbers fit, checkpoints are readable, "
                      "the results match the logs")
    return result.code
