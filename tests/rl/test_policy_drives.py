"""A trained policy's drives as a trajectory set: the env's own actions, replayable, in the pool's world."""

from dataclasses import replace

import numpy as np
import pytest

from prefnav.generation import GenerationConfig, generate_set
from prefnav.rl.policy_drives import check_world, policy_drives
from prefnav.rl.presets import town_run_config


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from prefnav.rl.run_folder import read_run
    from prefnav.rl.train import train

    out = tmp_path_factory.mktemp("rollout") / "run"
    config = town_run_config("smoke", algo="sac", seed=0, steps=120, backend="sb3")
    config = replace(config, env=replace(config.env, min_throttle=-0.5))  # the env gets other actions than SAC's
    train(config, [1.0, 1 / 3, 0.5, 0.7, 0.01, 4e-5], out)
    run = read_run(out)
    return run, run.load_model(out / "final_model.zip")


def test_policy_drives_replay_exactly_in_the_pools_world(trained):
    from prefnav.sim.replay import render_trajectory_frames

    run, model = trained
    pool = generate_set(GenerationConfig(n=2, protocol="paper", town={k: v for k, v in run.spec.env.town.items()
                                                                      if not k.startswith("camera")}), seed=0)
    check_world(pool.meta, run.spec)
    ts = policy_drives(model, run.spec, [5, 6, 7], "loop_policy_r1", pool.meta)
    assert ts.n == 3 and ts.kinds == ("loop_policy_r1",) * 3 and ts.meta["town_config"] == pool.meta["town_config"]
    assert pool.concat(ts).n == 5
    # the recorded actions are the ones the env received (after ThrottleRange): replaying them retraces the drive
    for i in range(ts.n):
        top, _ = render_trajectory_frames(ts.meta["town_config"], ts.meta["start"][i], ts.meta["goal"][i],
                                          ts.actions[ts.steps(i)], width_px=64)
        assert len(top) == ts.length(i) + 1
    from prefnav.sim.towns import make_town_env, town_config

    env = make_town_env("town", town_config("town", ts.meta["town_config"]))
    env.reset(options={"start": ts.meta["start"][0], "goal": ts.meta["goal"][0]})
    for a, s in zip(ts.actions[ts.steps(0)], ts.states[ts.steps(0)], strict=True):
        _, _, _, _, info = env.step(a)
        np.testing.assert_allclose(info["pos_m"], s[:2], atol=1e-4)
    assert ts.actions[:, 1].min() >= -0.5 - 1e-6  # SAC's throttle_brake mapped onto [-0.5, 1]


def test_a_pool_of_another_world_is_refused(trained):
    run, _ = trained
    pool = generate_set(GenerationConfig(n=2, protocol="paper", town={"blocks": (3, 3), "max_steps": 40}), seed=0)
    with pytest.raises(ValueError, match="another world.*blocks"):
        check_world(pool.meta, run.spec)
