"""The procedural town: determinism, geometry, spawn points, collision map."""

import numpy as np
import pytest

from prefnav.sim.town import BUILDING, MARKING, ROAD, SIDEWALK, TREE, TownSpec, build_town, footprint_blocked
from prefnav.sim.vehicle import VehicleParams, footprint_offsets

FP = footprint_offsets(VehicleParams())


def test_same_spec_same_town_and_seeds_differ():
    a, b = build_town(TownSpec(seed=0)), build_town(TownSpec(seed=1))
    a2 = build_town.__wrapped__(TownSpec(seed=0))  # rebuilt without the cache
    assert np.array_equal(a.semantic, a2.semantic) and np.array_equal(a.spawn, a2.spawn)
    assert not np.array_equal(a.node_xy, b.node_xy)


def test_town_has_all_classes_and_read_only_maps():
    t = build_town(TownSpec())
    present = set(np.unique(t.semantic))
    assert {ROAD, MARKING, SIDEWALK, BUILDING, TREE} <= present
    assert not t.blocked.flags.writeable
    assert t.blocked[t.semantic == BUILDING].all() and not t.blocked[t.semantic == ROAD].any()
    assert (t.height_m[t.semantic == BUILDING] > 0).all()


def test_curved_segments_exist():
    t = build_town(TownSpec())
    straightness = [np.linalg.norm(p[-1] - p[0]) / np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
                    for p in t.edge_polylines]
    assert min(straightness) < 0.98


def test_spawn_points_are_free_and_on_the_right_lane():
    t = build_town(TownSpec())
    assert t.n_spawn >= 40
    for x, y, yaw in t.spawn:
        assert not footprint_blocked(t.blocked, t.mpp, x, y, yaw, FP)
    # right lane: the edge's centreline lies to the left of the car
    for k in range(0, t.n_spawn, 7):
        x, y, yaw = t.spawn[k]
        poly = t.edge_polylines[t.spawn_edge[k]]
        near = poly[np.argmin(np.linalg.norm(poly - [x, y], axis=1))]
        left = np.array([-np.sin(yaw), np.cos(yaw)])
        assert np.dot(near - [x, y], left) == pytest.approx(t.spec.lane_width_m / 2, abs=0.3)


def test_footprint_blocked_off_road_and_outside_map():
    t = build_town(TownSpec())
    assert footprint_blocked(t.blocked, t.mpp, 1.0, 1.0, 0.0, FP)  # grass border
    assert footprint_blocked(t.blocked, t.mpp, -100.0, 5e3, 0.0, FP)  # far outside: clipped to the border
    x, y, yaw = t.spawn[0]
    assert not footprint_blocked(t.blocked, t.mpp, x, y, yaw, FP)


def test_spec_validation():
    with pytest.raises(ValueError):
        TownSpec(blocks_x=1)
    with pytest.raises(ValueError):
        TownSpec(corner_radius_m=40.0)
