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
