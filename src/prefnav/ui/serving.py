"""Serving a study's page for the commands: the port's range, the non-loopback warning, "cannot listen on …"."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from prefnav.errors import UsageError
from prefnav.ui import LOOPBACK_NAMES

NOT_LOOPBACK_WARNING = ("warning: binding {host}: anyone who can reach this address and has the link can answer; the "
                        "token in the link is the only protection (a request must name this machine as its Host, "
                        "or a name given with --allowed-host)")


def check_port(port: int | None) -> None:
    """UsageError unless the port is None (the study's last, or any free one) or in 0..65535."""
    if port is not None and not 0 <= port <= 65535:
        raise UsageError(f"--port must be in 0..65535, got {port}")


def check_host(host: str, port: int | None = None) -> None:
    """UsageError "cannot listen on HOST:PORT: …" unless a socket can bind host (and port, when given; else any free
    one) now: a name that does not resolve or an address not of this machine is refused before a command makes
    anything (the socket is closed at once; serving binds it again)."""
    import socket

    check_port(port)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((host, port or 0))
    except (OSError, OverflowError, UnicodeError) as exc:
        where = host if port is None else f"{host}:{port}"
        raise UsageError(f"cannot listen on {where}: {getattr(exc, 'strerror', None) or exc}") from None


def check_allowed_hosts(names) -> tuple[str, ...]:
    """The --allowed-host names, lower case (an IPv6 address without its brackets); UsageError for one that is no
    host name or address (empty, with a port, a scheme, a path or spaces)."""
    out = []
    for name in names or ():
        n = str(name).strip().lower()
        bare = n[1:-1] if n.startswith("[") and n.endswith("]") else n
        if not bare or n.count(":") == 1 or any(c in bare for c in "/@[]# \t,?") or not bare.isprintable():
            raise UsageError(f"--allowed-host {name!r}: give a host name or address as a Host header names it, "
                             "without a port (e.g. --allowed-host study.example.org)")
        out.append(bare.rstrip("."))
    return tuple(out)


def serve_study(session, host: str, port: int | None, run_dir: Path, *, new_token: bool = False,
                allowed_hosts=(), say: Callable[[str], None] = lambda line: None):
    """Serve the study's page at its kept address (ui.address.start_study_server) and return the RunningServer.

    `say` gets the warning for a host other than this machine's loopback and the note when the port the study was
    served on before is taken; `allowed_hosts` (--allowed-host): Host names accepted besides this machine's own.
    UsageError for a port out of range, a bad allowed host, or "cannot listen on HOST:PORT: …". The web stack is
    imported here, when a study is served, not by the commands that import this module.
    """
    from prefnav.ui.address import start_study_server  # fastapi (address -> app): off prefnav --help

    check_port(port)
    allowed_hosts = check_allowed_hosts(allowed_hosts)
    if host not in LOOPBACK_NAMES:
        say(NOT_LOOPBACK_WARNING.format(host=host))
    try:
        server, note = start_study_server(session, host, port, Path(run_dir), new_token=new_token,
                                          allowed_hosts=allowed_hosts)
    except OSError as exc:
        raise UsageError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
    if note:
        say(note)
    return server
