import csv
import json

from prefnav.cli import main


def test_bench_preference_smoke(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bench", "preference", "--preset", "smoke", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mutual_information" in text and "one whole iteration" in text
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert {(r["optimizer"], r["belief"]) for r in rows} == {
        ("random", "metropolis"), ("random", "nuts"), ("mutual_information", "metropolis"),
        ("mutual_information", "nuts")}
    assert len(rows) == 4 * 2 * 4  # configurations × seeds × queries
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timing"][0]["total_cpu_ms"] > 0
    assert (out / "fig6.png").stat().st_size > 1000
