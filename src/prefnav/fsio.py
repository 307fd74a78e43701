"""Durable file writes: atomic replace (temp + fsync + rename) and fsynced JSONL appends."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes, mode: int | None = None) -> None:
    """Write to a temp file beside `path`, fsync, rename over it, fsync the folder. `mode` (e.g. 0o600): the file's
    permissions from its creation on, never wider for a moment."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        if mode is not None:
            tmp.unlink(missing_ok=True)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
            os.fchmod(fd, mode)  # the umask narrowed it at most; make it exactly `mode`
            os.close(fd)
        with open(tmp, "r+b" if mode is not None else "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a failed write (disk full, a kill's KeyboardInterrupt) leaves no temporary
        raise
    _fsync_dir(path.parent)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(Path(path), (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def atomic_write_csv(path: Path, rows: Sequence[Mapping[str, Any]], fieldnames: Sequence[str] | None = None, *,
                     lineterminator: str = "\r\n", extrasaction: str = "raise") -> None:
    """Rows as a CSV with a header (columns: `fieldnames`, else the first row's keys), written atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fieldnames if fieldnames is not None else rows[0]),
                       lineterminator=lineterminator, extrasaction=extrasaction)
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(Path(path), buf.getvalue().encode())


def _complete_length(fd: int, size: int, chunk: int = 65536) -> int:
    """The length of the file up to the end of its last complete line (size when it ends in a newline or is empty):
    what lies past it is a torn final line (a crash mid-append, never acknowledged)."""
    if size == 0 or os.pread(fd, 1, size - 1) == b"\n":
        return size  # the usual case: one byte read
    end = size
    while end > 0:
        start = max(0, end - chunk)
        nl = os.pread(fd, end - start, start).rfind(b"\n")
        if nl >= 0:
            return start + nl + 1
        end = start
    return 0


def append_jsonl(path: Path, record: dict[str, Any]) -> None:
    """Append one JSON line and fsync before returning (the record is on disk when this returns). A torn final line
    (a crash mid-append, never acknowledged) is cut first, so the record starts on a fresh line and never fuses with
    it into a corrupt one. A failed append (a full disk) is rolled back to the file's previous complete length and
    re-raised: an error means "not recorded". Unbuffered: no byte of a failed line is left in a buffer to be written
    later."""
    path = Path(path)
    data = (json.dumps(record, sort_keys=True) + "\n").encode()
    fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        on_disk = os.fstat(fd).st_size
        size = _complete_length(fd, on_disk)
        if on_disk > size:
            os.ftruncate(fd, size)  # O_APPEND: the write below lands at the new end
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        except BaseException:
            try:
                os.ftruncate(fd, size)
            except OSError:
                pass  # the torn line is never acknowledged: the next open drops it
            raise
    finally:
        os.close(fd)


def read_jsonl(path: Path) -> tuple[list[dict[str, Any]], int]:
    """Read complete JSON lines. Returns (records, good_bytes): the length of the file up to the end of the last
    complete line. A torn final line (a crash mid-append, never acknowledged) is left out; a bad line before the
    end raises ValueError (real corruption)."""
    path = Path(path)
    if not path.exists():
        return [], 0
    raw = path.read_bytes()
    records: list[dict[str, Any]] = []
    pos = 0
    lineno = 0
    while pos < len(raw):
        nl = raw.find(b"\n", pos)
        lineno += 1
        if nl < 0:  # no newline: a torn final write
            break
        line = raw[pos:nl]
        if line.strip():
            try:
                rec = json.loads(line)
            except ValueError as exc:
                raise ValueError(f"{path}: corrupt line {lineno}: {exc}") from exc
            if not isinstance(rec, dict):
                raise ValueError(f"{path}: corrupt line {lineno}: not a JSON object")
            records.append(rec)
        pos = nl + 1
    return records, pos


def drop_torn_tail(path: Path, good_bytes: int) -> bool:
    """Cut an unacknowledged torn final line so that the next append starts on a fresh line."""
    path = Path(path)
    if path.exists() and path.stat().st_size > good_bytes:
        os.truncate(path, good_bytes)
        return True
    return False
