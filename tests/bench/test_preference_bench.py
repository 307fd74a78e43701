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


def test_bench_preference_chosen_configs_and_seed_range(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bench", "preference", "--preset", "smoke", "--configs", "mutual_information+nuts",
                 "--first-seed", "7", "--seeds", "1", "--allow-repeats", "--n-samples", "100", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert {(r["optimizer"], r["belief"], r["seed"]) for r in rows} == {("mutual_information", "nuts", "7")}
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["allow_repeats"] is True and cfg["n_samples"] == 100 and cfg["first_seed"] == 7
    assert json.loads((out / "summary.json").read_text())["mi_nuts_ahead_of_mi_metropolis_all"] is None


def test_bench_preference_rejects_unknown_config(tmp_path, capsys):
    assert main(["bench", "preference", "--preset", "smoke", "--configs", "mutual_information+gibbs",
                 "--out", str(tmp_path / "b")]) == 2
    assert "optimizer+belief" in capsys.readouterr().err
