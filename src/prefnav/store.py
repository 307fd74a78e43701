"""Run folders of a preference study: config.json, trajectories.npz, queries.jsonl and answers.jsonl (appended,
fsynced, never rewritten), and atomic belief checkpoints (one per answer count, tagged with the answer history)."""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from prefnav.fsio import append_jsonl, atomic_write_bytes, atomic_write_json, drop_torn_tail, read_jsonl
from prefnav.learning.belief import BeliefState, Diagnostics

CONFIG = "config.json"
TRAJECTORIES = "trajectories.npz"
QUERIES = "queries.jsonl"
ANSWERS = "answers.jsonl"
CHECKPOINTS = "checkpoints"
WEIGHTS = "weights.json"
METRICS = "metrics.csv"


class RunFolderError(ValueError):
    """A run folder is missing, corrupt, or does not match what was asked."""


def history_tag(answers: list[tuple[int, int]]) -> str:
    """A hash of the (query id, answer) history, to tell whether a checkpoint belongs to it."""
    return hashlib.sha256(json.dumps(answers).encode()).hexdigest()[:16]


class RunFolder:
    def __init__(self, path: str | Path):
        self.path = Path(path)

    def exists(self) -> bool:
        return (self.path / CONFIG).is_file()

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

    # ------------------------------------------------------------ checkpoints
    def _ckpt(self, n: int) -> Path:
        return self.path / CHECKPOINTS / f"belief-{n:05d}.npz"

    def save_belief(self, state: BeliefState, tag: str) -> None:
        buf = io.BytesIO()
        np.savez(buf, samples=state.samples, z=state.z, positions=state.positions,
                 step_size=np.float64(state.step_size), inv_mass=state.inv_mass, n_data=np.int64(state.n_data),
                 diagnostics=np.frombuffer(json.dumps(state.diagnostics._asdict()).encode(), np.uint8),
                 tag=np.frombuffer(tag.encode(), np.uint8))
        atomic_write_bytes(self._ckpt(state.n_data), buf.getvalue())

    def load_belief(self, n: int, tag: str) -> BeliefState | None:
        """The checkpoint after n answers if it exists, is readable and belongs to this history; else None."""
        p = self._ckpt(n)
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                if z["tag"].tobytes().decode() != tag:
                    return None
                diag = Diagnostics(**json.loads(z["diagnostics"].tobytes().decode()))
                return BeliefState(samples=z["samples"], z=z["z"], positions=z["positions"],
                                   step_size=float(z["step_size"]), inv_mass=z["inv_mass"],
                                   diagnostics=diag, n_data=int(z["n_data"]))
        except (OSError, ValueError, KeyError, TypeError):
            return None  # a torn or foreign checkpoint is recomputed, not trusted
