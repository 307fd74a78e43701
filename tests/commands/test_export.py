import csv

from prefnav.cli import main


def test_export_writes_a_table_of_the_answers_and_refuses_a_non_study(tmp_path, capfdbinary):
    run = tmp_path / "run"
    assert main(["learn", "--out", str(run), "--synthetic", "10", "--queries", "3", "--samples", "200"]) == 0
    out = tmp_path / "answers.csv"
    assert main(["export", str(run), "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out)))
    assert [r["kind"] for r in rows] == ["answer"] * 3 and {r["participant"] for r in rows} == {"person"}
    capfdbinary.readouterr()
    assert main(["export", str(run), "--out", "-"]) == 0
    assert capfdbinary.readouterr().out == out.read_bytes()  # the same table on standard output
    assert main(["export", str(tmp_path), "--out", str(tmp_path / "x.csv")]) == 2
    assert b"holds no study" in capfdbinary.readouterr().err and not (tmp_path / "x.csv").exists()
