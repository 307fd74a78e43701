"""Routes on a CARLA map for the modular driver: a lane graph from `Map.get_topology()`, lane changes, A*, dense paths.

Lanes are keyed (road_id, section_id, lane_id); `get_topology()` gives (lane entry, successor lane entry) waypoint
pairs, so each pair is a directed edge between lanes. Every lane's centre line is sampled with `Waypoint.next(step_m)`
(which advances s) while the key stays the same, and each sample is a node of the search graph: along the lane to the
next sample, from a lane's last sample to its successors' entries, and — where the waypoint's `lane_change` flag
allows it — a lane change to the neighbouring lane (`get_left_lane` / `get_right_lane`) when that is a driving lane of
the same road and the same direction (lane ids of equal sign), outside junctions, over `change_m` metres along which
the neighbour stays the same. A lane change costs its length plus `change_penalty_m`; its dense path is a cosine
blend between the two centre lines over `change_m`, so the lateral shift is smooth. Paths are returned in prefnav's
right-handed frame (x, −y of CARLA's), like `CarlaEnv.car_state`. No U-turns beyond what the junction lanes allow.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np

LaneKey = tuple[int, int, int]
DEFAULT_WHEELBASE_M = 2.875  # vehicle.tesla.model3
DEFAULT_MAX_STEER_DEG = 70.0  # CARLA's default front-wheel max_steer_angle
LANE_CHANGE_M = 25.0  # a lane change's along-lane length where there is room (3.5 m across: 2 m/s² at 31 km/h)
MIN_LANE_CHANGE_M = 10.0  # the shortest lane change, on short roads (the driver slows to ~15 km/h for it)
LANE_CHANGE_PENALTY_M = 10.0  # a change of LANE_CHANGE_M costs this many metres more than its length; a shorter
# change of length l costs LANE_CHANGE_PENALTY_M * LANE_CHANGE_M / l more
DRIVING = 2  # carla.LaneType.Driving
CHANGE_RIGHT, CHANGE_LEFT = 1, 2  # carla.LaneChange.Right / .Left (flags; Both = 3)


def lane_key(wp: Any) -> LaneKey:
    return int(wp.road_id), int(wp.section_id), int(wp.lane_id)


def _xy_rh(wp: Any) -> tuple[float, float]:
    loc = wp.transform.location
    return float(loc.x), -float(loc.y)


def _polyline_length_m(pts: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0


def change_target(wp: Any, side: int) -> Any | None:
    """The waypoint a driver may change lanes to from `wp` on `side` (CHANGE_LEFT / CHANGE_RIGHT), or None: the
    marking allows it (`wp.lane_change`), neither is in a junction, and the neighbour is a driving lane of the
    same road running the same way (lane ids of equal sign)."""
    if wp.is_junction or not int(wp.lane_change) & side:
        return None
    nb = wp.get_left_lane() if side == CHANGE_LEFT else wp.get_right_lane()
    if nb is None or nb.is_junction or int(nb.lane_type) != DRIVING:
        return None
    if int(nb.road_id) != int(wp.road_id) or int(nb.lane_id) * int(wp.lane_id) <= 0:
        return None
    return nb


def _project(pts: np.ndarray, cum: np.ndarray, xy: np.ndarray) -> float:
    """Arc length along the polyline `pts` (cumulative lengths `cum`) of the point nearest to `xy`."""
    if len(pts) == 1:
        return 0.0
    a, d = pts[:-1], np.diff(pts, axis=0)
    n2 = np.maximum((d * d).sum(axis=1), 1e-12)
    t = np.clip(((xy - a) * d).sum(axis=1) / n2, 0.0, 1.0)
    dist = np.linalg.norm(a + t[:, None] * d - xy, axis=1)
    k = int(np.argmin(dist))
    return float(cum[k] + t[k] * (cum[k + 1] - cum[k]))


@dataclass(frozen=True)
class LaneChangeEdge:
    """One lane-change edge: from sample i of lane a to sample j of lane b, alongside b's sample j0 at the start."""

    a: LaneKey
    i: int
    b: LaneKey
    j0: int
    j: int
    cost_m: float


@dataclass(frozen=True)
class Route:
    """A planned route: the dense right-handed path, its length, the lanes driven and the lane changes made."""

    path: np.ndarray
    length_m: float
    lanes: tuple[LaneKey, ...]
    lane_changes: tuple[LaneChangeEdge, ...]


class RoadGraph:
    """The search graph of one carla.Map: every lane sampled every step_m (one node per sample), with lane-change
    edges unless `lane_changes=False`."""

    def __init__(self, carla_map: Any, step_m: float = 1.0, max_lane_points: int = 5000, lane_changes: bool = True,
                 change_m: float = LANE_CHANGE_M, min_change_m: float = MIN_LANE_CHANGE_M,
                 change_penalty_m: float = LANE_CHANGE_PENALTY_M):
        if not step_m > 0:
            raise ValueError(f"step_m must be > 0, got {step_m}")
        if lane_changes and not (2 * step_m <= min_change_m <= change_m and change_penalty_m >= 0):
            raise ValueError(f"need 2 * step_m <= min_change_m <= change_m and change_penalty_m >= 0, got "
                             f"step_m={step_m}, min_change_m={min_change_m}, change_m={change_m}, "
                             f"change_penalty_m={change_penalty_m}")
        self.map, self.step_m, self.max_lane_points = carla_map, float(step_m), int(max_lane_points)
        self.lane_changes_enabled = bool(lane_changes)
        self.change_m, self.min_change_m = float(change_m), float(min_change_m)
        self.change_penalty_m = float(change_penalty_m)
        self.entries: dict[LaneKey, Any] = {}
        self.successors: dict[LaneKey, list[LaneKey]] = {}
        for a, b in carla_map.get_topology():
            ka, kb = lane_key(a), lane_key(b)
            self.entries.setdefault(ka, a)
            succ = self.successors.setdefault(ka, [])
            if kb != ka and kb not in succ:  # (entry, end of the same lane) marks a dead end
                succ.append(kb)
                self.entries.setdefault(kb, b)
        if not self.entries:
            raise ValueError("the map's topology is empty")
        self.keys: list[LaneKey] = list(self.entries)
        self._lanes: dict[LaneKey, np.ndarray] = {}
        self._cum: dict[LaneKey, np.ndarray] = {}
        beside = self._sample_all()
        self.offset: dict[LaneKey, int] = {}  # lane -> node id of its first sample; a lane's samples are consecutive
        n = 0
        for k in self.keys:
            self.offset[k] = n
            n += len(self._lanes[k])
        self.node_key = np.repeat(np.arange(len(self.keys)), [len(self._lanes[k]) for k in self.keys])
        self.node_xy = np.vstack([self._lanes[k] for k in self.keys])
        self._xs, self._ys = self.node_xy[:, 0].tolist(), self.node_xy[:, 1].tolist()
        self.changes: list[LaneChangeEdge] = self._lane_changes(beside) if self.lane_changes_enabled else []
        self.adj: list[list[tuple[int, float]]] = self._edges()

    def _sample_all(self) -> dict[LaneKey, list]:
        """Sample every lane (self._lanes, self._cum); per sample, the lanes a driver may change to (or [])."""
        beside = {}
        for k in self.keys:
            pts, nbs = self._sample_lane(self.entries[k], with_neighbours=self.lane_changes_enabled)
            self._lanes[k] = pts
            self._cum[k] = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
            beside[k] = nbs
        return beside

    def _edges(self) -> list[list[tuple[int, float]]]:
        """Adjacency (node, cost in m) per node: the next sample, the successors' entries, lane changes."""
        adj: list[list[tuple[int, float]]] = [[] for _ in range(len(self.node_xy))]
        for k in self.keys:
            o, pts, cum = self.offset[k], self._lanes[k], self._cum[k]
            for i in range(len(pts) - 1):
                adj[o + i].append((o + i + 1, float(cum[i + 1] - cum[i])))
            last = o + len(pts) - 1
            for k2 in self.successors.get(k, []):
                o2 = self.offset[k2]
                adj[last].append((o2, float(np.linalg.norm(self.node_xy[o2] - pts[-1]))))
        self._change_at: dict[tuple[int, int], LaneChangeEdge] = {}
        for c in self.changes:
            u, v = self.offset[c.a] + c.i, self.offset[c.b] + c.j
            adj[u].append((v, c.cost_m))
            self._change_at[(u, v)] = c
        return adj

    # --- sampling ----------------------------------------------------------------------------------------------------

    def _sample_lane(self, wp: Any, with_neighbours: bool = False):
        """(k, 2) right-handed points from `wp` to its lane's end (ending on the successors' common entry) and, per
        point, the (lane key, right-handed xy) a driver may change to on each side, or None."""
        key = lane_key(wp)
        pts, nbs = [_xy_rh(wp)], []
        cur = wp
        for _ in range(self.max_lane_points):
            if with_neighbours:
                nbs.append([self._beside(cur, side) for side in (CHANGE_LEFT, CHANGE_RIGHT)])
            same = [w for w in cur.next(self.step_m) if lane_key(w) == key]
            if not same:
                break
            cur = same[0]
            pts.append(_xy_rh(cur))
        else:
            if with_neighbours:
                nbs.append([self._beside(cur, side) for side in (CHANGE_LEFT, CHANGE_RIGHT)])
        succ = self.successors.get(key, [])
        if succ:
            end = _xy_rh(self.entries[succ[0]])
            if math.dist(end, pts[-1]) > 1e-3:
                pts.append(end)
                nbs.append([None, None])
        return np.array(pts, dtype=np.float64), nbs

    def _beside(self, wp: Any, side: int) -> tuple[LaneKey, np.ndarray] | None:
        nb = change_target(wp, side)
        if nb is None or lane_key(nb) not in self.entries:
            return None
        return lane_key(nb), np.array(_xy_rh(nb))

    def _lane_changes(self, beside) -> list[LaneChangeEdge]:
        """From every sample with a permitting neighbour, changes of change_m and shorter ones, every 5 m down to
        min_change_m, that run beside that one neighbour and land on it; shorter (harsher) ones cost more."""
        n_pref = max(2, int(round(self.change_m / self.step_m)))
        n_min = max(2, int(round(self.min_change_m / self.step_m)))
        lengths = sorted({n_pref, *range(n_min, n_pref, max(1, int(round(5.0 / self.step_m))))})
        out = []
        for a in self.keys:
            nbs, pts_a, cum_a = beside[a], self._lanes[a], self._cum[a]
            for side in (0, 1):
                keys = [n[side][0] if n[side] is not None else None for n in nbs]
                run = [0] * (len(keys) + 1)  # run[i]: how many samples from i on have the same neighbour as i
                for i in range(len(keys) - 1, -1, -1):
                    if keys[i] is not None:
                        run[i] = 1 + (run[i + 1] if i + 1 < len(keys) and keys[i + 1] == keys[i] else 0)
                for i, b in enumerate(keys):
                    if b is None or run[i] - 1 < n_min:
                        continue
                    pts_b = self._lanes[b]
                    j0 = int(np.argmin(np.linalg.norm(pts_b - nbs[i][side][1], axis=1)))
                    across = float(np.linalg.norm(pts_a[i] - pts_b[j0]))
                    for n in lengths:
                        if n > run[i] - 1 or j0 + n > len(pts_b) - 1:
                            break
                        along = float(cum_a[i + n] - cum_a[i])
                        chord = float(np.linalg.norm(pts_a[i] - pts_b[j0 + n]))
                        cost = max(math.hypot(along, across), chord) + self.change_penalty_m * n_pref / n
                        out.append(LaneChangeEdge(a, i, b, j0, j0 + n, cost))
        return out

    def sample_from(self, wp: Any) -> np.ndarray:
        """(k, 2) right-handed points from `wp` to the end of its lane, ending on the successors' common entry."""
        return self._sample_lane(wp)[0]

    def lane(self, key: LaneKey) -> np.ndarray:
        return self._lanes[key]

    def change_path(self, c: LaneChangeEdge) -> np.ndarray:
        """The dense path of a lane change: a cosine blend from lane a's centre line to lane b's over change_m."""
        n = c.j - c.j0
        pa, pb = self._lanes[c.a][c.i:c.i + n + 1], self._lanes[c.b][c.j0:c.j + 1]
        w = (0.5 - 0.5 * np.cos(np.pi * np.arange(n + 1) / n))[:, None]
        return (1.0 - w) * pa + w * pb

    # --- search ------------------------------------------------------------------------------------------------------

    def locate(self, transform: Any) -> Any:
        """The driving-lane waypoint nearest to a transform's location (e.g. a spawn point)."""
        wp = self.map.get_waypoint(transform.location)
        if wp is None or lane_key(wp) not in self.entries:
            raise ValueError(f"location {transform.location} is not on a lane of the map's topology")
        return wp

    def _along(self, wp: Any) -> tuple[LaneKey, float]:
        key = lane_key(wp)
        if key not in self.entries:
            raise ValueError(f"waypoint on lane {key} is not on a lane of the map's topology")
        return key, _project(self._lanes[key], self._cum[key], np.array(_xy_rh(wp)))

    def plan(self, start_wp: Any, goal_wp: Any) -> Route | None:
        """The cheapest route (by length, lane changes penalised) from start to goal, or None if there is none."""
        ks, us = self._along(start_wp)
        kg, ug = self._along(goal_wp)
        start_xy, goal_xy = np.array(_xy_rh(start_wp)), np.array(_xy_rh(goal_wp))
        cum_s, cum_g = self._cum[ks], self._cum[kg]
        i_s = min(int(np.searchsorted(cum_s, us - 1e-9)), len(cum_s) - 1)  # first sample at or ahead of the start
        j_g = max(int(np.searchsorted(cum_g, ug + 1e-9, side="right")) - 1, 0)  # last sample at or before the goal
        if ks == kg and us <= ug and i_s > j_g:  # the goal is ahead, before the next sample
            return _route([start_xy, goal_xy], (ks,), ())
        src, dst = self.offset[ks] + i_s, self.offset[kg] + j_g
        prev = self._search(src, dst, goal_xy)
        if prev is None:
            return None
        nodes = [dst]
        while nodes[-1] != src:
            nodes.append(prev[nodes[-1]])
        nodes.reverse()
        pieces, lanes, changes = [start_xy[None, :], self.node_xy[src][None, :]], [ks], []
        for u, v in zip(nodes, nodes[1:], strict=False):
            c = self._change_at.get((u, v))
            if c is not None:
                pieces.append(self.change_path(c)[1:])
                changes.append(c)
            else:
                pieces.append(self.node_xy[v][None, :])
            kv = self.keys[int(self.node_key[v])]
            if kv != lanes[-1]:
                lanes.append(kv)
        pieces.append(goal_xy[None, :])
        return _route(np.vstack(pieces), tuple(lanes), tuple(changes))

    def _search(self, src: int, dst: int, goal_xy: np.ndarray) -> dict[int, int] | None:
        """A* over the sample graph (straight-line distance to the goal as the heuristic): predecessors or None."""
        gx, gy = float(goal_xy[0]), float(goal_xy[1])
        xs, ys = self._xs, self._ys
        h = lambda u: math.hypot(xs[u] - gx, ys[u] - gy)  # noqa: E731
        best = {src: 0.0}
        prev: dict[int, int] = {}
        heap = [(h(src), 0.0, src)]
        done: set[int] = set()
        adj = self.adj
        while heap:
            _, g, u = heapq.heappop(heap)
            if u in done:
                continue
            if u == dst:
                return prev
            done.add(u)
            for v, w in adj[u]:
                g2 = g + w
                if g2 < best.get(v, math.inf):
                    best[v], prev[v] = g2, u
                    heapq.heappush(heap, (g2 + h(v), g2, v))
        return None

    def route(self, start_wp: Any, goal_wp: Any) -> np.ndarray | None:
        """The dense path of `plan` (right-handed (k, 2)), or None when the goal cannot be reached."""
        r = self.plan(start_wp, goal_wp)
        return None if r is None else r.path

    def random_walk(self, start_wp: Any, rng: np.random.Generator, n_lanes: int = 40) -> np.ndarray:
        """A path from start through n_lanes lanes picked uniformly among each lane's successors (no lane changes)."""
        pieces = [self.sample_from(start_wp)]
        k = lane_key(start_wp)
        for _ in range(n_lanes):
            options = self.successors.get(k, [])
            if not options:
                break
            k = options[int(rng.integers(len(options)))]
            pieces.append(self.lane(k))
        return _dedup(np.vstack(pieces))


def _route(path, lanes: tuple[LaneKey, ...], changes: tuple[LaneChangeEdge, ...]) -> Route:
    path = np.asarray(path, dtype=np.float64)
    p = _dedup(path)
    p[-1] = path[-1]  # end exactly on the goal (dedup keeps the first of two close points)
    return Route(p, _polyline_length_m(p), lanes, changes)


def _dedup(path: np.ndarray, tol_m: float = 0.05) -> np.ndarray:
    keep = np.concatenate([[True], np.linalg.norm(np.diff(path, axis=0), axis=1) > tol_m])
    return path[keep]


@dataclass(frozen=True)
class VehicleGeometry:
    """What pure pursuit needs from the vehicle: wheelbase, front-wheel lock, control period."""

    wheelbase_m: float
    max_steer_rad: float
    dt_s: float


def vehicle_geometry(vehicle: Any, dt_s: float) -> VehicleGeometry:
    """From `vehicle.get_physics_control()` (wheel positions in world cm, max_steer_angle in degrees); CARLA's
    defaults for a Tesla Model 3 when the physics control is missing or implausible."""
    wheelbase_m, steer_deg = DEFAULT_WHEELBASE_M, DEFAULT_MAX_STEER_DEG
    try:
        wheels = list(vehicle.get_physics_control().wheels)
    except (AttributeError, RuntimeError):
        wheels = []
    if len(wheels) >= 4:
        steer = max(float(w.max_steer_angle) for w in wheels)
        pos = [np.array([w.position.x, w.position.y]) / 100.0 for w in wheels]
        wb = float(np.linalg.norm((pos[0] + pos[1]) / 2 - (pos[2] + pos[3]) / 2))
        if 1.0 <= wb <= 8.0 and 5.0 <= steer <= 90.0:
            wheelbase_m, steer_deg = wb, steer
    return VehicleGeometry(wheelbase_m, math.radians(steer_deg), float(dt_s))


def road_graph(env: Any) -> RoadGraph:
    """The RoadGraph of a connected CarlaEnv's map, built once per connection (cached in env.map_cache)."""
    cache: dict[Hashable, Any] = env.map_cache
    if "road_graph" not in cache:
        with env.session.translate_errors("reading the map topology"):
            cache["road_graph"] = RoadGraph(env.carla_map)
    return cache["road_graph"]


def env_vehicle_geometry(env: Any) -> VehicleGeometry:
    """vehicle_geometry of a CarlaEnv's ego vehicle, read once per connection."""
    cache: dict[Hashable, Any] = env.map_cache
    if "vehicle_geometry" not in cache:
        with env.session.translate_errors("reading the vehicle physics"):
            cache["vehicle_geometry"] = vehicle_geometry(env.session.vehicle, env.dt_s)
    return cache["vehicle_geometry"]


def random_route(env: Any, rng: np.random.Generator, n_lanes: int = 40) -> np.ndarray:
    """Right-handed path from the env's start through n_lanes randomly chosen lanes (ignores the goal)."""
    graph = road_graph(env)
    with env.session.translate_errors("planning a random route"):
        path = graph.random_walk(graph.locate(env.session.spawn_points[env.start_index]), rng, n_lanes).copy()
    path[0] = env.car_state[:2]
    return path


def plan_route(env: Any) -> np.ndarray:
    """Right-handed path from the env's start spawn point to its goal (a straight line if none is found)."""
    graph = road_graph(env)
    spawns = env.session.spawn_points
    with env.session.translate_errors("locating the start and goal on the map"):
        start_wp = graph.locate(spawns[env.start_index])
        goal_wp = graph.locate(spawns[env.goal_index])
    with env.session.translate_errors("planning a route"):
        path = graph.route(start_wp, goal_wp)
    start_xy, goal_xy = np.array(env.car_state[:2]), np.array(env.goal_xy)
    if path is None:
        return np.vstack([start_xy, goal_xy])
    path = path.copy()
    path[0], path[-1] = start_xy, goal_xy  # spawn points sit on (not exactly at) the lane centre
    return path
