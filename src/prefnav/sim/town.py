"""Seeded procedural grid town: road graph, buildings, trees, spawn/goal points, and its raster maps.

World coordinates are metres, x to the right and y "up" (right-handed; yaw from +x toward +y). The rasters
index [row, col] = [floor(y / mpp), floor(x / mpp)]; top-down renders flip rows for display.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from prefnav.sim.vehicle import VehicleParams, footprint_offsets

# Semantic classes of the top-down map.
GRASS, SIDEWALK, ROAD, MARKING, BUILDING, TREE = range(6)
CLASS_NAMES: tuple[str, ...] = ("grass", "sidewalk", "road", "marking", "building", "tree")
DRIVABLE_CLASSES: tuple[int, ...] = (ROAD, MARKING)
CLASS_COLORS = np.array([[86, 125, 70], [170, 170, 165], [62, 62, 66], [235, 235, 225], [150, 120, 100],
                         [40, 105, 45]], dtype=np.uint8)
BUILDING_PALETTE = np.array([[176, 140, 112], [150, 150, 160], [196, 180, 150], [120, 100, 96],
                             [170, 120, 90], [205, 200, 190], [110, 125, 140]], dtype=np.uint8)
_SHIFT = 2  # cv2 sub-pixel bits


@dataclass(frozen=True)
class TownSpec:
    """Everything that determines a town (the same spec always builds the same town)."""

    seed: int = 0
    blocks_x: int = 4
    blocks_y: int = 4
    block_m: tuple[float, float] = (50.0, 72.0)
    lane_width_m: float = 4.0
    sidewalk_m: float = 2.5
    margin_m: float = 24.0
    corner_radius_m: float = 16.0
    n_curved: int = 3
    curve_amplitude_m: tuple[float, float] = (4.0, 8.0)
    spawn_spacing_m: float = 22.0
    kerb_radius_m: float = 8.0
    mpp: float = 0.25

    def __post_init__(self) -> None:
        if self.blocks_x < 2 or self.blocks_y < 2:
            raise ValueError(f"need at least 2x2 blocks, got {self.blocks_x}x{self.blocks_y}")
        lo, hi = self.block_m
        if not 20.0 <= lo <= hi:
            raise ValueError(f"block_m must be (lo, hi) with 20 <= lo <= hi, got {self.block_m}")
        if not 0 < self.mpp <= 1.0:
            raise ValueError(f"mpp must be in (0, 1], got {self.mpp}")
        if not 0 <= self.corner_radius_m <= lo / 2 - self.road_width_m:
            raise ValueError(f"corner_radius_m must be in [0, {lo / 2 - self.road_width_m}], got "
                             f"{self.corner_radius_m}")
        if self.spawn_spacing_m <= 0 or self.lane_width_m <= 0:
            raise ValueError("spawn_spacing_m and lane_width_m must be > 0")

    @property
    def road_width_m(self) -> float:
        return 2.0 * self.lane_width_m


@dataclass(frozen=True, eq=False)
class Town:
    """A built town: road graph with centreline polylines, obstacles, spawn points and raster maps."""

    spec: TownSpec
    node_xy: np.ndarray  # (n_nodes, 2)
    edges: np.ndarray  # (n_edges, 2) int: node a, node b
    edge_polylines: tuple[np.ndarray, ...]  # centreline from a to b, (k, 2), ~1 m apart
    edge_length_m: np.ndarray  # (n_edges,)
    buildings: np.ndarray  # (n_b, 5): x0, y0, x1, y1, height_m
    trees: np.ndarray  # (n_t, 4): x, y, radius_m, height_m
    spawn: np.ndarray  # (k, 3): x_m, y_m, yaw_rad on the right lane
    spawn_edge: np.ndarray  # (k,) edge index
    spawn_forward: np.ndarray  # (k,) bool: driving from edge's a to b
    spawn_s_m: np.ndarray  # (k,) arc length along the a->b polyline
    semantic: np.ndarray  # (H, W) uint8 classes
    blocked: np.ndarray  # (H, W) bool: not drivable
    height_m: np.ndarray  # (H, W) float32 obstacle height (0 where none)
    color: np.ndarray  # (H, W, 3) uint8 top-down colours
    extent_m: tuple[float, float] = field(default=(0.0, 0.0))  # width (x), height (y)
    # True: each edge is one driving lane, driven from a to b only (a route never drives it backwards); False: each
    # edge is a two-way road, driven either way on its right lane (the procedural town).
    directed: bool = False
    # Lane changes between side-by-side edges of one direction: (m, 2) int rows (from edge, to edge) and, per row, the
    # arc lengths (m) along the from edge's polyline between which a change may run. Empty in the procedural town.
    lane_change_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    lane_change_window_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.float64))

    def __post_init__(self) -> None:
        n_changes, n_edges = len(self.lane_change_edges), len(self.edges)
        if np.shape(self.lane_change_edges) != (n_changes, 2) or np.shape(self.lane_change_window_m) != (n_changes, 2):
            raise ValueError(f"lane_change_edges and lane_change_window_m must both be (m, 2), got "
                             f"{np.shape(self.lane_change_edges)} and {np.shape(self.lane_change_window_m)}")
        if n_changes and not ((self.lane_change_edges >= 0) & (self.lane_change_edges < n_edges)).all():
            raise ValueError(f"lane_change_edges must index the {n_edges} edges")
        if n_changes and not (np.diff(self.lane_change_window_m, axis=1) >= 0).all():
            raise ValueError("each lane_change_window_m row must be (start_m, end_m) with start_m <= end_m")

    @property
    def mpp(self) -> float:
        return self.spec.mpp

    @property
    def n_spawn(self) -> int:
        return len(self.spawn)

    def node_edges(self, node: int) -> np.ndarray:
        return np.flatnonzero((self.edges[:, 0] == node) | (self.edges[:, 1] == node))


# ----------------------------------------------------------------------------------------------- geometry
def _sample_segment(a: np.ndarray, b: np.ndarray, step_m: float = 1.0) -> np.ndarray:
    n = max(2, int(math.ceil(np.linalg.norm(b - a) / step_m)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a + t * (b - a)


def _resample(poly: np.ndarray, step_m: float = 1.0) -> np.ndarray:
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / step_m)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])], axis=1)


def polyline_length(poly: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())


def _arc(center: np.ndarray, r: float, a0: float, a1: float, step_m: float = 1.0) -> np.ndarray:
    n = max(3, int(math.ceil(abs(a1 - a0) * r / step_m)) + 1)
    ang = np.linspace(a0, a1, n)
    return center + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _grid_lines(rng: np.random.Generator, n_blocks: int, spec: TownSpec) -> np.ndarray:
    widths = rng.uniform(spec.block_m[0], spec.block_m[1], size=n_blocks)
    return spec.margin_m + np.concatenate([[0.0], np.cumsum(widths)])


def _build_graph(rng: np.random.Generator, spec: TownSpec):
    xs = _grid_lines(rng, spec.blocks_x, spec)
    ys = _grid_lines(rng, spec.blocks_y, spec)
    nx, ny = len(xs), len(ys)
    node_id = np.arange(nx * ny).reshape(nx, ny)
    node_xy = np.array([[xs[i], ys[j]] for i in range(nx) for j in range(ny)], dtype=np.float64)
    edges, polys = [], []
    for i in range(nx):
        for j in range(ny):
            if i + 1 < nx:
                edges.append((node_id[i, j], node_id[i + 1, j]))
            if j + 1 < ny:
                edges.append((node_id[i, j], node_id[i, j + 1]))
    for a, b in edges:
        polys.append(_sample_segment(node_xy[a], node_xy[b]))
    edges_arr = np.array(edges, dtype=np.int64)

    # Rounded outer corners: the corner node moves to the arc's midpoint; each incident edge takes half the arc.
    r = spec.corner_radius_m
    if r > 0:
        for ci, cj in ((0, 0), (nx - 1, 0), (0, ny - 1), (nx - 1, ny - 1)):
            c = node_id[ci, cj]
            cxy = node_xy[c].copy()
            ux = np.array([1.0 if ci == 0 else -1.0, 0.0])
            uy = np.array([0.0, 1.0 if cj == 0 else -1.0])
            center = cxy + r * (ux + uy)
            ang_x = math.atan2(-uy[1], -uy[0])  # tangent point on the x-road is center - r*uy
            ang_y = math.atan2(-ux[1], -ux[0])
            d = (ang_y - ang_x + math.pi) % (2 * math.pi) - math.pi
            ang_mid = ang_x + d / 2
            mid = center + r * np.array([math.cos(ang_mid), math.sin(ang_mid)])
            node_xy[c] = mid
            for e in np.flatnonzero((edges_arr[:, 0] == c) | (edges_arr[:, 1] == c)):
                a, b = edges_arr[e]
                other = b if a == c else a
                along_x = abs(node_xy[other][1] - cxy[1]) < 1e-6
                a_t = ang_x if along_x else ang_y
                a_t = ang_mid + (a_t - ang_mid + math.pi) % (2 * math.pi) - math.pi
                tangent_pt = center + r * np.array([math.cos(a_t), math.sin(a_t)])
                poly = np.concatenate([_arc(center, r, ang_mid, a_t), _sample_segment(tangent_pt, node_xy[other])[1:]])
                polys[e] = _resample(poly if a == c else poly[::-1])

    # A few interior edges become smooth S-free bends (sin^2 bulge, tangent to the grid at both ends).
    def on_ring(a: int, b: int) -> bool:
        (ia, ja), (ib, jb) = divmod(int(a), ny), divmod(int(b), ny)
        return (ja == jb and ja in (0, ny - 1)) or (ia == ib and ia in (0, nx - 1))

    interior = [e for e, (a, b) in enumerate(edges) if not on_ring(a, b)]
    if interior and spec.n_curved > 0:
        chosen = rng.choice(interior, size=min(spec.n_curved, len(interior)), replace=False)
        for e in chosen:
            a, b = edges_arr[e]
            pa, pb = node_xy[a], node_xy[b]
            t = np.linspace(0.0, 1.0, max(3, int(np.linalg.norm(pb - pa)) + 1))[:, None]
            d = (pb - pa) / np.linalg.norm(pb - pa)
            normal = np.array([-d[1], d[0]])
            amp = rng.uniform(*spec.curve_amplitude_m) * rng.choice([-1.0, 1.0])
            polys[e] = _resample(pa + t * (pb - pa) + amp * np.sin(np.pi * t) ** 2 * normal)
    return node_xy, edges_arr, tuple(polys)


# ----------------------------------------------------------------------------------------------- raster
def _px(points_m: np.ndarray, mpp: float) -> np.ndarray:
    return np.round(np.asarray(points_m) / mpp * (1 << _SHIFT)).astype(np.int32)


def _draw_polys(img: np.ndarray, polys, value, width_m: float, mpp: float) -> None:
    thick = max(1, int(round(width_m / mpp)))
    for poly in polys:
        cv2.polylines(img, [_px(poly, mpp)], False, value, thickness=thick, lineType=cv2.LINE_8, shift=_SHIFT)


def _draw_discs(img: np.ndarray, centers: np.ndarray, radius_m: float, value, mpp: float) -> None:
    for c in centers:
        cv2.circle(img, tuple(int(v) for v in _px(c, mpp)), int(round(radius_m / mpp * (1 << _SHIFT))), value,
                   thickness=-1, lineType=cv2.LINE_8, shift=_SHIFT)


def _disc_kernel(radius_m: float, mpp: float) -> np.ndarray:
    r = max(1, int(round(radius_m / mpp)))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def _dashes(poly: np.ndarray, skip_m: float, on_m: float = 3.0, off_m: float = 3.0) -> list[np.ndarray]:
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    out = []
    start = skip_m
    while start + on_m < s[-1] - skip_m:
        t = np.linspace(start, start + on_m, 4)
        out.append(np.stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])], axis=1))
        start += on_m + off_m
    return out


def _place_buildings(rng: np.random.Generator, spec: TownSpec, node_xy: np.ndarray, keep_out: np.ndarray,
                     shape: tuple[int, int]) -> np.ndarray:
    xs = np.unique(np.round(node_xy[:, 0], 6))
    ys = np.unique(np.round(node_xy[:, 1], 6))
    inset = spec.lane_width_m + spec.sidewalk_m + 1.5
    out = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            x0, x1 = xs[i] + inset, xs[i + 1] - inset
            y0, y1 = ys[j] + inset, ys[j + 1] - inset
            if rng.random() < 0.15:  # a park: trees only
                continue
            nxl, nyl = int(rng.integers(1, 4)), int(rng.integers(1, 4))
            gx = np.linspace(x0, x1, nxl + 1)
            gy = np.linspace(y0, y1, nyl + 1)
            for a in range(nxl):
                for b in range(nyl):
                    bx0 = gx[a] + rng.uniform(0.5, 3.0)
                    bx1 = gx[a + 1] - rng.uniform(0.5, 3.0)
                    by0 = gy[b] + rng.uniform(0.5, 3.0)
                    by1 = gy[b + 1] - rng.uniform(0.5, 3.0)
                    if bx1 - bx0 < 4 or by1 - by0 < 4:
                        continue
                    c0, c1 = int(bx0 / spec.mpp), int(math.ceil(bx1 / spec.mpp))
                    r0, r1 = int(by0 / spec.mpp), int(math.ceil(by1 / spec.mpp))
                    if keep_out[max(r0, 0):min(r1, shape[0]), max(c0, 0):min(c1, shape[1])].any():
                        continue
                    out.append((bx0, by0, bx1, by1, rng.uniform(6.0, 32.0)))
    return np.array(out, dtype=np.float64).reshape(-1, 5)


def _place_trees(rng: np.random.Generator, spec: TownSpec, polys, keep_out_road: np.ndarray,
                 buildings_mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    off = spec.lane_width_m + spec.sidewalk_m + 1.2
    out = []
    for poly in polys:
        seg = np.diff(poly, axis=0)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
        for side in (-1.0, 1.0):
            pos = rng.uniform(4.0, 10.0)
            while pos < s[-1] - 4.0:
                k = min(int(np.searchsorted(s, pos)), len(poly) - 1)
                k0 = max(k - 1, 0)
                d = poly[min(k0 + 1, len(poly) - 1)] - poly[k0]
                d = d / (np.linalg.norm(d) + 1e-12)
                p = poly[k] + side * off * np.array([-d[1], d[0]])
                rad = rng.uniform(0.6, 1.1)
                r, c = int(p[1] / spec.mpp), int(p[0] / spec.mpp)
                rr = int(math.ceil((rad + 1.0) / spec.mpp))
                win = (slice(max(r - rr, 0), min(r + rr, shape[0])), slice(max(c - rr, 0), min(c + rr, shape[1])))
                if rng.random() < 0.6 and not keep_out_road[win].any() and not buildings_mask[win].any():
                    out.append((p[0], p[1], rad, rng.uniform(4.0, 8.0)))
                pos += rng.uniform(9.0, 20.0)
    return np.array(out, dtype=np.float64).reshape(-1, 4)


def _rasterise(spec: TownSpec, rng: np.random.Generator, node_xy, edges, polys, extent):
    mpp = spec.mpp
    shape = (int(math.ceil(extent[1] / mpp)), int(math.ceil(extent[0] / mpp)))
    sem = np.full(shape, GRASS, dtype=np.uint8)
    half = spec.lane_width_m
    road = np.zeros(shape, dtype=np.uint8)
    _draw_polys(road, polys, 1, 2 * half, mpp)
    # Rounded kerbs: a morphological closing fills every concave corner with a fillet of radius kerb_radius_m.
    road = cv2.morphologyEx(road, cv2.MORPH_CLOSE, _disc_kernel(spec.kerb_radius_m, mpp))
    walk = cv2.dilate(road, _disc_kernel(spec.sidewalk_m, mpp))
    sem[walk > 0] = SIDEWALK
    sem[road > 0] = ROAD
    fillet_r = half + spec.kerb_radius_m
    for poly in polys:
        dashes = _dashes(poly, skip_m=fillet_r + 1.0)
        if dashes:
            _draw_polys(sem, dashes, MARKING, 0.2, mpp)

    keep_out = cv2.dilate(road, _disc_kernel(spec.sidewalk_m + 1.0, mpp))
    keep_out = keep_out.astype(bool)
    buildings = _place_buildings(rng, spec, node_xy, keep_out, shape)
    height = np.zeros(shape, dtype=np.float32)
    color = CLASS_COLORS[sem]
    bmask = np.zeros(shape, dtype=bool)
    for k, (x0, y0, x1, y1, h) in enumerate(buildings):
        r0, r1, c0, c1 = int(y0 / mpp), int(math.ceil(y1 / mpp)), int(x0 / mpp), int(math.ceil(x1 / mpp))
        sem[r0:r1, c0:c1] = BUILDING
        height[r0:r1, c0:c1] = h
        color[r0:r1, c0:c1] = BUILDING_PALETTE[k % len(BUILDING_PALETTE)]
        bmask[r0:r1, c0:c1] = True
    trees = _place_trees(rng, spec, polys, keep_out & (sem != SIDEWALK) & (sem != GRASS), bmask, shape)
    tree_layer = np.zeros(shape, dtype=np.uint8)
    for x, y, rad, h in trees:
        tree_layer[:] = 0
        _draw_discs(tree_layer, np.array([[x, y]]), rad, 1, mpp)
        m = tree_layer.astype(bool)
        sem[m] = TREE
        height[m] = h
        color[m] = CLASS_COLORS[TREE]
    blocked = ~np.isin(sem, DRIVABLE_CLASSES)
    # The map's border is never drivable, so clipped indices always collide.
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    return sem, blocked, height, color, buildings, trees


def _spawn_points(spec: TownSpec, polys, blocked: np.ndarray, footprint: np.ndarray):
    half_lane = spec.lane_width_m / 2
    clear = spec.lane_width_m + spec.kerb_radius_m + 3.0
    rows = []
    for e, poly in enumerate(polys):
        seg = np.diff(poly, axis=0)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
        length = s[-1]
        n = int((length - 2 * clear) // spec.spawn_spacing_m) + 1
        if length - 2 * clear < 0:
            continue
        first = (length - (n - 1) * spec.spawn_spacing_m) / 2
        for k in range(n):
            pos = first + k * spec.spawn_spacing_m
            i = min(int(np.searchsorted(s, pos)), len(poly) - 1)
            i0 = min(max(i - 1, 0), len(poly) - 2)
            d = poly[i0 + 1] - poly[i0]
            d = d / np.linalg.norm(d)
            frac = (pos - s[i0]) / max(s[i0 + 1] - s[i0], 1e-9)
            p = poly[i0] + frac * (poly[i0 + 1] - poly[i0])
            right = np.array([d[1], -d[0]])
            for forward in (True, False):
                heading = d if forward else -d
                r_vec = right if forward else -right
                xy = p + half_lane * r_vec
                yaw = math.atan2(heading[1], heading[0])
                if not footprint_blocked(blocked, spec.mpp, xy[0], xy[1], yaw, footprint):
                    rows.append((xy[0], xy[1], yaw, e, forward, pos))
    arr = np.array(rows, dtype=np.float64)
    return arr[:, :3].copy(), arr[:, 3].astype(np.int64), arr[:, 4].astype(bool), arr[:, 5].copy()


def footprint_blocked(blocked: np.ndarray, mpp: float, x_m: float, y_m: float, yaw_rad: float,
                      offsets: np.ndarray) -> bool:
    """True when any footprint sample point (offsets in the car frame, (K, 2)) lies on a non-drivable pixel."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    inv = 1.0 / mpp
    ox, oy = offsets[:, 0], offsets[:, 1]
    col = ((x_m + ox * c - oy * s) * inv).astype(np.intp)
    row = ((y_m + ox * s + oy * c) * inv).astype(np.intp)
    h, w = blocked.shape
    np.minimum(np.maximum(col, 0, out=col), w - 1, out=col)
    np.minimum(np.maximum(row, 0, out=row), h - 1, out=row)
    return bool(blocked[row, col].any())


def _default_footprint() -> np.ndarray:
    return footprint_offsets(VehicleParams())


@functools.lru_cache(maxsize=8)
def build_town(spec: TownSpec = TownSpec()) -> Town:
    """Build (and cache) the town of a spec; its arrays are read-only and shared by all envs."""
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, 0x70E4]))
    node_xy, edges, polys = _build_graph(rng, spec)
    extent = (float(node_xy[:, 0].max() + spec.margin_m), float(node_xy[:, 1].max() + spec.margin_m))
    sem, blocked, height, color, buildings, trees = _rasterise(spec, rng, node_xy, edges, polys, extent)
    spawn, spawn_edge, spawn_fwd, spawn_s = _spawn_points(spec, polys, blocked, _default_footprint())
    arrays = dict(node_xy=node_xy, edges=edges, edge_length_m=np.array([polyline_length(p) for p in polys]),
                  buildings=buildings, trees=trees, spawn=spawn, spawn_edge=spawn_edge, spawn_forward=spawn_fwd,
                  spawn_s_m=spawn_s, semantic=sem, blocked=blocked, height_m=height, color=color)
    for arr in arrays.values():
        arr.setflags(write=False)
    for p in polys:
        p.setflags(write=False)
    return Town(spec=spec, edge_polylines=polys, extent_m=extent, **arrays)
