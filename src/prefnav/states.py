"""Reading a TrajectorySet's per-step state columns by name: positions, speed, distance to the goal, step time."""

from __future__ import annotations

import numpy as np

from prefnav.trajectory import TrajectorySet

DEFAULT_DT_S = 0.1

# Candidate column names in meta["state_names"], first match wins.
X_NAMES = ("x_m", "x", "pos_x", "px")
Y_NAMES = ("y_m", "y", "pos_y", "py")
YAW_NAMES = ("yaw_rad", "yaw", "heading", "theta", "psi")
SPEED_KMH_NAMES = ("speed_kmh", "v_kmh", "velocity_kmh")
SPEED_MS_NAMES = ("speed_mps", "speed_ms", "speed", "v")
DIST_NAMES = ("dist_to_goal_m", "dist_goal", "distance_to_goal", "goal_dist", "dist_to_goal", "goal_distance")


def column(ts: TrajectorySet, names: tuple[str, ...]) -> int | None:
    """Index of the first state column whose name is in `names`, or None."""
    state_names = [str(s).lower() for s in ts.meta.get("state_names", ())]
    for name in names:
        if name in state_names:
            return state_names.index(name)
    return None


def step_dt(ts: TrajectorySet) -> float:
    """Seconds per step, from the set's meta (top level or its env/town config), else 0.1 s."""
    for holder in (
        ts.meta,
        ts.meta.get("env", {}),
        ts.meta.get("env_config", {}),
        ts.meta.get("town", {}),
        ts.meta.get("town_config", {}),
        ts.meta.get("carla_config", {}),
    ):
        if isinstance(holder, dict):
            for key in ("dt", "dt_s", "step_dt"):
                v = holder.get(key)
                if isinstance(v, int | float) and v > 0:
                    return float(v)
    return DEFAULT_DT_S


def speed_kmh(ts: TrajectorySet, i: int) -> np.ndarray | None:
    """Per-step speed (km/h) of trajectory i: its speed column, else from the positions; None when unknown."""
    if ts.offsets is None or ts.states is None:
        return None
    st = np.asarray(ts.states[ts.steps(i)], dtype=np.float64)
    j = column(ts, SPEED_KMH_NAMES)
    if j is not None:
        return st[:, j]
    j = column(ts, SPEED_MS_NAMES)
    if j is not None:
        return st[:, j] * 3.6
    jx, jy = column(ts, X_NAMES), column(ts, Y_NAMES)
    if jx is None or jy is None or len(st) < 2:
        return None
    steps = np.hypot(np.diff(st[:, jx]), np.diff(st[:, jy]))
    return np.concatenate([steps[:1], steps]) / step_dt(ts) * 3.6
