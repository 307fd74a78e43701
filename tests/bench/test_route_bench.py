"""`prefnav bench route`: routes on the packaged Town10HD map through the offline carla client, with and without
lane changes; its run folder; a clear error without the client."""

from __future__ import annotations

import csv
import json
import sys

import pytest

from prefnav.cli import main


def run_bench(tmp_path, name: str, *extra: str) -> tuple[int, dict, list[dict]]:
    out = tmp_path / name
    rc = main(["bench", "route", "--pairs", "40", "--seed", "3", "--out", str(out), *extra])
    summary = json.loads((out / "summary.json").read_text()) if rc == 0 else {}
    rows = list(csv.DictReader((out / "routes.csv").open())) if rc == 0 else []
    return rc, summary, rows


def test_bench_route_smoke_reports_both_ways_and_writes_its_run_folder(tmp_path, capsys):
    pytest.importorskip("carla", reason="the real CARLA client is not installed: pip install -e '.[carla]'")
    rc, summary, rows = run_bench(tmp_path, "a")
    assert rc == 0
    text = capsys.readouterr().out
    assert "lane changes" in text and "no lane changes" in text and "routable only with lane changes" in text
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert config["map"] == "Town10HD" and config["pairs"] == 40 and config["seed"] == 3
    with_lc, without = summary["lane_changes"], summary["no_lane_changes"]
    assert with_lc["routable_fraction"] == 1.0 and without["routable_fraction"] < 1.0
    assert with_lc["ratio_median"] < without["ratio_median"] and with_lc["ratio_p90"] <= without["ratio_p90"]
    assert summary["comparison"]["routable_only_with_lane_changes"] == 40 - without["routable"]
    assert 0 < with_lc["plan_ms_median"] < 100 and summary["lanes"] == 168
    assert len(rows) == 40 and all(r["lane_changes_routable"] == "True" for r in rows)
    assert any(int(r["lane_changes_lane_changes"]) > 0 for r in rows)


def test_bench_route_draws_the_same_pairs_for_the_same_seed(tmp_path):
    pytest.importorskip("carla", reason="the real CARLA client is not installed: pip install -e '.[carla]'")
    _, _, a = run_bench(tmp_path, "a")
    _, _, b = run_bench(tmp_path, "b")
    _, _, c = run_bench(tmp_path, "c", "--seed", "4")

    def routes(rows):
        return [(r["start"], r["goal"], r["lane_changes_length_m"]) for r in rows]

    assert routes(a) == routes(b) and routes(a) != routes(c)


def test_bench_route_without_the_carla_client_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "carla", None)  # `import carla` raises ImportError
    assert main(["bench", "route", "--pairs", "5", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "prefnav[carla]" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_bench_route_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["bench", "route", "--pairs", "0"]) == 2
    assert main(["bench", "route", "--spacing-m", "0"]) == 2
