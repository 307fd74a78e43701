"""The sbx (JAX) backend: train → checkpoint → crash → resume → evaluate, with the backend in config.json."""

import json

import pytest
from crashing import Crash

from prefnav.cli import main
from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.run_folder import read_run
from prefnav.rl.train import train
from prefnav.rl.train_config import AgentConfig, with_overrides


@pytest.mark.parametrize("algo", ["sac", pytest.param("drlndt", marks=pytest.mark.slow)])
def test_sbx_run_resumes_and_evaluates_with_its_backend(tmp_path, tiny_config, capsys, algo):
    config = with_overrides(tiny_config, agent={"algo": algo, "backend": "sbx", "steps": 120},
                            eval={"eval_freq": 60, "checkpoint_freq": 60})
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="simulated crash"):
        train(config, PAPER_LEARNED_WEIGHTS, out, extra_callbacks=[Crash(90)])
    assert json.loads((out / "config.json").read_text())["train"]["agent"]["backend"] == "sbx"
    with pytest.raises(ValueError, match="config differs"):  # the same run on the other backend is another run
        train(with_overrides(config, agent={"backend": "sb3"}), PAPER_LEARNED_WEIGHTS, out, resume=True)
    result = train(config, PAPER_LEARNED_WEIGHTS, out, resume=True)
    assert result.resumed_from == 60 and result.num_timesteps == 120
    assert type(read_run(out).load_model(out / "best_model.zip")).__module__ == "prefnav.rl.sbx_sac"
    capsys.readouterr()
    assert main(["evaluate", "--model", str(out / "final_model.zip"), "--episodes", "1", "--videos", "0"]) == 0
    assert "response_time" in capsys.readouterr().out


def test_train_command_resumes_on_the_runs_backend(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--weights", "paper", "--preset", "smoke", "--out", str(out), "--steps"]
    assert main([*argv, "110", "--backend", "sbx"]) == 0
    assert main([*argv, "120", "--resume"]) == 0  # no --backend: the run's own
    assert "resumed from 110" in capsys.readouterr().out
    assert read_run(out).config.agent.backend == "sbx"


def test_backend_names_are_checked(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"backend must be one of \('sb3', 'sbx'\), got 'jax'"):
        AgentConfig(backend="jax")
    with pytest.raises(ValueError, match="sbx backend trains sac and drlndt"):
        AgentConfig(algo="dqn", backend="sbx")
    with pytest.raises(SystemExit):
        main(["train", "--weights", "paper", "--backend", "jax", "--out", str(tmp_path / "x")])
    assert "invalid choice: 'jax'" in capsys.readouterr().err
