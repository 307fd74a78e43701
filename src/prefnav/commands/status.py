"""`prefnav status RUN`: a study's progress and, for a study of several people, each participant's answers, pace,
consistency and agreement with the pooled reward, and who is flagged."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from prefnav.errors import CliError

HELP = ("a study's progress and, per participant, answers, pace, fitted β and lapses, agreement with the pooled "
        "reward and flags (read-only; --exclude recomputes the pooled reward without someone)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="RUN", help="a study folder")
    p.add_argument("--exclude", default="", metavar="NAME[,NAME...]",
                   help="the pooled reward without these participants (their answers stay on disk)")
    p.add_argument("--json", action="store_true", help="print the status as JSON (what the researcher's page shows)")
    p.add_argument("--weights", type=Path, metavar="FILE",
                   help="also write the pooled weights.json (without --exclude's participants) to FILE")


def _fmt(v, digits: int = 2) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from prefnav import participants, study_status
    from prefnav.session import PreferenceSession, RunFolderError

    if not (args.run / "config.json").is_file():
        raise CliError(f"{args.run} holds no study (no config.json)")
    try:
        exclude = participants.names_of(args.exclude) if args.exclude else []
        registry = participants.read(args.run)
        session, _ = PreferenceSession.inspect(args.run)
        known = set(registry.names) | set(session.asked_to_names())
        unknown = [n for n in exclude if n not in known]
        if unknown:
            raise ValueError(f"--exclude names {', '.join(unknown)}, not participants of this study "
                             f"({', '.join(sorted(known)) or 'none'})")
        st = study_status.status(session, registry, exclude)
        if args.weights is not None:
            from prefnav import weights_file

            weights_file.write_weights_json(args.weights, session.weights_json(exclude=exclude, registry=registry))
    except (RunFolderError, ValueError, OSError) as exc:
        raise CliError(f"cannot read {args.run}: {exc}") from exc
    if args.json:
        print(json.dumps(st, indent=1))
        return 0
    console = Console() if sys.stdout.isatty() else Console(width=160)  # a file or pipe: the table unwrapped
    left = f"{st['n_answered']} of {st['n_queries']} answers"
    state = f"complete ({st['stopped_because']})" if st["done"] else (
        f"about {st['more_answers']} more to the target" if st["more_answers"] is not None else "in progress")
    print(f"{args.run}: {left}, {state}; expected cosine {st['expected_cosine']:.3f}")
    pooled = ", ".join(f"{n} {m:+.2f}" for n, m in zip(st["pooled"]["names"], st["pooled"]["mean"], strict=True))
    without = f" without {', '.join(st['excluded'])}" if st["excluded"] else ""
    print(f"pooled reward{without} ({st['n_pooled']} answers): {pooled}")
    if st["participants"]:
        t = Table()
        for col in ("participant", "answers", "skips", "median s", "β (90%)", "lapses", "P(shares)", "cos (90%)",
                    "flags"):
            t.add_column(col)
        for r in st["participants"]:
            a = r["agreement"]
            beta = "—" if r["beta"] is None else f"{r['beta']:.2f} ({r['beta_90'][0]:.2f}–{r['beta_90'][1]:.2f})"
            cos = "—" if a["cosine"] is None else f"{a['cosine']:.2f} ({a['cosine_90'][0]:.2f}–{a['cosine_90'][1]:.2f})"
            t.add_row(r["name"] + ("" if r["active"] else " (revoked)") + (" (excluded)" if r["excluded"] else ""),
                      str(r["n_answered"]), str(r["n_skipped"]), _fmt(r["seconds_median"], 1), beta,
                      "—" if r["lapse"] is None else f"{r['lapse']:.0%}", _fmt(a["p_shared"]), cos,
                      ", ".join(r["flags"]) or "—")
        console.print(t)
        style = "bold red" if st["flagged"] else ""
        console.print(f"[{style}]{st['line']}[/]" if style else st["line"], highlight=False)
    return 0
