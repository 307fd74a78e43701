"""Road kinds (sim.roads.road_place) on the procedural town and on the embedded Town10HD."""

import numpy as np

from prefnav.sim.roads import ROAD_KINDS, junction_edges, lane_index, road_place
from prefnav.sim.town import TownSpec, build_town
from prefnav.sim.town10hd import load_town10hd, load_town10hd_arrays


def test_procedural_town_junctions_corners_and_spawns():
    town = build_town(TownSpec(blocks_x=2, blocks_y=2))
    degree = np.bincount(town.edges.ravel(), minlength=len(town.node_xy))
    for node, xy in enumerate(town.node_xy):
        kind = road_place(town, *xy, 0.0).kind
        # 3 or 4 roads meet: a crossing; 2 roads: the ring road's rounded corner, a curve
        assert kind == ("junction" if degree[node] >= 3 else "curve"), (node, degree[node], kind)
    for x, y, yaw in town.spawn:  # spawn points lie on their lane, facing along it, away from the crossings
        place = road_place(town, x, y, yaw)
        assert place.kind in ("curve", "straight") and abs(place.lane_offset_m) < 0.3
        assert abs(place.heading_error_rad) < 0.1
    x, y, yaw = town.spawn[0]
    assert abs(road_place(town, x, y, yaw + np.pi).heading_error_rad) > 3.0  # facing the wrong way


def test_town10hd_junction_lanes_lane_changes_and_spawns():
    town = load_town10hd()
    junction = junction_edges(town)
    assert 0 < junction.sum() < len(junction)
    a = load_town10hd_arrays()
    spawn_roads = set(a["spawn_road_lane"][:, 0].tolist())
    assert not spawn_roads & set(a["edge_road_id"][junction].tolist())  # spawns are outside the junctions
    idx = lane_index(town)
    for e in np.flatnonzero(junction)[::5]:
        c = idx.centres[e]
        mid = c[len(c) // 2]
        assert road_place(town, *mid, 0.0).kind == "junction", e
    kinds = [road_place(town, x, y, yaw) for x, y, yaw in town.spawn]
    assert all(p.kind in ("curve", "straight") and abs(p.lane_offset_m) < 0.3 for p in kinds)
    # halfway between two lanes of a lane-change row, inside its window: mid lane change
    (e_from, e_to), (w0, w1) = town.lane_change_edges[4], town.lane_change_window_m[4]
    cf, ct = idx.centres[e_from], idx.centres[e_to]
    s = (w0 + w1) / 2
    p = np.array([np.interp(s, idx.cum[e_from], cf[:, 0]), np.interp(s, idx.cum[e_from], cf[:, 1])])
    q = ct[np.argmin(np.linalg.norm(ct - p, axis=1))]
    assert road_place(town, *(0.5 * (p + q)), 0.0).kind == "lane_change"
    assert road_place(town, *p, 0.0).kind in ("curve", "straight")  # on the lane's centre: no change
    assert road_place(town, *p, 0.0).change_allowed
    assert set(ROAD_KINDS) == {"junction", "lane_change", "curve", "straight"}
