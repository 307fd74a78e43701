"""Routes on a CARLA map (prefnav.sim.carla_route) and the query policies on CarlaEnv, against the fake `carla`."""

from __future__ import annotations

import math

import fake_carla as FAKE  # tests/sim is on sys.path (rootdir-less test folders); one fake server
import numpy as np
import pytest

from prefnav.policies import ALL_KINDS, make_policy, run_episode
from prefnav.sim.carla_env import CarlaConfig, CarlaConnectionError, CarlaEnv
from prefnav.sim.carla_route import (
    DEFAULT_WHEELBASE_M,
    RoadGraph,
    lane_key,
    vehicle_geometry,
)


@pytest.fixture
def server(fake_server):
    """conftest's fresh fake server, installed as `carla`."""
    return fake_server


def fake_map(server):
    return FAKE.World(server).get_map()


def rh(loc) -> np.ndarray:
    return np.array([loc.x, -loc.y])


# --- the fake's map follows CARLA's semantics ------------------------------------------------------------------------

def test_topology_pairs_are_lane_entry_and_successor_entry(server):
    m = fake_map(server)
    topo = m.get_topology()
    assert topo and all(a.lane_type == FAKE.LaneType.Driving for a, _ in topo)
    for a, b in topo:
        assert lane_key(a) != lane_key(b)
        # b starts where a's lane ends: walking a's lane to its end lands on b's entry
        end = a.next_until_lane_end(2.0)[-1]
        assert end.transform.location.distance(b.transform.location) < 1e-6
        assert not (a.is_junction and b.is_junction)  # connecting lanes link two ordinary roads
    assert any(a.is_junction for a, _ in topo) and any(not a.is_junction for a, _ in topo)


def test_waypoint_next_branches_at_junctions_and_s_runs_along_the_reference_line(server):
    m = fake_map(server)
    sp = m.get_spawn_points()[0]
    wp = m.get_waypoint(sp.location)
    assert wp.transform.location.distance(FAKE.Location(sp.location.x, sp.location.y, 0.0)) < 1e-6
    assert abs(wp.transform.rotation.yaw - sp.rotation.yaw) < 1e-6
    ahead = wp.next(5.0)
    assert len(ahead) == 1 and lane_key(ahead[0]) == lane_key(wp)
    assert ahead[0].transform.location.distance(wp.transform.location) == pytest.approx(5.0, abs=1e-6)
    branches = wp.next(25.0)  # 5 m past the end of the road: one waypoint per connecting lane
    assert len(branches) >= 2 and all(b.is_junction for b in branches)
    assert len({b.road_id for b in branches}) == len(branches)
    back = next(w for w in (m.get_waypoint(p.location) for p in m.get_spawn_points()) if w.lane_id > 0)
    assert back.next(3.0)[0].s == pytest.approx(back.s - 3.0)  # a left (positive) lane drives towards s = 0
    with pytest.raises(RuntimeError):
        wp.next(0.0)


def test_get_waypoint_projects_to_the_nearest_lane(server):
    m = fake_map(server)
    sp = m.get_spawn_points()[0]
    off = FAKE.Location(sp.location.x + 0.5 * math.sin(math.radians(sp.rotation.yaw)), sp.location.y, 0.0)
    wp = m.get_waypoint(off)
    assert lane_key(wp) == lane_key(m.get_waypoint(sp.location))
    far = FAKE.Location(30.0, 30.0, 0.0)  # the middle of a block
    assert m.get_waypoint(far, project_to_road=False) is None
    assert m.get_waypoint(far) is not None


# --- RoadGraph ------------------------------------------------------------------------------------------------------

def test_routes_are_connected_and_run_from_start_to_goal(server):
    m = fake_map(server)
    graph = RoadGraph(m)
    spawns = m.get_spawn_points()
    for s, g in [(0, 5), (3, 17), (10, 2), (23, 0), (1, 0)]:
        path = graph.route(graph.locate(spawns[s]), graph.locate(spawns[g]))
        assert path is not None
        assert np.linalg.norm(path[0] - rh(spawns[s].location)) < 1e-6
        assert np.linalg.norm(path[-1] - rh(spawns[g].location)) < 1e-6
        gaps = np.linalg.norm(np.diff(path, axis=0), axis=1)
        assert gaps.max() <= graph.step_m + 1e-6  # no jumps: every piece follows a lane


def test_goal_ahead_on_the_same_lane_is_direct_and_behind_goes_round_the_block(server):
    m = fake_map(server)
    graph = RoadGraph(m)
    wp = graph.locate(m.get_spawn_points()[0])
    ahead, behind = wp.next(12.0)[0], wp.previous(12.0)[0]
    direct = graph.route(wp, ahead)
    assert len(direct) <= 14 and np.linalg.norm(direct[-1] - rh(ahead.transform.location)) < 1e-6
    loop = graph.route(wp, behind)
    length = np.linalg.norm(np.diff(loop, axis=0), axis=1).sum()
    assert length > 150.0  # round a 60 m block: no U-turns


def test_random_walk_is_deterministic_per_generator(server):
    m = fake_map(server)
    graph = RoadGraph(m)
    wp = graph.locate(m.get_spawn_points()[4])
    a = graph.random_walk(wp, np.random.default_rng(1), n_lanes=10)
    b = graph.random_walk(wp, np.random.default_rng(1), n_lanes=10)
    c = graph.random_walk(wp, np.random.default_rng(2), n_lanes=10)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.linalg.norm(np.diff(a, axis=0), axis=1).max() <= graph.step_m + 1e-6


def test_vehicle_geometry_from_physics_and_fallback(server):
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5))
    env.reset(seed=0)
    g = vehicle_geometry(env.session.vehicle, 0.1)
    assert g.wheelbase_m == pytest.approx(FAKE.WHEELBASE_M) and g.max_steer_rad == pytest.approx(FAKE.MAX_STEER_RAD)
    env.close()
    bare = vehicle_geometry(object(), 0.1)
    assert bare.wheelbase_m == DEFAULT_WHEELBASE_M and bare.max_steer_rad == pytest.approx(math.radians(70.0))


# --- policies on CarlaEnv -------------------------------------------------------------------------------------------

def lane_offset_m(server, xy) -> float:
    return server.road_map.nearest(float(xy[0]), -float(xy[1]))[2]


def test_modular_driver_reaches_most_goals_and_keeps_to_its_lane(server):
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5, max_steps=600))
    policy = make_policy("modular", np.random.default_rng(0))
    outcomes, worst = [], 0.0
    for k in range(10):
        _, infos, outcome, _, _ = run_episode(env, policy, seed=100 + k)
        outcomes.append(outcome)
        worst = max(worst, max(lane_offset_m(server, i["pos_m"]) for i in infos[::4]))
    env.close()
    assert np.mean([o == "success" for o in outcomes]) >= 0.8, outcomes
    assert worst < 1.75, worst  # never leaves its lane (the fake has no kerbs to collide with)


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_every_kind_runs_on_carla_and_is_deterministic(server, kind):
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5, max_steps=120))
    a1, _, outcome, s1, g1 = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    a2, _, _, s2, g2 = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    env.close()
    assert np.array_equal(a1, a2) and (s1, g1) == (s2, g2)
    assert a1.dtype == np.float32 and a1.shape[1] == 2 and np.all(np.abs(a1) <= 1.0)
    assert outcome in {"success", "collision", "long_time", "timeout"}


def test_random_route_follows_lanes_not_the_goal(server):
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5, max_steps=300))
    _, infos, outcome, _, _ = run_episode(env, make_policy("random_route", np.random.default_rng(5)), seed=2)
    env.close()
    assert max(lane_offset_m(server, i["pos_m"]) for i in infos[::4]) < 1.75
    assert sum(i["speed_kmh"] > 10 for i in infos) > 100


def test_map_errors_while_planning_are_connection_errors(server):
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5))
    env.reset(seed=0)
    server.disconnect()
    with pytest.raises(CarlaConnectionError, match="topology"):
        make_policy("modular", np.random.default_rng(0)).reset(env)
    env.close()
