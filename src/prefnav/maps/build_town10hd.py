"""Build `Town10HD.town.npz`, the embedded Town10HD, from the packaged OpenDRIVE file (needs the `carla` client).

    python -m prefnav.maps.build_town10hd [--out PATH] [--figure docs/town10hd.png]

The lane geometry comes from CARLA's own OpenDRIVE reader, offline (`prefnav.maps.carla_map`): every lane of every
road is sampled every SAMPLE_M metres along s (driving lanes with `Map.generate_waypoints`, the shoulders and
sidewalks beside them by walking `get_right_lane` / `get_left_lane` outward until the next driving lane), and each
pair of consecutive samples fills the quadrilateral between the lane's two borders (± lane_width / 2). Classes:
driving lanes are ROAD (drivable), painted last so nothing covers them; shoulders (the kerb strips) and sidewalks
are SIDEWALK (blocked); everything else is GRASS (blocked). Lane markings (broken, solid, double solid, from
`Waypoint.left_lane_marking`) are MARKING, drivable, painted only on ROAD. The file has no buildings or trees:
buildings are seeded rectangles on a jittered grid wherever they stay BUILDING_CLEARANCE_M from every lane, and
trees are seeded discs just beyond the sidewalks' outer borders.

Frame: prefnav's right-handed frame (x, −y of CARLA's, like `carla_route`), shifted by `origin_m` so the raster
starts at (0, 0): town_xy = (x_carla, −y_carla) − origin_m (`prefnav.sim.town10hd.carla_to_town`).

The road graph (for the modular driver, GRAPH = "lanes"): one edge per lane of `carla_route.RoadGraph` (every
driving lane, junction lanes included, sampled every 1 m, from its entry to its successors' entry, in the driving
direction), its polyline the lane's centre moved half a lane to the left, so the driver's path (half a lane to the
right of an edge it drives forward) is the lane's centre; nodes join each lane's end to its successors' entries.
The edges are directed (`directed`: a lane is driven a → b only). Lane changes come from the same RoadGraph's
(`Waypoint.lane_change` allows the change, the neighbour is a driving lane of the same road and direction, neither
is in a junction): `lane_change_edges` (from edge, to edge) and `lane_change_window_m`, the stretch of the from edge,
in arc length along its polyline, over which RoadGraph plans changes to that neighbour (merged, one row per stretch).
(GRAPH = "roads", the first version: one edge per road along its reference line, nodes at the road links; its
junction joins cut kerbs and medians; undirected, no lane changes.)

Spawn points ("the predetermined set"): every SPAWN_SPACING_M metres along every driving lane (±1, ±2) of every
non-junction road, at least SPAWN_CLEAR_M from the road's ends, facing along the lane, kept where the car's footprint
is clear; ordered by (road id, lane id, s).
"""

from __future__ import annotations

import argparse
import hashlib
import io
import math
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np

from prefnav import maps
from prefnav.sim.carla_route import RoadGraph
from prefnav.sim.render import draw_marker, topdown_image
from prefnav.sim.town import (
    BUILDING,
    BUILDING_PALETTE,
    CLASS_COLORS,
    DRIVABLE_CLASSES,
    GRASS,
    MARKING,
    ROAD,
    SIDEWALK,
    TREE,
    footprint_blocked,
)
from prefnav.sim.town10hd import load_town10hd, load_town10hd_arrays
from prefnav.sim.vehicle import VehicleParams, footprint_offsets

NAME = "Town10HD"
MPP = 0.25
SAMPLE_M = 0.5
MARGIN_M = 30.0
SEED = 10
SPAWN_SPACING_M = 20.0
SPAWN_LANES = (1, 2)  # every driving lane of Town10HD (±1 inner, ±2 outer)
SPAWN_CLEAR_M = 6.0
GRAPH = "lanes"
BUILDING_CLEARANCE_M = 1.5
LANE_WIDTH_M = 3.5  # every driving lane of Town10HD (checked by the builder)
SHOULDER_COLOR = (120, 120, 118)
FORMAT_VERSION = 2  # 2: directed, lane_change_edges, lane_change_window_m
DEFAULT_OUT = Path(__file__).with_name(f"{NAME}.town.npz")


def _rh(loc) -> tuple[float, float]:
    return float(loc.x), -float(loc.y)


def _lane_rows(carla_map):
    """Per lane sample: (kind, road, section, lane, s, x, y, yaw_rh, width, marking, junction) — kind 0 driving,
    1 shoulder/other, 2 sidewalk; marking 0 none, 1 broken, 2 solid/double (the sample's left marking)."""
    import carla

    rows = []
    seen = set()

    def add(w, kind):
        key = (w.road_id, w.section_id, w.lane_id, round(w.s, 3))
        if key in seen:
            return
        seen.add(key)
        t = w.transform
        mk = 0
        if kind == 0:
            name = str(w.left_lane_marking.type)
            mk = 1 if name == "Broken" else 2 if name in ("Solid", "SolidSolid", "SolidBroken", "BrokenSolid") else 0
        x, y = _rh(t.location)
        rows.append((kind, w.road_id, w.section_id, w.lane_id, w.s, x, y, -math.radians(t.rotation.yaw),
                     w.lane_width, mk, int(w.is_junction)))

    drive = carla_map.generate_waypoints(SAMPLE_M)
    for w in drive:
        add(w, 0)
        for step in (lambda v: v.get_right_lane(), lambda v: v.get_left_lane()):
            cur = step(w)
            while cur is not None and cur.lane_type != carla.LaneType.Driving and cur.lane_type != carla.LaneType.NONE:
                add(cur, 2 if cur.lane_type == carla.LaneType.Sidewalk else 1)
                cur = step(cur)
    arr = np.array(rows, dtype=np.float64)
    order = np.lexsort((arr[:, 4], arr[:, 3], arr[:, 2], arr[:, 1], arr[:, 0]))
    return arr[order]


def _borders(rows: np.ndarray, extra: float = 0.0):
    x, y, yaw, half = rows[:, 5], rows[:, 6], rows[:, 7], rows[:, 8] / 2 + extra
    rx, ry = np.sin(yaw), -np.cos(yaw)  # the lane's right, in the right-handed frame
    return np.stack([x - half * rx, y - half * ry], 1), np.stack([x + half * rx, y + half * ry], 1)


def _px(xy: np.ndarray) -> np.ndarray:
    return np.round(xy / MPP * 4).astype(np.int32)


def _fill_lanes(img: np.ndarray, rows: np.ndarray, value: int) -> None:
    """Quads between consecutive samples of each lane, plus a short quad around every sample (closes the joins)."""
    left, right = _borders(rows)
    key = rows[:, 1:4]
    same = np.all(key[1:] == key[:-1], axis=1) & (np.abs(np.diff(rows[:, 4])) <= 1.5 * SAMPLE_M)
    for i in np.flatnonzero(same):
        quad = np.array([left[i], left[i + 1], right[i + 1], right[i]])
        cv2.fillConvexPoly(img, _px(quad), value, lineType=cv2.LINE_8, shift=2)
    fx, fy = np.cos(rows[:, 7]) * 0.3, np.sin(rows[:, 7]) * 0.3
    f = np.stack([fx, fy], 1)
    for i in range(len(rows)):
        quad = np.array([left[i] - f[i], left[i] + f[i], right[i] + f[i], right[i] - f[i]])
        cv2.fillConvexPoly(img, _px(quad), value, lineType=cv2.LINE_8, shift=2)


def _markings(sem: np.ndarray, rows: np.ndarray) -> None:
    d = rows[(rows[:, 0] == 0) & (rows[:, 9] > 0) & (rows[:, 10] == 0)]
    left, _ = _borders(d)
    layer = np.zeros(sem.shape, dtype=np.uint8)
    key = d[:, 1:4]
    same = np.all(key[1:] == key[:-1], axis=1) & (np.abs(np.diff(d[:, 4])) <= 1.5 * SAMPLE_M)
    for i in np.flatnonzero(same):
        broken = d[i, 9] == 1
        if broken and (int(d[i, 4] // 3.0) % 2):
            continue
        cv2.line(layer, tuple(int(v) for v in _px(left[i])), tuple(int(v) for v in _px(left[i + 1])), 1,
                 thickness=1, lineType=cv2.LINE_8, shift=2)
    sem[(layer > 0) & (sem == ROAD)] = MARKING


def _buildings(rng: np.random.Generator, keep_out: np.ndarray) -> np.ndarray:
    h, w = keep_out.shape
    taken = keep_out.copy()
    out = []
    cell = 18.0
    for gy in np.arange(2.0, h * MPP - 8.0, cell):
        for gx in np.arange(2.0, w * MPP - 8.0, cell):
            for _ in range(3):  # a few tries per cell, smaller each time
                bw, bh = rng.uniform(7.0, cell), rng.uniform(7.0, cell)
                x0, y0 = gx + rng.uniform(0, cell - bw + 1e-9), gy + rng.uniform(0, cell - bh + 1e-9)
                c0, c1 = int(x0 / MPP), int(math.ceil((x0 + bw) / MPP))
                r0, r1 = int(y0 / MPP), int(math.ceil((y0 + bh) / MPP))
                if r1 >= h or c1 >= w or taken[r0:r1, c0:c1].any():
                    continue
                out.append((x0, y0, x0 + bw, y0 + bh, rng.uniform(6.0, 30.0)))
                taken[max(r0 - 4, 0):r1 + 4, max(c0 - 4, 0):c1 + 4] = True
                break
    return np.array(out, dtype=np.float64).reshape(-1, 5)


def _trees(rng: np.random.Generator, rows: np.ndarray, free: np.ndarray) -> np.ndarray:
    walk = rows[rows[:, 0] == 2]
    out = []
    h, w = free.shape
    free = free.copy()
    for i in range(0, len(walk), 1):
        if rng.random() > 0.08:  # about one try every 6 m of sidewalk
            continue
        r = walk[i]
        rad = rng.uniform(0.7, 1.2)
        off = r[8] / 2 + BUILDING_CLEARANCE_M + rad + 0.3
        yaw = r[7]
        sides = (np.array([np.sin(yaw), -np.cos(yaw)]), -np.array([np.sin(yaw), -np.cos(yaw)]))
        for side in sides:
            p = r[5:7] + off * side
            rr = int(math.ceil((rad + 0.8) / MPP))
            cr, cc = int(p[1] / MPP), int(p[0] / MPP)
            win = free[max(cr - rr, 0):min(cr + rr, h), max(cc - rr, 0):min(cc + rr, w)]
            if win.size and win.all():
                out.append((p[0], p[1], rad, rng.uniform(4.0, 9.0)))
                win[:] = False
    return np.array(out, dtype=np.float64).reshape(-1, 4)


def _inner_lane(road) -> int | None:
    """The lane (±1) the road graph follows on `road`: a driving lane ±1 (on a junction's connecting road, one that
    links the road before to the road after), or None. (Keeping only connecting lanes from lane ±1 to lane ±1 lines
    their ends up with the roads' but leaves 11% of the spawn pairs without a route: the turns from the outer lanes.)"""
    for ln in road.iter("lane"):
        if ln.get("type") != "driving" or abs(int(ln.get("id"))) != 1:
            continue
        if road.get("junction") == "-1":
            return int(ln.get("id"))
        pred, succ = ln.find("link/predecessor"), ln.find("link/successor")
        if pred is not None and succ is not None:
            return int(ln.get("id"))
    return None


def _road_graph(xodr: str, carla_map, origin: np.ndarray):
    """(node_xy, edges, polylines, road ids) of the roads and of the junctions' connecting roads from lane ±1 to
    lane ±1; see the module docstring."""
    root = ET.fromstring(xodr)
    roads = [(r, lane) for r in root.findall("road") if (lane := _inner_lane(r)) is not None]
    parent = {}

    def find(k):
        while parent.setdefault(k, k) != k:
            k = parent[k]
        return k

    def union(a, b):
        parent[find(a)] = find(b)

    for r, _ in roads:
        rid = int(r.get("id"))
        for end, tag in (("start", "predecessor"), ("end", "successor")):
            find(("r", rid, end))
            link = r.find("link")
            el = link.find(tag) if link is not None else None
            if el is not None and el.get("elementType") == "road":
                union(("r", rid, end), ("r", int(el.get("elementId")), el.get("contactPoint")))
    polys, ids, ends = [], [], []
    for r, lane in roads:
        rid, length = int(r.get("id")), float(r.get("length"))
        n = max(2, int(math.ceil(length / 1.0)) + 1)
        pts = []
        for s in np.linspace(0.0, length - 1e-3, n):
            wp = carla_map.get_waypoint_xodr(rid, lane, float(s))
            if wp is None:
                continue
            x, y = _rh(wp.transform.location)
            yaw = -math.radians(wp.transform.rotation.yaw)
            # lane 0 is to lane -1's left, and to lane 1's right (lane 1 drives against s)
            sign = 1.0 if lane == -1 else -1.0
            hw = sign * wp.lane_width / 2
            pts.append((x - hw * math.sin(yaw), y + hw * math.cos(yaw)))
        pts = np.array(pts) - origin
        polys.append(pts)
        ids.append(rid)
        ends.append((find(("r", rid, "start")), find(("r", rid, "end"))))
    names = sorted({k for e in ends for k in e}, key=str)
    index = {k: i for i, k in enumerate(names)}
    edges = np.array([(index[a], index[b]) for a, b in ends], dtype=np.int64)
    node_xy = np.zeros((len(names), 2))
    count = np.zeros(len(names))
    for (a, b), p in zip(edges, polys, strict=True):
        node_xy[a] += p[0]
        node_xy[b] += p[-1]
        count[a] += 1
        count[b] += 1
    node_xy /= count[:, None]
    return node_xy, edges, polys, np.array(ids, dtype=np.int64)


def _shift_left(poly: np.ndarray, dist_m: float) -> np.ndarray:
    t = np.gradient(poly, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True) + 1e-12
    return poly + dist_m * np.stack([-t[:, 1], t[:, 0]], axis=1)


def _lane_graph(carla_map, origin: np.ndarray):
    """(node_xy, edges, polylines, lane keys, lane centres, lane-change edges, their windows): one directed edge per
    lane of `carla_route.RoadGraph` (every driving lane, junction lanes included, a → b in the driving direction), its
    polyline the lane's centre moved half a lane to the left, so the modular driver's path (half a lane right of the
    edge) is the lane's centre; nodes join a lane's end to its successors' entries; lane changes as in
    `_change_windows`."""

    g = RoadGraph(carla_map, step_m=1.0, lane_changes=True)
    parent = {}

    def find(k):
        while parent.setdefault(k, k) != k:
            k = parent[k]
        return k

    keys = sorted(g.keys)
    for k in keys:
        find(("s", k))
        for k2 in g.successors.get(k, []):
            parent[find(("e", k))] = find(("s", k2))
        find(("e", k))
    names = sorted({find((t, k)) for k in keys for t in ("s", "e")}, key=str)
    index = {n: i for i, n in enumerate(names)}
    centres = [g.lane(k) - origin for k in keys]
    polys = [_shift_left(c, LANE_WIDTH_M / 2) for c in centres]
    edges = np.array([(index[find(("s", k))], index[find(("e", k))]) for k in keys], dtype=np.int64)
    node_xy = np.zeros((len(names), 2))
    count = np.zeros(len(names))
    for (a, b), c in zip(edges, polys, strict=True):
        node_xy[a] += c[0]
        node_xy[b] += c[-1]
        count[a] += 1
        count[b] += 1
    change_edges, change_window = _change_windows(g, keys, polys)
    return node_xy / count[:, None], edges, polys, keys, centres, change_edges, change_window


def _change_windows(g, keys, polys) -> tuple[np.ndarray, np.ndarray]:
    """Lane changes as (from edge, to edge) rows and, per row, the arc lengths (m) along the from edge's polyline
    between which a change may run: the merged spans [i, i + n] of `g.changes` (a change from sample i of length n
    samples), i.e. where the marking allows the change and the neighbour is the same same-direction driving lane."""
    index = {k: e for e, k in enumerate(keys)}
    spans: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for c in g.changes:
        spans.setdefault((index[c.a], index[c.b]), []).append((c.i, c.i + c.j - c.j0))
    rows, windows = [], []
    for (a, b), ss in sorted(spans.items()):
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(polys[a], axis=0), axis=1))])
        ss.sort()
        lo, hi = ss[0]
        for i0, i1 in ss[1:] + [(math.inf, math.inf)]:
            if i0 > hi:
                rows.append((a, b))
                windows.append((cum[lo], cum[min(hi, len(cum) - 1)]))
                lo, hi = i0, i1
            else:
                hi = max(hi, i1)
    return np.array(rows, dtype=np.int64).reshape(-1, 2), np.array(windows, dtype=np.float64).reshape(-1, 2)


def _assign_lanes(spawn: np.ndarray, road_lane: np.ndarray, keys, centres, polys):
    """Each spawn point's lane edge (forward) and arc length along that edge's polyline."""
    edge, s_m = [], []
    for (x, y, _), (rid, lane) in zip(spawn, road_lane, strict=True):
        best = None
        for e, k in enumerate(keys):
            if k[0] != rid or k[2] != lane:
                continue
            d = np.hypot(centres[e][:, 0] - x, centres[e][:, 1] - y)
            i = int(np.argmin(d))
            if best is None or d[i] < best[0]:
                best = (d[i], e, i)
        _, e, i = best
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(polys[e], axis=0), axis=1))])
        edge.append(e)
        s_m.append(cum[i])
    return np.array(edge, dtype=np.int64), np.ones(len(edge), dtype=bool), np.array(s_m)


def _spawn(rows: np.ndarray, road_ids: np.ndarray, polys, blocked: np.ndarray, origin: np.ndarray):
    fp = footprint_offsets(VehicleParams())
    edge_of = {int(r): e for e, r in enumerate(road_ids)}
    d = rows[(rows[:, 0] == 0) & (rows[:, 10] == 0)]
    out = []
    for rid in sorted(edge_of):
        e = edge_of[rid]
        poly = polys[e]
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
        length = cum[-1]
        lanes = sorted({int(v) for v in d[d[:, 1] == rid, 3] if abs(v) in SPAWN_LANES}, key=lambda v: (abs(v), v))
        n = int((length - 2 * SPAWN_CLEAR_M) // SPAWN_SPACING_M) + 1 if length >= 2 * SPAWN_CLEAR_M else 0
        first = (length - (n - 1) * SPAWN_SPACING_M) / 2
        for lane in lanes:
            ln = d[(d[:, 1] == rid) & (d[:, 3] == lane)]
            for k in range(n):
                s = first + k * SPAWN_SPACING_M
                i = int(np.argmin(np.abs(ln[:, 4] - s)))
                if abs(ln[i, 4] - s) > SAMPLE_M:
                    continue
                x, y = ln[i, 5] - origin[0], ln[i, 6] - origin[1]
                yaw = float(ln[i, 7])
                if footprint_blocked(blocked, MPP, x, y, yaw, fp):
                    continue
                out.append((x, y, (yaw + math.pi) % (2 * math.pi) - math.pi, e, lane < 0, s, rid, lane))
    arr = np.array(out, dtype=np.float64)
    return (arr[:, :3].copy(), arr[:, 3].astype(np.int64), arr[:, 4].astype(bool), arr[:, 5].copy(),
            arr[:, 6:8].astype(np.int64))


def build_arrays(seed: int = SEED) -> dict[str, np.ndarray]:
    """Every array of the embedded Town10HD (the npz's contents), built from the packaged OpenDRIVE file."""

    xodr = maps.xodr_text(NAME)
    cmap = maps.carla_map(NAME)
    rows = _lane_rows(cmap)
    if not np.allclose(rows[rows[:, 0] == 0, 8], LANE_WIDTH_M):
        raise ValueError(f"expected every driving lane {LANE_WIDTH_M} m wide")
    left, right = _borders(rows)
    both = np.vstack([left, right])
    lo = both.min(axis=0) - MARGIN_M
    hi = both.max(axis=0) + MARGIN_M
    origin = np.floor(lo)
    extent = np.ceil(hi - origin)
    local = rows.copy()
    local[:, 5:7] -= origin
    shape = (int(extent[1] / MPP), int(extent[0] / MPP))
    sem = np.full(shape, GRASS, dtype=np.uint8)
    shoulder = np.zeros(shape, dtype=np.uint8)
    _fill_lanes(shoulder, local[local[:, 0] == 1], 1)
    walk = np.zeros(shape, dtype=np.uint8)
    _fill_lanes(walk, local[local[:, 0] == 2], 1)
    road = np.zeros(shape, dtype=np.uint8)
    _fill_lanes(road, local[local[:, 0] == 0], 1)
    sem[walk > 0] = SIDEWALK
    sem[shoulder > 0] = SIDEWALK
    sem[road > 0] = ROAD
    _markings(sem, local)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x10D]))
    lanes = (road | walk | shoulder).astype(np.uint8)
    r = int(round(BUILDING_CLEARANCE_M / MPP))
    keep_out = cv2.dilate(lanes, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0
    buildings = _buildings(rng, keep_out)
    height = np.zeros(shape, dtype=np.float32)
    color = CLASS_COLORS[sem]
    color[(shoulder > 0) & (road == 0)] = SHOULDER_COLOR
    for k, (x0, y0, x1, y1, h) in enumerate(buildings):
        r0, r1, c0, c1 = int(y0 / MPP), int(math.ceil(y1 / MPP)), int(x0 / MPP), int(math.ceil(x1 / MPP))
        sem[r0:r1, c0:c1] = BUILDING
        height[r0:r1, c0:c1] = h
        color[r0:r1, c0:c1] = BUILDING_PALETTE[k % len(BUILDING_PALETTE)]
    near_b = cv2.dilate((sem == BUILDING).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    trees = _trees(rng, local, (sem == GRASS) & ~near_b)
    for x, y, rad, h in trees:
        layer = np.zeros((int(2 * rad / MPP) + 3,) * 2, dtype=np.uint8)
        c = layer.shape[0] // 2
        cv2.circle(layer, (c, c), int(round(rad / MPP)), 1, thickness=-1)
        r0, c0 = int(y / MPP) - c, int(x / MPP) - c
        win = (slice(r0, r0 + layer.shape[0]), slice(c0, c0 + layer.shape[1]))
        m = layer.astype(bool)
        sem[win][m], height[win][m], color[win][m] = TREE, h, CLASS_COLORS[TREE]
    blocked = ~np.isin(sem, DRIVABLE_CLASSES)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    node_xy, edges, polys, road_ids = _road_graph(xodr, cmap, origin)
    spawn, spawn_edge, spawn_fwd, spawn_s, spawn_lane = _spawn(rows, road_ids, polys, blocked, origin)
    if GRAPH == "lanes":
        node_xy, edges, polys, keys, centres, change_edges, change_window = _lane_graph(cmap, origin)
        road_ids = np.array([k[0] for k in keys], dtype=np.int64)
        spawn_edge, spawn_fwd, spawn_s = _assign_lanes(spawn, spawn_lane, keys, centres, polys)
    else:
        change_edges, change_window = np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2))
    offsets = np.cumsum([0] + [len(p) for p in polys])
    return dict(format_version=np.array(FORMAT_VERSION), seed=np.array(seed), mpp=np.array(MPP),
                origin_m=origin, extent_m=extent, xodr_sha256=np.array(maps.expected_sha256(NAME)),
                semantic=sem, height_m=height, color=color, buildings=buildings, trees=trees, node_xy=node_xy,
                edges=edges, edge_road_id=road_ids, edge_points=np.vstack(polys), edge_offsets=offsets,
                spawn=spawn, spawn_edge=spawn_edge, spawn_forward=spawn_fwd, spawn_s_m=spawn_s,
                spawn_road_lane=spawn_lane, lane_width_m=np.array(LANE_WIDTH_M), directed=np.array(GRAPH == "lanes"),
                lane_change_edges=change_edges, lane_change_window_m=change_window)


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def lane_plot(ax, carla_map=None) -> None:
    """The OpenDRIVE lanes (driving, shoulders, sidewalks as sample points) in the town frame, on a matplotlib axis."""

    cmap = carla_map if carla_map is not None else maps.carla_map(NAME)

    origin = load_town10hd_arrays()["origin_m"]
    rows = _lane_rows(cmap)
    for kind, col, lab in ((2, "#aaaaa5", "sidewalk"), (1, "#777777", "shoulder"), (0, "#222266", "driving")):
        r = rows[rows[:, 0] == kind]
        left, right = _borders(r)
        for b in (left, right):
            ax.plot(b[:, 0] - origin[0], b[:, 1] - origin[1], ",", color=col)
        ax.plot([], [], "-", color=col, label=f"{lab} lane borders")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)


def make_figure(path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    town = load_town10hd()
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.4))
    img = topdown_image(town, width_px=1100)
    scale = 1100 / town.color.shape[1]
    for p in town.spawn:
        draw_marker(img, town, scale, p[:2], (30, 120, 255), radius_px=3)
    ax = axes[0]
    ax.imshow(img, extent=(0, town.extent_m[0], 0, town.extent_m[1]))
    ax.set_title(f"prefnav/Town10HD-v0: embedded top-down render, {town.n_spawn} spawn points (blue)")
    lane_plot(axes[1])
    axes[1].set_xlim(0, town.extent_m[0])
    axes[1].set_ylim(0, town.extent_m[1])
    axes[1].set_title("Town10HD.xodr lanes read by carla.Map (offline)")
    for a in axes:
        a.set_xlabel("x (m)")
        a.set_ylabel("y (m)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--figure", type=Path, default=None, help="also draw the docs figure (render beside the lanes)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    data = npz_bytes(build_arrays())
    args.out.write_bytes(data)
    print(f"wrote {args.out}: {len(data) / 1e6:.2f} MB, sha256 {hashlib.sha256(data).hexdigest()[:16]}, "
          f"built in {time.perf_counter() - t0:.1f} s")
    if args.figure is not None:
        print(f"wrote {make_figure(args.figure)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
