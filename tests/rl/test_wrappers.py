import numpy as np
import pytest

from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.rl.wrappers import HistoryObservation, LinearReward, StateObservation
from prefnav.sim.env import EGO_NAMES, TownConfig, TownEnv


def test_reward_is_w_raw_dot_phi_step_by_step(small_town):
    w = np.array([0.3, -0.2, 0.5, 0.1, 0.7, 0.05])
    env = LinearReward(TownEnv(TownConfig(**{**small_town, "camera": False})), w, scale=0.5)
    rng = np.random.default_rng(0)
    env.reset(seed=3)
    n_steps, outcomes = 0, set()
    for _ in range(300):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2))
        assert r == pytest.approx(0.5 * float(w @ info["phi"]), abs=1e-12)
        assert list(info["features"].values()) == pytest.approx(list(info["phi"]))
        n_steps += 1
        if term or trunc:
            outcomes.add(info["outcome"])
            assert info["phi"][:4].any()  # the terminal feature is in φ, hence in the reward
            env.reset(seed=int(rng.integers(1000)))
    assert n_steps == 300 and outcomes


def test_state_observation_is_ego_scaled_without_encoder(small_town):
    env = StateObservation(TownEnv(TownConfig(**{**small_town, "camera": False})), EGO_NAMES, None)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (len(EGO_NAMES),) and obs.dtype == np.float32
    raw = env.unwrapped._ego()
    assert obs[EGO_NAMES.index("dist_to_goal_m")] == pytest.approx(raw[EGO_NAMES.index("dist_to_goal_m")] / 100)


def test_state_observation_concatenates_latent(small_town):
    env = StateObservation(TownEnv(TownConfig(**small_town)), EGO_NAMES, lambda img: np.full(3, img.mean()), 3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3 + len(EGO_NAMES),)
    assert obs[0] == obs[1] == obs[2] > 0


def test_history_window_pads_then_slides(small_town):
    env = HistoryObservation(StateObservation(TownEnv(TownConfig(**{**small_town, "camera": False})), EGO_NAMES,
                                              None), history_len=3)
    obs, _ = env.reset(seed=0)
    d = len(EGO_NAMES)
    assert obs.shape == (3, d + 3)
    np.testing.assert_array_equal(obs[:, -1], [0, 0, 1])
    assert not obs[:2].any()
    first = obs[-1, :d].copy()
    a1, a2, a3 = np.array([0.2, 0.9]), np.array([-0.4, 0.5]), np.array([2.0, 0.1])
    env.step(a1)
    env.step(a2)
    obs, *_ = env.step(a3)
    np.testing.assert_array_equal(obs[:, -1], [1, 1, 1])
    np.testing.assert_allclose(obs[0, d:d + 2], a1)
    np.testing.assert_allclose(obs[2, d:d + 2], [1.0, 0.1])  # clipped to the action space
    assert not np.allclose(obs[0, :d], first)  # the reset frame slid out


def test_make_env_stack_and_spec_validation(small_town):
    env = make_env(EnvSpec(EnvConfig(town=small_town), w_raw=tuple(PAPER_LEARNED_WEIGHTS), history_len=2))
    obs, _ = env.reset(seed=1)
    assert obs.shape == (2, len(EGO_NAMES) + 3)
    with pytest.raises(ValueError, match="w_raw"):
        EnvSpec(EnvConfig(), w_raw=(1.0, 2.0))
    with pytest.raises(ValueError, match="reward_scale"):
        EnvSpec(EnvConfig(), w_raw=tuple(PAPER_LEARNED_WEIGHTS), reward_scale=0)
