import csv
import json

import pytest

from prefnav.cli import main


@pytest.mark.slow  # ≈ 16 s: eight studies and the timing runs compile NUTS and Metropolis per shape; the samplers,
# optimizers and session it drives are tested by default (tests/learning, tests/querying, tests/test_session.py)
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


@pytest.mark.slow  # ≈ 8 s; test_bench_preference_smoke covers the command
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


@pytest.mark.slow  # ≈ 12 s: two full bench runs; the smoke test covers the command
def test_bench_preference_pools_disjoint_runs(tmp_path, capsys):
    a, b, pooled = tmp_path / "a", tmp_path / "b", tmp_path / "p"
    for out, first in ((a, 0), (b, 1)):
        assert main(["bench", "preference", "--preset", "smoke", "--configs", "mutual_information+nuts",
                     "--seeds", "1", "--first-seed", str(first), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["bench", "preference", "--pool", str(a), str(b), str(a), "--out", str(pooled)]) == 0
    assert "over 2 seeds" in capsys.readouterr().out
    rows = list(csv.DictReader(open(pooled / "results.csv")))
    assert sorted({r["seed"] for r in rows}) == ["0", "1"] and len(rows) == 2 * 4  # a given twice counts once
    assert json.loads((pooled / "summary.json").read_text())["n_seeds"] == 2
    assert (pooled / "fig6.png").stat().st_size > 1000
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "results.csv").write_text("seed,optimizer\nx,y\n")
    assert main(["bench", "preference", "--pool", str(tmp_path / "bad"), "--out", str(tmp_path / "q")]) == 2
    assert "not a bench preference results.csv" in capsys.readouterr().err
    assert main(["bench", "preference", "--pool", str(tmp_path / "none"), "--out", str(tmp_path / "q")]) == 2
