"""Bounded start-goal route lengths (the cpu preset's task) and the training-free pixel camera state."""

from __future__ import annotations

import numpy as np
import pytest

from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.rl.wrappers import BoundedPairs, PixelEncoder, route_lengths
from prefnav.sim.env import TownConfig, TownEnv


def test_route_lengths_are_at_least_the_straight_line_distance(small_town):
    town = TownEnv(TownConfig(**{**small_town, "camera": False})).town
    lengths = route_lengths(town)
    sp = town.spawn[:, :2]
    straight = np.linalg.norm(sp[:, None] - sp[None], axis=-1)
    ok = np.isfinite(lengths)
    assert ok.sum() > town.n_spawn  # most pairs are routable
    assert not ok[np.eye(town.n_spawn, dtype=bool)].any()
    assert np.all(lengths[ok] >= 0.95 * straight[ok])  # same-lane pairs use the centreline arc length


def test_bounded_pairs_draws_only_bounded_routes_reproducibly(small_town):
    env = BoundedPairs(TownEnv(TownConfig(**{**small_town, "camera": False})), max_route_m=60.0)
    lengths = route_lengths(env.unwrapped.town)
    draws = []
    for k in range(20):
        _, info = env.reset(seed=k)
        assert lengths[info["start"], info["goal"]] <= 60.0
        draws.append((info["start"], info["goal"]))
    again = [(i["start"], i["goal"]) for i in (env.reset(seed=k)[1] for k in range(20))]
    assert draws == again
    assert len(set(draws)) > 3
    _, info = env.reset(seed=0, options={"start": 0, "goal": 5})  # explicit options pass through
    assert (info["start"], info["goal"]) == (0, 5)
    with pytest.raises(ValueError):
        BoundedPairs(TownEnv(TownConfig(**{**small_town, "camera": False})), max_route_m=1.0)


def test_pixel_encoder_grid():
    enc = PixelEncoder(size=4, rows=0.5)
    frame = np.zeros((8, 8, 3), dtype=np.uint8)
    frame[4:, :4] = 255  # lower-left quarter white
    z = enc(frame).reshape(4, 4)
    assert z.shape == (4, 4) and enc.latent_dim == 16
    np.testing.assert_allclose(z[:, :2], 1.0)
    np.testing.assert_allclose(z[:, 2:], 0.0)


def test_make_env_with_pixels_and_bounds(small_town):
    env = make_env(EnvSpec(EnvConfig(town=small_town, pixels=6, max_route_m=80.0), w_raw=tuple(PAPER_LEARNED_WEIGHTS)))
    obs, _ = env.reset(seed=1)
    assert obs.shape == (36 + 8,) and np.all(obs[:36] >= 0) and np.all(obs[:36] <= 1)
    with pytest.raises(ValueError):
        EnvConfig(pixels=4, vae_path="x.pt")


def test_throttle_range_maps_the_action_centre_to_mild_throttle(small_town):
    from prefnav.rl.wrappers import ThrottleRange

    env = ThrottleRange(TownEnv(TownConfig(**{**small_town, "camera": False})), min_tb=-0.5)
    np.testing.assert_allclose(env.action(np.array([0.3, -1.0])), [0.3, -0.5])
    np.testing.assert_allclose(env.action(np.array([-0.2, 0.0])), [-0.2, 0.25])
    np.testing.assert_allclose(env.action(np.array([0.0, 1.0])), [0.0, 1.0])
    env.reset(seed=0)
    for _ in range(10):
        _, _, term, trunc, info = env.step(np.zeros(2))
    assert info["speed_kmh"] > 1.0  # action 0 drives forward
    with pytest.raises(ValueError):
        ThrottleRange(env, min_tb=1.0)


def test_cpu_preset_bounds_training_and_reports_unbounded_eval():
    from prefnav.rl.presets import get_preset

    preset = get_preset("cpu")
    cfg = preset.train_config(__import__("prefnav.rl.experiment", fromlist=["POLICIES"]).POLICIES[0], 1, None)
    spec = cfg.env_spec(tuple(PAPER_LEARNED_WEIGHTS))
    assert spec.env.max_route_m == 70.0 and spec.env.pixels == 12 and spec.env.vae_path is None
    assert cfg.agent.seed == 1 and cfg.env.town["success_radius_m"] == 2.0


def test_range_beams_join_the_state_before_the_ego_vector(small_town):
    from prefnav.rl.models import goal_layout
    from prefnav.rl.relabel import goal_inputs
    from prefnav.sim.ranges import RANGE_MAX_M, beam_angles, free_ranges_m

    w = tuple(PAPER_LEARNED_WEIGHTS)
    plain = make_env(EnvSpec(EnvConfig(town=small_town, pixels=6), w_raw=w))
    spec = EnvSpec(EnvConfig(town=small_town, pixels=6, ranges=7), w_raw=w)
    env = make_env(spec)
    obs, _ = env.reset(seed=2)
    ref, _ = plain.reset(seed=2)
    assert obs.shape == (36 + 7 + 8,) and env.observation_space.shape == obs.shape
    np.testing.assert_array_equal(obs[:36], ref[:36])  # the camera grid first, the ego vector still last
    np.testing.assert_array_equal(obs[-8:], ref[-8:])
    base = env.unwrapped
    x, y, yaw, _ = base.car_state
    want = free_ranges_m(base.town.blocked, base.town.mpp, x, y, yaw, beam_angles(7)) / RANGE_MAX_M
    np.testing.assert_allclose(obs[36:43], want, rtol=1e-6)
    assert np.all((obs[36:43] >= 0) & (obs[36:43] <= 1)) and obs[36:43].min() < 1  # a kerb is in sight
    obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
    layout = goal_layout(spec, env.observation_space)  # goal relabelling still finds the goal inputs
    pose = np.array(base.car_state[:3])
    np.testing.assert_allclose(obs[list(layout.columns)], goal_inputs(pose, np.array(base.goal_xy), layout),
                               atol=1e-5)


def test_range_beams_need_a_drive_env_with_a_map():
    import gymnasium as gym

    from prefnav.rl.wrappers import RangeObservation

    with pytest.raises(ValueError, match="ranges"):
        EnvConfig(ranges=-1)
    with pytest.raises(ValueError, match="ranges"):
        EnvConfig(kind="gym", factory="gymnasium.envs.classic_control:PendulumEnv", ranges=3)
    with pytest.raises(ValueError, match="drivable map"):
        RangeObservation(gym.make("Pendulum-v1"), 3, n_ego=1)
