import pytest

from prefnav.fsio import append_jsonl, atomic_write_json, drop_torn_tail, read_jsonl


def test_append_and_torn_tail(tmp_path):
    p = tmp_path / "a.jsonl"
    append_jsonl(p, {"a": 1})
    append_jsonl(p, {"a": 2})
    with open(p, "ab") as f:
        f.write(b'{"a": 3')  # a crash mid-append
    recs, good = read_jsonl(p)
    assert [r["a"] for r in recs] == [1, 2]
    assert drop_torn_tail(p, good)
    append_jsonl(p, {"a": 4})
    assert [r["a"] for r in read_jsonl(p)[0]] == [1, 2, 4]


def test_corrupt_middle_line_raises(tmp_path):
    p = tmp_path / "a.jsonl"
    p.write_text('{"a": 1}\nnot json\n{"a": 2}\n')
    with pytest.raises(ValueError, match="corrupt line 2"):
        read_jsonl(p)


def test_atomic_json_leaves_no_temp(tmp_path):
    atomic_write_json(tmp_path / "c.json", {"x": 1})
    assert [p.name for p in tmp_path.iterdir()] == ["c.json"]


def test_atomic_csv_header_and_columns(tmp_path):
    import csv

    from prefnav.fsio import atomic_write_csv

    atomic_write_csv(tmp_path / "t.csv", [{"a": 1, "b": 2}, {"a": 3, "b": 4}])
    assert list(csv.DictReader(open(tmp_path / "t.csv"))) == [{"a": "1", "b": "2"}, {"a": "3", "b": "4"}]
    atomic_write_csv(tmp_path / "u.csv", [{"a": 1, "x": 9}], ["a"], lineterminator="\n", extrasaction="ignore")
    assert (tmp_path / "u.csv").read_text() == "a\n1\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "u.csv"]


def test_a_failed_append_is_rolled_back(tmp_path, monkeypatch):
    import os

    import pytest

    from prefnav.fsio import append_jsonl, read_jsonl

    path = tmp_path / "log.jsonl"
    append_jsonl(path, {"a": 1})
    before = path.read_bytes()
    real_fsync = os.fsync

    def full_disk(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError):
        append_jsonl(path, {"a": 2})
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert path.read_bytes() == before and read_jsonl(path)[0] == [{"a": 1}]
