"""Which kind of road a point of a town lies on: a junction, mid lane change, a curve or a straight stretch.

`road_place(town, x, y, yaw)` is a pure lookup on the town's lanes (cached per town by `lane_index`):

- the lanes: on the procedural town (two-way roads) each edge carries two lanes, half a lane to the right of its
  centreline in each direction; on a directed town (Town10HD) an edge is one lane, its centre half a lane to the right
  of the edge's polyline (the path the modular driver follows). The point's lane is the nearest lane centre.
- **junction**: on the procedural town, within `lane_width_m + kerb_radius_m` of a node where three or more roads meet
  (the crossing and its kerb fillets; a node of two roads is the rounded corner of the ring road, a curve); on
  Town10HD, the nearest lane is a junction's connecting lane (its OpenDRIVE road has `junction != -1`, read from the
  packaged xodr through `edge_road_id`).
- **lane_change**: between two lanes of one direction where a change is allowed (`Town.lane_change_edges` and the from
  lane's `lane_change_window_m`): more than a quarter lane off the nearest lane's centre, toward a neighbour lane whose
  centre lies within a lane width. Only directed towns list lane changes.
- **curve**: otherwise, where the lane turns by more than `CURVE_RAD` over the `CURVE_SPAN_M` around the point.
- **straight**: everything else.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from prefnav.sim import map_files as maps
from prefnav.sim.town import Town
from prefnav.sim.town10hd import load_town10hd, load_town10hd_arrays

ROAD_KINDS: tuple[str, ...] = ("junction", "lane_change", "curve", "straight")
CURVE_SPAN_M = 10.0  # the stretch of lane (centred on the point) whose turn decides "curve"
CURVE_RAD = 0.15  # more turn than this over CURVE_SPAN_M is a curve (a radius under about 67 m)
JUNCTION_MIN_DEGREE = 3  # procedural town: a node of this many roads or more is a junction


@dataclass(frozen=True)
class RoadPlace:
    """Where a point lies: its road kind, its nearest lane (edge and direction along the edge), the arc length along
    that lane in its driving direction, the signed distance from the lane centre (+: to the lane's left), the car's
    heading relative to the lane (wrapped to [-pi, pi)) and whether a lane change is allowed there."""

    kind: str
    edge: int
    forward: bool
    s_m: float
    lane_offset_m: float
    heading_error_rad: float
    change_allowed: bool

    def to_dict(self) -> dict:
        return {"road_kind": self.kind, "edge": self.edge, "forward": self.forward, "s_m": self.s_m,
                "lane_offset_m": self.lane_offset_m, "heading_error_rad": self.heading_error_rad,
                "change_allowed": self.change_allowed}


@dataclass(frozen=True, eq=False)
class LaneIndex:
    """The lanes of a town as segments (for nearest-lane lookups) plus what the road kinds need."""

    lanes: tuple[tuple[int, bool], ...]  # (edge, forward) per lane
    centres: tuple[np.ndarray, ...]  # lane centre polyline in the driving direction, per lane
    cum: tuple[np.ndarray, ...]  # arc length at each centre point, per lane
    heading: tuple[np.ndarray, ...]  # unwrapped heading of each centre segment, per lane
    seg_a: np.ndarray  # (m, 2) segment starts, all lanes
    seg_d: np.ndarray  # (m, 2) segment vectors
    seg_lane: np.ndarray  # (m,) lane of each segment
    seg_k: np.ndarray  # (m,) index of the segment within its lane
    junction_edge: np.ndarray  # (n_edges,) bool: a junction's connecting lane (directed towns)
    junction_xy: np.ndarray  # (j, 2) junction nodes (procedural town)
    junction_radius_m: float
    changes: tuple[tuple[tuple[int, float, float], ...], ...]  # per lane: (to lane, window start, window end)
    lane_width_m: float


def _offset_right(poly: np.ndarray, dist_m: float) -> np.ndarray:
    t = np.gradient(poly, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True) + 1e-12
    return poly + dist_m * np.stack([t[:, 1], -t[:, 0]], axis=1)


@functools.lru_cache(maxsize=1)
def _town10hd_junction_edges() -> np.ndarray:
    """Per edge of the embedded Town10HD: True where its OpenDRIVE road belongs to a junction."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(maps.xodr_text("Town10HD"))
    in_junction = {int(r.get("id")): r.get("junction", "-1") != "-1" for r in root.findall("road")}
    out = np.array([in_junction[int(i)] for i in load_town10hd_arrays()["edge_road_id"]], dtype=bool)
    out.setflags(write=False)
    return out


def junction_edges(town: Town) -> np.ndarray:
    """(n_edges,) bool: edges that are junction lanes. The embedded Town10HD says which (its xodr); the procedural
    town's junctions are nodes, not edges (all False)."""
    if town.directed:
        if town is load_town10hd():
            return _town10hd_junction_edges()
    return np.zeros(len(town.edges), dtype=bool)


@functools.lru_cache(maxsize=8)
def lane_index(town: Town) -> LaneIndex:
    """The town's LaneIndex (cached per town)."""
    half = town.spec.lane_width_m / 2
    lanes, centres = [], []
    for e, poly in enumerate(town.edge_polylines):
        poly = np.asarray(poly, dtype=np.float64)
        if town.directed:  # the polyline is the lane centre moved half a lane to the left
            lanes.append((e, True))
            centres.append(_offset_right(poly, half))
        else:  # a two-way road: its right lane each way
            lanes += [(e, True), (e, False)]
            centres += [_offset_right(poly, half), _offset_right(poly[::-1], half)]
    cum, heading, seg_a, seg_d, seg_lane, seg_k = [], [], [], [], [], []
    for i, c in enumerate(centres):
        d = np.diff(c, axis=0)
        cum.append(np.concatenate([[0.0], np.cumsum(np.linalg.norm(d, axis=1))]))
        heading.append(np.unwrap(np.arctan2(d[:, 1], d[:, 0])))
        seg_a.append(c[:-1])
        seg_d.append(d)
        seg_lane.append(np.full(len(d), i))
        seg_k.append(np.arange(len(d)))
    lane_of = {ln: i for i, ln in enumerate(lanes)}
    changes: list[list[tuple[int, float, float]]] = [[] for _ in lanes]
    for (a, b), (w0, w1) in zip(town.lane_change_edges, town.lane_change_window_m, strict=True):
        if (int(a), True) in lane_of and (int(b), True) in lane_of:
            changes[lane_of[(int(a), True)]].append((lane_of[(int(b), True)], float(w0), float(w1)))
    if town.directed:
        junction_xy = np.zeros((0, 2))
    else:
        degree = np.bincount(np.asarray(town.edges).ravel(), minlength=len(town.node_xy))
        junction_xy = np.asarray(town.node_xy)[degree >= JUNCTION_MIN_DEGREE]
    radius = town.spec.lane_width_m + getattr(town.spec, "kerb_radius_m", 0.0)
    return LaneIndex(lanes=tuple(lanes), centres=tuple(centres), cum=tuple(cum), heading=tuple(heading),
                     seg_a=np.concatenate(seg_a), seg_d=np.concatenate(seg_d), seg_lane=np.concatenate(seg_lane),
                     seg_k=np.concatenate(seg_k), junction_edge=junction_edges(town), junction_xy=junction_xy,
                     junction_radius_m=float(radius), changes=tuple(tuple(c) for c in changes),
                     lane_width_m=float(town.spec.lane_width_m))


def _project(a: np.ndarray, d: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from p to each segment (a, a + d) and the segment parameter t in [0, 1] of the nearest point."""
    n2 = np.maximum((d * d).sum(axis=1), 1e-12)
    rel = p[None, :] - a
    t = np.clip((rel * d).sum(axis=1) / n2, 0.0, 1.0)
    return np.linalg.norm(rel - t[:, None] * d, axis=1), t


def _lane_heading_at(idx: LaneIndex, lane: int, s_m: float) -> float:
    cum, h = idx.cum[lane], idx.heading[lane]
    k = int(np.clip(np.searchsorted(cum, s_m, side="right") - 1, 0, len(h) - 1))
    return float(h[k])


def _turn_rad(idx: LaneIndex, lane: int, s_m: float) -> float:
    """How far the lane turns over CURVE_SPAN_M centred on s_m (clamped to the lane's ends)."""
    half = CURVE_SPAN_M / 2
    return abs(_lane_heading_at(idx, lane, s_m + half) - _lane_heading_at(idx, lane, s_m - half))


def road_place(town: Town, x_m: float, y_m: float, yaw_rad: float) -> RoadPlace:
    """The road kind at (x, y) and the nearest lane there (see the module docstring for the rules)."""
    idx = lane_index(town)
    p = np.array([x_m, y_m], dtype=np.float64)
    dist, t = _project(idx.seg_a, idx.seg_d, p)
    j = int(np.argmin(dist))
    lane, k = int(idx.seg_lane[j]), int(idx.seg_k[j])
    edge, forward = idx.lanes[lane]
    cum = idx.cum[lane]
    s = float(cum[k] + t[j] * (cum[k + 1] - cum[k]))
    d = idx.seg_d[j]
    cross = d[0] * (p[1] - idx.seg_a[j][1]) - d[1] * (p[0] - idx.seg_a[j][0])
    offset = float(math.copysign(dist[j], cross))  # + to the lane's left
    lane_yaw = math.atan2(d[1], d[0])
    heading_error = float((yaw_rad - lane_yaw + math.pi) % (2 * math.pi) - math.pi)

    change_allowed, between = False, False
    for to_lane, w0, w1 in idx.changes[lane]:
        if not w0 <= s <= w1:
            continue
        change_allowed = True
        c = idx.centres[to_lane]
        d_to, _ = _project(c[:-1], np.diff(c, axis=0), p)
        if abs(offset) > idx.lane_width_m / 4 and float(d_to.min()) < idx.lane_width_m:
            between = True

    if idx.junction_edge[edge] or (len(idx.junction_xy) and
                                   float(np.linalg.norm(idx.junction_xy - p, axis=1).min()) <= idx.junction_radius_m):
        kind = "junction"
    elif between:
        kind = "lane_change"
    elif _turn_rad(idx, lane, s) > CURVE_RAD:
        kind = "curve"
    else:
        kind = "straight"
    return RoadPlace(kind, int(edge), bool(forward), s, offset, heading_error, change_allowed)
