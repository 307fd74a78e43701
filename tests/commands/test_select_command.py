import csv

from prefnav.cli import main
from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.envs import EnvConfig
from prefnav.rl.select import read_selection
from prefnav.rl.train import train
from prefnav.rl.train_config import AgentConfig, EvalConfig, TrainConfig

TINY = TrainConfig(AgentConfig(steps=240, learning_starts=60, batch_size=16, buffer_size=500, net_arch=(16, 16)),
                   EnvConfig(town={"blocks": (2, 2), "camera_hw": (32, 32), "max_steps": 40}),
                   EvalConfig(eval_freq=40, eval_episodes=1, checkpoint_freq=80))


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _kept_steps(out):
    return sorted(int(p.stem.removeprefix("step_")) for p in (out / "candidates").glob("step_*.zip"))


def test_select_command_on_a_run_that_kept_no_snapshots(tmp_path, capsys):
    out = tmp_path / "run"
    train(TINY, PAPER_LEARNED_WEIGHTS, out)
    periodic_best = (out / "best_model.zip").read_bytes()
    best_step = max((float(r["mean_reward"]), -int(r["timestep"])) for r in _rows(out / "eval.csv"))
    assert main(["select", "--run", str(out), "--episodes", "2", "--seed", "30000"]) == 0
    printed = capsys.readouterr().out
    assert "chosen" in printed and "best_model.zip is now" in printed
    kept = _kept_steps(out)
    assert kept == [-best_step[1]] and (out / "candidates" / f"step_{kept[0]:010d}.zip").read_bytes() == periodic_best
    record = read_selection(out)
    assert [r["model"] for r in record["candidates"]][-1] == "final_model.zip" or kept == [240]
    assert (out / "best_model.zip").read_bytes() == (out / record["chosen"]).read_bytes()
    assert main(["select", "--run", str(out), "--episodes", "2", "--seed", "30000"]) == 0  # again: the same
    assert _kept_steps(out) == kept and read_selection(out)["chosen"] == record["chosen"]
    capsys.readouterr()
    assert main(["select", "--run", str(out), "--episodes", "2", "--seed", "10000"]) == 2
    assert "overlap the periodic evaluation" in capsys.readouterr().err
    assert main(["select", "--run", str(tmp_path), "--episodes", "2"]) == 2
    assert "not a finished training run" in capsys.readouterr().err
