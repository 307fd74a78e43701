"""Any Gymnasium env naming its reward terms: φ_t from info, rollouts, the reward wrapper, and a 4-feature env
(tests/corridor_env.py) end to end through the CLI: generate → study → train → evaluate."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from corridor_env import FEATURES, OWN_WEIGHTS, make_corridor
from prefnav.cli import main
from prefnav.gymenv.features import FeatureReader, episode_outcome, info_scalars, probe_feature_names
from prefnav.gymenv.rollout import GymGenerationConfig, generate_gym_set
from prefnav.policies.generic import check_spec, policy_factory, sample_action
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.trajectory import TrajectorySet

ENV = "corridor_env:make_corridor"


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def test_feature_reader_by_name_or_from_phi():
    info = {"rewards": {"b": 2.0, "a": 1.0}}
    np.testing.assert_array_equal(FeatureReader(("a", "b"))(info), [1.0, 2.0])
    np.testing.assert_array_equal(FeatureReader(("b", "a"), env_names=("a", "b"))({"phi": [1.0, 2.0]}), [2.0, 1.0])
    with pytest.raises(ValueError, match=r"missing \['c'\]; extra \['b'\]"):
        FeatureReader(("a", "c"))(info)
    with pytest.raises(ValueError, match="no names"):
        FeatureReader(("a", "b"))({"phi": [1.0, 2.0]})
    with pytest.raises(ValueError, match="neither 'rewards'"):
        FeatureReader(("a",))({"speed": 3.0})
    with pytest.raises(ValueError, match=r"missing \['c'\]"):
        FeatureReader(("a", "c"), env_names=("a", "b"))


def test_outcomes_and_info_scalars():
    assert episode_outcome({}, False, False) == ""
    assert episode_outcome({"crashed": True}, True, False) == "collision"
    assert episode_outcome({"is_success": True}, True, False) == "success"
    assert episode_outcome({}, True, False) == "terminated" and episode_outcome({}, False, True) == "truncated"
    assert episode_outcome({"outcome": "timeout"}, False, True) == "timeout"  # the env's own word wins
    got = info_scalars({"speed": np.float32(2.5), "crashed": True, "rewards": {"a": 1}, "action": 3,
                        "name": "x", "nan": float("nan"), "pos": np.zeros(2)})
    assert got == {"speed": 2.5, "crashed": 1.0}


def test_policy_specs_and_seeded_sampling():
    import gymnasium as gym

    rng = np.random.default_rng(0)
    draws = [sample_action(gym.spaces.Discrete(3), rng, np.array([0.0, 0.0, 1.0])) for _ in range(5)]
    assert draws == [2] * 5
    box = sample_action(gym.spaces.Box(-1, 1, (2,), np.float32), np.random.default_rng(1))
    assert box.shape == (2,) and box.dtype == np.float32
    np.testing.assert_array_equal(box, sample_action(gym.spaces.Box(-1, 1, (2,), np.float32), np.random.default_rng(1)))
    for bad in ("uniform", "random:-1,2", "random:x", "dqn:", "call:nomodule"):
        with pytest.raises(ValueError, match="policy"):
            check_spec(bad)
    with pytest.raises(ValueError, match="no such file"):
        policy_factory("dqn:/nonexistent/model.zip")
    with pytest.raises(ValueError, match="Box action space"):
        sample_action(gym.spaces.Box(-np.inf, np.inf, (1,)), rng)


def test_probe_feature_names_reads_the_step_info():
    assert probe_feature_names(make_corridor(), seed=0) == FEATURES


def test_rollout_records_named_features_and_is_seeded():
    cfg = GymGenerationConfig(env=ENV, n=6, policies=("random", "random:1,1,4"), max_steps=40)
    ts = generate_gym_set(cfg, seed=4)
    assert ts.feature_names == FEATURES and ts.kinds == ("random", "random:1,1,4") * 3
    assert ts.meta["source"] == "gym" and ts.meta["state_names"][:2] == ["crashed", "is_success"]
    assert ts.actions.shape == (ts.offsets[-1], 1) and ts.states.shape[0] == ts.offsets[-1]
    for i in range(ts.n):
        np.testing.assert_allclose(ts.phi[i], ts.step_phi[ts.steps(i)].sum(axis=0))
        assert ts.outcomes[i] in ("success", "collision", "truncated")
        crash = ts.phi[i, FEATURES.index("crash")]
        assert (crash == -1.0) == (ts.outcomes[i] == "collision")
    again = generate_gym_set(cfg, seed=4)
    np.testing.assert_array_equal(again.phi, ts.phi)
    assert not np.array_equal(generate_gym_set(cfg, seed=5).phi, ts.phi)
    with pytest.raises(ValueError, match="module:function"):
        GymGenerationConfig(env="corridor", n=4)


def test_reward_wrapper_by_name_and_the_envs_own():
    w = {"goal": 3.0, "crash": 2.0, "energy": 0.5, "progress": 1.0}  # another order than the env's
    names = tuple(w)
    corridor = EnvConfig(kind="gym", factory=ENV)
    env = make_env(EnvSpec(corridor, w_raw=tuple(w.values()), feature_names=names), monitor=False)
    own = make_env(EnvSpec(corridor, w_raw=None, reward_scale=2.0), monitor=False)
    env.reset(seed=1)
    own.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = int(rng.integers(3))
        _, r, term, trunc, info = env.step(a)
        _, r_own, *_, info_own = own.step(a)
        assert r == pytest.approx(sum(w[k] * info["rewards"][k] for k in names))
        assert info["weighted_rewards"] == pytest.approx({k: w[k] * info["rewards"][k] for k in names})
        assert info["env_reward"] == pytest.approx(sum(OWN_WEIGHTS[k] * v for k, v in info["rewards"].items()))
        assert r_own == pytest.approx(2.0 * info_own["env_reward"]) and info_own["env_reward"] == info["env_reward"]
        assert info["reward"] == r and info["outcome"] == episode_outcome(info, term, trunc)
        if term or trunc:
            env.reset(seed=int(rng.integers(100)))
            own.reset(seed=int(rng.integers(100)))
            break
    with pytest.raises(ValueError, match="town / CARLA options"):
        EnvConfig(kind="gym", factory=ENV, pixels=4)
    with pytest.raises(ValueError, match="w_raw is required"):
        EnvSpec(EnvConfig(), w_raw=None)
    wrong = make_env(EnvSpec(EnvConfig(kind="gym", factory=ENV), w_raw=(1.0, 1.0), feature_names=("progress", "speed")))
    wrong.reset(seed=0)
    with pytest.raises(ValueError, match=r"missing \['speed'\]; extra \['energy', 'crash', 'goal'\]"):
        wrong.step(1)


def test_four_feature_env_end_to_end(tmp_path, capsys):
    """generate → a simulated person's study → DQN a few hundred steps → evaluate; then SAC on its Box variant."""
    traj, study, run = tmp_path / "traj", tmp_path / "study", tmp_path / "dqn"
    assert main(["generate", "--env", ENV, "--n", "12", "--policy", "random", "--policy", "random:1,1,3",
                 "--policy", "random:2,3,2", "--seed", "3", "--out", str(traj)]) == 0
    ts = TrajectorySet.load(traj / "trajectories.npz")
    assert ts.feature_names == FEATURES and (traj / "summary.csv").is_file()
    assert json.loads((traj / "config.json").read_text())["feature_names"] == list(FEATURES)
    assert main(["learn", "--trajectories", str(traj), "--out", str(study), "--queries", "6", "--samples", "200",
                 "--true-weights", "0.1,0.05,1,1"]) == 0
    weights = json.loads((study / "weights.json").read_text())
    assert weights["feature_names"] == list(FEATURES) and weights["complete"]
    assert main(["train", "--env", ENV, "--weights", str(study / "weights.json"), "--preset", "smoke", "--steps",
                 "300", "--out", str(run)]) == 0
    record = json.loads((run / "config.json").read_text())
    assert record["train"]["agent"]["algo"] == "dqn" and record["feature_names"] == list(FEATURES)
    assert record["w_raw"] == pytest.approx(weights["w_raw"])
    assert json.loads((run / "final.json").read_text())["num_timesteps"] == 300
    capsys.readouterr()
    assert main(["evaluate", "--model", str(run / "best_model.zip"), "--episodes", "3", "--videos", "1"]) == 0
    assert "collision_rate" in capsys.readouterr().out
    result = json.loads((run / "evaluate" / "evaluation.json").read_text())
    assert result["n_episodes"] == 3 and len(result["videos"]) == 1
    assert {"mean_env_return", "collision_rate", "mean_speed"} <= set(result)
    sac = tmp_path / "sac"
    assert main(["train", "--env", ENV, "--env-kwargs", '{"continuous": true}', "--weights",
                 str(study / "weights.json"), "--preset", "smoke", "--steps", "200", "--out", str(sac)]) == 0
    assert json.loads((sac / "config.json").read_text())["train"]["agent"]["algo"] == "sac"
    # the trained agent drives the next pool (an SB3 model as a generating policy)
    more = tmp_path / "more"
    assert main(["generate", "--env", ENV, "--n", "2", "--policy", f"dqn:{run / 'best_model.zip'}",
                 "--out", str(more)]) == 0
    assert TrajectorySet.load(more / "trajectories.npz").kinds[0].startswith("dqn:")


@pytest.mark.parametrize("argv, match", [
    (["--weights", "navigator"], r"missing \['progress', 'energy', 'crash', 'goal'\]"),
    (["--weights", "default", "--vae", "v.pt"], "--vae: town / CARLA options"),
    (["--weights", "default", "--preset", "cpu"], "the town's"),
    (["--weights", "default", "--env-kwargs", "{"], "not JSON"),
    (["--weights", "default", "--env-kwargs", '{"wheels": 3}'], "unexpected keyword"),
    (["--weights", "default", "--algo", "sac"], "cannot act in the action space Discrete"),
])
def test_train_refuses_bad_input_and_writes_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "run"
    assert main(["train", "--env", ENV, "--out", str(out), "--preset", "smoke", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and __import__("re").search(match, err), err
    assert not out.exists()


def test_generate_refuses_town_flags_and_bad_envs(tmp_path, capsys):
    out = tmp_path / "g"
    for argv, match in ((["--env", ENV, "--protocol", "paper"], "--protocol: town"),
                        (["--env", "corridor_env:nothing"], "no function 'nothing'"),
                        (["--env", "no_such_module:make"], "cannot import"),
                        (["--env", ENV, "--policy", "bogus"], "unknown policy"),
                        (["--policy", "random"], "give --env")):
        assert main(["generate", "--out", str(out), "--n", "3", *argv]) == 2
        assert match in capsys.readouterr().err
        assert not out.exists()
