"""The study log: its records, replay into a StudyLog (refusing a record the session never writes), staging."""

import json

import numpy as np
import pytest

from prefnav import study_log as sl
from prefnav.store import ANSWERS, MemoryFolder, RunFolderError, StudyFolder, unlock_folder
from prefnav.study_log import Answer, Query, Skip, StudyLog
from prefnav.trajectory import synthetic_set

ASKED = {0: Query(0, 1, 2), 1: Query(1, 3, 0), 2: Query(2, 2, 3)}


def _log(**kw):
    return StudyLog(asked=ASKED, **kw)


def _replay(records, start=None, allowed=(1, -1), has_target=True):
    log = start if start is not None else _log()
    for rec in records:
        log = sl.replay_answer(log, rec, allowed, has_target)
    return log


def test_records_name_their_fields_in_order_and_seconds_only_when_measured():
    q = Query(4, 2, 7)
    assert list(sl.query_record(q, 3)) == ["id", "a", "b", "round", "time"]
    rec = sl.answer_record(Answer(4, -1, 9), q)
    assert list(rec) == ["type", "seq", "query_id", "a", "b", "answer", "time"] and rec["answer"] == -1
    assert sl.answer_record(Answer(4, 1, 9, 2.34567), q)["seconds"] == 2.346
    assert list(sl.skip_record(Skip(4, 9), q)) == ["type", "seq", "query_id", "a", "b", "time"]
    assert sl.undo_record(10, 4)["type"] == "undo"
    assert list(sl.study_record("finish", 11, 3)) == ["type", "seq", "n_answered", "time"]
    with pytest.raises(ValueError, match="'continue' or 'finish'"):
        sl.study_record("stop", 11, 3)


def test_the_records_the_session_writes_replay_into_the_same_state():
    log = _log()
    live = sl.answered(log, Answer(0, 1, 0))
    live = sl.skipped(live, Skip(1, 1, 2.5))
    live = sl.undone(live, 2)
    live = sl.answered(live, Answer(1, -1, 3))
    records = [sl.answer_record(Answer(0, 1, 0), ASKED[0]), sl.skip_record(Skip(1, 1, 2.5), ASKED[1]),
               sl.undo_record(2, 1), sl.answer_record(Answer(1, -1, 3), ASKED[1])]
    replayed = _replay(json.loads(json.dumps(records)))
    assert replayed == live
    assert replayed.seq == 4 and [a.query_id for a in replayed.answers] == [0, 1] and replayed.skips == ()
    assert sl.pending(replayed) == [ASKED[2]] and sl.closed_ids(replayed) == {0, 1}


@pytest.mark.parametrize("record, match", [
    ({"type": "answer", "seq": 0, "query_id": 9, "answer": 1}, "never asked"),
    ({"type": "answer", "seq": 0, "query_id": True, "answer": 1}, "never asked"),
    ({"type": "answer", "seq": 0, "query_id": 0, "answer": 0}, "must be one of"),
    ({"type": "answer", "seq": 0, "query_id": 0, "answer": 1, "seconds": -1}, "seconds"),
    ({"type": "answer", "seq": "0", "query_id": 0, "answer": 1}, "sequence number"),
    ({"type": "undo", "seq": 0, "query_id": 0}, "does not match the last answer"),
    ({"type": "finish", "seq": 0, "n_answered": 0}, "did not go on past its target"),
    ({"type": "rewind", "seq": 0, "query_id": 0}, "unknown record type"),
])
def test_a_record_the_session_never_writes_is_refused(record, match):
    with pytest.raises(RunFolderError, match=match):
        _replay([record])


def test_answers_run_forward_once_each():
    first = {"type": "answer", "seq": 0, "query_id": 0, "answer": 1}
    with pytest.raises(RunFolderError, match="a second time"):
        _replay([first, {**first, "seq": 1}])
    with pytest.raises(RunFolderError, match="no sequence number after 0"):
        _replay([first, {"type": "answer", "seq": 0, "query_id": 1, "answer": 1}])
    with pytest.raises(RunFolderError, match="answered or skipped"):
        _replay([first, {"type": "skip", "seq": 1, "query_id": 0}])
    with pytest.raises(RunFolderError, match="it must be 1"):  # the session numbers its records 0, 1, 2, ...
        _replay([first, {"type": "answer", "seq": 2, "query_id": 1, "answer": 1}])


def test_continue_needs_a_target_and_a_growth_after_it_reopens_the_study():
    cont = {"type": "continue", "seq": 1, "n_answered": 1}
    answer = {"type": "answer", "seq": 0, "query_id": 0, "answer": 1}
    assert _replay([answer, cont]).continued
    with pytest.raises(RunFolderError, match="does not fit"):
        _replay([answer, cont], has_target=False)
    with pytest.raises(RunFolderError, match="does not fit"):
        _replay([answer, {**cont, "n_answered": 0}])
    after_growth = _replay([answer, cont, {"type": "finish", "seq": 2, "n_answered": 1}], start=_log(grown_at=3))
    assert not after_growth.continued and not after_growth.finished  # both came before the growth at seq 3
    finished = _replay([answer, cont, {"type": "finish", "seq": 2, "n_answered": 1}])
    assert finished.finished and not sl.undone(finished, 3).finished  # an undo reopens a finished study


def test_states_are_values_never_changed_in_place():
    log = _log()
    after = sl.with_query(sl.answered(log, Answer(0, 1, 0)), Query(3, 0, 1))
    assert log.answers == () and 3 not in log.asked and 3 in after.asked and log.seq == 0
    with pytest.raises(TypeError):
        after.asked[4] = Query(4, 0, 2)  # type: ignore[index]
    assert sl.last_taken(log) is None and sl.last_taken(sl.skipped(after, Skip(1, 1))) == Skip(1, 1)
    with pytest.raises(ValueError, match="no answer to undo"):
        sl.undone(log, 0)


def test_pending_refusal_names_what_is_wrong():
    log = sl.answered(_log(), Answer(0, 1, 0))
    assert sl.pending_refusal(log, 1, None) is None and sl.pending_refusal(log, np.int64(1), 3.5) is None
    assert "integer" in sl.pending_refusal(log, "1", None)
    assert "not asked" in sl.pending_refusal(log, 7, None)
    assert "already answered" in sl.pending_refusal(log, 0, None)
    assert "seconds" in sl.pending_refusal(log, 1, 86400)


def test_replay_queries_refuses_a_drive_outside_the_pool_and_a_repeated_id():
    assert sl.replay_queries([{"id": 0, "a": 1, "b": 2}], 3) == {0: Query(0, 1, 2)}
    with pytest.raises(RunFolderError, match="does not fit"):
        sl.replay_queries([{"id": 0, "a": 1, "b": 3}], 3)
    with pytest.raises(RunFolderError, match="does not fit"):
        sl.replay_queries([{"id": 0, "a": 1, "b": 2}, {"id": 0, "a": 0, "b": 2}], 3)
    with pytest.raises(RunFolderError, match="bad record"):
        sl.replay_queries([{"id": 0, "a": 1}], 3)


def test_read_logs_counts_a_torn_tail_and_drops_it(tmp_path):
    folder = StudyFolder(tmp_path)
    folder.append("queries.jsonl", sl.query_record(Query(0, 0, 1), 0))
    folder.append(ANSWERS, sl.answer_record(Answer(0, 1, 0), Query(0, 0, 1)))
    with open(tmp_path / ANSWERS, "ab") as f:
        f.write(b'{"type": "ans')
    log, good = sl.read_logs(folder, StudyLog(), 2, (1, -1), False)
    assert log.answers == (Answer(0, 1, 0),) and sl.torn_bytes(folder, good) == {"queries.jsonl": 0, ANSWERS: 13}
    sl.drop_torn_tails(folder, good)
    assert sl.torn_bytes(folder, good) == {"queries.jsonl": 0, ANSWERS: 0}


def test_grown_pool_checks_each_growth_against_its_file():
    rng = np.random.default_rng(0)
    base, more = synthetic_set(5, 6, rng), synthetic_set(3, 6, rng)
    folder = MemoryFolder()
    folder.write_pool_set(sl.pool_file(1), more)
    rec = sl.growth_record(1, more, n_before=5, budget=9, min_answers=2, n_answered=3, seq=4, note=None,
                           optimizer=None)
    assert rec["file"] == "round-001.npz" and rec["n_added"] == 3 and rec["note"] == {}
    folder.append("pool.jsonl", rec)
    grown, records = sl.grown_pool(folder, base, ("random",))
    assert grown.n == 8 and records[0]["budget"] == 9
    bad = MemoryFolder()
    bad.write_pool_set(sl.pool_file(1), more)
    bad.append("pool.jsonl", {**rec, "optimizer": "unheard_of"})
    with pytest.raises(RunFolderError, match="does not fit the pool"):
        sl.grown_pool(bad, base, ("random",))


def test_staged_leaves_nothing_when_building_fails_and_the_whole_study_when_it_works(tmp_path):
    target = StudyFolder(tmp_path / "run")

    def build(staging, lock):
        (staging.path / "config.json").write_text("{}")
        return staging, lock

    def broken(made):
        raise OSError("disk full")

    closed = []

    def close(made):
        closed.append(made[0].path)
        unlock_folder(made[1])

    with pytest.raises(OSError, match="disk full"):
        sl.staged(target, build, broken, close)
    assert closed and not target.path.exists() and list(tmp_path.iterdir()) == []
    staging, lock = sl.staged(target, build, lambda made: {"study.json": {"user": "sim"}}, close)
    unlock_folder(lock)
    assert staging.path != target.path and (target.path / "study.json").is_file() and target.exists()
    with pytest.raises(RunFolderError, match="already holds a study"):
        sl.refuse_occupied(target)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(RunFolderError, match="not empty"):
        sl.refuse_occupied(StudyFolder(tmp_path / "other"))
