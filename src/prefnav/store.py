"""Run folders of a preference study: config.json, trajectories.npz, queries.jsonl and answers.jsonl (appended,
fsynced, never rewritten), and atomic belief checkpoints (one per answer count, tagged with the answer history)."""

from __future__ import annotations

import errno
import fcntl
import hashlib
import io
import json
import logging
import os
import threading
import zipfile
import zlib
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from prefnav.errors import RunFolderError  # raised here; store's name for it too
from prefnav.fsio import append_jsonl, atomic_write_bytes, atomic_write_json, drop_torn_tail, read_jsonl
from prefnav.learning.types import BeliefState, Diagnostics, people_of
from prefnav.trajectory import TrajectorySet

CONFIG = "config.json"
TRAJECTORIES = "trajectories.npz"
QUERIES = "queries.jsonl"
ANSWERS = "answers.jsonl"
CHECKPOINTS = "checkpoints"
WEIGHTS = "weights.json"
METRICS = "metrics.csv"
STUDY = "study.json"
POOL = "pool.jsonl"  # the drives added to a study's pool after it began, one record per growth
POOL_DIR = "pool"  # their trajectory sets, pool/round-NNN.npz
LOCK = ".lock"
# Any of these in a folder means it holds (part of) a study: a fresh study is never written into it.
STUDY_FILES = (CONFIG, TRAJECTORIES, QUERIES, ANSWERS, CHECKPOINTS, WEIGHTS, STUDY, POOL, POOL_DIR)

log = logging.getLogger(__name__)


def history_tag(answers: list[tuple[int, int]]) -> str:
    """A hash of the (query id, answer) history, to tell whether a checkpoint belongs to it."""
    return hashlib.sha256(json.dumps(answers).encode()).hexdigest()[:16]


# The writer locks this process holds: (st_dev, st_ino) of a study folder → [fd, holders]. The lock is an flock on
# the folder itself (an O_DIRECTORY fd), not on a file in it that another process could delete or replace; the
# folder's inode moves with it, so a lock taken in a study's temporary folder still holds after the rename.
_LOCKS: dict[tuple[int, int], list[int]] = {}
_LOCKS_GUARD = threading.Lock()


def _lock_holder(path: Path) -> str:
    """The PID the holder noted in path/.lock ("?" when it is gone or unreadable): for the message only."""
    try:
        with open(Path(path) / LOCK, "rb") as f:
            return f.read(32).decode(errors="replace").strip() or "?"
    except OSError:
        return "?"


def lock_folder(path: Path) -> tuple[int, int]:
    """Take the writer lock of a study folder: an exclusive flock on the folder itself, held by this process until
    every holder released it (or the process ends: the OS drops it, so a killed writer never blocks the next). The
    holder notes its PID in path/.lock for another process's refusal, a RunFolderError that names it; deleting that
    file takes nothing away. Re-entrant within a process."""
    try:
        fd = os.open(Path(path), os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        raise RunFolderError(f"{path}: cannot open its lock file: {exc.strerror or exc}") from exc
    st = os.fstat(fd)
    key = (st.st_dev, st.st_ino)
    with _LOCKS_GUARD:
        if key in _LOCKS:
            os.close(fd)
            _LOCKS[key][1] += 1
            return key
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise RunFolderError(f"{path} is being written by another process (PID {_lock_holder(path)}): a "
                                     "study has one writer at a time; stop that `prefnav serve` / `learn` first"
                                     ) from None
            raise RunFolderError(f"{path}: cannot lock it: {exc.strerror or exc}") from exc
        try:
            note = os.open(Path(path) / LOCK, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
            try:
                os.write(note, f"{os.getpid()}\n".encode())
            finally:
                os.close(note)
        except OSError as exc:
            os.close(fd)  # gives the flock back
            raise RunFolderError(f"{path}: cannot open its lock file: {exc.strerror or exc}") from exc
        _LOCKS[key] = [fd, 1]
    return key


def unlock_folder(key: tuple[int, int]) -> None:
    """Give back one hold of a lock taken by lock_folder; the last one closes it (the PID note in .lock stays)."""
    with _LOCKS_GUARD:
        entry = _LOCKS.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] <= 0:
            del _LOCKS[key]
            os.close(entry[0])


class StudyStore(Protocol):
    """Where a study keeps its records and checkpoints: a StudyFolder (files) or a MemoryFolder (in memory)."""

    path: Path | None  # the run folder (None in memory)

    def exists(self) -> bool: ...

    def study_files(self) -> list[str]: ...

    def read_config(self) -> dict[str, Any]: ...

    def write_config(self, cfg: dict[str, Any]) -> None: ...

    def events(self, name: str) -> tuple[list[dict[str, Any]], int]: ...

    def drop_torn_tail(self, name: str, good_bytes: int) -> bool: ...

    def append(self, name: str, record: dict[str, Any]) -> None: ...

    def write_pool_set(self, name: str, trajset: TrajectorySet) -> None: ...

    def read_pool_set(self, name: str) -> TrajectorySet: ...

    def save_belief(self, state: BeliefState, tag: str) -> bool: ...

    def load_belief(self, n: int, tag: str, like: BeliefState | None = None) -> BeliefState | None: ...


class StudyFolder:
    def __init__(self, path: str | Path):
        self.path = Path(path)

    def exists(self) -> bool:
        return (self.path / CONFIG).is_file()

    def study_files(self) -> list[str]:
        """The study files this folder holds (any of them: it is, or was being made into, a study)."""
        return [name for name in STUDY_FILES if (self.path / name).exists()]

    def read_config(self) -> dict[str, Any]:
        p = self.path / CONFIG
        if not p.is_file():
            raise RunFolderError(f"{self.path} is not a prefnav run folder (no {CONFIG})")
        try:
            cfg = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RunFolderError(f"{p} is corrupt: {exc}") from exc
        if not isinstance(cfg, dict):
            raise RunFolderError(f"{p} is corrupt: not a JSON object")
        return cfg

    def write_config(self, cfg: dict[str, Any]) -> None:
        atomic_write_json(self.path / CONFIG, cfg)

    def events(self, name: str) -> tuple[list[dict[str, Any]], int]:
        """(records, good_bytes) of a JSONL log; a corrupt line before the end is a RunFolderError."""
        try:
            return read_jsonl(self.path / name)
        except ValueError as exc:
            raise RunFolderError(str(exc)) from exc

    def drop_torn_tail(self, name: str, good_bytes: int) -> bool:
        return drop_torn_tail(self.path / name, good_bytes)

    def append(self, name: str, record: dict[str, Any]) -> None:
        append_jsonl(self.path / name, record)

    def write_pool_set(self, name: str, trajset: TrajectorySet) -> None:
        """A grown pool's added drives (atomic; a file that no pool record names yet is never read)."""
        trajset.save(self.path / POOL_DIR / name)

    def read_pool_set(self, name: str) -> TrajectorySet:
        return TrajectorySet.load(self.path / POOL_DIR / name)

    # ------------------------------------------------------------ checkpoints
    def _ckpt(self, n: int) -> Path:
        return self.path / CHECKPOINTS / f"belief-{n:05d}.npz"

    def save_belief(self, state: BeliefState, tag: str) -> bool:
        """Write a checkpoint, best-effort: it only saves recomputation, so a failed write (disk full, checkpoints/
        not a folder) is logged and leaves no temporary file. True when written."""
        buf = io.BytesIO()
        # the inferred person model's per-sample β and ε ((M,), or (M, P) for several people), after the fixed model's
        # arrays (whose files stay as they were)
        person = {k: v for k, v in (("betas", state.betas), ("lapses", state.lapses)) if v is not None}
        np.savez(buf, samples=state.samples, z=state.z, positions=state.positions,
                 step_size=np.float64(state.step_size), inv_mass=state.inv_mass, n_data=np.int64(state.n_data),
                 diagnostics=np.frombuffer(json.dumps(state.diagnostics._asdict()).encode(), np.uint8),
                 tag=np.frombuffer(tag.encode(), np.uint8), **person)
        try:
            atomic_write_bytes(self._ckpt(state.n_data), buf.getvalue())
        except OSError as exc:
            log.warning("%s: belief checkpoint %d not written (%s); it will be recomputed from the logs",
                        self.path, state.n_data, exc.strerror or exc)
            return False
        return True

    def load_belief(self, n: int, tag: str, like: BeliefState | None = None) -> BeliefState | None:
        """The checkpoint after n answers if it exists, is readable, belongs to this history and (given `like`, a
        belief of this study) has its arrays' shapes (belief_misfit); else None."""
        p = self._ckpt(n)
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                if z["tag"].tobytes().decode() != tag:
                    return None
            state, _ = read_belief(p)
        except NPZ_ERRORS as exc:
            log.warning("%s: checkpoint %s is unreadable (%s); recomputing it from the logs", self.path, p.name,
                        exc)
            return None  # a torn or foreign checkpoint is recomputed, not trusted
        misfit = belief_misfit(state, n, like) if like is not None else None
        if misfit is not None:
            log.warning("%s: checkpoint %s does not fit this study (%s); recomputing it from the logs", self.path,
                        p.name, misfit)
            return None
        return state


# what reading a damaged .npz may raise (a torn or bit-flipped zip, a bad header or compression method)
NPZ_ERRORS = (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError)


def read_belief(path: Path) -> tuple[BeliefState, str]:
    """A checkpoint file's belief and tag; one of NPZ_ERRORS when it cannot be read."""
    with np.load(path, allow_pickle=False) as z:
        tag = z["tag"].tobytes().decode()
        diag = Diagnostics(**json.loads(z["diagnostics"].tobytes().decode()))
        return BeliefState(samples=z["samples"], z=z["z"], positions=z["positions"],
                           step_size=float(z["step_size"]), inv_mass=z["inv_mass"],
                           diagnostics=diag, n_data=int(z["n_data"]),
                           betas=z["betas"] if "betas" in z.files else None,
                           lapses=z["lapses"] if "lapses" in z.files else None), tag


def belief_misfit(state: BeliefState, n: int, like: BeliefState) -> str | None:
    """Why a checkpoint's belief (after n answers) is not one of the study whose belief `like` is (its prior): an
    array of another shape or not of finite numbers, a person model's arrays it lacks or has, or another n; None
    when it fits. A belief of the inferred person model may hold another number of people than `like` (P ≥ 2 people
    who answered): then its arrays must have like's shapes with 2P person coordinates, betas and lapses (M, P)."""
    if state.n_data != n:
        return f"it holds the belief after {state.n_data} answers, not {n}"
    shapes = _people_shapes(like, people_of(state)) if state.betas is not None and like.betas is not None else {}
    for name in ("samples", "z", "positions", "inv_mass", "betas", "lapses"):
        got, want = getattr(state, name), getattr(like, name)
        if (got is None) != (want is None):
            return f"{name} is {'missing' if got is None else 'there'}, which does not fit this study's person model"
        if want is None:
            continue
        shape = shapes.get(name, np.shape(want))
        if np.shape(got) != shape:
            return f"{name} has shape {np.shape(got)}, this study's is {shape}"
        if got.dtype.kind != "f" or not np.all(np.isfinite(got)):
            return f"{name} is not an array of finite numbers"
    if not np.isfinite(state.step_size):
        return "its step size is not a finite number"
    return None


def _people_shapes(like: BeliefState, n_people: int) -> dict[str, tuple[int, ...]]:
    """The shapes of an inferred-model belief of n_people people in the study whose belief `like` is: like's own
    when it has as many people; else its draws and chains with d + 2·n_people coordinates (none when `like`'s do not
    tell d)."""
    if n_people == people_of(like):
        return {}
    m, d = np.shape(like.samples)
    if np.shape(like.z)[1] != d + 2 * people_of(like):  # (u, log β_p, logit ε_p): 2 coordinates per person
        return {}
    dim = d + 2 * n_people
    per = (m,) if n_people == 1 else (m, n_people)
    return {"z": (m, dim), "positions": (np.shape(like.positions)[0], dim), "inv_mass": (dim, dim), "betas": per,
            "lapses": per}


class MemoryFolder:
    """The store of a study kept in memory (notebooks, tests, studies inside a larger program): the same records
    and checkpoints as a StudyFolder, no files, no fsync, nothing left when the process ends. `path` is None."""

    path = None

    def __init__(self) -> None:
        self._config: dict[str, Any] | None = None
        self._logs: dict[str, list[dict[str, Any]]] = {}
        self._beliefs: dict[int, tuple[str, BeliefState]] = {}
        self._pool: dict[str, TrajectorySet] = {}

    def exists(self) -> bool:
        return self._config is not None

    def study_files(self) -> list[str]:
        return [CONFIG] if self._config is not None else []

    def read_config(self) -> dict[str, Any]:
        if self._config is None:
            raise RunFolderError("this in-memory study has no config yet")
        return json.loads(json.dumps(self._config))

    def write_config(self, cfg: dict[str, Any]) -> None:
        self._config = json.loads(json.dumps(cfg))  # a copy, JSON-clean as the file would be

    def events(self, name: str) -> tuple[list[dict[str, Any]], int]:
        recs = self._logs.get(name, [])
        return [dict(r) for r in recs], len(recs)

    def drop_torn_tail(self, name: str, good_bytes: int) -> bool:
        return False  # nothing is ever torn in memory

    def append(self, name: str, record: dict[str, Any]) -> None:
        self._logs.setdefault(name, []).append(json.loads(json.dumps(record)))

    def write_pool_set(self, name: str, trajset: TrajectorySet) -> None:
        self._pool[name] = trajset

    def read_pool_set(self, name: str) -> TrajectorySet:
        return self._pool[name]

    def save_belief(self, state: BeliefState, tag: str) -> bool:
        self._beliefs[int(state.n_data)] = (tag, state)
        return True

    def load_belief(self, n: int, tag: str, like: BeliefState | None = None) -> BeliefState | None:
        got = self._beliefs.get(int(n))
        return got[1] if got is not None and got[0] == tag else None
