"""`prefnav export RUN --out FILE`: a study's answers as a table (CSV, or Parquet with pyarrow), one row per record."""

from __future__ import annotations

import argparse
from pathlib import Path

from prefnav.errors import CliError

HELP = "a study's answers as a table: one row per answer, skip, undo, continue and finish (CSV or Parquet)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="RUN", help="a study folder")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="the file to write (replaced atomically), or - for standard output")
    p.add_argument("--format", choices=("csv", "parquet"), default=None,
                   help="default: parquet for a .parquet file, else csv")


def run(args: argparse.Namespace) -> int:
    import sys

    from prefnav.export_file import study_rows, write_export  # JAX (the study's replay): off prefnav --help
    from prefnav.session import RunFolderError

    if not (args.run / "config.json").is_file():
        raise CliError(f"{args.run} holds no study (no config.json)")
    try:
        rows, names = study_rows(args.run)
        fmt = write_export(rows, names, args.out, args.format)
    except (RunFolderError, ValueError, OSError) as exc:
        raise CliError(f"cannot export {args.run}: {exc}") from exc
    if args.out != "-":
        answers = sum(r["kind"] == "answer" and r["stands"] for r in rows)
        print(f"wrote {args.out} ({fmt}): {len(rows)} rows, {answers} answers that stand", file=sys.stderr)
    return 0
