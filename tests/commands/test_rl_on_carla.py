"""`prefnav train` and `prefnav evaluate` with --sim carla, against the fake `carla` module."""

import json

from prefnav.cli import main

CARLA = ["--sim", "carla", "--carla-timeout-s", "0.5"]


def test_train_and_evaluate_on_carla(tmp_path, fake_server):
    out = tmp_path / "sac"
    assert main(["train", "--algo", "sac", "--weights", "paper", "--preset", "smoke", "--out", str(out), *CARLA]) == 0
    record = json.loads((out / "config.json").read_text())
    train = record["train"]
    assert train["env"]["factory"] == "prefnav.sim.carla_env:make_carla"
    assert train["env"]["town"]["timeout_s"] == 0.5 and train["env"]["max_route_m"] is None
    assert train["env"]["town"]["max_steps"] == 60  # the smoke preset's episode settings carry over
    assert fake_server.alive_actors() == [] and fake_server.settings.synchronous_mode is False
    ev = tmp_path / "ev"
    model = out / "best_model.zip"
    assert main(["evaluate", "--model", str(model), "--episodes", "2", "--videos", "0", "--out", str(ev), *CARLA]) == 0
    result = json.loads((ev / "evaluation.json").read_text())
    episodes = result["episodes"]
    assert result["n_episodes"] == 2 and [e["seed"] for e in episodes] == [result["seed"], result["seed"] + 1]
    # every episode on the server ended in one of the four endings, within the preset's step limit
    assert all(e["outcome"] in {"success", "collision", "long_time", "timeout"} for e in episodes)
    assert all(1 <= e["length"] <= 60 for e in episodes)
    assert all(e["success"] == (e["outcome"] == "success") for e in episodes)
    # and the paper's metrics summarise those episodes
    assert result["success_rate"] == sum(e["success"] for e in episodes) / 2
    assert result["mean_length"] == sum(e["length"] for e in episodes) / 2
    assert fake_server.alive_actors() == []


def test_unreachable_server_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CARLA_PORT", "notaport")
    argv = ["train", "--weights", "paper", "--preset", "smoke", "--out", str(tmp_path / "x"), "--sim", "carla"]
    assert main(argv) == 2
    assert "bad CARLA settings" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_lost_server_during_training_is_a_clear_error(tmp_path, capsys, fake_server):
    fake_server.disconnect()  # the server is gone before the first reset
    argv = ["train", "--weights", "paper", "--preset", "smoke", "--out", str(tmp_path / "x"), *CARLA]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err
