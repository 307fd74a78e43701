import json

from prefnav.cli import main

TINY = ["--rounds", "1", "--first-answers", "3", "--answers-per-round", "2", "--max-answers-per-round", "3",
        "--drives", "2", "--sample-policies", "0", "--preset", "smoke", "--round-steps", "150", "--final-steps", "150",
        "--eval-episodes", "2", "--backend", "sb3"]


def test_loop_command_smoke_and_its_errors(tmp_path, capsys):
    pool = tmp_path / "pool"
    assert main(["generate", "--out", str(pool), "--n", "6", "--preset", "smoke"]) == 0
    capsys.readouterr()
    # a pool from another world than the training task's town is refused before anything is trained
    assert main(["loop", "--out", str(tmp_path / "a"), "--trajectories", str(pool), *TINY]) == 2
    assert "another world" in capsys.readouterr().err
    assert main(["loop", "--out", str(tmp_path / "b"), *TINY, "--drives", "1"]) == 2
    assert "drives" in capsys.readouterr().err
    assert main(["loop", "--out", str(tmp_path / "c"), *TINY, "--ask-on-optimizer", "oracle"]) == 2
    assert "unknown ask_on_optimizer 'oracle'" in capsys.readouterr().err
    out = tmp_path / "loop"
    assert main(["loop", "--out", str(out), *TINY]) == 0
    err = capsys.readouterr().err
    assert "round 1: the policy" in err and "final policy success" in err and "round wall time" in err
    assert (out / "report.md").is_file() and (out / "trajectories" / "trajectories.npz").is_file()
    assert json.loads((out / "final" / "policy" / "config.json").read_text())["warm_start"].endswith("round-1/policy")
    fresh = tmp_path / "fresh"
    assert main(["loop", "--out", str(fresh), *TINY, "--fresh-policies", "--rounds", "0"]) == 0
    assert json.loads((fresh / "loop.json").read_text())["config"]["carry_policy"] is False
