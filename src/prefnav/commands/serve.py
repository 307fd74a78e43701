"""`prefnav serve --session RUN_DIR`: serve a study's queries to a person in a local web page."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from prefnav.commands.common import (
    add_participants_argument,
    add_web_arguments,
    invited,
    print_links,
    print_next,
    print_verdict,
    say_dropped,
)
from prefnav.errors import CliError
from prefnav.ui.serving import check_allowed_hosts, check_port, serve_study

HELP = (
    "serve a study's queries to a person in a web page (resumes the run folder; answers are saved as given; "
    "weights.json is written when the study is complete and rewritten after an undo; serves until the person "
    "presses Finish on the page, or Ctrl-C)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--session",
        required=True,
        metavar="RUN_DIR",
        help="run folder of the study (made by `prefnav learn`), resumed where it stopped",
    )
    add_participants_argument(parser)
    add_web_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from prefnav.session import PreferenceSession, RunFolderError  # JAX: off prefnav --help

    check_port(args.port)
    check_allowed_hosts(args.allowed_host)
    run_dir = Path(args.session)
    if not run_dir.is_dir():
        raise CliError(f"no run folder at {run_dir}; create one with `prefnav learn --user web` first")
    try:
        session = PreferenceSession.open(run_dir)
    except RunFolderError as exc:
        raise CliError(str(exc)) from exc
    try:
        registry = invited(run_dir, args.participants)
    except CliError:
        session.close()
        raise
    say_dropped(session, run_dir, lambda line: print(line, file=sys.stderr))
    server = serve_study(session, args.host, args.port, run_dir, new_token=args.new_token,
                         allowed_hosts=args.allowed_host, say=lambda line: print(line, file=sys.stderr))
    print(f"prefnav serve: {run_dir} ({_state(session)})")
    several = bool(registry.participants)
    if several:
        print_links(server, run_dir, registry)
    else:
        print(f"Open this address to answer the queries:\n  {server.url}", flush=True)
        print("The page says when the answers suffice; press Finish there (or Ctrl-C here) to stop serving.",
              flush=True)
    try:
        server.wait(until_closed=not several)
    except KeyboardInterrupt:
        print(f"interrupted: {session.n_answered} answers are saved in {run_dir}; resume with\n"
              f"  prefnav serve --session {run_dir}", file=sys.stderr)
        raise
    console = Console()
    if session.done:
        print(f"study complete; weights written to {run_dir / 'weights.json'}")
        print_verdict(console, session)
    print_next(console, run_dir, session)
    return 0


def _state(session) -> str:
    """How far the study is, e.g. "2 of 40 answered" or "complete"."""
    limit = (f"up to {session.n_queries}, stopping at expected cosine {session.config.stop_at}"
             if session.config.stop_at is not None else str(session.n_queries))
    return "complete" if session.done else f"{session.n_answered} of {limit} answered"
