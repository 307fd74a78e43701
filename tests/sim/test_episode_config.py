"""EpisodeConfig: the ten camera and episode fields TownConfig and CarlaConfig share, and one validation of them."""

import dataclasses
import math

import pytest

from prefnav.sim.camera import CameraParams
from prefnav.sim.carla_env import CarlaConfig
from prefnav.sim.env import TownConfig
from prefnav.sim.episode_config import CAMERA_PX, FOV_DEG, EpisodeConfig

SHARED = ("camera", "camera_hw", "camera_fov_deg", "max_steps", "timeout_steps", "timeout_speed_kmh",
          "success_radius_m", "min_start_goal_dist_m", "v_low_kmh", "v_high_kmh")

# the dicts the configs wrote before they shared EpisodeConfig (trajectory sets' meta, RL run folders)
OLD_TOWN = {"town_seed": 3, "camera": False, "camera_hw": [64, 64], "camera_fov_deg": 90.0, "max_steps": 1000,
            "timeout_steps": 50, "timeout_speed_kmh": 0.05, "success_radius_m": 0.5, "min_start_goal_dist_m": 40.0,
            "v_low_kmh": 25.0, "v_high_kmh": 50.0, "blocks": [2, 3]}
OLD_CARLA = {"host": "sim", "port": 2010, "timeout_s": 0.5, "town": "Town03", "camera": True, "camera_hw": [32, 48],
             "camera_fov_deg": 100.0, "max_steps": 60, "timeout_steps": 50, "timeout_speed_kmh": 0.05,
             "success_radius_m": 2.0, "min_start_goal_dist_m": 30.0, "v_low_kmh": 25.0, "v_high_kmh": 50.0,
             "spawn_retries": 10, "vehicle_filter": "vehicle.tesla.model3"}


def test_both_configs_declare_the_shared_fields_once():
    assert tuple(f.name for f in dataclasses.fields(EpisodeConfig)) == SHARED
    for cls in (TownConfig, CarlaConfig):
        assert issubclass(cls, EpisodeConfig)
        own = {f.name for f in dataclasses.fields(cls)} - set(SHARED)
        assert not own & set(SHARED) and own  # their own fields only: the town's, or the server's
        defaults = cls()
        assert all(getattr(defaults, n) == getattr(EpisodeConfig(), n) for n in SHARED)


@pytest.mark.parametrize("old,cls", [(OLD_TOWN, TownConfig), (OLD_CARLA, CarlaConfig)])
def test_old_dicts_load_and_round_trip_unchanged(old, cls):
    cfg = cls.from_dict(old)
    assert cfg.to_dict() == old and cls.from_dict(cfg.to_dict()) == cfg
    assert cfg.camera_hw == tuple(old["camera_hw"]) and cfg.feature_config.success_radius_m == old["success_radius_m"]


BAD = [({"camera_hw": (CAMERA_PX[0] - 1, 64)}, "camera_hw"), ({"camera_hw": (64, CAMERA_PX[1] + 1)}, "camera_hw"),
       ({"camera_hw": (64, 64, 3)}, "camera_hw"), ({"camera_fov_deg": FOV_DEG[0] - 1}, "camera_fov_deg"),
       ({"camera_fov_deg": FOV_DEG[1] + 1}, "camera_fov_deg"), ({"camera_fov_deg": math.nan}, "camera_fov_deg"),
       ({"max_steps": 0}, "max_steps"), ({"timeout_steps": 0}, "timeout_steps"),
       ({"timeout_speed_kmh": -1.0}, "timeout_speed_kmh"), ({"min_start_goal_dist_m": math.nan}, "min_start_goal"),
       ({"success_radius_m": 0.0}, "success_radius_m"), ({"v_low_kmh": 60.0}, "v_low_kmh")]


@pytest.mark.parametrize("bad,field", BAD)
def test_one_validation_for_both_simulators(bad, field):
    """The same bad episode value is refused by both configs, with the same message."""
    messages = []
    for cls in (EpisodeConfig, TownConfig, CarlaConfig):
        with pytest.raises(ValueError, match=field) as e:
            cls(**bad)
        messages.append(str(e.value))
    assert len(set(messages)) == 1


def test_the_ranges_ends_are_accepted_and_the_town_camera_renders_them():
    from prefnav.sim.env import TownEnv

    for hw in ((CAMERA_PX[0], CAMERA_PX[0]), (CAMERA_PX[0], CAMERA_PX[1])):
        for fov in FOV_DEG:
            assert CarlaConfig(camera_hw=hw, camera_fov_deg=fov).camera_hw == hw
            env = TownEnv(TownConfig(camera_hw=hw, camera_fov_deg=fov, blocks=(2, 2)))
            obs, _ = env.reset(seed=0)
            assert obs["camera"].shape == (*hw, 3) and obs["camera"].std() > 0  # a real view, not a blank frame
    assert CameraParams(fov_deg=FOV_DEG[0]).fov_deg == FOV_DEG[0]  # the camera's own check uses the same range
    with pytest.raises(ValueError, match="fov_deg"):
        CameraParams(fov_deg=FOV_DEG[1] + 1)
