"""The conventional modular driver: route search on the road graph (Dijkstra, no U-turns), a lane-centre path
with smoothed junction turns, pure-pursuit steering and PID speed control near 35 km/h.

The route source depends on the env: the town's road graph (TownEnv, `env.town`) or the CARLA map's lane
topology (CarlaEnv, prefnav.sim.carla_route); PathFollower, the controller, is the same for both.

Two kinds of town graph, told apart by `Town.directed`:

- two-way roads (the procedural town): an edge is a road with a lane each way, a route may drive it either way
  (on its right lane); `route_edges` searches (edge, direction) states, no U-turns.
- directed lanes (Town10HD): an edge is one driving lane, driven a → b only; besides the lane successors a route may
  change to the lane beside it (`Town.lane_change_edges`, within the row's `lane_change_window_m`). A change begins
  LANE_CHANGE_LEAD_M past where the car entered the lane (or started), as early as it can, runs LANE_CHANGE_M along
  the lane (down to MIN_LANE_CHANGE_M where the lane is shorter) and ends LANE_CHANGE_CLEAR_M before the lane's end
  or the goal; its path is a cosine blend from one lane centre to the other (`change_span`, `change_path`). A route
  is still a list of (edge, forward) steps: a step to an edge that is not a successor is a lane change, and
  `lane_path` finds the same span again.
"""

from __future__ import annotations

import functools
import heapq
import math
from dataclasses import dataclass

import numpy as np

from prefnav.sim.carla_route import env_vehicle_geometry, plan_route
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
    """Directed edges (edge, forward) from the start spawn point's edge to the goal's, without U-turns; [] when
    there is no route. On a directed town only forward steps, and a step to a lane beside is a lane change.

    None when the goal lies ahead on the start's own lane (no junction to cross)."""
    es, fs, ss = int(town.spawn_edge[start]), bool(town.spawn_forward[start]), float(town.spawn_s_m[start])
    eg, fg, sg = int(town.spawn_edge[goal]), bool(town.spawn_forward[goal]), float(town.spawn_s_m[goal])
    if es == eg and fs == fg and ((sg > ss) if fs else (sg < ss)):
        return None
    if town.directed:
        return _route_directed(town, es, ss, eg, sg)
    return _route_two_way(town, es, fs, ss, eg, fg)


def _route_two_way(town: Town, es: int, fs: bool, ss: float, eg: int, fg: bool) -> list[tuple[int, bool]]:
    """route_edges on a town of two-way roads: Dijkstra over (edge, direction), no U-turns."""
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


# ------------------------------------------------------------------------------------------- directed lanes
LANE_CHANGE_M = 30.0  # a lane change's along-lane length where there is room (3.5 m across: 1.8 m/s² at 35 km/h)
MIN_LANE_CHANGE_M = 20.0  # the shortest lane change planned (the driver slows to about 25 km/h for it)
LANE_CHANGE_PENALTY_M = 15.0  # a lane change costs this many metres more than the distance it covers
LANE_CHANGE_LEAD_M = 5.0  # a change begins at least this far past where the car entered the lane or started
LANE_CHANGE_CLEAR_M = 5.0  # a change ends at least this far before the lane's end, or before the goal


@dataclass(frozen=True)
class ChangeSpan:
    """Where one lane change runs: from arc length begin_m to end_m along the from edge, landing at land_m along
    the to edge."""

    begin_m: float
    end_m: float
    land_m: float

    def __post_init__(self) -> None:
        if not self.begin_m <= self.end_m:
            raise ValueError(f"a change span must have begin_m <= end_m, got {self.begin_m}, {self.end_m}")

    @property
    def length_m(self) -> float:
        return self.end_m - self.begin_m


@dataclass(frozen=True, eq=False)
class LaneChange:
    """One lane-change row of a town, with the from edge's arc lengths mapped onto the to edge (by projection)."""

    to_edge: int
    window_m: tuple[float, float]  # where along the from edge a change may run
    s_from_m: np.ndarray  # arc lengths of the from edge's polyline points
    s_to_m: np.ndarray  # the same points projected onto the to edge, as its arc lengths (non-decreasing)

    def __post_init__(self) -> None:
        if not self.window_m[0] <= self.window_m[1]:
            raise ValueError(f"window_m must be (start_m, end_m) with start_m <= end_m, got {self.window_m}")
        if np.shape(self.s_from_m) != np.shape(self.s_to_m) or len(self.s_from_m) < 2:
            raise ValueError("s_from_m and s_to_m must be the same length, at least 2")


def arc_lengths_m(poly: np.ndarray) -> np.ndarray:
    """Cumulative arc length (m) at each point of a polyline."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])


def project_s_m(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Arc length along `poly` of the point of `poly` nearest to each of `pts` ((n, 2) → (n,))."""
    cum = arc_lengths_m(poly)
    a, d = poly[:-1], np.diff(poly, axis=0)
    n2 = np.maximum((d * d).sum(axis=1), 1e-12)
    rel = pts[:, None, :] - a[None, :, :]
    t = np.clip((rel * d[None]).sum(axis=2) / n2[None], 0.0, 1.0)
    dist = np.linalg.norm(rel - t[..., None] * d[None], axis=2)
    k = np.argmin(dist, axis=1)
    return cum[k] + t[np.arange(len(pts)), k] * (cum[k + 1] - cum[k])


@functools.lru_cache(maxsize=8)
def _lane_graph(town: Town) -> tuple[tuple[tuple[int, ...], ...], tuple[dict[int, tuple[LaneChange, ...]], ...]]:
    """Per edge of a directed town: its successor edges (no self-loops) and its lane changes by the edge they lead to
    (cached per town)."""
    n = len(town.edges)
    succ = tuple(tuple(int(e2) for e2 in np.flatnonzero(town.edges[:, 0] == town.edges[e, 1]) if e2 != e)
                 for e in range(n))
    changes: list[dict[int, tuple[LaneChange, ...]]] = [{} for _ in range(n)]
    for (a, b), (w0, w1) in zip(town.lane_change_edges, town.lane_change_window_m, strict=True):
        pa, pb = town.edge_polylines[int(a)], town.edge_polylines[int(b)]
        s_to = np.maximum.accumulate(project_s_m(pb, pa))
        row = LaneChange(int(b), (float(w0), float(w1)), arc_lengths_m(pa), s_to)
        changes[int(a)][int(b)] = changes[int(a)].get(int(b), ()) + (row,)
    return succ, tuple(changes)


def change_span(c: LaneChange, entry_m: float, limit_m: float) -> ChangeSpan | None:
    """The lane change `c` for a car that entered the from edge at arc length entry_m and must be on the to edge by
    its arc length limit_m: as early as it can begin, as long as it can be up to LANE_CHANGE_M; None if under
    MIN_LANE_CHANGE_M fits."""
    begin = max(c.window_m[0], entry_m + LANE_CHANGE_LEAD_M)
    end_by_limit = float(np.interp(limit_m, c.s_to_m, c.s_from_m)) if limit_m < c.s_to_m[-1] else c.s_from_m[-1]
    end = min(begin + LANE_CHANGE_M, c.window_m[1], end_by_limit)
    if end - begin < MIN_LANE_CHANGE_M:
        return None
    return ChangeSpan(begin, end, round(float(np.interp(end, c.s_from_m, c.s_to_m)), 6))


def _change_cost_m(span: ChangeSpan, entry_m: float) -> float:
    """What a lane change costs the search: the lane driven before it, its length and LANE_CHANGE_PENALTY_M."""
    return span.begin_m - entry_m + span.length_m + LANE_CHANGE_PENALTY_M


def _step_span(town: Town, a: int, b: int, entry_m: float, limit_m: float) -> tuple[LaneChange, ChangeSpan] | None:
    """The lane change from edge a to edge b (the first of its rows that fits) and its span, or None."""
    for c in _lane_graph(town)[1][a].get(b, ()):
        span = change_span(c, entry_m, limit_m)
        if span is not None:
            return c, span
    return None


def _distinct(poly: np.ndarray, tol_m: float = 1e-6) -> np.ndarray:
    """A polyline without points repeating the one before (a repeated point has no tangent to offset along)."""
    keep = np.concatenate([[True], np.linalg.norm(np.diff(poly, axis=0), axis=1) > tol_m])
    return poly[keep]


def _along(poly: np.ndarray, cum: np.ndarray, s_m: np.ndarray) -> np.ndarray:
    """Points of a polyline at arc lengths s_m (its cumulative lengths `cum`)."""
    return np.stack([np.interp(s_m, cum, poly[:, 0]), np.interp(s_m, cum, poly[:, 1])], axis=1)


def change_path(town: Town, a: int, c: LaneChange, span: ChangeSpan, step_m: float = 0.5) -> np.ndarray:
    """The path of a lane change from edge a: a cosine blend from a's lane centre to the lane centre of c.to_edge
    over the span, so the lateral move starts and ends tangent to the lanes."""
    half_lane = town.spec.lane_width_m / 2
    pa, pb = town.edge_polylines[a], town.edge_polylines[c.to_edge]
    n = max(3, int(math.ceil(span.length_m / step_m)) + 1)
    s_a = np.linspace(span.begin_m, span.end_m, n)
    s_b = np.interp(s_a, c.s_from_m, c.s_to_m)
    on_a = _along(_offset(pa, half_lane), arc_lengths_m(pa), s_a)
    on_b = _along(_offset(pb, half_lane), arc_lengths_m(pb), s_b)
    w = (0.5 - 0.5 * np.cos(np.pi * np.linspace(0.0, 1.0, n)))[:, None]
    return (1.0 - w) * on_a + w * on_b


def _directed_steps(town: Town, ss: float, seq: list[tuple[int, bool]], sg: float | None):
    """Per step of a directed-town route from arc length ss on its first edge (to sg on its last): (edge, lo, hi,
    change) — the part [lo, hi] of the edge driven (arc lengths a → b) and the lane change (LaneChange, ChangeSpan)
    that follows, or None; the spans are the ones the search planned. A forward step to an edge that is not a
    successor is a lane change where one fits; any other step is joined as at a junction."""
    succ = _lane_graph(town)[0]
    lo = ss if seq[0][1] else float(town.edge_length_m[seq[0][0]]) - ss
    out = []
    for k, (e, f) in enumerate(seq):
        le = float(town.edge_length_m[e])
        last = k == len(seq) - 1
        hi = (sg if f else le - sg) if last and sg is not None else le
        found = None
        if not last and f and seq[k + 1][1] and seq[k + 1][0] not in succ[e]:
            b = seq[k + 1][0]
            to_goal = k + 1 == len(seq) - 1 and sg is not None
            limit = (sg if to_goal else float(town.edge_length_m[b])) - LANE_CHANGE_CLEAR_M
            found = _step_span(town, e, b, lo, limit)
            if found is not None:
                hi = found[1].begin_m
        out.append((e, lo, hi, found) if f else (e, le - hi, le - lo, None))
        lo = found[1].land_m if found is not None else 0.0
    return out


def lane_change_spans(town: Town, start: int, seq: list[tuple[int, bool]], goal: int | None = None
                      ) -> list[ChangeSpan]:
    """Where each lane change of a route from the start spawn point (to the goal's, if given) runs."""
    sg = None if goal is None else float(town.spawn_s_m[goal])
    steps = _directed_steps(town, float(town.spawn_s_m[start]), seq, sg) if town.directed else []
    return [found[1] for *_, found in steps if found is not None]


def _directed_pieces(town: Town, ss: float, seq: list[tuple[int, bool]], sg: float | None) -> list[np.ndarray]:
    """Lane-centre pieces of a directed-town route: a lane change and the lane after it continue the piece before
    them; a new piece starts at each lane successor."""
    half_lane = town.spec.lane_width_m / 2
    pieces: list[np.ndarray] = []
    changed = False
    for (e, lo, hi, found), (_, f) in zip(_directed_steps(town, ss, seq, sg), seq, strict=True):
        poly = town.edge_polylines[e]
        cut = lo > 0 or hi < float(town.edge_length_m[e])
        piece = _distinct(_cut(poly, lo, hi)) if cut else poly
        piece = _offset(piece if f else piece[::-1], half_lane)
        if changed:
            pieces[-1] = np.vstack([pieces[-1], piece[1:]])
        else:
            pieces.append(piece)
        if found is not None:
            pieces[-1] = np.vstack([pieces[-1], change_path(town, e, *found)[1:]])
        changed = found is not None
    return pieces


def _route_directed(town: Town, es: int, ss: float, eg: int, sg: float) -> list[tuple[int, bool]]:
    """route_edges on a town of directed lanes: Dijkstra over (edge, arc length where the car entered it), along
    lane successors and lane changes, to the cheapest arrival on the goal's edge at or before the goal."""
    succ, changes = _lane_graph(town)
    lengths = town.edge_length_m
    start = (es, ss)
    best: dict[tuple[int, float], float] = {start: 0.0}
    prev: dict[tuple[int, float], tuple[int, float]] = {}
    goal_cost, goal_from = math.inf, None  # the cheapest finish found so far, and the state it leaves from
    heap: list[tuple[float, int, float]] = [(0.0, es, ss)]
    while heap and heap[0][0] < goal_cost:
        cost, e, entry = heapq.heappop(heap)
        if cost > best[(e, entry)]:
            continue
        moves = [(cost + float(lengths[e]) - entry, e2, 0.0) for e2 in succ[e]]  # (cost, edge, entry)
        for b in changes[e]:
            found = _step_span(town, e, b, entry, float(lengths[b]) - LANE_CHANGE_CLEAR_M)
            if found is not None:
                moves.append((cost + _change_cost_m(found[1], entry), b, found[1].land_m))
            if b == eg:  # a change that ends on the goal's lane before the goal
                found = _step_span(town, e, b, entry, sg - LANE_CHANGE_CLEAR_M)
                g = math.inf if found is None else cost + _change_cost_m(found[1], entry) + sg - found[1].land_m
                if g < goal_cost:
                    goal_cost, goal_from = g, (e, entry)
        for c2, e2, entry2 in moves:
            if e2 == eg and entry2 == 0.0 and c2 + sg < goal_cost:  # a successor: into the goal's lane at its start
                goal_cost, goal_from = c2 + sg, (e, entry)
            if c2 < best.get((e2, entry2), math.inf):
                best[(e2, entry2)] = c2
                prev[(e2, entry2)] = (e, entry)
                heapq.heappush(heap, (c2, e2, entry2))
    if goal_from is None:
        return []
    out = [goal_from]
    while out[-1] != start:
        out.append(prev[out[-1]])
    return [(e, True) for e, _ in out[::-1]] + [(eg, True)]


def next_steps(town: Town, edge: int, forward: bool) -> list[tuple[int, bool]]:
    """The (edge, forward) steps a route may take after (edge, forward), lane changes aside: on a directed town the
    lane's successors, on a two-way town every other edge at the node ahead, driven away from it (no U-turns)."""
    if town.directed:
        return [(e2, True) for e2 in _lane_graph(town)[0][edge]]
    v = int(town.edges[edge, 1] if forward else town.edges[edge, 0])
    return [(int(e2), bool(town.edges[e2, 0] == v)) for e2 in town.node_edges(v) if e2 != edge]


def lane_change_steps(town: Town, seq: list[tuple[int, bool]]) -> list[int]:
    """The indices k of a route's steps whose move to step k + 1 is a lane change: forward, to an edge that is not a
    successor (none on a two-way town)."""
    if not town.directed:
        return []
    succ = _lane_graph(town)[0]
    return [k for k in range(len(seq) - 1) if seq[k][1] and seq[k + 1][1] and seq[k + 1][0] not in succ[seq[k][0]]]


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
    """Lane-centre path (k, 2) from the start spawn point along directed edges (to the goal point if given), lane
    changes (on a directed town) as cosine blends between the lane centres."""
    half_lane = town.spec.lane_width_m / 2
    es, fs, ss = int(town.spawn_edge[start]), bool(town.spawn_forward[start]), float(town.spawn_s_m[start])
    length_s = float(town.edge_length_m[es])
    if edges_seq is None:  # goal ahead on the same lane
        sg = float(town.spawn_s_m[goal])
        poly = _directed(town, es, fs)
        a, b = (ss, sg) if fs else (length_s - ss, length_s - sg)
        pieces = [_offset(_cut(poly, a, b), half_lane)]
    elif town.directed:
        pieces = _directed_pieces(town, ss, edges_seq, None if goal is None else float(town.spawn_s_m[goal]))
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
