"""Route guidance in the state: where the way to the goal runs a set distance ahead of the car, in the car's frame.

A satnav's arrow for the policy. In the env (`rl.wrappers.RouteObservation`) the way is the modular driver's route
from the start spawn to the goal: the car's progress along it is its nearest point that runs its way (searched
near the last progress first, so a route that passes a place twice is followed in order), and for each distance L in
`ahead_m` the state gets the route's point L metres further on, as (forward, left) / L in the car's frame (clipped
to ±GUIDANCE_CLIP; the goal itself once the route ends). For a relabelled goal (`rl.relabel`) the way is the car's
own driven path to that goal, the one way it is known to reach it: `driven_points` finds the same points on it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from prefnav.policies.modular import arc_lengths_m

GUIDANCE_CLIP = 2.0  # (forward, left) / L: on the route |·| ≤ 1; off it the point may lie further than L
BACK_M, AHEAD_M, REJOIN_M = 10.0, 60.0, 8.0  # progress search window; beyond REJOIN_M off it, search the whole route

__all__ = ["GUIDANCE_CLIP", "arc_lengths_m", "check_ahead_m", "driven_points", "guidance_inputs",
           "nearest_on_path", "point_at", "progress_m", "route_inputs"]


def check_ahead_m(ahead_m: Sequence[float]) -> tuple[float, ...]:
    """The distances as a tuple of floats (ValueError unless each is finite, > 0 and they increase)."""
    out = tuple(float(v) for v in ahead_m)
    if any(not (np.isfinite(v) and v > 0) for v in out) or any(np.diff(out) <= 0):
        raise ValueError(f"route guidance distances must be finite, > 0 and increasing, got {list(out)}")
    return out


def point_at(path: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(..., 2): the polyline's points at arc lengths `s` (clipped to the polyline)."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, cum[-1])
    if len(path) == 1:
        return np.broadcast_to(path[0], (*s.shape, 2)).copy()
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(path) - 2)
    span = np.maximum(cum[k + 1] - cum[k], 1e-12)
    t = ((s - cum[k]) / span)[..., None]
    return path[k] + t * (path[k + 1] - path[k])


def nearest_on_path(path: np.ndarray, cum: np.ndarray, xy: np.ndarray, lo: int = 0, hi: int | None = None,
                    heading: np.ndarray | None = None) -> tuple[float, float]:
    """(arc length, distance) of the point nearest `xy` on the polyline's segments lo .. hi - 1 (default: all; with
    `heading`, a unit vector: only among those running within 90° of it; (nan, inf) when none does)."""
    hi = len(path) - 1 if hi is None else hi
    a, d = path[lo:hi], path[lo + 1:hi + 1] - path[lo:hi]
    rel = xy - a
    t = np.clip((rel * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-12), 0.0, 1.0)
    gap = np.linalg.norm(rel - t[:, None] * d, axis=1)
    if heading is not None:
        gap = np.where(d @ heading > 0, gap, np.inf)
    k = int(np.argmin(gap))
    if not np.isfinite(gap[k]):
        return float("nan"), float("inf")
    return float(cum[lo + k] + t[k] * (cum[lo + k + 1] - cum[lo + k])), float(gap[k])


def progress_m(path: np.ndarray, cum: np.ndarray, pose: np.ndarray, last_m: float) -> float:
    """The progress along the route of a car at `pose` (x, y, yaw) whose last progress was `last_m`: its nearest
    point on the segments from BACK_M before to AHEAD_M after `last_m` that run within 90° of its heading (so a route
    that comes back past a place, e.g. on the road's other lane, is followed in order); failing one within REJOIN_M,
    the nearest such point on the whole route; failing that (the car faces against the whole route), the nearest."""
    if len(path) < 2:
        return 0.0
    xy = np.asarray(pose[:2], dtype=np.float64)
    heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
    lo = max(int(np.searchsorted(cum, last_m - BACK_M, side="right")) - 1, 0)
    hi = max(min(int(np.searchsorted(cum, last_m + AHEAD_M, side="left")) + 1, len(path) - 1), lo + 1)
    s, gap = nearest_on_path(path, cum, xy, lo, hi, heading)
    if gap > REJOIN_M:
        s, gap = nearest_on_path(path, cum, xy, heading=heading)
    if not np.isfinite(gap):
        s, _ = nearest_on_path(path, cum, xy)
    return s


def guidance_inputs(poses: np.ndarray, points: np.ndarray, ahead_m: Sequence[float]) -> np.ndarray:
    """(..., 2K) float32: each point (..., K, 2) in the frame of the car at its pose (..., 3: x, y, yaw), as
    (forward, left) / L for its distance L, interleaved [f1, l1, f2, l2, ...]."""
    poses = np.asarray(poses, dtype=np.float64)
    dx = points[..., 0] - poses[..., None, 0]
    dy = points[..., 1] - poses[..., None, 1]
    c, s = np.cos(poses[..., None, 2]), np.sin(poses[..., None, 2])
    scale = np.asarray(ahead_m, dtype=np.float64)
    fwd, left = (dx * c + dy * s) / scale, (-dx * s + dy * c) / scale
    out = np.clip(np.stack([fwd, left], axis=-1), -GUIDANCE_CLIP, GUIDANCE_CLIP)
    return out.reshape(*out.shape[:-2], -1).astype(np.float32)


def route_inputs(path: np.ndarray, cum: np.ndarray, pose: np.ndarray, at_m: float,
                 ahead_m: Sequence[float]) -> np.ndarray:
    """(2K,) guidance of a car at `pose` whose progress along the route is `at_m`."""
    points = point_at(path, cum, at_m + np.asarray(ahead_m, dtype=np.float64))
    return guidance_inputs(np.asarray(pose, dtype=np.float64), points, ahead_m)


def driven_points(pos_before: np.ndarray, pos_after: np.ndarray, arc_after: np.ndarray, start: np.ndarray,
                  span: np.ndarray, at_m: np.ndarray, ahead_m: Sequence[float]) -> np.ndarray:
    """(B, K, 2): the points L metres (each L in `ahead_m`) along a driven path beyond arc length `at_m` (B,).

    The path is a ring buffer of steps (positions before and after each step, (N, 2), and the arc length driven
    in its episode after each step, (N,)); row b's path runs over the span[b] + 1 steps start[b], start[b] + 1,
    ... (indices taken mod N; its last position, after step start[b] + span[b], is the goal): the point is found by
    bisection on the arc lengths and interpolated along its step; past the goal it is the goal."""
    n_buf = len(arc_after)
    ahead = np.asarray(ahead_m, dtype=np.float64)
    target = np.asarray(at_m, dtype=np.float64)[:, None] + ahead[None, :]  # (B, K)
    start = np.asarray(start, dtype=np.int64)[:, None]
    span = np.maximum(np.asarray(span, dtype=np.int64), 0)[:, None]
    lo, hi = np.zeros_like(target, dtype=np.int64), np.broadcast_to(span, target.shape).copy()
    for _ in range(int(span.max(initial=0)).bit_length() + 1):  # smallest offset whose arc reaches the target
        mid = (lo + hi) // 2
        reached = arc_after[(start + mid) % n_buf] >= target
        hi, lo = np.where(reached, mid, hi), np.where(reached, lo, mid + 1)
    idx = (start + np.minimum(lo, span)) % n_buf
    a, b = pos_before[idx], pos_after[idx]
    seg = np.linalg.norm(b - a, axis=-1)
    arc_b = arc_after[idx]
    t = np.clip(1.0 - (arc_b - target) / np.maximum(seg, 1e-12), 0.0, 1.0)[..., None]
    return a + t * (b - a)
