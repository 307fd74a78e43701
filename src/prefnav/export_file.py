"""A study's answers as a table (`prefnav export`): the schema, the writer (CSV, or Parquet with pyarrow) and the
reader, and the study folder the rows rebuild.

One row per record of answers.jsonl, in its order (`seq`): every answer, skip ("can't tell"), undo, continue and
finish, each with its participant, and for an answer or skip the query it closes (`query_id`, the `round` it was
asked in, whether it was an attention check, the drives shown as A and B with their raw features, when it was
asked) and whether it still stands (an undo takes back the newest one). A study of one person names its
participant SOLE_PARTICIPANT. The rows hold everything the logs hold about the answers, so a study folder rebuilt
from them (`rebuild_study`: the source study's config, drives and growths, the logs from the rows) gives the same
estimate.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from prefnav.fsio import atomic_write_bytes
from prefnav.store import ANSWERS, CONFIG, POOL, POOL_DIR, QUERIES, STUDY, TRAJECTORIES, StudyFolder
from prefnav.trajectory import TrajectorySet

SOLE_PARTICIPANT = "person"  # the participant of a study made for one person (its records name none)
KINDS = ("answer", "skip", "undo", "continue", "finish")  # answers.jsonl's record types
FORMATS = ("csv", "parquet")
# the columns before the drives' features, then a_<feature> and b_<feature> for each feature, then AFTER
BEFORE = ("participant", "seq", "kind", "query_id", "round", "check", "a", "b")
AFTER = ("answer", "seconds", "asked_time", "time", "stands", "n_answered")
INT_COLUMNS = ("seq", "query_id", "round", "a", "b", "answer", "n_answered")
BOOL_COLUMNS = ("check", "stands")
FLOAT_COLUMNS = ("seconds", "asked_time", "time")


class ExportFileError(ValueError):
    """An export file that cannot be read back as a study's answers (one line, naming the row and column)."""


def columns(feature_names: Sequence[str]) -> tuple[str, ...]:
    """The columns of an export of a study with these features."""
    return (*BEFORE, *(f"a_{n}" for n in feature_names), *(f"b_{n}" for n in feature_names), *AFTER)


def study_rows(run_dir: str | Path) -> tuple[list[dict[str, Any]], tuple[str, ...]]:
    """(rows, feature names) of the study in run_dir, read without writing (its logs validated first, as
    `prefnav check` reads them; a grown pool's drives included)."""
    from prefnav.session import PreferenceSession  # JAX: only when a study is read

    session, _ = PreferenceSession.inspect(run_dir)
    folder = StudyFolder(run_dir)
    queries = {int(r["id"]): r for r in folder.events(QUERIES)[0]}
    records = folder.events(ANSWERS)[0]
    names = tuple(session.trajset.feature_names)
    phi = session.trajset.phi
    stands = _standing(records)
    rows = []
    for rec in records:
        kind = rec["type"]
        row: dict[str, Any] = {c: None for c in columns(names)}
        row.update(participant=rec.get("participant", SOLE_PARTICIPANT), seq=rec["seq"], kind=kind,
                   time=rec.get("time"), n_answered=rec.get("n_answered"))
        if kind in ("answer", "skip", "undo"):
            q = queries[int(rec["query_id"])]
            row.update(query_id=q["id"], round=q.get("round"), check=bool(q.get("check", False)), a=q["a"],
                       b=q["b"], asked_time=q.get("time"))
        if kind in ("answer", "skip"):
            row.update({f"a_{n}": float(phi[q["a"], j]) for j, n in enumerate(names)})
            row.update({f"b_{n}": float(phi[q["b"], j]) for j, n in enumerate(names)})
            row.update(answer=rec.get("answer"), seconds=rec.get("seconds"), stands=rec["seq"] in stands)
        rows.append(row)
    session.close()
    return rows, names


def _standing(records: Sequence[Mapping[str, Any]]) -> set[int]:
    """The seqs of the answers and skips no undo took back."""
    taken: list[int] = []
    for rec in records:
        if rec["type"] in ("answer", "skip"):
            taken.append(rec["seq"])
        elif rec["type"] == "undo" and taken:
            taken.pop()
    return set(taken)


def export_format(out: str, fmt: str | None) -> str:
    """The format of an export to `out`: fmt if given, else parquet for a .parquet file, else csv."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise ValueError(f"unknown format {fmt!r}; choose from {FORMATS}")
        return fmt
    return "parquet" if str(out).endswith(".parquet") else "csv"


def _csv_bytes(rows: Sequence[Mapping[str, Any]], cols: Sequence[str]) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(cols), lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({c: ("" if row[c] is None else row[c]) for c in cols})
    return buf.getvalue().encode()


def _parquet_bytes(rows: Sequence[Mapping[str, Any]], cols: Sequence[str]) -> bytes:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ValueError("Parquet needs pyarrow (pip install 'prefnav[data]'); CSV does not") from exc

    def typed(c: str) -> Any:
        return pa.int64() if c in INT_COLUMNS else pa.bool_() if c in BOOL_COLUMNS else (
            pa.string() if c in ("participant", "kind") else pa.float64())

    table = pa.table({c: pa.array([row[c] for row in rows], type=typed(c)) for c in cols})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def write_export(rows: Sequence[Mapping[str, Any]], feature_names: Sequence[str], out: str | Path,
                 fmt: str | None = None, stdout: BinaryIO | None = None) -> str:
    """Write the rows to `out` (atomically), or to standard output for "-"; returns the format written."""
    fmt = export_format(str(out), fmt)
    cols = columns(feature_names)
    data = _csv_bytes(rows, cols) if fmt == "csv" else _parquet_bytes(rows, cols)
    if str(out) == "-":
        stream = stdout if stdout is not None else sys.stdout.buffer
        stream.write(data)
        stream.flush()
    else:
        atomic_write_bytes(Path(out), data)
    return fmt


def read_export(path: str | Path) -> tuple[list[dict[str, Any]], tuple[str, ...]]:
    """(rows, feature names) of an export file (CSV, or Parquet by its magic bytes), every value checked:
    ExportFileError for a file that is not one."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ExportFileError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
    raw = _parquet_rows(data, path) if data[:4] == b"PAR1" else _csv_rows(data, path)
    if not raw:
        raise ExportFileError(f"{path}: no header")
    header = list(raw[0])
    names = _feature_names(header, path)
    rows = [_typed_row(r, i + 2, path) for i, r in enumerate(raw[1:])]
    return rows, names


def _csv_rows(data: bytes, path: Path) -> list[dict[str, Any]]:
    try:
        reader = csv.reader(io.StringIO(data.decode()))
        lines = list(reader)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ExportFileError(f"{path}: not a CSV export ({exc})") from exc
    if not lines:
        return []
    header = lines[0]
    out: list[dict[str, Any]] = [dict.fromkeys(header)]
    for k, line in enumerate(lines[1:]):
        if len(line) != len(header):
            raise ExportFileError(f"{path}: row {k + 2} has {len(line)} fields, the header {len(header)}")
        out.append({c: (v if v != "" else None) for c, v in zip(header, line, strict=True)})
    return out


def _parquet_rows(data: bytes, path: Path) -> list[dict[str, Any]]:
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ExportFileError(f"{path}: a Parquet file needs pyarrow to be read") from exc
    try:
        table = pq.read_table(io.BytesIO(data))
    except Exception as exc:  # pyarrow raises its own error types for a damaged file
        raise ExportFileError(f"{path}: not a readable Parquet file ({exc})") from exc
    return [dict.fromkeys(table.column_names), *table.to_pylist()]


def _feature_names(header: Sequence[str], path: Path) -> tuple[str, ...]:
    names = tuple(c[2:] for c in header if c.startswith("a_"))
    if list(header) != list(columns(names)):
        raise ExportFileError(f"{path}: the columns are not an export's ({', '.join(columns(names))})")
    return names


def _typed_row(row: Mapping[str, Any], line: int, path: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for c, v in row.items():
        try:
            out[c] = _typed(c, v)
        except (TypeError, ValueError) as exc:
            raise ExportFileError(f"{path}: row {line}, column {c}: {v!r} ({exc})") from exc
    if out["kind"] not in KINDS:
        raise ExportFileError(f"{path}: row {line}: kind must be one of {KINDS}, got {out['kind']!r}")
    if out["seq"] is None or not isinstance(out["participant"], str) or not out["participant"]:
        raise ExportFileError(f"{path}: row {line}: every row needs its seq and participant")
    if out["kind"] in ("answer", "skip", "undo") and None in (out["query_id"], out["a"], out["b"]):
        raise ExportFileError(f"{path}: row {line}: a {out['kind']} row needs query_id, a and b")
    if out["kind"] == "answer" and out["answer"] is None:
        raise ExportFileError(f"{path}: row {line}: an answer row needs its answer")
    return out


def _typed(column: str, v: Any) -> Any:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    if column in INT_COLUMNS:
        if isinstance(v, bool) or (isinstance(v, float) and not v.is_integer()):
            raise ValueError("not an integer")
        return int(v)
    if column in BOOL_COLUMNS:
        if isinstance(v, bool):
            return v
        if str(v) in ("True", "False"):
            return str(v) == "True"
        raise ValueError("not True or False")
    if column in ("participant", "kind"):
        return str(v)
    f = float(v)
    if not math.isfinite(f):
        raise ValueError("not a finite number")
    return f


def log_records(rows: Sequence[Mapping[str, Any]]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(queries.jsonl, answers.jsonl) records of the rows: each answered or skipped query once, then every row's
    record as the session wrote it. A query asked and never closed is not in an export: when one lay between
    others, the queries are numbered densely and lose their round (neither reaches the belief)."""
    queries: dict[int, dict[str, Any]] = {}
    answers = []
    for row in rows:
        kind = row["kind"]
        if kind in ("answer", "skip"):
            q: dict[str, Any] = {"id": row["query_id"], "a": row["a"], "b": row["b"]}
            if row["round"] is not None:
                q["round"] = row["round"]
            if row["check"]:
                q["check"] = True
            if row["participant"] != SOLE_PARTICIPANT:  # asked to the participant who closed it
                q["participant"] = row["participant"]
            if row["asked_time"] is not None:
                q["time"] = row["asked_time"]
            queries.setdefault(row["query_id"], q)
        rec: dict[str, Any] = {"type": kind, "seq": row["seq"]}
        if kind in ("answer", "skip", "undo"):
            rec["query_id"] = row["query_id"]
        if kind in ("answer", "skip"):
            rec.update(a=row["a"], b=row["b"])
        if kind == "answer":
            rec["answer"] = row["answer"]
        if kind in ("continue", "finish"):
            rec["n_answered"] = row["n_answered"]
        if row["participant"] != SOLE_PARTICIPANT:
            rec["participant"] = row["participant"]
        if row["time"] is not None:
            rec["time"] = row["time"]
        if row["seconds"] is not None:
            rec["seconds"] = row["seconds"]
        answers.append(rec)
    ids = sorted(queries)
    if ids != list(range(len(ids))):  # a query asked and never closed lies between: number the rest densely
        new = {old: k for k, old in enumerate(ids)}
        queries = {new[k]: {key: v for key, v in q.items() if key != "round"} | {"id": new[k]}
                   for k, q in queries.items()}
        for rec in answers:
            if "query_id" in rec:
                rec["query_id"] = new[rec["query_id"]]
        ids = list(range(len(ids)))
    return [queries[k] for k in ids], answers


def rebuild_study(rows: Sequence[Mapping[str, Any]], source: str | Path, out: str | Path) -> Path:
    """A study folder `out` with the source study's config.json, trajectories.npz, study.json and growths
    (pool.jsonl, pool/) and logs written from the rows (log_records): opening it gives the estimate the rows'
    answers give. `out` must not exist."""
    source, out = Path(source), Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists: rebuild into a new folder")
    queries, answers = log_records(rows)
    out.mkdir(parents=True)
    for name in (CONFIG, TRAJECTORIES, STUDY, POOL):
        if (source / name).is_file():
            shutil.copy2(source / name, out / name)
    if (source / POOL_DIR).is_dir():
        shutil.copytree(source / POOL_DIR, out / POOL_DIR)
    for name, recs in ((QUERIES, queries), (ANSWERS, answers)):
        (out / name).write_text("".join(json.dumps(r) + "\n" for r in recs))
    TrajectorySet.load(out / TRAJECTORIES)  # the copy is readable
    return out
