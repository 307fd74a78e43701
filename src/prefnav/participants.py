"""participants.json: who may answer a study of several people, each with a link token of their own (schema, reader,
writer, invite and revoke).

The file lives in the study's run folder with mode 0600 (only its owner may read it): it holds every participant's
token, so one readable by others is refused as no secret any more (`prefnav invite RUN --new-tokens` makes new
ones). A study whose file names nobody is a study of one person, served at the study's own link (ui.address); once
someone is invited, the study's own token becomes the researcher's (their page at /researcher) and each participant
answers at their own link. Revoking keeps the name and its answers; the link stops working at once, in a running
server too (it reads the file again when it changes).

    {"version": 1, "participants": [{"name": "ana", "token": "…", "invited": 1766570000.0, "revoked": null}]}
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import secrets
import stat
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from prefnav.fsio import atomic_write_bytes
from prefnav.store import RunFolderError

__all__ = ["PARTICIPANTS", "Participant", "Registry", "check_name", "invite", "new_tokens", "read", "revoke"]

PARTICIPANTS = "participants.json"
VERSION = 1
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,31}")
RESERVED = frozenset({"researcher", "person"})  # the study's own link; the participant of a one-person study


class Participant(NamedTuple):
    name: str
    token: str
    invited: float  # time.time() of the invitation (or of its newest token)
    revoked: float | None = None  # when the link was revoked (None: it works)

    @property
    def active(self) -> bool:
        return self.revoked is None


class Registry(NamedTuple):
    """Everyone invited to a study, in the order invited."""

    participants: tuple[Participant, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.participants)

    @property
    def active(self) -> tuple[Participant, ...]:
        return tuple(p for p in self.participants if p.active)

    def by_token(self, token: str) -> Participant | None:
        """The active participant whose token this is (constant-time compare), or None."""
        found = None
        for p in self.active:
            if secrets.compare_digest(p.token.encode(), token.encode()):
                found = p
        return found

    def get(self, name: str) -> Participant | None:
        return next((p for p in self.participants if p.name == name), None)


def check_name(name: Any) -> str:
    """A participant's name as given; ValueError unless it is 1–32 letters, digits, '_', '.' or '-' (starting with a
    letter or digit) and not a reserved one."""
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ValueError(f"a participant's name is 1-32 letters, digits, '_', '.' or '-', starting with a letter or "
                         f"digit; got {name!r}")
    if name in RESERVED:
        raise ValueError(f"{name!r} is reserved ({', '.join(sorted(RESERVED))}): choose another name")
    return name


def _path(run_dir: str | Path) -> Path:
    return Path(run_dir) / PARTICIPANTS


def _from_record(rec: Any, where: str) -> Participant:
    if not isinstance(rec, dict) or set(rec) != {"name", "token", "invited", "revoked"}:
        raise RunFolderError(f"{where}: a participant is a record of name, token, invited and revoked, got {rec!r}")
    try:
        name = check_name(rec["name"])
    except ValueError as exc:
        raise RunFolderError(f"{where}: {exc}") from None
    token, invited, revoked = rec["token"], rec["invited"], rec["revoked"]
    if not isinstance(token, str) or len(token) < 16 or not token.isascii() or not token.isprintable():
        raise RunFolderError(f"{where}: participant {name}'s token is not one prefnav writes")
    for label, v in (("invited", invited), ("revoked", revoked)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0):
            raise RunFolderError(f"{where}: participant {name}'s {label} must be a time, got {v!r}")
    if invited is None:
        raise RunFolderError(f"{where}: participant {name} has no invitation time")
    return Participant(name, token, float(invited), None if revoked is None else float(revoked))


def read(run_dir: str | Path) -> Registry:
    """The study's participants (an empty Registry when it has no participants.json). RunFolderError for a file
    another user may read (its tokens are no secret) or one prefnav did not write."""
    path = _path(run_dir)
    try:
        st = path.stat()
    except FileNotFoundError:
        return Registry()
    except OSError as exc:
        raise RunFolderError(f"{path}: cannot read it: {exc.strerror or exc}") from exc
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO) or st.st_uid != os.getuid():
        raise RunFolderError(f"{path} may be read by others, so its links are no secret any more: run `prefnav "
                             f"invite {Path(run_dir)} --new-tokens` to make new ones (the old links stop working)")
    try:
        obj = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RunFolderError(f"{path} cannot be read: {exc}") from exc
    if not isinstance(obj, dict) or obj.get("version") != VERSION or not isinstance(obj.get("participants"), list):
        raise RunFolderError(f"{path} is not a participants file prefnav {VERSION} writes")
    people = tuple(_from_record(r, str(path)) for r in obj["participants"])
    names = [p.name for p in people]
    if len(set(names)) != len(names):
        raise RunFolderError(f"{path} names a participant twice")
    tokens = [p.token for p in people]
    if len(set(tokens)) != len(tokens):
        raise RunFolderError(f"{path} gives two participants the same token")
    return Registry(people)


def _write(run_dir: str | Path, registry: Registry) -> None:
    obj = {"version": VERSION, "participants": [p._asdict() for p in registry.participants]}
    atomic_write_bytes(_path(run_dir), (json.dumps(obj, indent=1) + "\n").encode(), mode=0o600)


class _Locked:
    """An exclusive flock on the run folder's .participants.lock while the registry is read and rewritten (two
    `prefnav invite` at once must not lose one of the invitations)."""

    def __init__(self, run_dir: str | Path):
        self.path = Path(run_dir) / ".participants.lock"

    def __enter__(self) -> None:
        try:
            self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o600)
        except OSError as exc:
            raise RunFolderError(f"{self.path}: cannot open it: {exc.strerror or exc}") from exc
        fcntl.flock(self.fd, fcntl.LOCK_EX)

    def __exit__(self, *exc: Any) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


def _checked_folder(run_dir: str | Path) -> Path:
    path = Path(run_dir)
    if not (path / "config.json").is_file():
        raise RunFolderError(f"no study at {path} (no config.json): make one with `prefnav learn --user web` first")
    return path


def invite(run_dir: str | Path, names: Iterable[str], *, new_token: bool = False) -> tuple[Participant, ...]:
    """Invite each of `names` (ValueError for a bad or repeated name): a new participant gets a token of their own;
    one already invited keeps theirs (a revoked one is invited again with a new token, as is anyone with
    `new_token`). Returns the named participants as they are now."""
    wanted = [check_name(n) for n in names]
    if len(set(wanted)) != len(wanted):
        raise ValueError(f"a name is given twice: {', '.join(wanted)}")
    path = _checked_folder(run_dir)
    with _Locked(path):
        reg = read(path)
        people = list(reg.participants)
        now = time.time()
        for name in wanted:
            old = reg.get(name)
            fresh = Participant(name, secrets.token_urlsafe(24), now)
            if old is None:
                people.append(fresh)
            elif new_token or not old.active:
                people[people.index(old)] = fresh
        out = Registry(tuple(people))
        if out != reg:
            _write(path, out)
    return tuple(out.get(n) for n in wanted)


def revoke(run_dir: str | Path, name: str) -> Participant:
    """Revoke a participant's link (KeyError if never invited); their answers stay. Revoking twice keeps the first
    time."""
    path = _checked_folder(run_dir)
    with _Locked(path):
        reg = read(path)
        old = reg.get(check_name(name))
        if old is None:
            raise KeyError(f"{name!r} was never invited to {path} (invited: {', '.join(reg.names) or 'nobody'})")
        if not old.active:
            return old
        people = list(reg.participants)
        people[people.index(old)] = new = old._replace(revoked=time.time())
        _write(path, Registry(tuple(people)))
    return new


def new_tokens(run_dir: str | Path) -> tuple[Participant, ...]:
    """A new token for every active participant (the old links stop working), also where the file had become
    readable by others. Returns them."""
    path = _checked_folder(run_dir)
    with _Locked(path):
        p = _path(path)
        if p.exists():
            os.chmod(p, 0o600)
        reg = read(path)
        now = time.time()
        people = [q._replace(token=secrets.token_urlsafe(24), invited=now) if q.active else q
                  for q in reg.participants]
        _write(path, Registry(tuple(people)))
    return tuple(q for q in people if q.active)


def link(base_url: str, participant: Participant) -> str:
    """A participant's own address: the server's base address with their token."""
    return base_url.split("?", 1)[0] + f"?token={participant.token}"


def names_of(text: str | Sequence[str]) -> list[str]:
    """NAME[,NAME...] (as --participants gives them) as a list; ValueError for a bad one."""
    parts = text.split(",") if isinstance(text, str) else list(text)
    return [check_name(p.strip()) for p in parts if p.strip()]
