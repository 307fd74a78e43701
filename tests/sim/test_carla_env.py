"""CarlaEnv against the in-process fake `carla` module (tests/sim/fake_carla.py)."""

from __future__ import annotations

import math
import sys
import threading
import time

import fake_carla as FAKE  # tests/sim is on sys.path (rootdir-less test folders); one fake server
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, FeatureConfig, features_dict, step_features
from prefnav.sim.carla_env import (
    ENV_ID,
    CarlaConfig,
    CarlaConnectionError,
    CarlaEnv,
    CarlaError,
    CarlaSensorError,
    CarlaSpawnError,
    CarlaVersionError,
    make_carla,
    pose_rh,
    register,
)
from prefnav.sim.carla_session import bgra_to_rgb, versions_match
from prefnav.sim.env import EGO_NAMES

HW = (16, 24)
EGO = {n: i for i, n in enumerate(EGO_NAMES)}




@pytest.fixture
def server(fake_server):
    """conftest's fresh fake server, installed as `carla`."""
    return fake_server


def make_env(**kw) -> CarlaEnv:
    cfg = {"timeout_s": 0.5, "camera_hw": HW, "min_start_goal_dist_m": 30.0, **kw}
    return CarlaEnv(CarlaConfig(**cfg))


def bounded(fn, limit_s: float):
    """Run fn in a thread; fail if it does not return or raise within limit_s. Returns (result, exception)."""
    out: dict = {}

    def run():
        try:
            out["result"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed back to the test
            out["error"] = e

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(limit_s)
    assert not th.is_alive(), f"call did not return within {limit_s} s (hang)"
    return out.get("result"), out.get("error")


def kinds(srv) -> list[str]:
    return sorted(a.type_id for a in srv.alive_actors())


# --- contract -------------------------------------------------------------------------------------------------------

def test_spaces_obs_and_info_contract(server):
    env = make_env()
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    assert env.observation_space["camera"].shape == (*HW, 3)
    assert env.observation_space["camera"].dtype == np.uint8
    assert env.observation_space["ego"].shape == (len(EGO_NAMES),)
    obs, info = env.reset(seed=3)
    assert obs["camera"].dtype == np.uint8 and obs["camera"].shape == (*HW, 3)
    assert obs["ego"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert info["outcome"] == "" and info["step"] == 0
    assert info["dist_to_goal_m"] == pytest.approx(float(obs["ego"][EGO["dist_to_goal_m"]]), rel=1e-6)
    prev_dist = info["dist_to_goal_m"]
    rng = np.random.default_rng(0)
    for t in range(1, 6):
        action = np.array([rng.uniform(-0.3, 0.3), 0.8], dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert set(info) >= {"phi", "features", "outcome", "dist_to_goal_m", "pos_m", "yaw_rad", "speed_kmh",
                             "start", "goal", "step"}
        phi = info["phi"]
        assert phi.dtype == np.float64 and phi.shape == (6,)
        expected = step_features(prev_dist_m=prev_dist, dist_m=info["dist_to_goal_m"], speed_kmh=info["speed_kmh"],
                                 success=False, collision=False, long_time=False, timeout=False,
                                 config=FeatureConfig())
        np.testing.assert_allclose(phi, expected)
        assert info["features"] == features_dict(phi)
        assert list(info["features"]) == list(FEATURE_NAMES)
        assert reward == pytest.approx(float(HAND_DESIGNED_WEIGHTS @ phi))
        assert info["step"] == t and info["outcome"] == "" and not (terminated or truncated)
        ego = obs["ego"]
        assert ego[EGO["speed_kmh"]] == pytest.approx(info["speed_kmh"], rel=1e-5)
        assert ego[EGO["prev_steer"]] == pytest.approx(action[0]) and ego[EGO["prev_throttle_brake"]] == 0.8
        assert math.hypot(ego[EGO["goal_cos"]], ego[EGO["goal_sin"]]) == pytest.approx(1.0, abs=1e-5)
        prev_dist = info["dist_to_goal_m"]
    assert info["speed_kmh"] > 5.0  # the fake car accelerates under throttle
    env.close()


def test_action_maps_to_vehicle_control_with_town_steer_sign(server):
    env = make_env()
    env.reset(seed=0)
    env.step(np.array([0.5, 0.7]))
    env.step(np.array([-0.25, -0.4]))
    env.step(np.array([3.0, -2.0]))  # clipped to the box
    vehicle = next(a for a in server.alive_actors() if a.type_id.startswith("vehicle."))
    got = [(c.steer, c.throttle, c.brake) for c in vehicle.controls]
    assert got == [(-0.5, 0.7, 0.0), (0.25, 0.0, 0.4), (-1.0, 0.0, 1.0)]
    env.close()


def test_steer_positive_turns_left_and_goal_sin_is_left(server):
    # one spawn point heading +x, the other 50 m to CARLA's −y, which is the driver's left
    server.spawn_points = [FAKE.Transform(FAKE.Location(0, 0, 0.6), FAKE.Rotation(yaw=0)),
                           FAKE.Transform(FAKE.Location(0, -50, 0.6), FAKE.Rotation(yaw=0))]
    env = make_env()
    obs, _ = env.reset(seed=0, options={"start": 0, "goal": 1})
    assert obs["ego"][EGO["goal_sin"]] == pytest.approx(1.0, abs=1e-6)
    assert obs["ego"][EGO["goal_cos"]] == pytest.approx(0.0, abs=1e-6)
    for _ in range(15):
        _, _, _, _, info = env.step(np.array([1.0, 1.0]))
    assert info["yaw_rad"] > 0.3  # counter-clockwise in the right-handed frame: a left turn
    assert info["pos_m"][1] > 0.5
    assert info["features"]["potential"] > 0  # turning towards the goal
    env.close()


def test_pose_rh_and_bgra_conversion():
    x, y, yaw = pose_rh(FAKE.Transform(FAKE.Location(3, 4, 1), FAKE.Rotation(yaw=90)))
    assert (x, y) == (3.0, -4.0) and yaw == pytest.approx(-math.pi / 2)
    raw = bytes([10, 20, 30, 255, 40, 50, 60, 255])  # two BGRA pixels
    rgb = bgra_to_rgb(raw, 1, 2)
    assert rgb.dtype == np.uint8 and rgb.shape == (1, 2, 3) and rgb.flags.c_contiguous
    assert rgb.tolist() == [[[30, 20, 10], [60, 50, 40]]]
    with pytest.raises(CarlaSensorError, match="bytes"):
        bgra_to_rgb(raw, 2, 2)


def test_camera_off_gives_ego_only_and_no_camera_actor(server):
    env = make_env(camera=False)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"ego"} and set(env.observation_space.spaces) == {"ego"}
    assert kinds(server) == ["sensor.other.collision", "vehicle.tesla.model3"]
    env.step(np.zeros(2))
    env.close()


def test_check_env_passes(server):
    env = make_env(max_steps=30)
    check_env(env, skip_render_check=True)
    env.close()
    assert server.alive_actors() == []


def test_gymnasium_registration_and_factory(server):
    register()
    register()  # idempotent
    assert gym.spec(ENV_ID).entry_point == "prefnav.sim.carla_env:CarlaEnv"
    env = gym.make(ENV_ID, config={"timeout_s": 0.5, "camera_hw": list(HW)})
    obs, _ = env.reset(seed=1)
    assert obs["camera"].shape == (*HW, 3)
    env.close()
    env = make_carla({"camera": False, "port": 2000})
    assert set(env.observation_space.spaces) == {"ego"}


# --- config and options ---------------------------------------------------------------------------------------------

def test_config_validation_and_from_dict():
    cfg = CarlaConfig.from_dict({"host": "sim", "port": 2010, "camera_hw": [32, 48]})
    assert cfg.camera_hw == (32, 48) and cfg.town == "Town10HD_Opt"
    assert CarlaConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown CarlaConfig keys"):
        CarlaConfig.from_dict({"hots": "x"})
    for bad in ({"port": 0}, {"timeout_s": 0}, {"camera_hw": (0, 4)}, {"camera_fov_deg": 180},
                {"max_steps": 0}, {"success_radius_m": 0}, {"spawn_retries": 0}, {"vehicle_filter": "walker.*"},
                {"host": ""}, {"v_low_kmh": 60.0}):
        with pytest.raises(ValueError):
            CarlaConfig(**bad)


def test_seeded_start_goal_are_reproducible_distinct_and_far(server):
    env = make_env()
    pairs = []
    for seed in (0, 0, 1, 2, 3):
        _, info = env.reset(seed=seed)
        s, g = info["start"], info["goal"]
        pts = server.spawn_points
        assert s != g and pts[s].location.distance(pts[g].location) >= 30.0
        pairs.append((s, g))
    assert pairs[0] == pairs[1]
    assert len(set(pairs)) > 2
    _, info = env.reset(options={"start": 4, "goal": 7})
    assert (info["start"], info["goal"]) == (4, 7)
    vehicle = next(a for a in server.alive_actors() if a.type_id.startswith("vehicle."))
    assert vehicle.get_location().distance(server.spawn_points[4].location) < 1e-9
    _, info = env.reset(seed=5, options={"goal": 0})
    assert info["goal"] == 0 and info["start"] != 0
    for bad in ({"start": 99}, {"start": 1, "goal": 1}, {"begin": 0}):
        with pytest.raises(ValueError):
            env.reset(options=bad)
    env.close()


# --- world settings, town, actors ----------------------------------------------------------------------------------

def test_synchronous_settings_applied_and_restored_on_close(server):
    server.settings = FAKE.WorldSettings(synchronous_mode=False, no_rendering_mode=True, fixed_delta_seconds=None)
    env = make_env()
    env.reset(seed=0)
    assert server.settings.synchronous_mode is True
    assert server.settings.fixed_delta_seconds == pytest.approx(0.1)
    assert server.settings.no_rendering_mode is True  # other settings left as they were
    env.step(np.zeros(2))
    env.close()
    assert server.settings == FAKE.WorldSettings(False, True, None)
    env.close()  # idempotent


def test_actors_destroyed_on_close_and_between_episodes(server):
    env = make_env()
    env.reset(seed=0)
    assert kinds(server) == ["sensor.camera.rgb", "sensor.other.collision", "vehicle.tesla.model3"]
    first = {a.id for a in server.alive_actors()}
    env.reset(seed=1)
    assert len(server.alive_actors()) == 3 and first.isdisjoint({a.id for a in server.alive_actors()})
    assert first <= set(server.destroyed_ids)
    env.close()
    assert server.alive_actors() == []
    cam = next(a for a in server.actors.values() if a.type_id == "sensor.camera.rgb")
    assert not cam.is_listening()


def test_error_mid_reset_destroys_actors_and_restores_settings(server):
    server.fail_sensor_spawn = True
    env = make_env()
    with pytest.raises(CarlaSpawnError, match="sensor.camera.rgb"):
        env.reset(seed=0)
    assert server.actors, "the vehicle had been spawned before the failure"
    assert server.alive_actors() == []
    assert server.settings.synchronous_mode is False
    server.fail_sensor_spawn = False
    obs, _ = env.reset(seed=0)  # reconnects
    assert obs["camera"].shape == (*HW, 3) and len(server.alive_actors()) == 3
    env.close()


def test_town_loaded_only_if_needed(server):
    env = make_env()
    env.reset(seed=0)
    env.close()
    assert server.load_log == []
    srv = FAKE.reset_server(map_name="Carla/Maps/Town01")
    env = make_env()
    env.reset(seed=0)
    assert srv.load_log == ["Town10HD_Opt"] and srv.map_name.endswith("Town10HD_Opt")
    assert srv.settings.synchronous_mode is True
    env.close()
    env = make_env()
    env.reset(seed=0)
    assert srv.load_log == ["Town10HD_Opt"]  # already there
    env.close()


def test_unknown_town_is_a_clear_error(server):
    env = make_env(town="Town99")
    with pytest.raises(CarlaError, match=r"Town99.*not on the server.*Town01"):
        env.reset(seed=0)
    assert server.settings_log == []


def test_spawn_retries_then_success(server):
    server.fail_spawns = 3
    env = make_env(spawn_retries=4)
    _, info = env.reset(seed=0)
    assert server.fail_spawns == 0 and len(server.alive_actors()) == 3
    env.close()


def test_spawn_retries_exhausted_is_a_clear_error(server):
    server.fail_spawns = 10
    env = make_env(spawn_retries=4)
    with pytest.raises(CarlaSpawnError, match="after 4 tries"):
        env.reset(seed=0)
    assert server.fail_spawns == 6
    assert server.alive_actors() == [] and server.settings.synchronous_mode is False


def test_explicit_start_blocked_by_another_car_is_retried_in_place(server):
    other = FAKE.World(server).spawn_actor(FAKE.World(server).get_blueprint_library().find("vehicle.lincoln.mkz_2020"),
                                           server.spawn_points[2])
    env = make_env(spawn_retries=3)
    with pytest.raises(CarlaSpawnError):
        env.reset(seed=0, options={"start": 2})
    assert [a.id for a in server.alive_actors()] == [other.id]  # the env destroys only its own actors
    other.destroy()
    _, info = env.reset(seed=0, options={"start": 2})
    assert info["start"] == 2
    env.close()


# --- sensors --------------------------------------------------------------------------------------------------------

def _stamp(cam: np.ndarray) -> int:
    return int(cam[0, 0, 0]) + 256 * int(cam[0, 0, 1])


def test_camera_image_matches_the_tick_frame_with_stale_and_late_images(server):
    server.stamp_frame = True
    server.stale_image_first = True
    server.camera_latency_s = 0.01
    env = make_env()
    obs, _ = env.reset(seed=0)
    assert _stamp(obs["camera"]) == env.frame % 65536
    for _ in range(6):
        obs, _, _, _, _ = env.step(np.array([0.0, 0.5]))
        assert env.frame == server.frame and _stamp(obs["camera"]) == env.frame % 65536
    assert obs["camera"][0, 5, 2] == 5  # the fake's blue gradient lands in the last RGB channel
    env.close()


def test_a_missing_camera_frame_is_a_clear_error_not_a_hang(server):
    env = make_env(timeout_s=0.3)
    env.reset(seed=0)
    missing = env.frame + 2
    server.drop_camera_frames = {missing}
    env.step(np.zeros(2))
    _, err = bounded(lambda: env.step(np.zeros(2)), 3.0)
    assert isinstance(err, CarlaSensorError) and f"frame {missing}" in str(err)
    assert server.alive_actors() == [] and server.settings.synchronous_mode is False
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_reset_skips_a_missing_first_frame(server):
    server.drop_camera_frames = {server.frame + 1}  # the tick right after spawning
    server.stamp_frame = True
    env = make_env()
    skipped = server.frame + 1
    obs, _ = env.reset(seed=0)
    assert env.frame == server.frame == skipped + 1 and _stamp(obs["camera"]) == env.frame
    env.close()


def test_collision_terminates_with_the_collision_feature(server):
    env = make_env()
    env.reset(seed=0)
    server.collision_frames = {env.frame + 3}
    for t in range(1, 4):
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 0.5]))
        assert terminated == (t == 3) and not truncated
    assert info["outcome"] == "collision"
    assert info["phi"][1] == -3.0 and info["features"]["collision"] == -3.0
    assert info["phi"][[0, 2, 3]].tolist() == [0.0, 0.0, 0.0]
    assert reward == pytest.approx(float(HAND_DESIGNED_WEIGHTS @ info["phi"]))
    env.close()


def test_collision_event_of_the_reset_frame_does_not_count(server):
    server.collision_frames = {server.frame + 1}
    env = make_env()
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.zeros(2))
    assert not terminated and info["phi"][1] == 0.0
    env.close()


def test_success_when_passing_within_the_radius(server):
    server.spawn_points = [FAKE.Transform(FAKE.Location(0, 0, 0.6), FAKE.Rotation(yaw=0)),
                           FAKE.Transform(FAKE.Location(40, 0, 0.6), FAKE.Rotation(yaw=0))]
    env = make_env()
    env.reset(seed=0, options={"start": 0, "goal": 1})
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(np.array([0.0, 1.0]))
        if terminated or truncated:
            break
    assert terminated and info["outcome"] == "success" and info["phi"][0] == 1.0
    env.close()


def test_timeout_after_50_stalled_steps(server):
    env = make_env()
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, terminated, truncated, info = env.step(np.array([0.0, -1.0]))
        assert truncated == (t == 50) and not terminated
    assert info["outcome"] == "timeout" and info["phi"][3] == -1.0 and info["phi"][2] == 0.0
    env.close()


def test_long_time_truncation_at_max_steps(server):
    env = make_env(max_steps=7)
    env.reset(seed=0)
    for t in range(1, 8):
        _, _, terminated, truncated, info = env.step(np.array([0.0, 0.3]))
        assert truncated == (t == 7) and not terminated
    assert info["outcome"] == "long_time" and info["phi"][2] == -1.0 and info["phi"][3] == 0.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.close()


# --- versions and connection ----------------------------------------------------------------------------------------

def test_version_check():
    assert versions_match("0.9.16", "0.9.16")
    assert versions_match("0.9.16", "0.9.16-3-gdeadbee")
    assert not versions_match("0.9.16", "0.9.15")


def test_version_mismatch_is_a_clear_error(server):
    server.version = "0.9.15"
    env = make_env()
    with pytest.raises(CarlaVersionError, match=r"0\.9\.16.*0\.9\.15.*localhost:2000"):
        env.reset(seed=0)
    assert server.settings_log == [] and server.actors == {}


def test_disconnect_mid_episode_raises_connection_error_quickly(server):
    env = make_env()
    env.reset(seed=0)
    env.step(np.zeros(2))
    server.disconnect()
    t0 = time.monotonic()
    _, err = bounded(lambda: env.step(np.zeros(2)), 3.0)
    assert time.monotonic() - t0 < 2.0
    assert isinstance(err, CarlaConnectionError)
    assert "localhost:2000" in str(err) and "time-out" in str(err)
    assert isinstance(err.__cause__, RuntimeError)
    assert server.calls_while_down == 1  # no clean-up RPCs to a dead server (each would wait timeout_s)
    assert env.session is None
    env.close()  # nothing left to do; must not raise


def test_disconnect_right_after_a_tick(server):
    env = make_env()
    env.reset(seed=0)
    server.disconnect_after_ticks = 2
    env.step(np.zeros(2))
    _, err = bounded(lambda: env.step(np.zeros(2)), 3.0)  # the server goes away right after this tick
    assert isinstance(err, CarlaConnectionError) and "reading the ego state" in str(err)
    assert server.frame == env.frame + 1


def test_unreachable_server_raises_connection_error(server):
    env = make_env(host="nowhere", port=2999)
    _, err = bounded(lambda: env.reset(seed=0), 3.0)
    assert isinstance(err, CarlaConnectionError) and "nowhere:2999" in str(err)


def test_missing_carla_module_is_a_clear_import_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "carla", None)
    env = make_env()  # building the env needs no client
    with pytest.raises(ImportError, match=r"pip install -e '\.\[carla\]'"):
        env.reset(seed=0)


def test_config_from_env_vars_and_overrides():
    env = {"CARLA_HOST": "gpu-box", "CARLA_PORT": "2010", "CARLA_TOWN": "Town01", "CARLA_TIMEOUT_S": "20"}
    cfg = CarlaConfig.from_env(env)
    assert (cfg.host, cfg.port, cfg.town, cfg.timeout_s) == ("gpu-box", 2010, "Town01", 20.0)
    cfg = CarlaConfig.from_env(env, host="other", port=None, max_steps=5)  # None: flag not given
    assert (cfg.host, cfg.port, cfg.max_steps) == ("other", 2010, 5)
    assert CarlaConfig.from_env({}) == CarlaConfig()
    with pytest.raises(ValueError, match="CARLA_PORT"):
        CarlaConfig.from_env({"CARLA_PORT": "abc"})


def test_a_forgotten_env_still_restores_the_server_when_collected(server):
    import gc

    env = make_env()
    env.reset(seed=0)
    assert server.settings.synchronous_mode and server.alive_actors()
    del env
    gc.collect()
    assert not server.settings.synchronous_mode and server.alive_actors() == []
