"""Plain-language trajectory summaries: reached goal, collision, time, mean speed, closest approach."""

from __future__ import annotations

from typing import Any

import numpy as np

from prefnav import set_meta
from prefnav.states import (  # noqa: F401  (re-exported: the page's modules read them from here)
    DEFAULT_DT_S,
    DIST_TO_GOAL_M,
    X_M,
    Y_M,
    YAW_RAD,
    column,
    speed_kmh,
    step_dt,
)
from prefnav.trajectory import TrajectorySet

OUTCOME_TEXT = {
    "success": "reached the goal",
    "collision": "collided",
    "long_time": "ran out of time",
    "timeout": "stopped and timed out",
}


def goal_xy(ts: TrajectorySet, i: int) -> tuple[float, float] | None:
    """Trajectory i's goal (x, y) in metres, where the set says (meta goal_xy)."""
    return set_meta.point(ts.meta, "goal_xy", i)


def start_xy(ts: TrajectorySet, i: int) -> tuple[float, float] | None:
    """Trajectory i's start (x, y) in metres, where the set says (meta start_xy)."""
    return set_meta.point(ts.meta, "start_xy", i)


def _feature(ts: TrajectorySet, i: int, name: str) -> float | None:
    if name in ts.feature_names:
        return float(ts.phi[i, ts.feature_names.index(name)])
    return None


def summarize(ts: TrajectorySet, i: int, goal: tuple[float, float] | None = None) -> dict[str, Any]:
    """What a person needs to compare trajectory i with another: facts (None where unknown) and sentences.

    `goal` (x, y in metres) overrides the goal position found in the set's meta (e.g. looked up in the town).
    """
    outcome = ts.outcomes[i] if ts.outcomes else ""
    success_f = _feature(ts, i, "success")
    collision_f = _feature(ts, i, "collision")
    reached = outcome == "success" if outcome else (success_f > 0 if success_f is not None else None)
    collided = outcome == "collision" if outcome else (collision_f < 0 if collision_f is not None else None)

    time_s = mean_speed = closest = None
    if ts.offsets is not None:
        n_steps = ts.length(i)
        time_s = round(n_steps * step_dt(ts), 2)
        if ts.states is not None and n_steps > 0:
            st = np.asarray(ts.states[ts.steps(i)], dtype=np.float64)
            mean_speed = _mean_speed_kmh(ts, i)
            closest = _closest_m(ts, st, i, goal)

    sentences = []
    if reached is not None:
        sentences.append("Reached the goal" if reached else "Did not reach the goal")
    if outcome and outcome != "success":
        sentences.append(f"Ended because it {OUTCOME_TEXT.get(outcome, outcome)}")
    if collided is not None:
        sentences.append("Collided" if collided else "No collision")
    if time_s is not None:
        sentences.append(f"Drove for {time_s:.1f} s")
    if mean_speed is not None:
        sentences.append(f"Mean speed {mean_speed:.0f} km/h")
    if closest is not None:
        sentences.append(f"Came within {closest:.1f} m of the goal")
    return {
        "index": int(i),
        "kind": ts.kinds[i] if ts.kinds else "",
        "outcome": outcome,
        "reached_goal": reached,
        "collision": collided,
        "time_s": time_s,
        "mean_speed_kmh": None if mean_speed is None else round(mean_speed, 1),
        "closest_to_goal_m": None if closest is None else round(closest, 2),
        "sentences": sentences,
        "features": {name: round(float(v), 4) for name, v in zip(ts.feature_names, ts.phi[i], strict=True)},
    }


def _mean_speed_kmh(ts: TrajectorySet, i: int) -> float | None:
    v = speed_kmh(ts, i)
    return None if v is None or len(v) == 0 else float(np.mean(v))


def _closest_m(ts: TrajectorySet, st: np.ndarray, i: int, goal: tuple[float, float] | None) -> float | None:
    j = column(ts, DIST_TO_GOAL_M)
    if j is not None:
        return float(np.min(st[:, j]))
    g = goal or goal_xy(ts, i)
    jx, jy = column(ts, X_M), column(ts, Y_M)
    if g is not None and jx is not None and jy is not None:
        return float(np.min(np.hypot(st[:, jx] - g[0], st[:, jy] - g[1])))
    return None
