import numpy as np
import pytest

from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.rl.evaluate import evaluate_model, response_time, run_episodes, summarize


class StraightAhead:
    """A stand-in policy (the env is real): full throttle, no steering."""

    def predict(self, obs, deterministic=True):
        return np.array([0.0, 1.0], dtype=np.float32), None


def test_summarize():
    eps = [{"length": 10, "reward": 1.0, "success": True, "decision_s": [1e-3, 3e-3]},
           {"length": 20, "reward": 3.0, "success": False, "decision_s": [2e-3]}]
    assert summarize(eps) == {"mean_length": 15.0, "mean_reward": 2.0, "success_rate": 0.5,
                              "response_time": pytest.approx(2e-3)}


def test_episodes_are_fixed_by_seed_and_reward_unscaled(small_town):
    spec = EnvSpec(EnvConfig(town=small_town), w_raw=tuple(PAPER_LEARNED_WEIGHTS), reward_scale=0.1)
    a = run_episodes(StraightAhead(), make_env(spec), 3, seed=7, reward_scale=0.1)
    b = run_episodes(StraightAhead(), make_env(spec), 3, seed=7, reward_scale=0.1)
    assert [e["reward"] for e in a] == [e["reward"] for e in b]
    assert all(e["outcome"] in ("success", "collision", "long_time", "timeout") for e in a)
    env = make_env(EnvSpec(EnvConfig(town=small_town), w_raw=tuple(PAPER_LEARNED_WEIGHTS)))
    c = run_episodes(StraightAhead(), env, 3, seed=7)
    np.testing.assert_allclose([e["reward"] for e in c], [e["reward"] for e in a])


def test_evaluate_model_writes_gifs(tmp_path, small_town):
    spec = EnvSpec(EnvConfig(town=small_town), w_raw=tuple(PAPER_LEARNED_WEIGHTS))
    result = evaluate_model(StraightAhead(), make_env(spec, render_mode="rgb_array"), 2, seed=0, videos=1,
                            video_dir=tmp_path)
    assert len(result["videos"]) == 1 and result["response_time"] > 0
    assert (tmp_path / result["videos"][0].split("/")[-1]).stat().st_size > 1000
    assert response_time(StraightAhead(), np.zeros(3), n=10, warmup=1) > 0


def test_video_episodes_show_a_success_and_each_ending():
    from prefnav.rl.evaluate import pick_video_episodes

    eps = [{"success": o == "success", "outcome": o} for o in
           ("collision", "collision", "timeout", "success", "collision", "success")]
    assert pick_video_episodes(eps, 2) == [0, 3]
    assert pick_video_episodes(eps, 3) == [0, 2, 3]
    assert pick_video_episodes(eps, 4) == [0, 1, 2, 3]
    assert pick_video_episodes(eps, 0) == []
    assert pick_video_episodes(eps[:1], 3) == [0]
