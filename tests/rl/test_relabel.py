"""rl.relabel: relabelling with the episode's own goal gives back exactly what the env gave; other goals give the
reward the env would have given; future goals come from the same episode."""

import numpy as np
import pytest

from prefnav.features import FEATURE_NAMES
from prefnav.named_weights import get_preset
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.rl.relabel import (
    GoalLayout,
    GoalRelabelBuffer,
    GoalRelabelHistoryBuffer,
    goal_inputs,
    relabelled_reward,
)

W = tuple(float(v) for v in get_preset("navigator").values)
TOWN = {"blocks": (2, 2), "max_steps": 80, "success_radius_m": 2.0}


def _episode(seed: int, history_len: int = 0, pixels: int = 0):
    """Roll a drive toward its goal; returns (env, obs list, infos, rewards, dones, goal)."""
    spec = EnvSpec(env=EnvConfig(town=TOWN, pixels=pixels), w_raw=W, reward_scale=10.0, history_len=history_len)
    env = make_env(spec, monitor=False)
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    goal = np.array(base.goal_xy)
    rng = np.random.default_rng(seed)
    out = [obs]
    infos, rewards, dones, acts = [], [], [], []
    done = False
    while not done:
        a = np.array([rng.uniform(-0.3, 0.3), rng.uniform(0.2, 1.0)], dtype=np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        infos.append(info)
        rewards.append(r)
        dones.append(term)
        acts.append(a)
        done = term or trunc
    return env, out, infos, np.array(rewards), np.array(dones), goal, np.array(acts)


def _layout(env, offset: int, radius: float = 2.0) -> GoalLayout:
    high = float(env.unwrapped.observation_space["ego"].high[3])
    return GoalLayout(offset=offset, w_raw=W, reward_scale=10.0, success_radius_m=radius, dist_high_m=high)


def test_the_episodes_own_goal_gives_back_the_envs_inputs_and_rewards():
    env, obs, infos, rewards, dones, goal, _ = _episode(3)
    layout = _layout(env, offset=0)
    before = np.array([i["pose_before"] for i in infos])
    after = np.array([(*i["pos_m"], i["yaw_rad"]) for i in infos])
    phi = np.array([i["phi"] for i in infos])
    g = np.broadcast_to(goal, (len(infos), 2))
    cols = list(layout.columns)
    np.testing.assert_allclose(goal_inputs(before, g, layout), np.array(obs[:-1])[:, cols], atol=1e-5)
    np.testing.assert_allclose(goal_inputs(after, g, layout), np.array(obs[1:])[:, cols], atol=1e-5)
    r, term = relabelled_reward(phi, before, after, g, layout)
    np.testing.assert_allclose(r, rewards, rtol=1e-5, atol=1e-6)
    assert np.array_equal(term, dones)


def test_a_goal_the_car_drove_through_is_reached_there_and_ends_the_step():
    env, obs, infos, rewards, dones, goal, _ = _episode(5)
    layout = _layout(env, offset=0, radius=0.5)
    before = np.array([i["pose_before"] for i in infos])
    after = np.array([(*i["pos_m"], i["yaw_rad"]) for i in infos])
    phi = np.array([i["phi"] for i in infos])
    k = len(infos) // 2
    g = np.broadcast_to(after[k, :2], (len(infos), 2))
    r, term = relabelled_reward(phi, before, after, g, layout)
    assert term[k] and not term[:k - 1].any()  # reached at step k (and not before, while it drove toward it)
    w = dict(zip(FEATURE_NAMES, W, strict=True))
    potential = np.hypot(*(g - before[:, :2]).T) - np.hypot(*(g - after[:, :2]).T)
    velocity = phi[:, FEATURE_NAMES.index("velocity")]
    expected = 10.0 * (w["potential"] * potential + w["velocity"] * velocity + w["success"] * term)
    np.testing.assert_allclose(r[:k + 1], expected[:k + 1], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("history_len", [0, 3])
def test_buffers_store_episodes_and_relabel_with_future_goals_of_the_same_episode(history_len):
    from stable_baselines3.common.vec_env import DummyVecEnv

    env, obs, infos, rewards, dones, goal, acts = _episode(7, history_len=history_len)
    vec = DummyVecEnv([lambda: env])
    layout = _layout(env, offset=0)
    cls = GoalRelabelHistoryBuffer if history_len else GoalRelabelBuffer
    buf = cls(1000, vec.observation_space, vec.action_space, device="cpu", layout=layout, fraction=1.0, seed=1)
    for t, info in enumerate(infos):
        buf.add(obs[t][None], obs[t + 1][None], acts[t][None], np.array([rewards[t]]), np.array([dones[t]]), [info])
    n = len(infos)
    assert np.all(buf.ep_len[:n, 0] == n) and np.array_equal(buf.ep_t[:n, 0], np.arange(n))
    after = np.array([(*i["pos_m"], i["yaw_rad"]) for i in infos])
    inds = np.arange(n)
    goals, ahead = buf._future_goals(inds, np.zeros(n, dtype=np.int64))
    assert np.all(ahead >= 0) and np.all(ahead <= n - 1 - inds)
    hit = [np.flatnonzero(np.all(np.isclose(after[:, :2], g), axis=1)) for g in goals]
    assert all(len(h) and h[-1] >= i for i, h in enumerate(hit))  # a position after a step at or after i
    batch = buf.sample(64)
    assert batch.observations.shape[0] == 64 and np.isfinite(batch.rewards.numpy()).all()
    assert batch.dones.numpy().mean() > 0  # some relabelled goals are reached in the sampled step


def test_the_layout_names_what_it_recomputes():
    with pytest.raises(ValueError, match="6 weights|weights for"):
        GoalLayout(offset=0, w_raw=(1.0,), reward_scale=1.0, success_radius_m=0.5)
    with pytest.raises(ValueError, match="potential"):
        GoalLayout(offset=0, w_raw=(1.0,), reward_scale=1.0, success_radius_m=0.5, feature_names=("success",))


@pytest.mark.parametrize("history_len", [0, 3])
def test_reweight_shows_the_whole_buffer_under_another_reward_and_ends_the_open_episode(history_len):
    from stable_baselines3.common.vec_env import DummyVecEnv

    env, obs, infos, rewards, dones, goal, acts = _episode(11, history_len=history_len)
    vec = DummyVecEnv([lambda: env])
    cls = GoalRelabelHistoryBuffer if history_len else GoalRelabelBuffer
    buf = cls(1000, vec.observation_space, vec.action_space, device="cpu", layout=_layout(env, 0), fraction=0.0,
              seed=1)
    n = len(infos) - 3  # the episode is still open in the buffer
    for t in range(n):
        buf.add(obs[t][None], obs[t + 1][None], acts[t][None], np.array([rewards[t]]), np.array([False]), [infos[t]])
    np.testing.assert_allclose(buf.rewards[:n, 0], rewards[:n], rtol=1e-5, atol=1e-6)
    other = get_preset("cautious").values
    buf.reweight(other, 2.0)
    phi = np.array([i["phi"] for i in infos[:n]])
    np.testing.assert_allclose(buf.rewards[:n, 0], 2.0 * phi @ np.asarray(other), rtol=1e-5, atol=1e-6)
    assert not buf.rewards[n:].any()  # nothing written past the stored steps
    assert buf.layout.w_raw == tuple(other) and buf.layout.reward_scale == 2.0  # relabelled goals use it too
    assert np.all(buf.ep_len[:n, 0] == n) and buf._t[0] == 0  # the open episode ends where it was cut
    g = np.broadcast_to(goal, (n, 2))
    before = np.array([i["pose_before"] for i in infos[:n]])
    after = np.array([(*i["pos_m"], i["yaw_rad"]) for i in infos[:n]])
    r, _ = relabelled_reward(phi, before, after, g, buf.layout)
    np.testing.assert_allclose(r, buf.rewards[:n, 0], rtol=1e-5, atol=1e-6)  # its own goal: the new reward
