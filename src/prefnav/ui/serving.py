"""Serving a study's page for the commands: the port's range, the non-loopback warning, "cannot listen on …"."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from prefnav.errors import UsageError
from prefnav.ui import LOOPBACK_NAMES

NOT_LOOPBACK_WARNING = ("warning: binding {host}: anyone who can reach this address and has the link can answer; the "
                        "token in the link is the only protection")


def check_port(port: int | None) -> None:
    """UsageError unless the port is None (the study's last, or any free one) or in 0..65535."""
    if port is not None and not 0 <= port <= 65535:
        raise UsageError(f"--port must be in 0..65535, got {port}")


def serve_study(session, host: str, port: int | None, run_dir: Path, *, new_token: bool = False,
                say: Callable[[str], None] = lambda line: None):
    """Serve the study's page at its kept address (ui.address.start_study_server) and return the RunningServer.

    `say` gets the warning for a host other than this machine's loopback and the note when the port the study was
    served on before is taken. UsageError for a port out of range, or "cannot listen on HOST:PORT: …". The web
    stack is imported here, when a study is served, not by the commands that import this module.
    """
    from prefnav.ui.address import start_study_server  # fastapi (address -> app): off prefnav --help

    check_port(port)
    if host not in LOOPBACK_NAMES:
        say(NOT_LOOPBACK_WARNING.format(host=host))
    try:
        server, note = start_study_server(session, host, port, Path(run_dir), new_token=new_token)
    except OSError as exc:
        raise UsageError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
    if note:
        say(note)
    return server
