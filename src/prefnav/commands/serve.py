"""`prefnav serve --session RUN_DIR`: serve a study's queries to a person in a local web page."""

from __future__ import annotations

import argparse
import sys

from prefnav.ui import LOOPBACK_NAMES

HELP = (
    "serve a study's queries to a person in a web page (resumes the run folder; answers are saved as given)"
)

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--session",
        required=True,
        metavar="RUN_DIR",
        help="run folder of the study (made by `prefnav learn`), resumed where it stopped",
    )
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)"
    )
    parser.add_argument("--port", type=int, default=0, help="port (default 0: any free port)")
    parser.add_argument(
        "--keep-open",
        action="store_true",
        help="keep serving after the last answer (default: stop once weights.json is written)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from prefnav.cli import CliError

    if not 0 <= args.port <= 65535:
        raise CliError(f"--port must be in 0..65535, got {args.port}")
    run_dir = Path(args.session)
    if not run_dir.is_dir():
        raise CliError(f"no run folder at {run_dir}; create one with `prefnav learn --user web` first")

    from prefnav.session import PreferenceSession, RunFolderError
    from prefnav.ui.app import start_server

    try:
        session = PreferenceSession.open(run_dir)
    except RunFolderError as exc:
        raise CliError(str(exc)) from exc
    if args.host not in LOOPBACK_NAMES:
        print(
            f"warning: binding {args.host}: anyone who can reach this address and has the link can answer; "
            "the token in the link is the only protection",
            file=sys.stderr,
        )
    try:
        server = start_server(session, args.host, args.port, run_dir=run_dir)
    except OSError as exc:
        raise CliError(f"cannot listen on {args.host}:{args.port}: {exc.strerror or exc}") from exc
    already_done = session.done
    limit = (f"up to {session.n_queries}, stopping at expected cosine {session.config.stop_at}"
             if session.config.stop_at is not None else str(session.n_queries))
    state = "complete" if already_done else f"{session.n_answered} of {limit} answered"
    print(f"prefnav serve: {run_dir} ({state})")
    print(f"Open this address to answer the queries:\n  {server.url}", flush=True)
    if already_done:
        print("the study is already complete: showing its weights until Ctrl-C", flush=True)
    server.wait(until_done=not (args.keep_open or already_done))
    if session.done:
        print(f"study complete; weights written to {run_dir / 'weights.json'}")
        from rich.console import Console

        from prefnav.commands.learn import print_verdict

        print_verdict(Console(), session)
    return 0
