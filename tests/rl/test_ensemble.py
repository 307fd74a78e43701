"""rl.ensemble: a run's kept snapshots and final model act as the mean of their deterministic actions; `prefnav
evaluate --ensemble` drives them together and refuses a run that kept none."""

import json

import numpy as np
import pytest

from prefnav.cli import main
from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.ensemble import MeanAction, load_snapshot_ensemble, snapshot_members
from prefnav.rl.envs import make_env
from prefnav.rl.run_folder import read_run
from prefnav.rl.train import train
from prefnav.rl.train_config import with_overrides


@pytest.fixture
def kept_run(tmp_path, tiny_config):
    config = with_overrides(tiny_config, eval={"eval_freq": 40, "checkpoint_freq": 80, "keep_candidates": 2,
                                               "select_episodes": 1, "select_seed": 20_000})
    out = tmp_path / "run"
    train(config, PAPER_LEARNED_WEIGHTS, out)
    return out


def test_the_ensemble_acts_as_the_mean_of_its_members(kept_run):
    run = read_run(kept_run)
    members = snapshot_members(kept_run)
    assert len(members) >= 2 and all(p.parent.name == "candidates" for p in members[:-1])
    ensemble = load_snapshot_ensemble(run)
    assert ensemble.names == [str(p.relative_to(kept_run)) for p in members]
    env = make_env(run.spec)
    obs = np.stack([env.reset(seed=k)[0] for k in range(8)])
    env.close()
    each = np.stack([m.predict(obs, deterministic=True)[0] for m in ensemble.models])
    assert not np.allclose(each[0], each[-1])  # the members differ, so the mean is not any one of them
    np.testing.assert_allclose(ensemble.predict(obs)[0], each.mean(axis=0), atol=1e-6)
    alone = MeanAction(ensemble.models[:1])
    np.testing.assert_allclose(alone.predict(obs)[0], each[0], atol=1e-6)
    with pytest.raises(ValueError, match="at least one model"):
        MeanAction([])


def test_evaluate_drives_the_ensemble_and_refuses_a_run_that_kept_no_snapshots(kept_run, tmp_path, capsys,
                                                                                tiny_config):
    out = tmp_path / "eval"
    assert main(["evaluate", "--model", str(kept_run / "best_model.zip"), "--episodes", "2", "--videos", "0",
                 "--ensemble", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    record = json.loads((out / "evaluation.json").read_text())
    assert record["ensemble"] == [str(p.relative_to(kept_run)) for p in snapshot_members(kept_run)]
    assert "the ensemble: candidates/step_" in printed and record["n_episodes"] == 2
    plain = tmp_path / "plain"
    train(tiny_config, PAPER_LEARNED_WEIGHTS, plain)  # keep_candidates 0
    assert main(["evaluate", "--model", str(plain / "final_model.zip"), "--episodes", "1", "--videos", "0",
                 "--ensemble"]) == 2
    assert "kept no candidate snapshots" in capsys.readouterr().err


def test_a_snapshot_of_the_final_step_stands_for_the_final_model(kept_run):
    from prefnav.rl.callbacks import candidate_path
    from prefnav.rl.select import final_step, kept_snapshots

    step = final_step(kept_run)
    last = candidate_path(kept_run, step)
    assert step == 240 and last in kept_snapshots(kept_run)  # the last evaluation was among the two best
    members = snapshot_members(kept_run)
    assert members == kept_snapshots(kept_run)  # the final model only one update past it: not a second member
    last.unlink()
    assert snapshot_members(kept_run) == [*kept_snapshots(kept_run), kept_run / "final_model.zip"]
    (kept_run / "final.json").write_text('{"num_timesteps": "240"}')
    with pytest.raises(ValueError, match="num_timesteps must be"):
        snapshot_members(kept_run)
