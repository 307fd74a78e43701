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
    road_graph,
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
        _, infos, outcome, _, _, *_ = run_episode(env, policy, seed=100 + k)
        outcomes.append(outcome)
        worst = max(worst, max(lane_offset_m(server, i["pos_m"]) for i in infos[::4]))
    env.close()
    assert np.mean([o == "success" for o in outcomes]) >= 0.8, outcomes
    assert worst < 1.75, worst  # never leaves its lane (the fake has no kerbs to collide with)


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_every_kind_runs_on_carla_and_is_deterministic(server, kind):
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5, max_steps=120))
    a1, _, outcome, s1, g1, *_ = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    a2, _, _, s2, g2, *_ = run_episode(env, make_policy(kind, np.random.default_rng(3)), seed=11)
    env.close()
    assert np.array_equal(a1, a2) and (s1, g1) == (s2, g2)
    assert a1.dtype == np.float32 and a1.shape[1] == 2 and np.all(np.abs(a1) <= 1.0)
    assert outcome in {"success", "collision", "long_time", "timeout"}


def test_random_route_follows_lanes_not_the_goal(server):
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5, max_steps=300))
    _, infos, outcome, _, _, *_ = run_episode(env, make_policy("random_route", np.random.default_rng(5)), seed=2)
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


# --- lane changes, on a fake town with two lanes each way ----------------------------------------------------------

SOLID_M = 5.0  # the last metres of each road before a junction, where the two lanes of a direction are divided
# by a solid line


def two_lane_server(centre=FAKE.LaneMarkingType.SolidSolid):
    """A fresh fake server whose roads have two lanes each way (a left turn from the inner lane, a right turn from
    the outer; no lane change in the last SOLID_M), installed as `carla` by the fake_server fixture."""
    return FAKE.reset_server(road_map=FAKE.RoadMap(lanes_per_side=2, centre_marking=centre, solid_lines_m=SOLID_M))


def road_waypoint(m, lane_id: int, road_id: int = 0):
    return next(w for w in m.generate_waypoints(5.0) if w.road_id == road_id and w.lane_id == lane_id and w.s > 5)


def test_fake_lane_markings_and_neighbours_follow_carla(server):
    m = fake_map(two_lane_server(centre=FAKE.LaneMarkingType.Broken))
    outer, inner = road_waypoint(m, -2), road_waypoint(m, -1)
    assert outer.right_lane_marking.type == FAKE.LaneMarkingType.Solid and outer.get_right_lane() is None
    assert outer.left_lane_marking.type == FAKE.LaneMarkingType.Broken and outer.lane_change == FAKE.LaneChange.Left
    left = outer.get_left_lane()
    assert lane_key(left) == (outer.road_id, 0, -1) and left.s == pytest.approx(outer.s)
    assert left.transform.location.distance(outer.transform.location) == pytest.approx(3.5)
    right_vec = outer.transform.get_right_vector()
    assert (left.transform.location - outer.transform.location).x * right_vec.x + \
        (left.transform.location - outer.transform.location).y * right_vec.y < 0  # to the left, in CARLA's frame
    assert inner.lane_change == FAKE.LaneChange.Both  # a broken centre line: the opposite lane may be entered
    across = inner.get_left_lane()
    assert across.lane_id == 1 and across.s == pytest.approx(inner.s)
    assert abs((across.transform.rotation.yaw - inner.transform.rotation.yaw) % 360 - 180) < 1e-6
    junction = next(w for w in m.generate_waypoints(5.0) if w.is_junction)
    assert junction.lane_change == FAKE.LaneChange.NONE and junction.get_left_lane() is None
    solid = road_waypoint(fake_map(FAKE.reset_server()), -1)  # the default town: one lane each way, solid centre
    assert solid.lane_change == FAKE.LaneChange.NONE and solid.get_left_lane().lane_id == 1  # CARLA does not check


def test_lane_changes_make_every_two_lane_pair_routable(server):
    m = fake_map(two_lane_server())
    with_lc, without = RoadGraph(m), RoadGraph(m, lane_changes=False)
    spawns = m.get_spawn_points()
    rng = np.random.default_rng(0)
    pairs = [(int(a), int(b)) for a, b in rng.integers(len(spawns), size=(120, 2)) if a != b]
    got = [(with_lc.route(with_lc.locate(spawns[a]), with_lc.locate(spawns[b])),
            without.route(without.locate(spawns[a]), without.locate(spawns[b]))) for a, b in pairs]
    assert all(r is not None for r, _ in got)
    assert sum(r0 is None for _, r0 in got) > len(pairs) // 3  # the outer lanes cannot turn left, the inner right
    for (a, b), (r, _) in zip(pairs, got, strict=True):
        assert np.linalg.norm(r[0] - rh(spawns[a].location)) < 1e-6
        assert np.linalg.norm(r[-1] - rh(spawns[b].location)) < 1e-6
        assert np.linalg.norm(np.diff(r, axis=0), axis=1).max() <= 1.25 * with_lc.step_m


def test_lane_changes_never_enter_the_opposite_direction(server):
    srv = two_lane_server(centre=FAKE.LaneMarkingType.Broken)
    m = fake_map(srv)
    assert road_waypoint(m, -1).lane_change & FAKE.LaneChange.Left  # the marking alone would allow it
    graph = RoadGraph(m)
    assert graph.changes
    assert all(c.a[0] == c.b[0] and c.a[2] * c.b[2] > 0 for c in graph.changes)
    assert {(abs(c.a[2]), abs(c.b[2])) for c in graph.changes} == {(1, 2), (2, 1)}


def test_lane_changes_stay_off_solid_lines(server):
    srv = two_lane_server()
    m = fake_map(srv)
    road_m = srv.road_map.road_lanes[0][0].length
    near_end = next(w for w in m.generate_waypoints(1.0) if w.road_id == 0 and w.lane_id == -2
                    and 1.0 < road_m - w.s < SOLID_M)
    assert near_end.left_lane_marking.type == FAKE.LaneMarkingType.Solid
    assert near_end.lane_change == FAKE.LaneChange.NONE and near_end.get_left_lane() is not None
    graph = RoadGraph(m)
    for c in graph.changes:
        pts = graph.lane(c.a)
        driven = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        assert driven[c.i + (c.j - c.j0)] <= road_m - SOLID_M + 1e-6, c  # done before the solid line begins


def test_a_lane_change_shifts_smoothly_and_is_shorter_only_where_the_road_is(server):
    m = fake_map(two_lane_server())
    graph = RoadGraph(m)
    lengths = {(c.j - c.j0) * graph.step_m for c in graph.changes}
    assert max(lengths) == graph.change_m and min(lengths) == graph.min_change_m
    for c in graph.changes[::40]:
        p = graph.change_path(c)
        across = np.linalg.norm(p - graph.lane(c.a)[c.i:c.i + len(p)], axis=1)
        assert across[0] == pytest.approx(0.0, abs=1e-9) and across[-1] == pytest.approx(3.5, abs=1e-6)
        assert np.all(np.diff(across) > 0)
        assert np.max(np.abs(np.diff(across))) <= 3.5 * math.pi / 2 / (c.j - c.j0) + 1e-9  # a cosine shift, no jump


def test_a_route_changes_lanes_to_turn_and_keeps_to_the_traffic(server):
    srv = two_lane_server()
    m = fake_map(srv)
    graph = RoadGraph(m)
    spawns = m.get_spawn_points()
    # the outer lane of the first road, then the inner lane's left turn at the next junction
    start = next(i for i, s in enumerate(spawns) if lane_key(m.get_waypoint(s.location)) == (0, 0, -2))
    plans = [graph.plan(graph.locate(spawns[start]), graph.locate(spawns[g])) for g in range(len(spawns))
             if g != start]
    changed = [r for r in plans if r.lane_changes]
    assert len(changed) >= 5 and all(r.lanes[0] == (0, 0, -2) for r in plans)
    for r in changed[:5]:
        heading = np.arctan2(np.gradient(r.path[:, 1]), np.gradient(r.path[:, 0]))
        for (x, y), h in zip(r.path[1:-1:2], heading[1:-1:2], strict=True):
            lane, u, d = srv.road_map.nearest(x, -y)
            assert d <= 1.75 + 1e-6
            if lane.road is not None:
                yaw = -math.radians(lane.pose(u)[2])
                assert math.cos(yaw - h) > 0.7  # with the traffic, at most ~45° across it while changing


def test_modular_driver_changes_lanes_and_arrives_on_two_lane_roads(server):
    srv = two_lane_server()
    env = CarlaEnv(CarlaConfig(camera=False, timeout_s=0.5, max_steps=600))
    policy = make_policy("modular", np.random.default_rng(0))
    outcomes, changes, worst = [], 0, 0.0
    for k in range(8):
        _, infos, outcome, s, g, *_ = run_episode(env, policy, seed=200 + k)
        graph = road_graph(env)
        route = graph.plan(graph.locate(env.session.spawn_points[s]), graph.locate(env.session.spawn_points[g]))
        changes += len(route.lane_changes)
        outcomes.append(outcome)
        for i in infos[::3]:
            lane, u, d = srv.road_map.nearest(i["pos_m"][0], -i["pos_m"][1])
            worst = max(worst, d)
            if lane.road is not None and i["speed_kmh"] > 5:
                assert math.cos(-math.radians(lane.pose(u)[2]) - i["yaw_rad"]) > 0.5  # never against the traffic
    env.close()
    assert changes >= 3 and np.mean([o == "success" for o in outcomes]) >= 0.8, (outcomes, changes)
    assert worst < 1.9, worst  # on the road: within 1.75 m of some lane centre, give or take the tracking error


def test_lane_change_settings_are_checked(server):
    m = fake_map(server)
    with pytest.raises(ValueError, match="min_change_m"):
        RoadGraph(m, change_m=5.0, min_change_m=10.0)
    with pytest.raises(ValueError, match="change_penalty_m"):
        RoadGraph(m, change_penalty_m=-1.0)
    assert RoadGraph(m, lane_changes=False, change_m=0.0).changes == []
