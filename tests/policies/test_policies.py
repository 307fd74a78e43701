"""Policies: every kind runs with valid actions, determinism per generator, modular driver success."""

import numpy as np
import pytest

from prefnav.policies import ALL_KINDS, make_policy, run_episode
from prefnav.policies.modular import route_edges
from prefnav.sim.env import TownEnv


@pytest.fixture(scope="module")
def env():
    return TownEnv(camera=False, max_steps=300)


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_each_kind_runs_and_is_deterministic(env, kind):
    a1, infos, outcome, s, g, *_ = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    a2, *_ = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    assert np.array_equal(a1, a2)
    assert a1.dtype == np.float32 and a1.shape[1] == 2 and np.all(np.abs(a1) <= 1.0)
    assert outcome in {"success", "collision", "long_time", "timeout"}


def test_special_policies_behave(env):
    """Standing still never moves and times out after timeout_steps; full throttle gains the vehicle's full
    acceleration every step on a constant heading until it leaves the road."""
    acts, infos, outcome, _, _, *_ = run_episode(env, make_policy("special_still", np.random.default_rng(0)), seed=0)
    assert outcome == "timeout" and len(acts) == env.config.timeout_steps
    assert all(i["speed_kmh"] == 0.0 for i in infos)
    assert all(np.array_equal(i["pos_m"], infos[0]["pos_m"]) for i in infos)
    full = make_policy("special_full_throttle", np.random.default_rng(0))
    acts, infos, outcome, _, _, *_ = run_episode(env, full, seed=0)
    speed = np.array([i["speed_kmh"] for i in infos])
    gain = env.vehicle.max_accel_mps2 * env.vehicle.dt_s * 3.6  # km/h per step at full throttle
    np.testing.assert_allclose(np.diff(speed, prepend=0.0), gain)
    np.testing.assert_allclose([i["yaw_rad"] for i in infos], infos[0]["yaw_rad"], atol=1e-12)
    assert outcome == "collision"


def test_unknown_kind_and_bad_rng():
    with pytest.raises(ValueError):
        make_policy("teleport", np.random.default_rng(0))
    with pytest.raises(TypeError):
        make_policy("modular", 0)


def test_route_has_no_u_turns_and_is_connected():
    town = TownEnv(camera=False).town
    for s, g in [(0, 40), (7, 3), (20, 90), (55, 12)]:
        seq = route_edges(town, s, g)
        assert seq, f"no route from spawn {s} to {g}: the town's road graph is connected"
        assert seq[0][0] == town.spawn_edge[s] and seq[-1] == (town.spawn_edge[g], bool(town.spawn_forward[g]))
        for (e1, f1), (e2, f2) in zip(seq, seq[1:], strict=False):
            head = town.edges[e1, 1] if f1 else town.edges[e1, 0]
            tail = town.edges[e2, 0] if f2 else town.edges[e2, 1]
            assert head == tail and e1 != e2


def test_modular_driver_succeeds_on_most_episodes():
    env = TownEnv(camera=False)
    policy = make_policy("modular", np.random.default_rng(0))
    outcomes = [run_episode(env, policy, seed=100 + k)[2] for k in range(12)]
    assert np.mean([o == "success" for o in outcomes]) >= 0.8, outcomes


def test_designed_variants_change_what_they_should():
    """On one start/goal pair: the arrive variant succeeds inside the speed band, slow drives below it, fast
    faster, crash / stop_short / out_of_time end as named, and all share the modular route's first steps."""
    from prefnav.generation import route_pair
    from prefnav.policies import DESIGNED_KINDS as LISTED
    from prefnav.policies.designed import DESIGNED_KINDS

    assert LISTED == DESIGNED_KINDS  # the package's own literal list names exactly the variants

    env = TownEnv(camera=False, max_steps=400)
    pair = route_pair(env, 2, (40.0, 120.0))
    res = {}
    for kind in DESIGNED_KINDS:
        acts, infos, outcome, s, g, *_ = run_episode(env, make_policy(kind, np.random.default_rng(1)), seed=2,
                                                 options=pair)
        assert (s, g) == (pair["start"], pair["goal"])
        res[kind] = (outcome, np.array([i["speed_kmh"] for i in infos]), acts)
    assert res["designed_crash"][0] == "collision" and res["designed_stop_short"][0] == "timeout"
    assert res["designed_out_of_time"][0] == "long_time"
    assert res["designed_arrive"][0] == "success" and res["designed_slow"][0] == "success"
    assert res["designed_slow"][1].max() < 25.0 < res["designed_arrive"][1].max() < 50.0
    assert res["designed_fast"][1].max() > res["designed_arrive"][1].max() + 1.0  # above the band where it can
    np.testing.assert_array_equal(res["designed_arrive"][2][:10], res["designed_crash"][2][:10])


def test_run_episode_hooks_cap_and_action_dtype(env):
    """on_step sees the reset and every step and can end the episode; max_steps caps it; dtype None passes the
    policy's actions to env.step as they are."""
    seen = []

    class Recorder:
        kind = "recorder"

        def reset(self, env):
            pass

        def act(self, obs, env):
            return np.array([0.0, 0.5], dtype=np.float64)

    stepped = []
    step = env.step
    env.step = lambda a: (stepped.append(a.dtype), step(a))[1]
    try:
        ep = run_episode(env, Recorder(), seed=1, dtype=None,
                         on_step=lambda e, obs, info: seen.append(info["step"]) or info["step"] >= 5)
        assert seen == [0, 1, 2, 3, 4, 5] and len(ep.actions) == 5 and ep.outcome == ""
        assert stepped == [np.float64] * 5 and ep.actions.dtype == np.float32
        stepped.clear()
        ep = run_episode(env, Recorder(), seed=1, max_steps=3)
        assert len(ep.infos) == 3 and stepped == [np.float32] * 3
        assert len(run_episode(env, Recorder(), seed=1, max_steps=0).actions) == 0
    finally:
        del env.step
