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
    a1, infos, outcome, s, g = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    a2, *_ = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    assert np.array_equal(a1, a2)
    assert a1.dtype == np.float32 and a1.shape[1] == 2 and np.all(np.abs(a1) <= 1.0)
    assert outcome in {"success", "collision", "long_time", "timeout"}


def test_special_policies_behave(env):
    _, _, outcome, _, _ = run_episode(env, make_policy("special_still", np.random.default_rng(0)), seed=0)
    assert outcome == "timeout"
    acts, _, _, _, _ = run_episode(env, make_policy("special_full_throttle", np.random.default_rng(0)), seed=0)
    assert np.all(acts == [0.0, 1.0])


def test_unknown_kind_and_bad_rng():
    with pytest.raises(ValueError):
        make_policy("teleport", np.random.default_rng(0))
    with pytest.raises(TypeError):
        make_policy("modular", 0)


def test_route_has_no_u_turns_and_is_connected():
    town = TownEnv(camera=False).town
    for s, g in [(0, 40), (7, 3), (20, 90), (55, 12)]:
        seq = route_edges(town, s, g)
        if seq is None:
            continue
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
