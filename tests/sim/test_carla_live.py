"""A short episode on a real CARLA 0.9.16 server (set CARLA_HOST, optionally CARLA_PORT; run with -m live)."""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest

from prefnav.sim.carla_env import CarlaConfig, CarlaEnv

pytestmark = pytest.mark.live


@pytest.fixture(scope="module")
def live_config() -> CarlaConfig:
    if not os.environ.get("CARLA_HOST"):
        pytest.skip("CARLA_HOST is not set")
    cfg = CarlaConfig.from_env(timeout_s=float(os.environ.get("CARLA_TIMEOUT_S", "30")))
    try:
        socket.create_connection((cfg.host, cfg.port), timeout=3.0).close()
    except OSError as e:
        pytest.skip(f"no CARLA server answers at {cfg.host}:{cfg.port}: {e}")
    carla = pytest.importorskip("carla", reason="pip install -e '.[carla]'")
    client = carla.Client(cfg.host, cfg.port)
    client.set_timeout(5.0)
    try:
        client.get_server_version()
    except RuntimeError as e:
        pytest.skip(f"CARLA at {cfg.host}:{cfg.port} does not answer RPCs within 5 s: {e}")
    return cfg


def test_short_episode_on_a_live_server(live_config):
    import carla

    client = carla.Client(live_config.host, live_config.port)
    client.set_timeout(live_config.timeout_s)
    env = CarlaEnv(live_config.replace(max_steps=40))
    ours: list[int] = []
    try:
        obs, info = env.reset(seed=0)
        original = env.session.original_settings
        world = client.get_world()
        assert world.get_map().name.endswith(live_config.town)
        settings = world.get_settings()
        assert settings.synchronous_mode and settings.fixed_delta_seconds == pytest.approx(0.1)
        ours = [a.id for a in (env.session.vehicle, env.session.camera, env.session.collision_sensor)]
        assert env.observation_space.contains(obs)
        frame0 = env.frame
        done, t = False, 0
        while not done:
            obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.6], dtype=np.float32))
            t += 1
            done = terminated or truncated
            assert env.observation_space.contains(obs)
            assert info["phi"].shape == (6,) and np.isfinite(info["phi"]).all()
            assert env.frame == frame0 + t  # one server frame per step, its own image
        assert info["outcome"] in ("success", "collision", "long_time", "timeout")
        assert t <= 40
        assert obs["camera"].std() > 0  # a rendered view, not a blank buffer
    finally:
        env.close()
    world = client.get_world()
    restored = world.get_settings()
    assert restored.synchronous_mode == original.synchronous_mode
    assert restored.fixed_delta_seconds == original.fixed_delta_seconds
    alive = {a.id for a in world.get_actors()}
    assert alive.isdisjoint(ours)


def test_generate_a_tiny_set_on_a_live_server(live_config):
    from prefnav.generation import GenerationConfig, generate_set

    carla = live_config.replace(max_steps=40, success_radius_m=2.0).to_dict()
    ts = generate_set(GenerationConfig(n=3, modular_frac=0.34, sim="carla", carla=carla), seed=0)
    assert ts.n == 3 and ts.meta["source"] == "carla" and ts.meta["resimulate"] is None
    assert ts.kinds[0] == "modular" and all(ts.length(i) <= 40 for i in range(ts.n))
    assert np.isfinite(ts.states).all() and np.isfinite(ts.phi).all()
