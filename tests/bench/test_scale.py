import csv
import json
import math

import pytest

from prefnav.bench import scale
from prefnav.cli import main


def _rows(n, seed, arm, cos, select_ms, answers=(1, 2)):
    return [{"n_drives": n, "seed": seed, "arm": arm, "path": "candidates", "n_answers": a, "first": int(a == 1),
             "select_cpu_ms": select_ms, "update_cpu_ms": 10.0, "cos_mean": cos + 0.01 * a,
             "mi_ratio": 1.0 if arm == "choose_pairs" and a == 1 else math.nan} for a in answers]


def _result(n, seeds, select_ms, exact_ms=None):
    rows = []
    for s in seeds:
        rows += _rows(n, s, "choose_pairs", 0.5 + 0.1 * s, select_ms)
        if exact_ms is not None:
            rows += _rows(n, s, "all_pairs", 0.5, exact_ms)
    return {"n_drives": n, "seeds": list(seeds), "rows": rows, "first_query_s": 2.0, "first_query_warm_s": [],
            "peak_rss_bytes": 5e8, "peak_rss_with_exact_bytes": 9e8}


def test_summary_pairs_the_arms_and_measures_growth(tmp_path):
    cfg = scale.ScaleBenchConfig(sizes=(100, 1000), seeds=2, answers=(1, 2), exact_max=100)
    results = [_result(100, (0,), 4.0, exact_ms=40.0), _result(100, (1,), 4.0, exact_ms=40.0),
               _result(1000, (0, 1), 10.0)]
    by_n = {r["n_drives"]: r for r in scale.summarise(cfg, results)}
    small, large = by_n[100], by_n[1000]
    assert small["seeds"] == 2 and small["pairs"] == 4950
    assert small["select_ms_median"] == 4.0 and small["exact_over_selection"] == 10.0
    assert small["cos_diff_at_2"] == pytest.approx(0.05) and small["cos_diff_se_at_2"] == pytest.approx(0.05)
    assert small["mi_ratio_mean"] == 1.0 and small["peak_rss_gb"] == 0.5 and small["peak_rss_with_exact_gb"] == 0.9
    assert math.isnan(large["exact_select_ms_median"]) and math.isnan(large["cos_diff_at_1"])
    assert large["growth_from_previous"] == 2.5 and math.isnan(small["growth_from_previous"])
    assert scale.plot(list(by_n.values()), tmp_path / "s.png").stat().st_size > 1000


def test_seeds_are_split_over_processes():
    cfg = scale.ScaleBenchConfig(sizes=(50, 200), seeds=5, first_seed=3, seeds_per_process=2)
    assert [(n, g) for n, g, _ in scale._tasks(cfg)] == [(50, (3, 4)), (50, (5, 6)), (50, (7,)), (200, (3, 4)),
                                                         (200, (5, 6)), (200, (7,))]


@pytest.mark.parametrize("flags,message", [(["--sizes", "1,50"], "sizes"), (["--answers", "0"], "answers"),
                                           (["--optimizer", "oracle"], "unknown optimizer")])
def test_bad_settings_are_usage_errors(tmp_path, capsys, flags, message):
    assert main(["bench", "scale", "--tiny", *flags, "--out", str(tmp_path / "b")]) == 2
    assert message in capsys.readouterr().err


def test_sizes_must_be_integers(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["bench", "scale", "--sizes", "5x", "--out", str(tmp_path / "b")])
    assert "comma-separated" in capsys.readouterr().err


@pytest.mark.slow  # ≈ 10 s: two fresh processes compile NUTS and the scores; the selection is tested by default
def test_bench_scale_tiny(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bench", "scale", "--tiny", "--out", str(out)]) == 0
    assert "choose_pairs" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert {(r["n_drives"], r["arm"]) for r in rows} == {("12", "choose_pairs"), ("300", "choose_pairs"),
                                                         ("300", "all_pairs")}
    assert len(rows) == 3 * 3  # (size, arm) × answers
    summary = [json.loads(line) for line in open(out / "summary.jsonl")]
    assert [r["n_drives"] for r in summary] == [12, 300] and summary[1]["path"] == "candidates"
    assert summary[1]["mi_ratio_mean"] > 0.9 and summary[0]["peak_rss_gb"] > 0
    assert json.loads((out / "config.json").read_text())["bench"] == "scale"
    assert (out / "scale.png").stat().st_size > 1000 and (out / "summary.csv").exists()
