"""The conventional modular driver: route search on the road graph (Dijkstra, no U-turns), a lane-centre path
with smoothed junction turns, pure-pursuit steering and PID speed control near 35 km/h.

The route source depends on the env: the town's road graph (TownEnv, `env.town`) or the CARLA map's lane
topology (CarlaEnv, prefnav.sim.carla_route); PathFollower, the controller, is the same for both."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from prefnav.sim.town import Town


# ------------------------------------------------------------------------------------------- route search
def _directed(town: Town, e: int, forward: bool) -> np.ndarray:
    poly = town.edge_polylines[e]
    return poly if forward else poly[::-1]


def _cut(poly: np.ndarray, s_from: float, s_to: float) -> np.ndarray:
    """The part of a polyline between arc lengths s_from < s_to."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    inside = (s > s_from) & (s < s_to)
    a = np.array([np.interp(s_from, s, poly[:, 0]), np.interp(s_from, s, poly[:, 1])])
    b = np.array([np.interp(s_to, s, poly[:, 0]), np.interp(s_to, s, poly[:, 1])])
    return np.vstack([a, poly[inside], b])


def route_edges(town: Town, start: int, goal: int) -> list[tuple[int, bool]] | None:
    """Directed edges (edge, forward) from the start spawn point's edge to the goal's, without U-turns.

    None when the goal lies ahead on the start's own lane (no junction to cross)."""
    es, fs, ss = int(town.spawn_edge[start]), bool(town.spawn_forward[start]), float(town.spawn_s_m[start])
    eg, fg, sg = int(town.spawn_edge[goal]), bool(town.spawn_forward[goal]), float(town.spawn_s_m[goal])
    if es == eg and fs == fg and ((sg > ss) if fs else (sg < ss)):
        return None
    edges, lengths = town.edges, town.edge_length_m

    def head(e: int, fwd: bool) -> int:
        return int(edges[e, 1] if fwd else edges[e, 0])

    incident: dict[int, list[int]] = {}
    for e, (a, b) in enumerate(edges):
        incident.setdefault(int(a), []).append(e)
        incident.setdefault(int(b), []).append(e)
    rem = lengths[es] - ss if fs else ss
    best = {(es, fs): rem}
    prev: dict[tuple[int, bool], tuple[int, bool]] = {}
    heap = [(rem, es, fs)]
    target = (eg, fg)
    goal_prev: tuple[int, bool] | None = None
    while heap:
        cost, e, f = heapq.heappop(heap)
        if cost > best.get((e, f), math.inf):
            continue
        if goal_prev is not None:
            break
        v = head(e, f)
        for e2 in incident[v]:
            if e2 == e:  # no U-turns
                continue
            f2 = bool(edges[e2, 0] == v)
            if (e2, f2) == target:
                goal_prev = (e, f)
                break
            c2 = cost + float(lengths[e2])
            if c2 < best.get((e2, f2), math.inf):
                best[(e2, f2)] = c2
                prev[(e2, f2)] = (e, f)
                heapq.heappush(heap, (c2, e2, f2))
    if goal_prev is None:
        return []
    out = [target, goal_prev]
    while out[-1] != (es, fs):
        out.append(prev[out[-1]])
    return out[::-1]


def _offset(poly: np.ndarray, dist_m: float) -> np.ndarray:
    """Shift a polyline to its right by dist_m (per-point tangents)."""
    t = np.gradient(poly, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True) + 1e-12
    return poly + dist_m * np.stack([t[:, 1], -t[:, 0]], axis=1)


def _bezier(a: np.ndarray, ctrl: np.ndarray, b: np.ndarray, step_m: float = 0.5) -> np.ndarray:
    n = max(3, int(np.linalg.norm(b - a) / step_m) + 2)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 2 * a + 2 * (1 - t) * t * ctrl + t**2 * b


def _join(pieces: list[np.ndarray], trim_m: float) -> np.ndarray:
    """Concatenate lane pieces, replacing each junction by a quadratic Bézier between the trimmed ends."""
    out = [pieces[0]]
    for nxt in pieces[1:]:
        cur = out[-1]
        if np.linalg.norm(cur[-1] - nxt[0]) < 0.5:  # a smooth continuation (e.g. the middle of a corner arc)
            out.append(nxt[1:])
            continue
        junction = (cur[-1] + nxt[0]) / 2
        keep_a = np.linalg.norm(cur - junction, axis=1) > trim_m
        keep_b = np.linalg.norm(nxt - junction, axis=1) > trim_m
        ia = np.flatnonzero(keep_a)
        ib = np.flatnonzero(keep_b)
        cur = cur[: ia[-1] + 1] if len(ia) else cur[:1]
        nxt = nxt[ib[0]:] if len(ib) else nxt[-1:]
        a, b = cur[-1], nxt[0]
        da = cur[-1] - cur[-2] if len(cur) > 1 else b - a
        db = nxt[1] - nxt[0] if len(nxt) > 1 else b - a
        da = da / (np.linalg.norm(da) + 1e-12)
        db = db / (np.linalg.norm(db) + 1e-12)
        cross = da[0] * db[1] - da[1] * db[0]
        if abs(cross) < 0.2:
            ctrl = (a + b) / 2
        else:  # intersection of the two lane lines
            m = np.array([[da[0], -db[0]], [da[1], -db[1]]])
            t = np.linalg.solve(m, b - a)
            ctrl = a + t[0] * da
        out[-1] = cur
        out.append(_bezier(a, ctrl, b)[1:-1])
        out.append(nxt)
    return np.vstack(out)


def lane_path(town: Town, start: int, edges_seq: list[tuple[int, bool]] | None, goal: int | None = None,
              extend_m: float = 15.0, trim_m: float = 9.0) -> np.ndarray:
    """Lane-centre path (k, 2) from the start spawn point along directed edges (to the goal point if given)."""
    half_lane = town.spec.lane_width_m / 2
    es, fs, ss = int(town.spawn_edge[start]), bool(town.spawn_forward[start]), float(town.spawn_s_m[start])
    length_s = float(town.edge_length_m[es])
    if edges_seq is None:  # goal ahead on the same lane
        sg = float(town.spawn_s_m[goal])
        poly = _directed(town, es, fs)
        a, b = (ss, sg) if fs else (length_s - ss, length_s - sg)
        pieces = [_offset(_cut(poly, a, b), half_lane)]
    else:
        pieces = []
        for k, (e, f) in enumerate(edges_seq):
            poly = _directed(town, e, f)
            le = float(town.edge_length_m[e])
            lo, hi = 0.0, le
            if k == 0:
                lo = ss if fs else le - ss
            if k == len(edges_seq) - 1 and goal is not None:
                sg = float(town.spawn_s_m[goal])
                hi = sg if f else le - sg
            pieces.append(_offset(_cut(poly, lo, hi) if (lo > 0 or hi < le) else poly, half_lane))
    path = _join(pieces, trim_m) if len(pieces) > 1 else pieces[0]
    start_xy = town.spawn[start, :2]
    path = np.vstack([start_xy, path[1:]])
    if goal is not None:
        path[-1] = town.spawn[goal, :2]
    d = path[-1] - path[-2]
    d = d / (np.linalg.norm(d) + 1e-12)
    tail = path[-1] + np.arange(1, int(extend_m) + 1)[:, None] * d
    return np.vstack([path, tail])


# ------------------------------------------------------------------------------------------- control
@dataclass(frozen=True)
class DriverParams:
    target_speed_kmh: float = 35.0
    lookahead_s: float = 0.3
    lookahead_min_m: float = 2.5
    lookahead_max_m: float = 8.0
    lookahead_curve_m: float = 3.0
    lat_accel_mps2: float = 2.0
    brake_plan_mps2: float = 2.5
    goal_speed_mps: float = 3.0
    kp: float = 0.6
    ki: float = 0.05
    kd: float = 0.02


class PathFollower:
    """Pure pursuit on a path plus PID speed control toward a curvature- and goal-limited target speed."""

    def __init__(self, path: np.ndarray, wheelbase_m: float, max_steer_rad: float, dt_s: float,
                 params: DriverParams = DriverParams(), goal_s_m: float | None = None):
        self.path = np.asarray(path, dtype=np.float64)
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.p, self.L, self.max_steer, self.dt = params, wheelbase_m, max_steer_rad, dt_s
        self.goal_s = goal_s_m
        heading = np.unwrap(np.arctan2(np.gradient(self.path[:, 1]), np.gradient(self.path[:, 0])))
        kappa = np.abs(np.gradient(heading)) / np.maximum(np.gradient(self.s), 1e-6)
        # Smooth curvature over ~3 m and limit speed by lateral acceleration.
        k = np.convolve(kappa, np.ones(5) / 5, mode="same")
        v_max = params.target_speed_kmh / 3.6
        self.v_curve = np.clip(np.sqrt(params.lat_accel_mps2 / np.maximum(k, 1e-6)), 3.0, v_max)
        self.curvy = k > 1.0 / 30.0
        self.i = 0
        self.integral = 0.0
        self.prev_err = 0.0

    def target_speed(self, s_now: float) -> float:
        p = self.p
        ahead = (self.s >= s_now) & (self.s <= s_now + 40.0)
        dist = self.s[ahead] - s_now
        v = float(np.min(np.sqrt(self.v_curve[ahead] ** 2 + 2 * p.brake_plan_mps2 * dist))) if ahead.any() \
            else p.target_speed_kmh / 3.6
        if self.goal_s is not None:
            dg = max(self.goal_s - s_now, 0.0)
            v = min(v, math.sqrt(p.goal_speed_mps**2 + 2 * p.brake_plan_mps2 * dg))
        return v

    def act(self, x: float, y: float, yaw: float, v: float) -> np.ndarray:
        p = self.p
        lo, hi = self.i, min(self.i + 60, len(self.path))
        d2 = (self.path[lo:hi, 0] - x) ** 2 + (self.path[lo:hi, 1] - y) ** 2
        self.i = lo + int(np.argmin(d2))
        s_now = float(self.s[self.i])
        ld = min(max(p.lookahead_s * v + p.lookahead_min_m, p.lookahead_min_m), p.lookahead_max_m)
        j_curve = min(int(np.searchsorted(self.s, s_now + 12.0)), len(self.path) - 1)
        if self.curvy[self.i:j_curve + 1].any():  # shorter lookahead into bends: less corner cutting
            ld = min(ld, p.lookahead_curve_m)
        j = min(int(np.searchsorted(self.s, s_now + ld)), len(self.path) - 1)
        tx, ty = self.path[j]
        alpha = math.atan2(ty - y, tx - x) - yaw
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        dist = max(math.hypot(tx - x, ty - y), 1e-3)
        delta = math.atan2(2.0 * self.L * math.sin(alpha), dist)
        steer = max(-1.0, min(1.0, delta / self.max_steer))
        err = self.target_speed(s_now) - v
        self.integral = max(-5.0, min(5.0, self.integral + err * self.dt))
        deriv = (err - self.prev_err) / self.dt
        self.prev_err = err
        u = p.kp * err + p.ki * self.integral + p.kd * deriv
        return np.array([steer, max(-1.0, min(1.0, u))], dtype=np.float32)


def is_town(env) -> bool:
    """True for the embedded town (its road graph is `env.town`), False for a CARLA env."""
    return getattr(env, "town", None) is not None


def goal_arc_length_m(path: np.ndarray, goal_xy) -> float:
    """Arc length along `path` of its point nearest to the goal."""
    d = np.linalg.norm(path - np.asarray(goal_xy, dtype=np.float64)[:2], axis=1)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return float(s[int(np.argmin(d))])


def extend_straight(path: np.ndarray, extend_m: float = 15.0) -> np.ndarray:
    """Append 1 m steps along the last segment (room for the lookahead past the goal)."""
    d = path[-1] - path[-2]
    d = d / (np.linalg.norm(d) + 1e-12)
    return np.vstack([path, path[-1] + np.arange(1, int(extend_m) + 1)[:, None] * d])


def vehicle_geometry(env) -> tuple[float, float, float]:
    """(wheelbase_m, max_steer_rad, dt_s) of the env's car."""
    if is_town(env):
        vp = env.vehicle
        return vp.wheelbase_m, vp.max_steer_rad, vp.dt_s
    from prefnav.sim.carla_route import env_vehicle_geometry

    g = env_vehicle_geometry(env)
    return g.wheelbase_m, g.max_steer_rad, g.dt_s


class ModularDriver:
    """Plans the shortest no-U-turn route to the goal and follows it (kind "modular")."""

    kind = "modular"

    def __init__(self, rng: np.random.Generator, params: DriverParams = DriverParams()):
        self.rng, self.params = rng, params
        self.follower: PathFollower | None = None

    def plan(self, env) -> tuple[np.ndarray, float | None]:
        if not is_town(env):
            from prefnav.sim.carla_route import plan_route

            path = extend_straight(plan_route(env))
            return path, goal_arc_length_m(path, env.goal_xy)
        town = env.town
        seq = route_edges(town, env.start_index, env.goal_index)
        path = lane_path(town, env.start_index, seq, env.goal_index)
        return path, goal_arc_length_m(path, town.spawn[env.goal_index, :2])

    def reset(self, env) -> None:
        path, goal_s = self.plan(env)
        wheelbase_m, max_steer_rad, dt_s = vehicle_geometry(env)
        self.follower = PathFollower(path, wheelbase_m, max_steer_rad, dt_s, self.params, goal_s)

    def act(self, obs, env) -> np.ndarray:
        x, y, yaw, v = env.car_state
        return self.follower.act(x, y, yaw, v)
