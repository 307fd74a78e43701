import csv
import json

import pytest

from prefnav.cli import main


@pytest.mark.slow  # ~45 s: five people's beliefs (the reference's prior draws of β and ε dominate)
def test_bench_people_tiny(tmp_path, capsys):
    """The tiny preset through the CLI: both scenarios' per-study files, studies.csv, summary.csv / summary.json and
    the table; a rerun skips the studies found and other settings are refused."""
    from prefnav.bench.people import PEOPLE, study_path

    out = tmp_path / "p"
    argv = ["bench", "people", "--preset", "tiny", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "consistent" in text and "p4 random" in " ".join(text.split()) and "2 studies run" in text
    for scenario in ("pooled", "mixed"):
        rec = json.loads(study_path(out, scenario, 0).read_text())
        assert [r["name"] for r in rec["final"]] == list(PEOPLE)
        assert rec["stop"]["n_answers"] == 5 * 3 and all(rec["stop"][f"n_{p}"] == 3 for p in PEOPLE)
        assert all(isinstance(r["flags"], list) for r in rec["final"])
    mixed = json.loads(study_path(out, "mixed", 0).read_text())
    assert mixed["stop"]["other_persona"] not in ("", mixed["stop"]["persona"])
    watched = [h for h in mixed["history"] if not h.get("checkpoint")]
    assert {h["participant"] for h in watched} <= {"p4", "p5"} and watched  # p5 from the 2nd
    # at the checkpoint (2 answers each) everyone's flags and evidences are read
    at = [h for h in mixed["history"] if h.get("checkpoint")]
    assert sorted(h["participant"] for h in at) == ["p1", "p2", "p3", "p4", "p5"]
    assert all(h["n_own"] == 2 and {"log_shared", "log_own", "log_random"} <= set(h) for h in at)
    summary = json.loads((out / "summary.json").read_text())
    rows = {r["scenario"]: r for r in summary["rows"]}
    assert set(rows) == {"pooled", "mixed"} and all(r["studies"] == 1 for r in rows.values())
    assert rows["pooled"]["consistent_total"] == 5 and rows["mixed"]["consistent_total"] == 3
    assert -1 <= rows["pooled"]["median_cosine"] <= 1 and "p5_differs_ever" in rows["mixed"]
    assert len(list(csv.DictReader(open(out / "studies.csv")))) == 2
    assert len(list(csv.DictReader(open(out / "summary.csv")))) == 2
    assert json.loads((out / "config.json").read_text())["session"]["n_queries"] == 15
    assert main(argv) == 0 and "0 studies run, 2 in the table" in capsys.readouterr().out
    assert main(argv + ["--answers-each", "4"]) == 2
    assert "other settings (answers_each, session)" in capsys.readouterr().err


def test_bench_people_bad_scenario(tmp_path, capsys):
    assert main(["bench", "people", "--preset", "tiny", "--scenarios", "pooled,chaos", "--out",
                 str(tmp_path / "p")]) == 2
    assert "unknown scenarios" in capsys.readouterr().err
