"""rl.presets: a run of a preset's task, the backend rule on resume, and a task moved onto another simulator."""

import json

import pytest

from prefnav.rl.presets import get_preset, run_backend, simulator_env_fields, town_run_config


def test_a_town_run_is_the_preset_in_its_town_with_agent_fields_by_name():
    config = town_run_config("smoke", algo="sac", seed=3, steps=None, backend="sbx")
    assert dict(config.env.town) == dict(get_preset("smoke").town)
    assert (config.agent.seed, config.agent.backend) == (3, "sbx")
    assert config.agent.steps == get_preset("smoke").train.agent.steps  # None: the preset's
    with pytest.raises(ValueError, match="unknown preset"):
        town_run_config("huge")


def test_a_resumed_run_keeps_its_backend_unless_one_is_asked_for(tmp_path):
    assert run_backend(None, tmp_path, resume=True, default="sbx") == "sbx"  # nothing to resume yet
    record = {"train": town_run_config("smoke", backend="sb3").to_dict(), "w_raw": None, "feature_names": None,
              "weights_source": "default"}
    (tmp_path / "config.json").write_text(json.dumps(record))
    assert run_backend(None, tmp_path, resume=True, default="sbx") == "sb3"  # the run's own
    assert run_backend(None, tmp_path, resume=False, default="sbx") == "sbx"
    assert run_backend(None, tmp_path, resume=False) is None  # the preset's
    assert run_backend("sbx", tmp_path, resume=True) == "sbx"  # asked for
    (tmp_path / "config.json").write_text(json.dumps({"not": "a training record"}))
    with pytest.raises(ValueError, match="not a readable training config"):
        run_backend(None, tmp_path, resume=True)


def test_a_task_moves_onto_town10hd_or_a_carla_server():
    town = dict(get_preset("cpu").town)
    assert simulator_env_fields("town", town) == {}
    hd = simulator_env_fields("town10hd", town)
    assert hd["factory"] == "prefnav.rl.envs:make_town10hd" and "blocks" not in hd["town"]
    carla = simulator_env_fields("carla", town, {"port": 2200})
    assert carla["town"]["port"] == 2200 and carla["town"]["success_radius_m"] == town["success_radius_m"]
    assert carla["max_route_m"] is None and carla["factory"] == "prefnav.sim.carla_env:make_carla"
    with pytest.raises(ValueError):
        simulator_env_fields("carla", town, {"port": "not a port"})
