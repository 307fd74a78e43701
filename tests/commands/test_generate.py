"""`prefnav generate`: output files and argument errors."""

import csv
import json

import pytest

from prefnav.cli import main
from prefnav.trajectory import TrajectorySet


def test_generate_smoke_writes_outputs(tmp_path):
    out = tmp_path / "gen"
    assert main(["generate", "--out", str(out), "--preset", "smoke", "--seed", "2"]) == 0
    ts = TrajectorySet.load(out / "trajectories.npz")
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["fingerprint"] == ts.fingerprint() and cfg["n"] == ts.n
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert sum(int(r["n"]) for r in rows) == ts.n
    assert (out / "trajectories.png").stat().st_size > 1000


def test_generate_options_reach_the_set(tmp_path):
    out = tmp_path / "g"
    assert main(["generate", "--out", str(out), "--n", "4", "--max-steps", "30", "--town-seed", "1"]) == 0
    ts = TrajectorySet.load(out / "trajectories.npz")
    assert ts.n == 4 and ts.meta["town_config"]["town_seed"] == 1
    assert max(ts.length(i) for i in range(ts.n)) <= 30


@pytest.mark.parametrize("argv", [["--n", "1"], ["--max-steps", "0"], ["--seed", "-1"]])
def test_bad_arguments_exit_2(tmp_path, argv, capsys):
    assert main(["generate", "--out", str(tmp_path / "x"), *argv]) == 2
    assert "error" in capsys.readouterr().err


def test_out_is_a_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    assert main(["generate", "--out", str(f), "--preset", "smoke"]) == 2
