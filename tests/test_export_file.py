"""export_file: a study's records as rows, written and read back (CSV, Parquet), and the study they rebuild."""

import io

import numpy as np
import pytest

from prefnav.export_file import (
    SOLE_PARTICIPANT,
    ExportFileError,
    columns,
    log_records,
    read_export,
    rebuild_study,
    study_rows,
    write_export,
)
from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.trajectory import synthetic_set


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A study with answers, a skip, an undo and measured seconds; closed."""
    run = tmp_path_factory.mktemp("export") / "run"
    ts = synthetic_set(12, 6, np.random.default_rng(0))
    s = PreferenceSession.create(run, ts, SessionConfig(n_queries=8, n_samples=200, seed=3, check_every=0))
    user = SoftmaxUser(unit(np.arange(1.0, 7.0)))
    phi = s.scaling.apply(ts.phi)
    rng = np.random.default_rng(1)
    k = 0
    while (q := s.ask()) is not None:
        k += 1
        if k == 3:
            s.skip(q.id, seconds=3.5)
            continue
        s.tell(q.id, user.answer(phi[q.a] - phi[q.b], rng), seconds=2.0 + k)
        if k == 5:
            s.undo()
    assert s.done
    estimate = s.estimate()
    s.close()
    return run, estimate


def test_rows_hold_every_record_with_its_query_and_drives(study):
    run, est = study
    rows, names = study_rows(run)
    kinds = [r["kind"] for r in rows]
    assert kinds.count("skip") == 1 and kinds.count("undo") == 1 and [r["seq"] for r in rows] == list(range(len(rows)))
    standing = [r for r in rows if r["kind"] == "answer" and r["stands"]]
    assert len(standing) == est.n_answers == 8
    undone = [r for r in rows if r["kind"] == "answer" and not r["stands"]]
    assert len(undone) == 1 and undone[0]["seq"] == rows[[r["kind"] for r in rows].index("undo")]["seq"] - 1
    ts = PreferenceSession.inspect(run)[0].trajset
    for r in standing:
        assert r["participant"] == SOLE_PARTICIPANT and r["seconds"] >= 2.0 and r["time"] > r["asked_time"] > 0
        assert [r[f"a_{n}"] for n in names] == pytest.approx(ts.phi[r["a"]].tolist())
        assert [r[f"b_{n}"] for n in names] == pytest.approx(ts.phi[r["b"]].tolist())


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_an_export_reads_back_and_rebuilds_the_same_estimate(study, tmp_path, fmt):
    run, est = study
    rows, names = study_rows(run)
    path = tmp_path / f"answers.{fmt}"
    assert write_export(rows, names, path) == fmt
    back, back_names = read_export(path)
    assert back_names == names and back == rows
    rebuilt = PreferenceSession.open(rebuild_study(back, run, tmp_path / "rebuilt"))
    again = rebuilt.estimate()
    np.testing.assert_array_equal(again.mean, est.mean)
    assert again.expected_cosine == est.expected_cosine and rebuilt.n_skipped == 1
    rebuilt.close()


def test_pandas_reads_both_formats(study, tmp_path):
    pd = pytest.importorskip("pandas")
    run, est = study
    rows, names = study_rows(run)
    write_export(rows, names, tmp_path / "a.csv")
    write_export(rows, names, tmp_path / "a.parquet")
    for frame in (pd.read_csv(tmp_path / "a.csv"), pd.read_parquet(tmp_path / "a.parquet")):
        assert list(frame.columns) == list(columns(names)) and len(frame) == len(rows)
        assert int(((frame["kind"] == "answer") & (frame["stands"] == True)).sum()) == est.n_answers  # noqa: E712


def test_standard_output_gets_the_csv(study):
    run, _ = study
    rows, names = study_rows(run)
    buf = io.BytesIO()
    write_export(rows, names, "-", stdout=buf)
    text = buf.getvalue().decode()
    assert text.splitlines()[0] == ",".join(columns(names)) and len(text.splitlines()) == len(rows) + 1


def test_a_query_never_closed_between_others_is_numbered_away(study):
    run, _ = study
    rows, _ = study_rows(run)
    later = [dict(r, query_id=r["query_id"] + 1) if r["query_id"] is not None and r["query_id"] >= 3 else r
             for r in rows]  # as if query 3 had been asked and left pending
    queries, answers = log_records(later)
    assert [q["id"] for q in queries] == list(range(len(queries))) and all("round" not in q for q in queries)
    assert {a["query_id"] for a in answers if "query_id" in a} <= set(range(len(queries)))


@pytest.mark.parametrize("edit, says", [
    (lambda t: t.replace("answer,", "answr,", 1), "not an export"),
    (lambda t: t.replace("\n" + t.splitlines()[1], "\n" + t.splitlines()[1].replace(",answer,", ",guess,"), 1),
     "kind must be one of"),
    (lambda t: t.replace("True", "yes", 1), "not True or False"),
    (lambda t: t + "1,2\n", "fields"),
])
def test_a_damaged_export_is_one_clear_error(study, tmp_path, edit, says):
    run, _ = study
    rows, names = study_rows(run)
    path = tmp_path / "a.csv"
    write_export(rows, names, path)
    path.write_text(edit(path.read_text()))
    with pytest.raises(ExportFileError, match=says):
        read_export(path)
