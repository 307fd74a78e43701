"""A study's page address, kept in its run folder so that it stays the same across `serve` restarts: the port in
serve.json, the token in a file only its owner can read (.token, mode 0600)."""

from __future__ import annotations

import json
import os
import secrets
import stat
from pathlib import Path

from prefnav.fsio import atomic_write_bytes, atomic_write_json
from prefnav.ui.app import start_server

ADDRESS = "serve.json"
TOKEN = ".token"


def load_port(run_dir: Path) -> int | None:
    """The port this study was last served on, or None (never served, or the file is unreadable)."""
    try:
        port = json.loads((Path(run_dir) / ADDRESS).read_text()).get("port")
    except (OSError, ValueError, AttributeError):
        return None
    return port if isinstance(port, int) and not isinstance(port, bool) and 0 < port <= 65535 else None


def save_port(run_dir: Path, host: str, port: int) -> None:
    atomic_write_json(Path(run_dir) / ADDRESS, {"host": host, "port": int(port)})


def load_or_make_token(run_dir: Path, new: bool = False) -> str:
    """The study's token: the saved one (a file readable by others is replaced: it is no secret any more), or a new one
    written with mode 0600; `new` always makes a new one (the old address stops working)."""
    path = Path(run_dir) / TOKEN
    if not new:
        try:
            st = path.stat()
            token = path.read_text().strip()
            if token and not st.st_mode & (stat.S_IRWXG | stat.S_IRWXO) and st.st_uid == os.getuid():
                return token
        except (OSError, UnicodeDecodeError):
            pass
    token = secrets.token_urlsafe(16)
    atomic_write_bytes(path, (token + "\n").encode(), mode=0o600)
    return token


def start_study_server(session, host: str, port: int | None, run_dir: Path, new_token: bool = False,
                       allowed_hosts: tuple[str, ...] = ()):
    """Serve a study at its kept address: the saved token (or a new one) and the saved port when port is None
    (any free port when it was never served or the saved one is taken); `allowed_hosts`: Host names accepted
    besides this machine's. Returns (RunningServer, note or None)."""

    token = load_or_make_token(run_dir, new=new_token)
    note = None
    saved = load_port(run_dir) if port is None else None
    if saved is not None:
        try:
            server = start_server(session, host, saved, token=token, run_dir=run_dir, allowed_hosts=allowed_hosts)
        except OSError as exc:
            note = f"port {saved}, where this study was served before, is taken ({exc}): serving on another port"
        else:
            save_port(run_dir, host, server.port)
            return server, None
    server = start_server(session, host, 0 if port is None else port, token=token, run_dir=run_dir,
                          allowed_hosts=allowed_hosts)
    save_port(run_dir, host, server.port)
    return server, note
