"""prefnav.sim.carla_route on the real Town10HD map, built offline by the real carla client (no server)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

carla = pytest.importorskip("carla", reason="the real CARLA client is not installed: pip install -e '.[carla]'")

from prefnav import maps  # noqa: E402
from prefnav.sim.carla_route import (  # noqa: E402
    CHANGE_LEFT,
    CHANGE_RIGHT,
    RoadGraph,
    change_target,
    lane_key,
)


@pytest.fixture(scope="module")
def town():
    return maps.carla_map("Town10HD")


@pytest.fixture(scope="module")
def graphs(town):
    return RoadGraph(town), RoadGraph(town, lane_changes=False)


@pytest.fixture(scope="module")
def waypoints(town):
    return town.generate_waypoints(2.0)


@pytest.fixture(scope="module")
def pairs(waypoints):
    rng = np.random.default_rng(0)
    return [(waypoints[a], waypoints[b]) for a, b in rng.integers(len(waypoints), size=(100, 2)) if a != b]


def xy(wp) -> np.ndarray:
    return np.array([wp.transform.location.x, -wp.transform.location.y])


def reached(adj, src: int) -> set[int]:
    seen, stack = {src}, [src]
    while stack:
        for v, _ in adj[stack.pop()]:
            if v not in seen:
                seen.add(v)
                stack.append(v)
    return seen


def test_the_offline_client_builds_the_packaged_map(town, waypoints):
    assert len(town.get_topology()) == 200
    assert len(waypoints) == 3066 and all(w.lane_type == carla.LaneType.Driving for w in waypoints)


def test_every_lane_reaches_every_lane_only_with_lane_changes(graphs):
    with_lc, without = graphs
    radj = [[] for _ in with_lc.adj]
    for u, out in enumerate(with_lc.adj):
        for v, w in out:
            radj[v].append((u, w))
    n = len(with_lc.adj)
    assert len(reached(with_lc.adj, 0)) == n and len(reached(radj, 0)) == n  # strongly connected
    assert any(len(reached(without.adj, without.offset[k])) < len(without.adj) for k in without.keys)


def test_the_issues_unroutable_lane_pair_gets_a_route_with_a_lane_change(graphs):
    with_lc, without = graphs
    start, goal = with_lc.entries[(10, 0, -2)], with_lc.entries[(1, 0, 1)]
    assert without.plan(start, goal) is None
    r = with_lc.plan(start, goal)
    assert r is not None and r.lane_changes and r.lanes[0] == (10, 0, -2) and r.lanes[-1] == (1, 0, 1)
    assert np.allclose(r.path[0], xy(start)) and np.allclose(r.path[-1], xy(goal))


def test_random_pairs_are_all_routable_and_no_longer_than_without_lane_changes(graphs, pairs):
    with_lc, without = graphs
    ratios, ratios0, n0 = [], [], 0
    for a, b in pairs:
        r, r0 = with_lc.plan(a, b), without.plan(a, b)
        assert r is not None
        assert np.allclose(r.path[0], xy(a)) and np.allclose(r.path[-1], xy(b))
        straight = max(float(np.linalg.norm(xy(a) - xy(b))), 1e-9)
        ratios.append(r.length_m / straight)
        if r0 is not None:
            n0 += 1
            ratios0.append(r0.length_m / straight)
            assert r.length_m <= r0.length_m + 1e-6  # lane changes only add ways
    assert n0 < len(pairs)
    assert np.median(ratios) < 0.75 * np.median(ratios0) and np.percentile(ratios, 90) < np.percentile(ratios0, 90)


def test_lane_change_edges_follow_the_markings_and_keep_the_direction(town, graphs):
    g = graphs[0]
    assert len(g.changes) > 1000
    for c in g.changes:
        assert c.a[0] == c.b[0] and c.a[2] * c.b[2] > 0 and abs(abs(c.a[2]) - abs(c.b[2])) == 1
        assert g.min_change_m - 1e-9 <= (c.j - c.j0) * g.step_m <= g.change_m + 1e-9
        for i in (c.i, c.i + (c.j - c.j0)):  # where the change starts and where it has moved across
            entry = g.entries[c.a]
            wp = entry if i == 0 else next(w for w in entry.next(i * g.step_m) if lane_key(w) == c.a)
            assert np.allclose(xy(wp), g.lane(c.a)[i], atol=1e-3) and not wp.is_junction
            side = next(s for s in (CHANGE_LEFT, CHANGE_RIGHT)
                        if (t := change_target(wp, s)) is not None and lane_key(t) == c.b)
            assert int(wp.lane_change) & side
            mark = wp.left_lane_marking if side == CHANGE_LEFT else wp.right_lane_marking
            assert mark.type == carla.LaneMarkingType.Broken


def test_change_targets_refuse_opposite_lanes_and_junctions(waypoints):
    seen_opposite = 0
    for w in waypoints:
        left = w.get_left_lane()
        if left is not None and left.lane_id * w.lane_id < 0:
            seen_opposite += 1
            assert change_target(w, CHANGE_LEFT) is None
        if w.is_junction:
            assert change_target(w, CHANGE_LEFT) is None and change_target(w, CHANGE_RIGHT) is None
    assert seen_opposite > 100


def on_driving_lane(town, x: float, y: float):
    """The driving-lane waypoint at a right-handed point, allowing 5 cm for a point on the line between two lanes."""
    loc = carla.Location(x=float(x), y=float(-y), z=0.0)
    wp = town.get_waypoint(loc, project_to_road=False, lane_type=carla.LaneType.Driving)
    if wp is None:
        near = town.get_waypoint(loc)
        if near.transform.location.distance(loc) <= near.lane_width / 2 + 0.05:
            return near
    return wp


def test_paths_with_lane_changes_stay_on_driving_lanes_with_the_traffic(town, graphs, pairs):
    g = graphs[0]
    routes = [r for r in (g.plan(a, b) for a, b in pairs) if r.lane_changes][:25]
    assert len(routes) >= 15
    for r in routes:
        p = r.path
        assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() <= 1.25 * g.step_m
        heading = np.arctan2(np.gradient(p[:, 1]), np.gradient(p[:, 0]))
        for (x, y), h in zip(p, heading, strict=True):
            wp = on_driving_lane(town, x, y)
            assert wp is not None, (x, y)
            if not wp.is_junction:
                assert math.cos(-math.radians(wp.transform.rotation.yaw) - h) > 0.8, (x, y)  # ≤ 37° off the lane


def test_a_lane_change_is_a_smooth_shift_over_metres(graphs):
    g = graphs[0]
    for c in g.changes[::50]:
        p = g.change_path(c)
        a, b = g.lane(c.a)[c.i], g.lane(c.b)[c.j]
        assert np.allclose(p[0], a) and np.allclose(p[-1], b)
        start_lane = g.lane(c.a)[c.i:c.i + len(p)]
        across = np.linalg.norm(p - start_lane, axis=1)
        assert np.all(np.diff(across) >= -1e-6) and 2.5 < across[-1] < 4.5  # one lane across, never back
        h = np.unwrap(np.arctan2(np.diff(p[:, 1]), np.diff(p[:, 0])))
        ds = np.linalg.norm(np.diff(p, axis=0), axis=1)
        assert np.max(np.abs(np.diff(h)) / ds[1:]) < 0.25  # a radius above 4 m for the shortest change on a bend


def test_planning_takes_milliseconds(graphs, pairs):
    g = graphs[0]
    times = []
    for a, b in pairs[:40]:
        t = time.perf_counter()
        g.plan(a, b)
        times.append(time.perf_counter() - t)
    assert np.median(times) < 0.05, times
