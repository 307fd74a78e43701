"""The modular driver on Town10HD's directed lanes: lane-change routes, smooth lane-change paths, episodes that
reach the goal, the designed variants; the procedural town's two-way search left as it was."""

import numpy as np
import pytest

from prefnav.policies import DESIGNED_KINDS, make_policy, run_episode
from prefnav.policies import modular as m
from prefnav.sim.env import TownEnv
from prefnav.sim.town import TownSpec, build_town
from prefnav.sim.town10hd import Town10HDEnv, load_town10hd, load_town10hd_arrays


@pytest.fixture(scope="module")
def env():
    return Town10HDEnv(camera=False)


def _beside_pair(town) -> tuple[int, int]:
    """A start and a goal 60+ m ahead of it on the other lane of the same road and direction."""
    road_lane = load_town10hd_arrays()["spawn_road_lane"]
    for i in range(town.n_spawn):
        for j in range(town.n_spawn):
            (ri, li), (rj, lj) = road_lane[i], road_lane[j]
            ahead = np.dot(town.spawn[j, :2] - town.spawn[i, :2],
                           [np.cos(town.spawn[i, 2]), np.sin(town.spawn[i, 2])])
            if ri == rj and li != lj and li * lj > 0 and ahead > 60.0:
                return i, j
    raise AssertionError("no spawn pair side by side on one road")


def test_a_goal_on_the_lane_beside_is_reached_by_a_lane_change(env):
    """A goal ahead on the neighbouring lane: one lane change, not a loop round the town; the change runs over at
    least MIN_LANE_CHANGE_M as a smooth lateral move that the driver follows to the goal, close to the path."""
    town = env.town
    i, j = _beside_pair(town)
    seq = m.route_edges(town, i, j)
    assert len(seq) == 2 and m.lane_change_steps(town, seq) == [0]
    path = m.lane_path(town, i, seq, j, extend_m=0.0)
    length_m = m.arc_lengths_m(path)[-1]
    assert length_m < 1.1 * np.linalg.norm(town.spawn[j, :2] - town.spawn[i, :2])
    (span,) = m.lane_change_spans(town, i, seq, j)
    assert span.length_m >= m.MIN_LANE_CHANGE_M
    heading = np.unwrap(np.arctan2(np.gradient(path[:, 1]), np.gradient(path[:, 0])))
    kappa = np.abs(np.gradient(heading)) / np.maximum(np.gradient(m.arc_lengths_m(path)), 1e-6)
    assert kappa.max() < 0.06  # 3.5 m across over >= 20 m: at most 1.75 π² / 20² = 0.043 per m
    driver = m.ModularDriver(np.random.default_rng(0))
    _, infos, outcome, *_ = run_episode(env, driver, seed=0, options={"start": i, "goal": j})
    assert outcome == "success"
    pos = np.array([info["pos_m"] for info in infos])
    off_path = np.min(np.linalg.norm(pos[:, None] - driver.follower.path[None], axis=2), axis=1)
    assert off_path.max() < 1.0
    assert max(info["speed_kmh"] for info in infos) > 25.0


def test_modular_driver_succeeds_on_town10hd(env):
    policy = make_policy("modular", np.random.default_rng(0))
    outcomes = [run_episode(env, policy, seed=k)[2] for k in range(16)]
    assert np.mean([o == "success" for o in outcomes]) >= 0.85, outcomes
    assert "collision" not in outcomes, outcomes


def test_designed_variants_on_town10hd():
    """The designed pool's variants of one modular route end as named on Town10HD too."""
    from prefnav.generation import route_pair

    env = Town10HDEnv(camera=False, max_steps=400)
    pair = route_pair(env, 2, (40.0, 120.0))
    outcomes = {kind: run_episode(env, make_policy(kind, np.random.default_rng(1)), seed=2, options=pair)[2]
                for kind in DESIGNED_KINDS}
    assert outcomes["designed_arrive"] == outcomes["designed_slow"] == outcomes["designed_fast"] == "success"
    assert outcomes["designed_crash"] == "collision" and outcomes["designed_stop_short"] == "timeout"
    assert outcomes["designed_out_of_time"] == "long_time"


def test_next_steps_follow_the_lanes_or_the_roads():
    """On Town10HD the steps after a lane are its successors, forward; on the procedural town every other road at
    the node ahead, driven away from it."""
    town = load_town10hd()
    for e in range(len(town.edges)):
        for e2, f2 in m.next_steps(town, e, True):
            assert f2 and town.edges[e2, 0] == town.edges[e, 1] and e2 != e
    proc = build_town(TownSpec(blocks_x=2, blocks_y=2))
    for e in range(len(proc.edges)):
        for f in (True, False):
            head = proc.edges[e, 1] if f else proc.edges[e, 0]
            for e2, f2 in m.next_steps(proc, e, f):
                assert e2 != e and (proc.edges[e2, 0] if f2 else proc.edges[e2, 1]) == head
    assert m.lane_change_steps(proc, m.route_edges(proc, 0, proc.n_spawn - 1)) == []


@pytest.mark.slow
def test_modular_success_rates_over_300_seeded_pairs(env):
    """≥ 90% success on Town10HD (no pair without a route, no collisions) and ≥ 95% on the procedural town, over
    300 seeded spawn pairs each (tests/policies/modular_success.py measures the same)."""
    for e, floor in ((env, 0.9), (TownEnv(camera=False), 0.95)):
        policy = make_policy("modular", np.random.default_rng(0))
        outcomes = []
        for k in range(300):
            e.reset(seed=k)
            pair = {"start": int(e.start_index), "goal": int(e.goal_index)}
            assert m.route_edges(e.town, pair["start"], pair["goal"]) != [], pair
            outcomes.append(run_episode(e, policy, seed=k, options=pair)[2])
        assert np.mean([o == "success" for o in outcomes]) >= floor
        if e is env:
            assert "collision" not in outcomes
