"""TrajectorySet: the query trajectories of a study as arrays (Φ per trajectory, optional per-step records) and npz I/O.

Per-step records are ragged; they are stored flat with `offsets` (N + 1,) so that trajectory i owns rows
offsets[i]:offsets[i+1] of `states`, `actions` and `step_phi`.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prefnav import set_meta
from prefnav.features import FEATURE_NAMES
from prefnav.fsio import atomic_write_bytes

FORMAT_VERSION = 1


class TrajectoryFileError(ValueError):
    """A trajectory-set file is missing, corrupt or inconsistent."""


@dataclass(frozen=True, eq=False)
class TrajectorySet:
    """N trajectories with their features Φ (N, d) and, optionally, what is needed to inspect or re-render them."""

    phi: np.ndarray  # (N, d) float64, Φ(ξ) = Σ_t φ_t
    feature_names: tuple[str, ...] = FEATURE_NAMES
    kinds: tuple[str, ...] = ()  # policy kind per trajectory ("modular", "random_uniform", ...)
    outcomes: tuple[str, ...] = ()  # "success" | "collision" | "long_time" | "timeout" | ""
    offsets: np.ndarray | None = None  # (N + 1,) int64
    states: np.ndarray | None = None  # (T_total, k) float32; columns named in meta["state_names"]
    actions: np.ndarray | None = None  # (T_total, 2) float32
    step_phi: np.ndarray | None = None  # (T_total, d) float64
    meta: dict[str, Any] = field(default_factory=dict)  # JSON-able, the keys prefnav.set_meta declares

    def __post_init__(self) -> None:
        phi = np.asarray(self.phi, dtype=np.float64)
        object.__setattr__(self, "phi", phi)
        if phi.ndim != 2 or phi.shape[0] < 2 or phi.shape[1] < 1:
            raise TrajectoryFileError(f"Φ must be (N >= 2, d >= 1), got shape {phi.shape}")
        if not np.all(np.isfinite(phi)):
            bad = sorted({int(i) for i in np.argwhere(~np.isfinite(phi))[:, 0]})
            raise TrajectoryFileError(f"Φ has NaN or infinite values in trajectories {bad[:10]}")
        n, d = phi.shape
        if len(self.feature_names) != d:
            raise TrajectoryFileError(f"{len(self.feature_names)} feature names for {d} feature columns")
        for name, seq in (("kinds", self.kinds), ("outcomes", self.outcomes)):
            if seq and len(seq) != n:
                raise TrajectoryFileError(f"{name} has {len(seq)} entries for {n} trajectories")
        if self.offsets is not None:
            off = np.asarray(self.offsets, dtype=np.int64)
            object.__setattr__(self, "offsets", off)
            if off.shape != (n + 1,) or off[0] != 0 or np.any(np.diff(off) < 0):
                raise TrajectoryFileError("offsets must be (N + 1,), start at 0 and not decrease")
            for name in ("states", "actions", "step_phi"):
                arr = getattr(self, name)
                if arr is not None and len(arr) != off[-1]:
                    raise TrajectoryFileError(f"{name} has {len(arr)} rows, offsets say {off[-1]}")

    @property
    def n(self) -> int:
        return self.phi.shape[0]

    @property
    def d(self) -> int:
        return self.phi.shape[1]

    def steps(self, i: int) -> slice:
        if self.offsets is None:
            raise ValueError("this trajectory set has no per-step records")
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def length(self, i: int) -> int:
        s = self.steps(i)
        return s.stop - s.start

    def fingerprint(self) -> str:
        """A short content hash of Φ and the names, to detect a mismatched run folder."""
        import hashlib

        h = hashlib.sha256(np.ascontiguousarray(self.phi).tobytes())
        h.update("|".join(self.feature_names).encode())
        return h.hexdigest()[:16]

    def concat(self, other: TrajectorySet) -> TrajectorySet:
        """This set followed by `other`'s drives (indices 0..n-1 keep their meaning): the same features, the same
        world (`set_meta.WORLD_KEYS` equal) and both with or both without per-step records; ValueError otherwise.
        Per-trajectory meta lists are joined; provenance stays this set's."""
        if tuple(other.feature_names) != tuple(self.feature_names):
            raise ValueError(f"the drives have features {list(other.feature_names)}, the set "
                             f"{list(self.feature_names)}")
        a, b = set_meta.upgrade(self.meta), set_meta.upgrade(other.meta)
        differ = [k for k in set_meta.WORLD_KEYS if a.get(k) != b.get(k)]
        if differ:
            raise ValueError(f"the drives come from another world than the set: {', '.join(differ)} differ")
        steps = ("offsets", "states", "actions", "step_phi")
        have = {name: (getattr(self, name) is not None, getattr(other, name) is not None) for name in steps}
        if any(x != y for x, y in have.values()):
            raise ValueError("both sets need the same per-step records (states, actions, step_phi)")
        meta = dict(a)
        for key in set_meta.PER_TRAJECTORY:
            if key in a or key in b:
                meta[key] = list(a.get(key) or [None] * self.n) + list(b.get(key) or [None] * other.n)
        arrays: dict[str, Any] = {}
        if self.offsets is not None:
            arrays["offsets"] = np.concatenate([self.offsets, self.offsets[-1] + other.offsets[1:]])
            for name in ("states", "actions", "step_phi"):
                x, y = getattr(self, name), getattr(other, name)
                arrays[name] = None if x is None else np.concatenate([x, y])

        def labels(ts: TrajectorySet, name: str) -> tuple[str, ...]:
            return tuple(getattr(ts, name)) or ("",) * ts.n

        return TrajectorySet(phi=np.concatenate([self.phi, other.phi]), feature_names=self.feature_names,
                             kinds=labels(self, "kinds") + labels(other, "kinds"),
                             outcomes=labels(self, "outcomes") + labels(other, "outcomes"), meta=meta, **arrays)

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temp file, fsync, rename) as an uncompressed-metadata npz, meta in its declared form."""
        path = Path(path)
        meta = set_meta.upgrade(self.meta)
        set_meta.validate(meta, self.n)  # a writer that breaks the schema fails here, not in a reader later
        arrays: dict[str, np.ndarray] = {"phi": self.phi}
        for name in ("offsets", "states", "actions", "step_phi"):
            arr = getattr(self, name)
            if arr is not None:
                arrays[name] = np.asarray(arr)
        header = {
            "format_version": FORMAT_VERSION,
            "feature_names": list(self.feature_names),
            "kinds": list(self.kinds),
            "outcomes": list(self.outcomes),
            "meta": meta,
        }
        arrays["header_json"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(path, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrajectorySet:
        path = Path(path)
        if not path.is_file():
            raise TrajectoryFileError(f"no trajectory set at {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise TrajectoryFileError(f"{path} is not a readable trajectory set: {exc}") from exc
        if "phi" not in data or "header_json" not in data:
            raise TrajectoryFileError(f"{path} lacks 'phi' or its header; not a prefnav trajectory set")
        try:
            header = json.loads(data["header_json"].tobytes().decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise TrajectoryFileError(f"{path}: corrupt header: {exc}") from exc
        _check_header(path, header)
        meta = header.get("meta", {})
        if not isinstance(meta, dict):
            raise TrajectoryFileError(f"{path}: meta must be a JSON object, got {type(meta).__name__}")
        meta = set_meta.upgrade(meta)
        try:
            set_meta.validate(meta, len(data["phi"]))
        except ValueError as exc:
            raise TrajectoryFileError(f"{path}: meta: {exc}") from exc
        try:
            return cls(
                phi=data["phi"],
                feature_names=tuple(header["feature_names"]),
                kinds=tuple(header.get("kinds", ())),
                outcomes=tuple(header.get("outcomes", ())),
                offsets=data.get("offsets"),
                states=data.get("states"),
                actions=data.get("actions"),
                step_phi=data.get("step_phi"),
                meta=meta,
            )
        except (TrajectoryFileError, TypeError, ValueError) as exc:  # arrays that do not fit the header or each other
            raise TrajectoryFileError(f"{path}: {exc}") from exc


def _check_header(path: Path, header: Any) -> None:
    """TrajectoryFileError naming the file and the key unless the header is a JSON object of format_version 1 with
    feature_names (a list of strings) and, when present, kinds and outcomes (lists of strings)."""
    if not isinstance(header, dict):
        raise TrajectoryFileError(f"{path}: corrupt header: a JSON object expected, got {type(header).__name__}")
    if header.get("format_version") != FORMAT_VERSION:
        raise TrajectoryFileError(f"{path}: format version {header.get('format_version')} != {FORMAT_VERSION}")
    if "feature_names" not in header:
        raise TrajectoryFileError(f"{path}: corrupt header: no 'feature_names'")
    for key in ("feature_names", "kinds", "outcomes"):
        v = header.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise TrajectoryFileError(f"{path}: corrupt header: '{key}' must be a list of strings, got {v!r:.80}")


def synthetic_set(n: int, d: int, rng: np.random.Generator, names: tuple[str, ...] | None = None) -> TrajectorySet:
    """Standard-normal features (the Fig. 6 benchmark problem when no simulator is used)."""
    names = names if names is not None else (FEATURE_NAMES if d == len(FEATURE_NAMES) else
                                             tuple(f"f{j}" for j in range(d)))
    return TrajectorySet(phi=rng.standard_normal((n, d)), feature_names=names, kinds=("synthetic",) * n,
                         meta={"meta_version": set_meta.META_VERSION, "source": "synthetic", "n": n, "d": d})
