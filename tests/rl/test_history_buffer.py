import numpy as np
import pytest
from gymnasium import spaces

from prefnav.features import HAND_DESIGNED_WEIGHTS
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.rl.history_buffer import HistoryReplayBuffer


def _drive(env, n_steps, rng):
    """Collect (obs window, next obs window, action, done) with resets, as SB3 would store them."""
    out = []
    obs, _ = env.reset(seed=int(rng.integers(1000)))
    for _ in range(n_steps):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        nxt, r, term, trunc, info = env.step(a)
        out.append((obs, nxt, a, r, term or trunc, info))
        obs = env.reset(seed=int(rng.integers(1000)))[0] if term or trunc else nxt
    return out


@pytest.mark.parametrize("buffer_size", [400, 97])  # 97 < steps: the buffer wraps around
def test_gathered_windows_equal_the_env_windows(small_town, buffer_size):
    env = make_env(EnvSpec(EnvConfig(town={**small_town, "max_steps": 15}), w_raw=tuple(HAND_DESIGNED_WEIGHTS),
                           history_len=5))
    rng = np.random.default_rng(0)
    steps = _drive(env, 150, rng)
    buf = HistoryReplayBuffer(buffer_size, env.observation_space, env.action_space, device="cpu", seed=1)
    for obs, nxt, a, r, done, info in steps:
        buf.add(obs[None], nxt[None], a[None], np.array([r]), np.array([done]), [info])
    assert buf.observations.shape == (buffer_size, 1, env.observation_space.shape[1])  # one frame per step
    n_kept = min(buffer_size, len(steps))
    kept = steps[-n_kept:]
    first = len(steps) - n_kept
    inds = np.arange(buf.history_len - 1 if buf.full else 0, n_kept)
    pos = (first + inds) % buffer_size
    obs_w, next_w = buf.windows(pos, np.zeros(len(pos), dtype=int))
    for k, i in enumerate(inds):
        np.testing.assert_array_equal(obs_w[k], kept[i][0])
        np.testing.assert_array_equal(next_w[k], kept[i][1])
    sample = buf.sample(32)
    assert sample.observations.shape == (32, 5, env.observation_space.shape[1])
    assert sample.next_observations.shape == sample.observations.shape


def test_two_envs_and_validation():
    space = spaces.Box(-np.inf, np.inf, shape=(3, 4), dtype=np.float32)
    act = spaces.Box(-1, 1, shape=(2,), dtype=np.float32)
    buf = HistoryReplayBuffer(40, space, act, device="cpu", n_envs=2)
    for t in range(10):
        w = np.zeros((2, 3, 4), dtype=np.float32)
        for k in range(min(t + 1, 3)):
            w[:, 2 - k] = [[t - k, 0, 0, 1], [100 + t - k, 0, 0, 1]]
        buf.add(w, w, np.zeros((2, 2)), np.zeros(2), np.zeros(2), [{}, {}])
    obs, _ = buf.windows(np.array([5, 5, 1]), np.array([0, 1, 1]))
    np.testing.assert_array_equal(obs[0, :, 0], [3, 4, 5])
    np.testing.assert_array_equal(obs[1, :, 0], [103, 104, 105])
    np.testing.assert_array_equal(obs[2, :, 0], [0, 100, 101])  # padding before the episode start is zero
    with pytest.raises(ValueError, match="window"):
        HistoryReplayBuffer(40, spaces.Box(0, 1, shape=(4,)), act)
    with pytest.raises(ValueError, match="exceed"):
        HistoryReplayBuffer(3, space, act)
