"""Range finder on an embedded town: the free distance along beams from the car to the nearest non-drivable pixel."""

from __future__ import annotations

import math

import numpy as np

RANGE_MAX_M = 40.0  # what a beam reports when nothing blocks it within this distance
ARC_RAD = math.pi  # the beams spread evenly over the half plane ahead: from heading -90° to +90°


def beam_angles(n_beams: int, arc_rad: float = ARC_RAD) -> np.ndarray:
    """(n,) beam directions relative to the car's heading (radians, increasing); a single beam looks straight ahead."""
    if n_beams < 1:
        raise ValueError(f"need n_beams >= 1, got {n_beams}")
    return np.zeros(1) if n_beams == 1 else np.linspace(-arc_rad / 2, arc_rad / 2, n_beams)


def _crossings(p: float, d: np.ndarray, mpp: float, n_lines: int) -> np.ndarray:
    """(n, n_lines) distances along each beam (direction component d) at which it crosses the next grid lines of one
    axis from coordinate p; inf for a beam parallel to them."""
    first = math.floor(p / mpp)
    j = np.arange(n_lines, dtype=np.float64)
    line = np.where(d[:, None] > 0, first + 1 + j, first - j) * mpp  # the lines ahead in the beam's direction
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (line - p) / d[:, None]
    return np.where(np.abs(d[:, None]) > 1e-12, t, np.inf)


def free_ranges_m(blocked: np.ndarray, mpp: float, x_m: float, y_m: float, yaw_rad: float, angles_rad: np.ndarray,
                  max_m: float = RANGE_MAX_M) -> np.ndarray:
    """(n,) metres from (x, y) along each beam (heading + angle) to where it first enters a non-drivable pixel of
    `blocked` (rows y / mpp, columns x / mpp; outside the map counts as blocked), exact for the pixel grid: every
    pixel a beam crosses is looked at (its crossings of the grid lines, vectorised over beams); `max_m` where the
    beam is free that far, 0 where the car's own pixel is blocked."""
    heading = yaw_rad + np.asarray(angles_rad, dtype=np.float64)
    c, s = np.cos(heading), np.sin(heading)
    n_lines = int(math.ceil(max_m / mpp)) + 1
    t = np.concatenate([np.zeros((len(c), 1)), _crossings(x_m, c, mpp, n_lines), _crossings(y_m, s, mpp, n_lines)],
                       axis=1)
    t = np.sort(np.minimum(t, max_m), axis=1)  # (n, 1 + 2 lines): where the beam enters each pixel it crosses
    mid = 0.5 * (t[:, :-1] + t[:, 1:])  # a point inside each of those pixels (a zero-length gap: its entry again)
    col = np.floor((x_m + c[:, None] * mid) / mpp).astype(np.intp)
    row = np.floor((y_m + s[:, None] * mid) / mpp).astype(np.intp)
    h, w = blocked.shape
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    hit = (~inside | blocked[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)]) & (t[:, 1:] > t[:, :-1])
    first = np.argmax(hit, axis=1)
    return np.where(hit.any(axis=1), t[np.arange(len(c)), first], max_m)
