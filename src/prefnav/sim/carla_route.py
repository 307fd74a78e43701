"""Routes on a CARLA map for the modular driver: a lane graph from `Map.get_topology()`, Dijkstra, dense paths.

Nodes are lanes, keyed (road_id, section_id, lane_id); `get_topology()` gives (lane entry, successor lane entry)
waypoint pairs, so each pair is a directed edge. A lane's centre line is sampled with `Waypoint.next(step_m)`
while the key stays the same. Paths are returned in prefnav's right-handed frame (x, −y of CARLA's), like
`CarlaEnv.car_state`. Lane changes are not planned (CARLA's junction lanes already connect every turn).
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


def lane_key(wp: Any) -> LaneKey:
    return int(wp.road_id), int(wp.section_id), int(wp.lane_id)


def _xy_rh(wp: Any) -> tuple[float, float]:
    loc = wp.transform.location
    return float(loc.x), -float(loc.y)


def _polyline_length_m(pts: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0


class RoadGraph:
    """The lane graph of one carla.Map; lanes are sampled lazily (and cached) as the search reaches them."""

    def __init__(self, carla_map: Any, step_m: float = 1.0, max_lane_points: int = 5000):
        if not step_m > 0:
            raise ValueError(f"step_m must be > 0, got {step_m}")
        self.map, self.step_m, self.max_lane_points = carla_map, float(step_m), int(max_lane_points)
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
        self._lanes: dict[LaneKey, np.ndarray] = {}

    def sample_from(self, wp: Any) -> np.ndarray:
        """(k, 2) right-handed points from `wp` to the end of its lane, ending on the successors' common entry."""
        key = lane_key(wp)
        pts = [_xy_rh(wp)]
        cur = wp
        for _ in range(self.max_lane_points):
            same = [w for w in cur.next(self.step_m) if lane_key(w) == key]
            if not same:
                break
            cur = same[0]
            pts.append(_xy_rh(cur))
        succ = self.successors.get(key, [])
        if succ:
            end = _xy_rh(self.entries[succ[0]])
            if math.dist(end, pts[-1]) > 1e-3:
                pts.append(end)
        return np.array(pts, dtype=np.float64)

    def lane(self, key: LaneKey) -> np.ndarray:
        if key not in self._lanes:
            self._lanes[key] = self.sample_from(self.entries[key])
        return self._lanes[key]

    def locate(self, transform: Any) -> Any:
        """The driving-lane waypoint nearest to a transform's location (e.g. a spawn point)."""
        wp = self.map.get_waypoint(transform.location)
        if wp is None or lane_key(wp) not in self.entries:
            raise ValueError(f"location {transform.location} is not on a lane of the map's topology")
        return wp

    def route(self, start_wp: Any, goal_wp: Any) -> np.ndarray | None:
        """Shortest path (by lane length) from start to goal, or None when the goal cannot be reached."""
        ks, kg = lane_key(start_wp), lane_key(goal_wp)
        goal_xy = np.array(_xy_rh(goal_wp))
        head = self.sample_from(start_wp)
        if ks == kg:
            d = np.linalg.norm(head - goal_xy, axis=1)
            i = int(np.argmin(d))
            if i > 0 and d[i] <= self.step_m + 0.5:  # the goal lies ahead on the start's own lane
                return _dedup(np.vstack([head[: i + 1], goal_xy]))
        heap: list[tuple[float, int, LaneKey]] = []
        prev: dict[LaneKey, LaneKey | None] = {}
        best: dict[LaneKey, float] = {}
        counter = 0
        base = _polyline_length_m(head)
        for k in self.successors.get(ks, []):
            if base < best.get(k, math.inf):
                best[k], prev[k] = base, None
                heapq.heappush(heap, (base, counter, k))
                counter += 1
        found = False
        while heap:
            cost, _, k = heapq.heappop(heap)
            if cost > best.get(k, math.inf):
                continue
            if k == kg:
                found = True
                break
            c2 = cost + _polyline_length_m(self.lane(k))
            for k2 in self.successors.get(k, []):
                if c2 < best.get(k2, math.inf):
                    best[k2], prev[k2] = c2, k
                    heapq.heappush(heap, (c2, counter, k2))
                    counter += 1
        if not found:
            return None
        chain = [kg]
        while prev[chain[-1]] is not None:
            chain.append(prev[chain[-1]])
        chain.reverse()
        pieces = [head] + [self.lane(k) for k in chain[:-1]]
        tail = self.lane(kg)
        j = int(np.argmin(np.linalg.norm(tail - goal_xy, axis=1)))
        pieces.append(np.vstack([tail[: j + 1], goal_xy]))
        return _dedup(np.vstack(pieces))

    def random_walk(self, start_wp: Any, rng: np.random.Generator, n_lanes: int = 40) -> np.ndarray:
        """A path from start through n_lanes lanes picked uniformly among each lane's successors."""
        pieces = [self.sample_from(start_wp)]
        k = lane_key(start_wp)
        for _ in range(n_lanes):
            options = self.successors.get(k, [])
            if not options:
                break
            k = options[int(rng.integers(len(options)))]
            pieces.append(self.lane(k))
        return _dedup(np.vstack(pieces))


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
