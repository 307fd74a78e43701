"""Reading a TrajectorySet's per-step state columns by their declared names (prefnav.set_meta): positions, speed,
distance to the goal, step time."""

from __future__ import annotations

import numpy as np

from prefnav import set_meta
from prefnav.set_meta import DEFAULT_DT_S, DIST_TO_GOAL_M, SPEED_KMH, X_M, Y_M, YAW_RAD  # noqa: F401
from prefnav.trajectory import TrajectorySet


def column(ts: TrajectorySet, name: str) -> int | None:
    """Index of the state column called `name` (one of set_meta's declared names), or None."""
    return set_meta.column(ts.meta, name)


def step_dt(ts: TrajectorySet) -> float:
    """Seconds per step: the set's dt_s, else DEFAULT_DT_S."""
    return set_meta.dt_s(ts.meta)


def speed_kmh(ts: TrajectorySet, i: int) -> np.ndarray | None:
    """Per-step speed (km/h) of trajectory i: its speed_kmh column, else from the positions; None when unknown."""
    if ts.offsets is None or ts.states is None:
        return None
    st = np.asarray(ts.states[ts.steps(i)], dtype=np.float64)
    j = column(ts, SPEED_KMH)
    if j is not None:
        return st[:, j]
    jx, jy = column(ts, X_M), column(ts, Y_M)
    if jx is None or jy is None or len(st) < 2:
        return None
    steps = np.hypot(np.diff(st[:, jx]), np.diff(st[:, jy]))
    return np.concatenate([steps[:1], steps]) / step_dt(ts) * 3.6
