"""The study log: queries.jsonl, answers.jsonl and pool.jsonl records, their replay and validation, and staging.

A study's history is its logs. `StudyLog` is what they say so far (the queries asked, the answers and skips that
stand, the next sequence number, whether the person went on past the target or finished); the functions here build
the records a session appends, apply one to a `StudyLog` (state in, state out), and replay a folder's logs into
one, refusing any record the session could not have written. `staged` makes a new study whole in a hidden folder
beside its place and renames it there, so a kill leaves no study or a complete one.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from pathlib import Path
from types import EllipsisType, MappingProxyType
from typing import Any, NamedTuple, TypeVar

import numpy as np

from prefnav.fsio import atomic_write_json
from prefnav.store import (
    ANSWERS,
    CONFIG,
    NPZ_ERRORS,
    POOL,
    QUERIES,
    RunFolderError,
    StudyFolder,
    StudyStore,
    lock_folder,
    unlock_folder,
)
from prefnav.trajectory import TrajectorySet

__all__ = [
    "Answer", "Query", "Skip", "StudyLog", "answer_record", "answered", "closed_ids", "drop_torn_tails", "gone_on",
    "grown", "grown_pool", "growth_record", "last_taken", "participant_of", "pending", "pending_refusal",
    "person_finished", "query_record", "read_logs", "refuse_occupied", "replay_answer", "replay_asked_to",
    "replay_checks", "replay_queries", "skip_record", "skipped", "staged", "study_record", "torn_bytes", "undo_record",
    "undone", "with_query",
]

Folder = StudyStore  # where a study keeps its records and checkpoints (store.StudyStore)
T = TypeVar("T")


class Query(NamedTuple):
    id: int
    a: int  # trajectory index shown as A
    b: int  # trajectory index shown as B


class Answer(NamedTuple):
    query_id: int
    answer: int
    seq: int  # position in answers.jsonl: the update's random key
    seconds: float | None = None  # the person's measured seconds on this query (None: not measured)


class Skip(NamedTuple):
    query_id: int
    seq: int
    seconds: float | None = None


class StudyLog(NamedTuple):
    """What a study's logs say so far. Never changed in place: every function returns a new one."""

    asked: Mapping[int, Query] = MappingProxyType({})  # every query asked, by id, in the order asked
    answers: tuple[Answer, ...] = ()  # the answers that stand (an undone one is gone)
    skips: tuple[Skip, ...] = ()  # "can't tell": shown, not answered, never asked again
    seq: int = 0  # the sequence number of the next answers.jsonl record
    continued: bool = False  # the person chose to go on past the stopping target
    finished: bool = False  # the person finished (after going on past the target)
    grown_at: int = 0  # the answers.jsonl seq of the newest growth of the pool (0: none)
    # every continue record: its seq and the answers that stood then (the target it went past is checked on them)
    continues: tuple[tuple[int, tuple[Answer, ...]], ...] = ()
    checks: frozenset[int] = frozenset()  # the ids of the queries asked as attention checks (queries.jsonl "check")
    # the participant each query was asked to, by id (queries.jsonl "participant"); a query of a study of one person
    # names nobody and is not in it
    asked_to: Mapping[int, str] = MappingProxyType({})


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _bad_seconds(sec: Any) -> bool:
    return sec is not None and (isinstance(sec, bool) or not isinstance(sec, int | float) or not sec >= 0)


# ---------------------------------------------------------------------------------------------------- what a log says
def closed_ids(log: StudyLog) -> set[int]:
    """The ids of the queries answered or skipped."""
    return {a.query_id for a in log.answers} | {k.query_id for k in log.skips}


def participant_of(log: StudyLog, query_id: int) -> str | None:
    """Who query_id was asked to (None: the one person of a study without participants)."""
    return log.asked_to.get(query_id)


def pending(log: StudyLog, participant: str | None | EllipsisType = ...) -> list[Query]:
    """The queries asked and neither answered nor skipped, by id: everyone's, or (given) one participant's."""
    closed = closed_ids(log)
    return [q for qid, q in sorted(log.asked.items())
            if qid not in closed and (participant is ... or log.asked_to.get(qid) == participant)]


def last_taken(log: StudyLog, participant: str | None | EllipsisType = ...) -> Answer | Skip | None:
    """The newest answer or skip (what undo takes back): anyone's, or (given) one participant's."""
    if participant is ...:
        cands = log.answers[-1:] + log.skips[-1:]
    else:
        mine = [a for a in (*log.answers, *log.skips) if log.asked_to.get(a.query_id) == participant]
        cands = tuple(mine)
    return max(cands, key=lambda x: x.seq) if cands else None


def pending_refusal(log: StudyLog, query_id: Any, seconds: Any) -> str | None:
    """Why query_id (with the measured seconds) cannot be answered or skipped now, or None when it can."""
    if isinstance(query_id, bool) or not isinstance(query_id, int | np.integer):
        return f"query id must be an integer, got {query_id!r}"
    if query_id not in log.asked:
        return f"query {query_id} was not asked"
    if any(a.query_id == query_id for a in log.answers):
        return f"query {query_id} was already answered"
    if any(k.query_id == query_id for k in log.skips):
        return f"query {query_id} was skipped"
    if seconds is not None and (isinstance(seconds, bool) or not isinstance(seconds, int | float | np.floating)
                                or not 0 <= float(seconds) < 86400):
        return f"seconds must be a number in [0, 86400), got {seconds!r}"
    return None



# ------------------------------------------------------------------------------------------- a log after one record
def with_query(log: StudyLog, q: Query, check: bool = False, participant: str | None = None) -> StudyLog:
    """The log after query q was asked (check: as an attention check; participant: to whom, None in a study of one
    person)."""
    log = log._replace(asked=MappingProxyType({**log.asked, q.id: q}))
    if participant is not None:
        log = log._replace(asked_to=MappingProxyType({**log.asked_to, q.id: participant}))
    return log._replace(checks=log.checks | {q.id}) if check else log


def answered(log: StudyLog, rec: Answer) -> StudyLog:
    return log._replace(answers=(*log.answers, rec), seq=rec.seq + 1)


def skipped(log: StudyLog, rec: Skip) -> StudyLog:
    return log._replace(skips=(*log.skips, rec), seq=rec.seq + 1)


def _taken_back(log: StudyLog, last: Answer | Skip) -> StudyLog:
    """Without the answer or skip `last`; a study the person finished reopens."""
    if isinstance(last, Answer):
        return log._replace(answers=tuple(a for a in log.answers if a is not last), finished=False)
    return log._replace(skips=tuple(k for k in log.skips if k is not last), finished=False)


def undone(log: StudyLog, seq: int, participant: str | None | EllipsisType = ...) -> StudyLog:
    """The log after an undo record with sequence number seq: the newest answer or skip (of `participant`, given)
    taken back."""
    last = last_taken(log, participant)
    if last is None:
        raise ValueError("there is no answer to undo")
    return _taken_back(log, last)._replace(seq=seq + 1)


def gone_on(log: StudyLog, seq: int) -> StudyLog:
    """After a continue record: the target no longer ends the study."""
    return log._replace(continued=True, seq=seq + 1, continues=(*log.continues, (seq, log.answers)))


def person_finished(log: StudyLog, seq: int) -> StudyLog:
    """After a finish record: the person ended the study."""
    return log._replace(finished=True, seq=seq + 1)


def grown(log: StudyLog) -> StudyLog:
    """After a growth of the pool (at the next seq): the study reopens and a continue before it does not carry over."""
    return log._replace(continued=False, finished=False, grown_at=log.seq)


# --------------------------------------------------------------------------------------------- the records appended
def _named(record: dict[str, Any], participant: str | None) -> dict[str, Any]:
    """The record with its participant (a study of one person names none: its records are as they always were)."""
    if participant is not None:
        record["participant"] = participant
    return record


def query_record(q: Query, round_no: int, check: bool = False, participant: str | None = None) -> dict[str, Any]:
    """queries.jsonl: one asked query (round_no: how many queries were asked before its round); `"check": true` only
    for an attention check (query_planner), so a study without them writes what it always wrote; `participant`: to
    whom it was asked (a study of several people)."""
    record: dict[str, Any] = {"id": q.id, "a": q.a, "b": q.b, "round": round_no}
    if check:
        record["check"] = True
    _named(record, participant)
    record["time"] = time.time()
    return record


def answer_record(rec: Answer, q: Query, participant: str | None = None) -> dict[str, Any]:
    """answers.jsonl: an answer to q (seconds only when measured, to the millisecond) by q's participant."""
    record = {"type": "answer", "seq": rec.seq, "query_id": q.id, "a": q.a, "b": q.b, "answer": rec.answer,
              "time": time.time()}
    if rec.seconds is not None:
        record["seconds"] = round(rec.seconds, 3)
    return _named(record, participant)


def skip_record(rec: Skip, q: Query, participant: str | None = None) -> dict[str, Any]:
    """answers.jsonl: q was shown and not answered ("can't tell")."""
    record = {"type": "skip", "seq": rec.seq, "query_id": q.id, "a": q.a, "b": q.b, "time": time.time()}
    if rec.seconds is not None:
        record["seconds"] = round(rec.seconds, 3)
    return _named(record, participant)


def undo_record(seq: int, query_id: int, participant: str | None = None) -> dict[str, Any]:
    """answers.jsonl: the newest answer or skip (to query_id; of its participant) is taken back."""
    return _named({"type": "undo", "seq": seq, "query_id": query_id, "time": time.time()}, participant)


def study_record(kind: str, seq: int, n_answered: int, participant: str | None = None) -> dict[str, Any]:
    """answers.jsonl: the person (participant) goes on past the target ("continue") or ends the study ("finish")."""
    if kind not in ("continue", "finish"):
        raise ValueError(f"a study record is 'continue' or 'finish', not {kind!r}")
    return _named({"type": kind, "seq": seq, "n_answered": n_answered, "time": time.time()}, participant)


def growth_record(round_no: int, drives: TrajectorySet | None, *, n_before: int, budget: int, min_answers: int,
                  n_answered: int, seq: int, note: dict[str, Any] | None, optimizer: str | None) -> dict[str, Any]:
    """pool.jsonl: growth round_no of the pool (drives None: the budget alone)."""
    return {"round": round_no, "file": pool_file(round_no) if drives is not None else None, "n_before": n_before,
            "n_added": 0 if drives is None else drives.n,
            "fingerprint": None if drives is None else drives.fingerprint(), "budget": int(budget),
            "min_answers": int(min_answers), "n_answered": n_answered, "seq": seq, "note": note or {},
            "optimizer": optimizer, "time": time.time()}


def pool_file(round_no: int) -> str:
    """The file under pool/ that holds the drives growth round_no added."""
    return f"round-{round_no:03d}.npz"


# ---------------------------------------------------------------------------------------------------------- replay
def replay_queries(records: Iterable[dict[str, Any]], n_drives: int) -> dict[int, Query]:
    """queries.jsonl's records as queries by id; RunFolderError for one this study could not have asked."""
    asked: dict[int, Query] = {}
    round_no = None  # the round of the query before (a round is named by how many queries were asked before it)
    for rec in records:
        try:
            q = Query(rec["id"], rec["a"], rec["b"])
        except (KeyError, TypeError) as exc:
            raise RunFolderError(f"{QUERIES}: bad record {rec}: {exc}") from exc
        if not all(_is_int(v) for v in q):
            raise RunFolderError(f"{QUERIES}: bad record {rec}: id, a and b must be integers")
        if q.id != len(asked):
            raise RunFolderError(f"{QUERIES}: query {rec} does not fit this study (ids run 0, 1, 2, ... in the order "
                                 f"asked: this one must be {len(asked)})")
        if not (0 <= q.a < n_drives and 0 <= q.b < n_drives) or q.a == q.b:
            raise RunFolderError(f"{QUERIES}: query {rec} does not fit this study (two different drives of "
                                 f"{n_drives})")
        if "round" in rec:  # a new round begins at its first query's id; the rest of a round keeps its number
            if not _is_int(rec["round"]) or rec["round"] not in (q.id, round_no):
                raise RunFolderError(f"{QUERIES}: query {rec} does not fit this study (its round must be {q.id}"
                                     f"{'' if round_no is None else f' or {round_no}'})")
            round_no = rec["round"]
        if "check" in rec and rec["check"] is not True:
            raise RunFolderError(f"{QUERIES}: bad record {rec}: check is written only as true")
        asked[q.id] = q
    return asked


def replay_checks(records: Iterable[dict[str, Any]]) -> frozenset[int]:
    """The ids of queries.jsonl's attention checks (records replay_queries accepted)."""
    return frozenset(rec["id"] for rec in records if rec.get("check") is True)


def replay_asked_to(records: Iterable[dict[str, Any]]) -> dict[int, str]:
    """Who each of queries.jsonl's queries (records replay_queries accepted) was asked to, where it names someone;
    RunFolderError for a name prefnav does not give."""
    from prefnav.participants import check_name

    out = {}
    for rec in records:
        if "participant" in rec:
            try:
                out[rec["id"]] = check_name(rec["participant"])
            except ValueError as exc:
                raise RunFolderError(f"{QUERIES}: bad record {rec}: {exc}") from None
    return out


def replay_answer(log: StudyLog, rec: dict[str, Any], allowed: Collection[int], has_target: bool) -> StudyLog:
    """The log after one answers.jsonl record; a record the session could not have written is a RunFolderError.

    allowed: the answers the study takes; has_target: whether it has a stopping target (else no continue)."""
    kind, qid, seq = rec.get("type"), rec.get("query_id"), rec.get("seq")
    if kind not in ("continue", "finish") and (not _is_int(qid) or qid not in log.asked):  # these name no query
        raise RunFolderError(f"{ANSWERS}: record {rec} names a query that was never asked")
    if not _is_int(seq) or seq != log.seq:  # the session numbers its records 0, 1, 2, ...
        raise RunFolderError(f"{ANSWERS}: record {rec} has no sequence number after {log.seq - 1} (it must be "
                             f"{log.seq})")
    who = rec.get("participant")
    if kind not in ("continue", "finish") and who != log.asked_to.get(qid):  # a query's records are its participant's
        raise RunFolderError(f"{ANSWERS}: record {rec} names participant {who!r}, but query {qid} was asked to "
                             f"{log.asked_to.get(qid)!r}")
    if who is not None and not isinstance(who, str):
        raise RunFolderError(f"{ANSWERS}: record {rec}: participant must be a name")
    after_growth = seq >= log.grown_at  # a growth after a continue or finish reopened the study
    if kind in ("answer", "skip"):
        q = log.asked[qid]
        if ("a" in rec or "b" in rec) and not (_is_int(rec.get("a")) and _is_int(rec.get("b"))
                                               and (rec["a"], rec["b"]) == (q.a, q.b)):
            raise RunFolderError(f"{ANSWERS}: record {rec} shows other drives than query {qid} (a={q.a}, b={q.b})")
        if after_growth and log.finished:
            raise RunFolderError(f"{ANSWERS}: record {rec} comes after the person finished the study")
    if kind == "answer":
        answer, sec = rec.get("answer"), rec.get("seconds")
        if not _is_int(answer) or answer not in allowed:
            raise RunFolderError(f"{ANSWERS}: record {rec}: the answer must be one of {tuple(allowed)}")
        if any(a.query_id == qid for a in log.answers):
            raise RunFolderError(f"{ANSWERS}: record {rec} answers query {qid} a second time")
        if any(k.query_id == qid for k in log.skips):
            raise RunFolderError(f"{ANSWERS}: record {rec} answers query {qid}, which was skipped")
        if _bad_seconds(sec):
            raise RunFolderError(f"{ANSWERS}: record {rec}: seconds must be a number >= 0")
        return answered(log, Answer(qid, answer, seq, None if sec is None else float(sec)))
    if kind == "skip":
        sec = rec.get("seconds")
        if qid in closed_ids(log):
            raise RunFolderError(f"{ANSWERS}: record {rec} skips query {qid}, which was answered or skipped")
        if _bad_seconds(sec):
            raise RunFolderError(f"{ANSWERS}: record {rec}: seconds must be a number >= 0")
        return skipped(log, Skip(qid, seq, None if sec is None else float(sec)))
    if kind == "undo":  # a participant takes back their own newest answer or skip
        last = last_taken(log, who)
        if last is None or last.query_id != qid:
            raise RunFolderError(f"{ANSWERS}: undo {rec} does not match the last answer")
        return undone(log, seq, who)
    n_answered = rec.get("n_answered")
    if kind == "continue":  # written only at the target: the session checks it on the belief after the replay
        if (not has_target or not _is_int(n_answered) or n_answered != len(log.answers)
                or (after_growth and (log.continued or log.finished))):
            raise RunFolderError(f"{ANSWERS}: record {rec} does not fit the answers before it")
        return log._replace(continued=after_growth, seq=seq + 1, continues=(*log.continues, (seq, log.answers)))
    if kind == "finish":
        if after_growth and (not log.continued or log.finished or not _is_int(n_answered)
                             or n_answered != len(log.answers)):
            raise RunFolderError(f"{ANSWERS}: record {rec} finishes a study that did not go on past its target, "
                                 "or was finished")
        return log._replace(finished=after_growth, seq=seq + 1)
    raise RunFolderError(f"{ANSWERS}: unknown record type in {rec}")


def read_logs(folder: Folder, start: StudyLog, n_drives: int, allowed: Collection[int], has_target: bool,
              pool: Sequence[Mapping[str, Any]] = (), n_queries: int | None = None
              ) -> tuple[StudyLog, dict[str, int]]:
    """Replay and validate queries.jsonl and answers.jsonl onto `start` (nothing written): the log, and the good
    bytes of each file (a torn last line, never acknowledged, lies past them).

    pool: the growths (pool.jsonl records, grown_pool), each replayed where its seq puts it and checked against the
    answers standing there; n_queries: the config's budget (then no answer, skip, continue or finish may come once
    the budget in force is spent)."""
    queries, q_good = folder.events(QUERIES)
    answers, a_good = folder.events(ANSWERS)
    log = start._replace(asked=MappingProxyType(replay_queries(queries, n_drives)), checks=replay_checks(queries),
                         asked_to=MappingProxyType(replay_asked_to(queries)))
    if pool:
        log = log._replace(grown_at=0)  # each growth is replayed in its place below
    budget, source, k = n_queries, f"{CONFIG} (session.n_queries)", 0

    def growths_until(seq: int) -> None:
        nonlocal log, budget, source, k
        while k < len(pool) and pool[k]["seq"] <= seq:
            g = pool[k]
            if g["seq"] != log.seq or g["n_answered"] != len(log.answers):
                raise RunFolderError(f"{POOL}: growth {k + 1} ({dict(g)}) does not fit the answers log (seq "
                                     f"{log.seq} with {len(log.answers)} answers)")
            log, budget, source, k = grown(log), g["budget"], f"{POOL} (growth {k + 1})", k + 1

    for rec in answers:
        growths_until(log.seq)
        if (budget is not None and rec.get("type") in ("answer", "skip", "continue", "finish")
                and len(log.answers) >= budget):
            raise RunFolderError(f"{ANSWERS}: record {rec} comes after the budget of {budget} answers ({source}) "
                                 "was spent")
        log = replay_answer(log, rec, allowed, has_target)
    growths_until(log.seq)
    if k < len(pool):
        raise RunFolderError(f"{POOL}: growth {k + 1} ({dict(pool[k])}) names seq {pool[k]['seq']}, beyond the "
                             f"answers log (next seq {log.seq})")
    return log, {QUERIES: q_good, ANSWERS: a_good}


def torn_bytes(folder: StudyFolder, good_bytes: Mapping[str, int]) -> dict[str, int]:
    """The bytes past each log's good bytes: a torn last line (0 for a missing file)."""
    torn = {}
    for name, good in good_bytes.items():
        p = folder.path / name
        torn[name] = (p.stat().st_size - good) if p.is_file() else 0
    return torn


def drop_torn_tails(folder: Folder, good_bytes: Mapping[str, int]) -> None:
    """Cut each log's torn last line (never acknowledged) so the next append starts cleanly; pool.jsonl too."""
    for name, good in good_bytes.items():
        folder.drop_torn_tail(name, good)
    folder.drop_torn_tail(POOL, folder.events(POOL)[1])


# ---------------------------------------------------------------------------------------------------------- the pool
def _growth_refusal(rec: Any, seq_before: int) -> str | None:
    """Why a pool.jsonl record is not one the session writes (grow: session._check_growth), or None; seq_before:
    the seq of the growth before it (0 for the first)."""
    if not isinstance(rec, dict):
        return "is not a record"
    fields = ("budget", "min_answers", "n_answered", "seq", "n_added")
    if not all(_is_int(rec.get(f)) for f in fields):
        return f"cannot be read: {', '.join(fields)} must be integers"
    if rec["min_answers"] < 0 or rec["n_answered"] < 0 or rec["n_added"] < 0:
        return "has a negative count"
    if rec["budget"] < max(1, rec["n_answered"] + rec["min_answers"]):
        return (f"has a budget below the {rec['n_answered']} answers given and the {rec['min_answers']} that must "
                "follow")
    if rec["seq"] < seq_before:
        return f"has seq {rec['seq']}, before the growth before it ({seq_before})"
    return None


def grown_pool(folder: Folder, trajset: TrajectorySet, optimizers: Collection[str]
               ) -> tuple[TrajectorySet, tuple[dict[str, Any], ...]]:
    """The first pool followed by every growth pool.jsonl records, each checked against its file (optimizers: the
    names a growth may switch to)."""
    records, _ = folder.events(POOL)  # a torn last record: a growth never completed, which did not happen
    seq = 0
    for k, rec in enumerate(records, start=1):
        refusal = _growth_refusal(rec, seq)
        if refusal is not None:
            raise RunFolderError(f"{POOL}: growth {k} ({rec}) {refusal}")
        seq = rec["seq"]
        try:
            ok = (rec["round"] == k and rec["n_before"] == trajset.n and _is_int(rec["n_added"])
                  and _is_int(rec["budget"]) and _is_int(rec["min_answers"]) and _is_int(rec["seq"])
                  and rec["file"] == (pool_file(k) if rec["n_added"] else None)
                  and rec.get("optimizer") in (None, *optimizers))
            if ok and not rec["n_added"]:  # the budget alone
                continue
            added = folder.read_pool_set(rec["file"]) if ok else None
        except NPZ_ERRORS as exc:
            raise RunFolderError(f"{POOL}: growth {k} ({rec}) cannot be read: {' '.join(str(exc).split())}"
                                 ) from exc  # TrajectoryFileError is a ValueError
        if added is None or added.n != rec["n_added"] or added.fingerprint() != rec.get("fingerprint"):
            raise RunFolderError(f"{POOL}: growth {k} ({rec}) does not fit the pool or its file (changed on "
                                 "disk?)")
        try:
            trajset = trajset.concat(added)
        except ValueError as exc:
            raise RunFolderError(f"{POOL}: growth {k}: {exc}") from exc
    return trajset, tuple(records)


# --------------------------------------------------------------------------------------------------------- staging
def refuse_occupied(folder: StudyFolder) -> None:
    """RunFolderError unless a new study may be made at folder: a missing or empty folder."""
    if folder.path.exists() and not folder.path.is_dir():
        raise RunFolderError(f"{folder.path} exists and is not a folder")
    held = folder.study_files() if folder.path.is_dir() else []
    if held:
        what = "a study; open it to resume" if folder.exists() else f"part of a study ({', '.join(held)})"
        raise RunFolderError(f"{folder.path} already holds {what}, or choose a new folder")
    if folder.path.is_dir() and any(folder.path.iterdir()):
        raise RunFolderError(f"{folder.path} is not empty; a study needs a new or empty folder")


def staged(folder: StudyFolder, build: Callable[[StudyFolder, tuple[int, int]], T],
           extra_files: Callable[[T], dict[str, Any]], close: Callable[[T], None]) -> T:
    """A new study made whole in a hidden folder beside `folder` and renamed into place.

    build(staging, lock) writes the study's files into the staging folder (whose writer lock it is given: the lock
    moves with the folder) and returns the study; extra_files(study) → {name: JSON} are written beside them. On any
    failure the staging folder is removed, and the study closed (else the lock given back)."""
    try:
        folder.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.path.name}.new-", dir=folder.path.parent))
    except OSError as exc:
        raise RunFolderError(f"cannot create {folder.path}: {exc.strerror or exc}") from exc
    lock, made = None, None
    try:
        lock = lock_folder(tmp)  # the lock file (and the lock) move with the folder
        made = build(StudyFolder(tmp), lock)
        for name, obj in extra_files(made).items():
            atomic_write_json(tmp / name, obj)
        try:
            os.rename(tmp, folder.path)  # onto a missing or empty folder: atomic
        except OSError as exc:  # another process's study (or files) got there while this one was being made
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
            raise RunFolderError(f"{folder.path} already holds a study (another process made it while this one was "
                                 "being written); open it to resume, or choose a new folder") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if made is not None:
            close(made)
        elif lock is not None:
            unlock_folder(lock)
        raise
    return made
