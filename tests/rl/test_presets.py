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


def test_the_preset_names_the_commands_offer_are_the_presets():
    from prefnav.rl import TOWN_PRESET_NAMES
    from prefnav.rl.presets import PRESETS

    assert TOWN_PRESET_NAMES == tuple(PRESETS)


def test_the_town10hd_preset_runs_on_town10hd_with_the_whole_draw_at_half_a_metre(tmp_path):
    """A smoke run of cpu-town10hd: its env is Town10HD (the map's spawn points, 1,000 steps, 0.5 m), and a few
    hundred steps of training write a run folder."""
    from dataclasses import replace

    from prefnav.features import FEATURE_NAMES
    from prefnav.rl.envs import make_env
    from prefnav.rl.train import train
    from prefnav.rl.train_config import with_overrides
    from prefnav.weights_file import load_weights as load

    def load_weights(name):
        return load(name, feature_names=FEATURE_NAMES)

    preset = get_preset("cpu-town10hd")
    config = preset.train_config(type("P", (), {"algo": "sac"})(), seed=1, vae_path=None)
    env = make_env(config.env_spec(load_weights("navigator")), monitor=False)
    try:
        base = env.unwrapped
        assert type(base).__name__ == "Town10HDEnv"
        assert base.config.max_steps == 1000 and base.config.success_radius_m == 0.5
        from prefnav.sim.episode import EGO_NAMES

        assert env.observation_space.shape == (12 * 12 + 9 + len(EGO_NAMES),)  # the grid, 9 range beams, the ego
    finally:
        env.close()
    tiny = with_overrides(config, agent={"steps": 200, "learning_starts": 50, "buffer_size": 1_000},
                          eval={"eval_freq": 100, "eval_episodes": 1, "checkpoint_freq": 100, "select_episodes": 1})
    tiny = replace(tiny, env=replace(tiny.env, town={**tiny.env.town, "max_steps": 50}))
    result = train(tiny, load_weights("navigator"), tmp_path / "run")
    assert result.num_timesteps == 200 and (tmp_path / "run" / "final.json").is_file()
    # the model is chosen on validation episodes among the kept snapshots and the final model
    assert config.eval.keep_candidates == 3 and config.eval.select_episodes == 50
    assert (tmp_path / "run" / "selection.json").is_file()
    # the final evaluation drives the run's snapshot ensemble, with the chosen model alone beside it
    from prefnav.rl.ensemble import snapshot_members
    from prefnav.rl.experiment import final_eval

    assert preset.final_policy == "ensemble"
    ev = final_eval(tmp_path / "run", replace(preset, final_eval_episodes=1, videos=0))
    members = [str(p.relative_to(tmp_path / "run")) for p in snapshot_members(tmp_path / "run")]
    assert ev["ensemble"] == members and len(members) >= 2 and "success_rate" in ev["chosen_alone"]
    # DRLNDT's transformer is wider than cpu-town's and its SAC networks also read the newest frame
    t = preset.train.agent.transformer
    assert (t.history_len, t.n_heads, t.head_dim, t.mlp_dim, t.skip_newest_frame) == (4, 2, 32, 128, True)
    assert get_preset("cpu-town").train.agent.transformer.head_dim == 16
