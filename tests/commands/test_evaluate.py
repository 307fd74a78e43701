import json

from prefnav.cli import main


def test_evaluate_command_smoke(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--algo", "drlndt", "--weights", "hand", "--steps", "150", "--out", str(run),
                 "--preset", "smoke"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--model", str(run / "best_model.zip"), "--episodes", "2", "--videos", "1"]) == 0
    out = capsys.readouterr().out
    assert "response_time" in out and "where episodes ended" in out
    result = json.loads((run / "evaluate" / "evaluation.json").read_text())
    assert result["n_episodes"] == 2 and result["response_time"] > 0 and len(result["videos"]) == 1
    assert sum(row["n"] for row in result["endings"].values()) == 2
    assert all("road_kind" in ep["ending"] and "route_progress" in ep["ending"] for ep in result["episodes"])
    assert main(["evaluate", "--model", str(tmp_path / "missing.zip")]) == 2


def test_evaluate_unbounded_drops_the_route_bound(tmp_path, capsys):
    from prefnav.rl.envs import EnvConfig
    from prefnav.rl.train import train
    from prefnav.rl.train_config import AgentConfig, EvalConfig, TrainConfig

    run = tmp_path / "run"
    town = {"blocks": (2, 2), "camera_hw": (32, 32), "max_steps": 30}
    cfg = TrainConfig(AgentConfig(steps=80, learning_starts=40, batch_size=16, buffer_size=200, net_arch=(16, 16)),
                      EnvConfig(town=town, pixels=4, max_route_m=60.0, min_throttle=-0.5),
                      EvalConfig(eval_freq=80, eval_episodes=1, checkpoint_freq=80))
    train(cfg, (1.0, 0.2, 0.9, 0.4, 0.01, 0.001), run)
    for flag in ([], ["--unbounded"]):
        out = tmp_path / f"eval{len(flag)}"
        assert main(["evaluate", "--model", str(run / "best_model.zip"), "--episodes", "2", "--videos", "0",
                     "--out", str(out), *flag]) == 0
        result = json.loads((out / "evaluation.json").read_text())
        assert result["unbounded"] is bool(flag) and result["n_episodes"] == 2
