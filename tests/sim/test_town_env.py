"""TownEnv contract: spaces, env checker, determinism, termination, features and reward."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import prefnav.sim  # noqa: F401  (registers prefnav/Town-v0)
from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, features_dict, step_features
from prefnav.sim.env import EGO_NAMES, TownConfig, TownEnv


@pytest.fixture(scope="module")
def env():
    return TownEnv(camera_hw=(32, 48))


def test_check_env_with_and_without_camera():
    check_env(TownEnv(camera_hw=(24, 24)), skip_render_check=True)
    check_env(TownEnv(camera=False), skip_render_check=True)


def test_spaces_and_obs(env):
    obs, info = env.reset(seed=0)
    assert set(obs) == {"camera", "ego"}
    assert obs["camera"].shape == (32, 48, 3) and obs["camera"].dtype == np.uint8
    assert obs["ego"].shape == (len(EGO_NAMES),) and len(EGO_NAMES) <= 8
    assert obs["ego"][EGO_NAMES.index("dist_to_goal_m")] == pytest.approx(info["dist_to_goal_m"], rel=1e-5)
    obs2, _ = TownEnv(camera=False).reset(seed=0)
    assert set(obs2) == {"ego"}


def test_gymnasium_make():
    e = gymnasium.make("prefnav/Town-v0", camera=False)
    obs, _ = e.reset(seed=1)
    assert "ego" in obs
    e.close()


def test_config_from_dict_rejects_unknown_and_validates():
    cfg = TownConfig.from_dict({"town_seed": 2, "camera_hw": [80, 96]})
    assert cfg.camera_hw == (80, 96)
    assert TownConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        TownConfig.from_dict({"camera_size": 3})
    for bad in ({"camera_hw": (8, 8)}, {"camera_hw": (700, 64)}, {"max_steps": 0}, {"success_radius_m": 0}):
        with pytest.raises(ValueError):
            TownConfig(**bad)


def _rollout(env, seed, actions, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs["ego"].copy(), info["pos_m"].copy())]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs["ego"].copy(), info["pos_m"].copy(), r))
        if term or trunc:
            break
    return env.start_index, env.goal_index, out


def test_deterministic_under_seed():
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (40, 2)).astype(np.float32)
    a = _rollout(TownEnv(camera=False), 7, acts)
    b = _rollout(TownEnv(camera=False), 7, acts)
    c = _rollout(TownEnv(camera=False), 8, acts)
    assert a[:2] == b[:2]
    assert all(np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) for x, y in zip(a[2], b[2], strict=True))
    assert a[:2] != c[:2]


def test_fixed_start_goal_options(env):
    _, info = env.reset(seed=0, options={"start": 3, "goal": 10})
    assert (info["start"], info["goal"]) == (3, 10)
    assert np.allclose(info["pos_m"], env.town.spawn[3, :2])
    _, info = env.reset(seed=0, options={"start": 3})
    assert info["start"] == 3 and info["goal"] != 3
    with pytest.raises(ValueError):
        env.reset(options={"start": 3, "goal": 3})
    with pytest.raises(ValueError):
        env.reset(options={"start": 10**6})
    with pytest.raises(ValueError):
        env.reset(options={"begin": 1})


def test_start_goal_min_distance():
    e = TownEnv(camera=False, min_start_goal_dist_m=60.0)
    for s in range(20):
        _, info = e.reset(seed=s)
        assert info["dist_to_goal_m"] >= 60.0


def test_timeout_when_standing_still():
    e = TownEnv(camera=False, timeout_steps=50)
    e.reset(seed=0)
    for t in range(1, 51):
        _, r, term, trunc, info = e.step(np.array([0.0, -1.0]))
        if t < 50:
            assert not (term or trunc) and info["outcome"] == ""
    assert trunc and not term and info["outcome"] == "timeout"
    assert info["features"]["timeout"] == -1.0 and info["phi"][FEATURE_NAMES.index("long_time")] == 0.0
    with pytest.raises(RuntimeError):
        e.step(np.zeros(2))


def test_long_time_at_max_steps():
    e = TownEnv(camera=False, max_steps=7)
    e.reset(seed=0)
    for _ in range(7):
        _, _, term, trunc, info = e.step(np.array([0.0, 0.2]))
    assert trunc and not term and info["outcome"] == "long_time" and info["features"]["long_time"] == -1.0


def test_collision_full_throttle():
    e = TownEnv(camera=False)
    e.reset(seed=0)
    for _ in range(1000):
        _, _, term, trunc, info = e.step(np.array([0.0, 1.0]))
        if term or trunc:
            break
    assert term and info["outcome"] == "collision" and info["features"]["collision"] == -3.0


def _ahead_pair(town):
    for i in range(town.n_spawn):
        for j in range(town.n_spawn):
            poly = town.edge_polylines[town.spawn_edge[i]]
            straight = np.linalg.norm(poly[-1] - poly[0]) > 0.9999 * town.edge_length_m[town.spawn_edge[i]]
            same_lane = town.spawn_edge[i] == town.spawn_edge[j] and town.spawn_forward[i] == town.spawn_forward[j]
            if (straight and i != j and same_lane
                    and (town.spawn_s_m[j] - town.spawn_s_m[i]) * (1 if town.spawn_forward[i] else -1) > 0):
                return i, j
    raise AssertionError("no pair on one straight lane")


def test_success_driving_straight_to_a_goal_ahead():
    e = TownEnv(camera=False, min_start_goal_dist_m=0.0)
    s, g = _ahead_pair(e.town)
    e.reset(options={"start": s, "goal": g})
    total_potential = 0.0
    for _ in range(500):
        _, _, term, trunc, info = e.step(np.array([0.0, 0.3]))
        total_potential += info["features"]["potential"]
        if term or trunc:
            break
    assert term and info["features"]["success"] == 1.0
    assert total_potential == pytest.approx(np.hypot(*(e.town.spawn[s, :2] - e.town.spawn[g, :2]))
                                            - info["dist_to_goal_m"], abs=1e-6)


def test_features_match_step_features_and_reward_is_w_dot_phi():
    w = np.array([0.3, -0.1, 0.2, 0.4, 0.5, 0.01])
    e = TownEnv(camera=False, reward_weights=w)
    _, info = e.reset(seed=3)
    prev = info["dist_to_goal_m"]
    for t in range(60):
        _, r, term, trunc, info = e.step(np.array([0.05, 0.8 if t < 30 else -0.5]))
        ref = step_features(prev_dist_m=prev, dist_m=info["dist_to_goal_m"], speed_kmh=info["speed_kmh"],
                            success=info["outcome"] == "success", collision=info["outcome"] == "collision",
                            long_time=info["outcome"] == "long_time", timeout=info["outcome"] == "timeout",
                            config=e.config.feature_config)
        assert np.array_equal(info["phi"], ref) and info["phi"].dtype == np.float64
        assert info["features"] == features_dict(ref)
        assert r == pytest.approx(float(w @ ref))
        prev = info["dist_to_goal_m"]
        if term or trunc:
            break
    assert np.array_equal(TownEnv(camera=False).reward_weights, HAND_DESIGNED_WEIGHTS)


def test_ego_goal_direction_in_car_frame(env):
    obs, info = env.reset(seed=5)
    x, y, yaw, _ = env.car_state
    gx, gy = env.goal_xy
    bearing = np.arctan2(gy - y, gx - x) - yaw
    ego = obs["ego"]
    assert ego[EGO_NAMES.index("goal_cos")] == pytest.approx(np.cos(bearing), abs=1e-5)
    assert ego[EGO_NAMES.index("goal_sin")] == pytest.approx(np.sin(bearing), abs=1e-5)
