"""prefnav/Town10HD-v0: the embedded Town10HD (packaged npz, no carla at run time) under the Town-v0 contract."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys

import numpy as np
import pytest

from prefnav.sim.env import TownEnv
from prefnav.sim.town import DRIVABLE_CLASSES, SIDEWALK, footprint_blocked
from prefnav.sim.town10hd import Town10HDEnv, load_town10hd, load_town10hd_arrays
from prefnav.sim.vehicle import DEFAULT_VEHICLE, footprint_offsets

HAS_CARLA = importlib.util.find_spec("carla") is not None


@pytest.fixture(scope="module")
def town():
    return load_town10hd()


def test_packaged_npz_loads_without_carla():
    code = ("import sys; sys.modules['carla'] = None\n"
            "from prefnav.sim.town10hd import Town10HDEnv\n"
            "e = Town10HDEnv(camera_hw=(32, 32)); o, i = e.reset(seed=0); e.step([0.0, 0.5])\n"
            "assert 'carla' not in sys.modules or sys.modules['carla'] is None\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_town_geometry(town):
    assert town.semantic.shape == town.color.shape[:2] == town.height_m.shape == town.blocked.shape
    assert town.mpp == 0.25
    assert town.n_spawn >= 100 and len(town.buildings) > 20 and len(town.trees) > 20
    assert np.isin(town.semantic, DRIVABLE_CLASSES).mean() > 0.1
    assert np.array_equal(town.blocked[1:-1, 1:-1], ~np.isin(town.semantic, DRIVABLE_CLASSES)[1:-1, 1:-1])
    assert (town.height_m[town.semantic == SIDEWALK] == 0).all()
    assert len(town.edge_polylines) == len(town.edges) == len(town.edge_length_m)
    a = load_town10hd_arrays()
    assert a["spawn_road_lane"].shape == (town.n_spawn, 2) and (a["spawn_road_lane"][:, 1] != 0).all()


def test_spawn_points_on_driving_lanes_are_clear(town):
    fp = footprint_offsets(DEFAULT_VEHICLE)
    for x, y, yaw in town.spawn:
        assert not footprint_blocked(town.blocked, town.mpp, x, y, yaw, fp)
        assert town.semantic[int(y / town.mpp), int(x / town.mpp)] in DRIVABLE_CLASSES


def test_same_contract_as_town_v0():
    ref, env = TownEnv(camera_hw=(64, 64)), Town10HDEnv(camera_hw=(64, 64))
    assert env.action_space == ref.action_space
    assert env.observation_space.keys() == ref.observation_space.keys()
    for k in ref.observation_space:
        assert env.observation_space[k].shape == ref.observation_space[k].shape
        assert env.observation_space[k].dtype == ref.observation_space[k].dtype
    o_ref, i_ref = ref.reset(seed=1)
    obs, info = env.reset(seed=1)
    assert obs.keys() == o_ref.keys() and info.keys() == i_ref.keys()
    assert obs["camera"].shape == (64, 64, 3) and obs["camera"].dtype == np.uint8
    assert env.observation_space.contains(obs)
    s_ref = ref.step([0.0, 0.5])
    s = env.step([0.0, 0.5])
    assert s[4].keys() == s_ref[4].keys() and s[4]["phi"].shape == (6,)
    assert env.observation_space.contains(s[0])
    assert env.render() is None
    img = Town10HDEnv(camera=False, render_mode="rgb_array")
    img.reset(seed=0)
    assert img.render().ndim == 3


def test_gymnasium_id():
    import gymnasium

    import prefnav  # noqa: F401  (registers the ids)

    e = gymnasium.make("prefnav/Town10HD-v0", camera=False)
    e.reset(seed=0)
    e.close()


def test_reset_options_and_drive_straight_collides_with_kerb(town):
    env = Town10HDEnv(camera=False, timeout_steps=1000, max_steps=1000)
    env.reset(seed=0, options={"start": 0, "goal": town.n_spawn - 1})
    assert env.start_index == 0
    # Steer hard right: the car leaves its lane onto the shoulder / sidewalk and the episode ends in a collision.
    for _ in range(200):
        _, _, term, trunc, info = env.step([1.0, 0.6])
        if term or trunc:
            break
    assert info["outcome"] == "collision"
    x, y, yaw = *info["pos_m"], info["yaw_rad"]
    c, s = math.cos(yaw), math.sin(yaw)
    fp = footprint_offsets(DEFAULT_VEHICLE)
    cols = ((x + fp[:, 0] * c - fp[:, 1] * s) / town.mpp).astype(int)
    rows = ((y + fp[:, 0] * s + fp[:, 1] * c) / town.mpp).astype(int)
    assert (town.semantic[rows, cols] == SIDEWALK).any()  # the kerb / sidewalk, not a hole in the road


def test_a_step_onto_the_sidewalk_collides(town):
    sw = np.argwhere(town.semantic == SIDEWALK)
    r, c = sw[len(sw) // 2]
    fp = footprint_offsets(DEFAULT_VEHICLE)
    assert footprint_blocked(town.blocked, town.mpp, (c + 0.5) * town.mpp, (r + 0.5) * town.mpp, 0.0, fp)
    assert math.isfinite(float(town.height_m.max()))


def test_town_says_its_edges_are_directed_lanes_with_lane_changes(town):
    """Town10HD's edges are one-way lanes; its lane changes join side-by-side lanes of one road and one direction
    (never a lane's own successor) within the from lane; the procedural town keeps two-way roads and no changes."""
    from prefnav.sim.town import TownSpec, build_town

    assert town.directed and len(town.lane_change_edges) > 20
    road = load_town10hd_arrays()["edge_road_id"]
    for (a, b), (w0, w1) in zip(town.lane_change_edges, town.lane_change_window_m, strict=True):
        assert a != b and road[a] == road[b] and town.edges[a, 1] != town.edges[b, 0]
        assert 0.0 <= w0 < w1 <= town.edge_length_m[a] + 1e-6
    proc = build_town(TownSpec(blocks_x=2, blocks_y=2))
    assert not proc.directed and proc.lane_change_edges.shape == (0, 2) and proc.lane_change_window_m.shape == (0, 2)


def test_town_rejects_malformed_lane_changes(town):
    import dataclasses

    with pytest.raises(ValueError):
        dataclasses.replace(town, lane_change_edges=np.zeros((2, 3), dtype=np.int64))
    with pytest.raises(ValueError):
        dataclasses.replace(town, lane_change_edges=np.array([[0, len(town.edges)]]),
                            lane_change_window_m=np.array([[0.0, 1.0]]))
    with pytest.raises(ValueError):
        dataclasses.replace(town, lane_change_edges=np.array([[0, 1]]), lane_change_window_m=np.array([[5.0, 1.0]]))


def test_every_spawn_pair_has_a_route_that_drives_every_lane_forward(town):
    """A seeded sample of spawn pairs: each has a route, and each step is forward, onto a successor lane or a lane
    change of the town (a lane driven backwards puts the path on the opposite lane, a median or a kerb)."""
    from prefnav.policies.modular import lane_change_steps, next_steps, route_edges

    changes = {(int(a), int(b)) for a, b in town.lane_change_edges}
    rng = np.random.default_rng(0)
    with_change = 0
    for i, j in rng.integers(0, town.n_spawn, size=(300, 2)):
        if i == j:
            continue
        seq = route_edges(town, int(i), int(j))
        assert seq != [], (i, j)
        if seq is None:
            continue
        assert all(f for _, f in seq), (i, j, seq)
        assert seq[0][0] == town.spawn_edge[i] and seq[-1][0] == town.spawn_edge[j]
        kinds = set(lane_change_steps(town, seq))
        for k, ((e1, _), step) in enumerate(zip(seq, seq[1:], strict=False)):
            assert (step in next_steps(town, e1, True)) != (k in kinds), (i, j, k)
            assert k not in kinds or (e1, step[0]) in changes
        with_change += bool(kinds)
    assert with_change > 50  # lane changes are used, not only present


def test_route_paths_stay_on_the_road(town):
    """Along the lane path of a route from every start (to a seeded goal; lane changes included), the car's
    footprint, heading along the path, never touches a blocked pixel."""
    from prefnav.policies.modular import lane_path, route_edges

    fp = footprint_offsets(DEFAULT_VEHICLE)
    rng = np.random.default_rng(1)
    for i in range(town.n_spawn):
        j = (i + int(rng.integers(1, town.n_spawn))) % town.n_spawn
        path = lane_path(town, int(i), route_edges(town, int(i), int(j)), int(j), extend_m=0.0)
        d = path[2:] - path[:-2]
        yaw = np.arctan2(d[:, 1], d[:, 0])[:, None]
        x = path[1:-1, :1] + fp[:, 0] * np.cos(yaw) - fp[:, 1] * np.sin(yaw)
        y = path[1:-1, 1:] + fp[:, 0] * np.sin(yaw) + fp[:, 1] * np.cos(yaw)
        hit = town.blocked[(y / town.mpp).astype(int), (x / town.mpp).astype(int)].any(axis=1)
        assert not hit.any(), (i, j, path[1:-1][hit][:3])


def test_modular_driver_runs():
    from prefnav.policies import make_policy, run_episode

    env = Town10HDEnv(camera=False)
    policy = make_policy("modular", np.random.default_rng(0))
    outcomes = {run_episode(env, policy, seed=k)[2] for k in range(5)}
    assert outcomes <= {"success", "collision", "timeout", "long_time"}


@pytest.mark.skipif(not HAS_CARLA, reason="the carla client is not installed")
def test_rebuild_equals_shipped():
    from prefnav.maps.build_town10hd import build_arrays

    built, shipped = build_arrays(), load_town10hd_arrays()
    assert built.keys() == shipped.keys()
    for k in built:
        np.testing.assert_array_equal(np.asarray(built[k]), shipped[k], err_msg=k)


@pytest.mark.skipif(not HAS_CARLA, reason="the carla client is not installed")
def test_a_carla_route_lines_up_with_the_raster(town):
    from prefnav import maps
    from prefnav.sim.carla_route import RoadGraph
    from prefnav.sim.town10hd import carla_to_town

    cmap = maps.carla_map("Town10HD")
    graph = RoadGraph(cmap)
    wps = [w for w in cmap.generate_waypoints(20.0) if not w.is_junction]
    drivable = 0
    total = 0
    for a, b in ((wps[0], wps[len(wps) // 2]), (wps[5], wps[-5])):
        route = graph.plan(a, b)
        assert route is not None
        xy = carla_to_town(route.path)
        rows, cols = (xy[:, 1] / town.mpp).astype(int), (xy[:, 0] / town.mpp).astype(int)
        drivable += int(np.isin(town.semantic[rows, cols], DRIVABLE_CLASSES).sum())
        total += len(xy)
    assert drivable == total
