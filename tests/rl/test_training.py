import csv
import json

import numpy as np
import pytest
from crashing import Crash

from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.callbacks import window_metrics
from prefnav.rl.envs import EnvConfig
from prefnav.rl.run_folder import latest_checkpoint, read_run
from prefnav.rl.train import train
from prefnav.rl.train_config import LEGACY_ENV_NAMES, AgentConfig, EvalConfig, TrainConfig, with_overrides


def test_window_metrics_follow_the_paper():
    lengths = list(range(1, 151))
    rewards = [float(x) for x in range(150)]
    m = window_metrics(lengths, rewards, successes=30, episodes=150, window=100)
    assert m == {"mean_length": np.mean(range(51, 151)), "mean_reward": np.mean(range(50, 150)),
                 "success_rate": 0.2}


def flat(train: dict) -> dict:
    """A nested config.json "train" in the flat layout of run folders from before the split."""
    old_name = {new: old for old, new in LEGACY_ENV_NAMES.items()}
    return {**train["agent"], **train["eval"], **{old_name.get(k, k): v for k, v in train["env"].items()}}


def test_config_validation_and_round_trip(tiny_config):
    with pytest.raises(ValueError, match="unknown TrainConfig keys"):
        TrainConfig.from_dict({"algo": "sac", "lr": 1})
    with pytest.raises(ValueError, match="unknown TrainConfig.agent keys"):
        TrainConfig.from_dict({"agent": {"lr": 1}})
    with pytest.raises(ValueError, match="algo"):
        AgentConfig(algo="ppo")
    with pytest.raises(ValueError, match="eval_freq"):
        EvalConfig(eval_freq=0)
    c = TrainConfig.from_dict({**TrainConfig().to_dict(), "agent": {"transformer": {"history_len": 3}}})
    assert c.agent.transformer.history_len == 3 and c.history_len == 0
    drl = with_overrides(tiny_config, agent={"algo": "drlndt", "steps": None})
    assert drl.history_len == 4 and drl.agent.steps == tiny_config.agent.steps
    record = json.loads(json.dumps(drl.to_dict()))  # what config.json holds, read back
    assert set(record) == {"agent", "env", "eval"} and TrainConfig.from_dict(record).to_dict() == record
    assert TrainConfig.from_flat(flat(record)).to_dict() == record == TrainConfig.from_dict(flat(record)).to_dict()
    assert not EnvConfig().one_world and EnvConfig(factory="prefnav.sim.carla_env:make_carla").one_world


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("algo", ["sac", "drlndt"])
def test_train_writes_metrics_and_models(tmp_path, tiny_config, algo):
    config = with_overrides(tiny_config, agent={"algo": algo})
    result = train(config, PAPER_LEARNED_WEIGHTS, tmp_path / algo, weights_source="paper")
    out = tmp_path / algo
    assert result.num_timesteps == 240 and result.steps_per_s > 0 and result.episodes >= 5
    rows = _rows(out / "metrics.csv")
    assert len(rows) == result.episodes
    lengths = [int(r["ep_length"]) for r in rows]
    assert float(rows[-1]["mean_length"]) == pytest.approx(np.mean(lengths[-100:]))
    assert [int(r["timestep"]) for r in rows] == sorted(int(r["timestep"]) for r in rows)
    assert len(_rows(out / "eval.csv")) == 2  # at 120 and 240
    for name in ("best_model.zip", "final_model.zip", "final.json", "config.json"):
        assert (out / name).is_file()
    assert any((out / "tb").rglob("events.out.tfevents*"))
    with pytest.raises(FileExistsError):
        train(config, PAPER_LEARNED_WEIGHTS, out)


def test_crash_and_resume(tmp_path, tiny_config):
    config = with_overrides(tiny_config, agent={"algo": "drlndt"})
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="simulated crash"):
        train(config, PAPER_LEARNED_WEIGHTS, out, extra_callbacks=[Crash(200)])
    ckpt = latest_checkpoint(out)
    assert ckpt is not None and ckpt.name == "step_0000000160"
    saved = json.loads((ckpt / "callbacks.json").read_text())["states"]["metrics"]
    assert not (out / "final.json").exists()
    with pytest.raises(ValueError, match="config differs"):
        train(with_overrides(config, agent={"batch_size": 8}), PAPER_LEARNED_WEIGHTS, out, resume=True)
    result = train(config, PAPER_LEARNED_WEIGHTS, out, resume=True)
    assert result.resumed_from == 160 and result.num_timesteps == 240
    rows = _rows(out / "metrics.csv")
    steps = [int(r["timestep"]) for r in rows]
    assert steps == sorted(steps) and len(set(zip(steps, [r["episodes"] for r in rows], strict=True))) == len(rows)
    assert [int(r["episodes"]) for r in rows] == list(range(1, len(rows) + 1))
    assert sum(s <= 160 for s in steps) == saved["n_rows"]
    assert [int(r["timestep"]) for r in _rows(out / "eval.csv")] == [120, 240]


def test_parallel_envs(tmp_path, tiny_config):
    config = with_overrides(tiny_config, agent={"algo": "drlndt", "n_envs": 2, "steps": 160},
                            eval={"eval_freq": 160, "checkpoint_freq": 160})
    result = train(config, PAPER_LEARNED_WEIGHTS, tmp_path / "par")
    assert result.num_timesteps == 160 and result.episodes >= 4
    assert json.loads((tmp_path / "par" / "final.json").read_text())["num_timesteps"] == 160


def test_a_run_from_before_named_features_resumes(tmp_path, tiny_config):
    """An older run folder: a flat config.json written before feature_names / env_kind / dqn existed, and a
    checkpoint whose callback states are a list. It reads back as the same run and resumes."""
    config = with_overrides(tiny_config, agent={"steps": 80}, eval={"eval_freq": 80, "checkpoint_freq": 80})
    out = tmp_path / "old"
    train(config, PAPER_LEARNED_WEIGHTS, out)
    record = json.loads((out / "config.json").read_text())
    del record["feature_names"]
    record["train"] = flat(record["train"])
    for key in ("env_kind", "env_kwargs", "dqn"):
        del record["train"][key]
    (out / "config.json").write_text(json.dumps(record))
    callbacks = latest_checkpoint(out) / "callbacks.json"
    states = json.loads(callbacks.read_text())
    callbacks.write_text(json.dumps({**states, "states": [states["states"]["metrics"], states["states"]["eval"]]}))
    assert read_run(out).config.to_dict() == config.to_dict()
    result = train(with_overrides(config, agent={"steps": 120}), PAPER_LEARNED_WEIGHTS, out, resume=True)
    assert result.resumed_from == 80 and result.num_timesteps == 120
    assert TrainConfig.from_dict(json.loads((out / "config.json").read_text())["train"]).agent.steps == 120


def test_dqn_on_a_gymnasium_env_with_named_weights_resumes(tmp_path):
    """DQN on the 4-feature corridor (tests/corridor_env.py): weights by name, crash and resume, refusals."""
    from prefnav.weights_file import RewardWeights

    config = TrainConfig(AgentConfig(algo="dqn", steps=160, learning_starts=40, batch_size=16, buffer_size=500,
                                     net_arch=(16, 16)),
                         EnvConfig(kind="gym", factory="corridor_env:make_corridor"),
                         EvalConfig(eval_freq=80, eval_episodes=1, checkpoint_freq=80))
    w = RewardWeights((1.0, 0.1, 2.0, 3.0), "test", ("progress", "energy", "crash", "goal"))
    out = tmp_path / "dqn"
    with pytest.raises(RuntimeError, match="simulated crash"):
        train(config, w, out, extra_callbacks=[Crash(100)])
    with pytest.raises(ValueError, match="config differs"):  # the same weights under other names: another run
        train(config, RewardWeights(w.w_raw, "test", ("energy", "progress", "crash", "goal")), out, resume=True)
    result = train(config, w.aligned(("goal", "crash", "energy", "progress")), out, resume=True)
    assert result.resumed_from == 80 and result.num_timesteps == 160
    record = json.loads((out / "config.json").read_text())
    assert record["feature_names"] == ["goal", "crash", "energy", "progress"] and record["w_raw"] == [3, 2, 0.1, 1]
    with pytest.raises(ValueError, match="DRLNDT reads the town's"):
        with_overrides(config, agent={"algo": "drlndt"})
    with pytest.raises(ValueError, match="cannot act in the action space Discrete"):
        train(with_overrides(config, agent={"algo": "sac"}), w, tmp_path / "sac")
    assert not (tmp_path / "sac").exists()


def test_a_warm_start_continues_another_runs_policy_and_replay_on_its_own_reward(tmp_path, tiny_config):
    from prefnav.features import HAND_DESIGNED_WEIGHTS
    from prefnav.rl.models import load_model

    config = with_overrides(tiny_config, agent={"relabel": 0.5, "steps": 120})
    first = train(config, HAND_DESIGNED_WEIGHTS, tmp_path / "a")
    w = tuple(float(v) for v in PAPER_LEARNED_WEIGHTS)
    with pytest.raises(ValueError, match="finished run"):
        train(config, w, tmp_path / "b", warm_start=tmp_path / "nothing")
    result = train(config, w, tmp_path / "b", warm_start=tmp_path / "a")
    assert result.resumed_from == 0 and result.num_timesteps == 120  # its own budget, counted from 0
    record = json.loads((tmp_path / "b" / "config.json").read_text())
    assert record["warm_start"] == str(tmp_path / "a") and record["w_raw"] == list(w)
    model = load_model(config.agent, latest_checkpoint(tmp_path / "b") / "model.zip")
    model.load_replay_buffer(latest_checkpoint(tmp_path / "b") / "replay.pkl")
    buf = model.replay_buffer
    assert buf.pos == first.num_timesteps + 120  # the first run's steps, then this run's
    np.testing.assert_allclose(buf.rewards[:buf.pos, 0], config.agent.reward_scale * buf.phi[:buf.pos, 0] @ np.array(w),
                               rtol=1e-5, atol=1e-6)  # every stored step under this run's reward
    assert buf.layout.w_raw == w
    again = train(with_overrides(config, agent={"steps": 160}), w, tmp_path / "b", resume=True,
                  warm_start=tmp_path / "a")  # resumes its own checkpoint
    assert again.resumed_from == 120 and again.num_timesteps == 160
    with pytest.raises(ValueError, match="config differs"):
        train(config, w, tmp_path / "b", resume=True)  # the same folder without its warm start is another run
    plain = with_overrides(tiny_config, agent={"steps": 120})
    train(plain, HAND_DESIGNED_WEIGHTS, tmp_path / "c")
    with pytest.raises(ValueError, match="goal relabelling"):
        train(config, w, tmp_path / "d", warm_start=tmp_path / "c")
