"""Trajectory sets for the clip player's tests: a subset of a set, straight drives with chosen endings."""

from __future__ import annotations

import dataclasses

import numpy as np
from ui_sets import speed_set

from prefnav.trajectory import TrajectorySet


def subset(ts: TrajectorySet, idx: list[int]) -> TrajectorySet:
    """Trajectories idx of ts (steps, outcomes and the per-trajectory lists of its meta with them)."""
    idx = [int(i) for i in idx]
    lengths = [ts.length(i) for i in idx]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)

    def steps(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.concatenate([a[ts.steps(i)] for i in idx])

    meta = {k: ([v[i] for i in idx] if isinstance(v, list) and len(v) == ts.n else v) for k, v in ts.meta.items()}
    return TrajectorySet(
        phi=ts.phi[idx],
        feature_names=ts.feature_names,
        kinds=tuple(ts.kinds[i] for i in idx) if ts.kinds else (),
        outcomes=tuple(ts.outcomes[i] for i in idx) if ts.outcomes else (),
        offsets=offsets,
        states=steps(ts.states),
        actions=steps(ts.actions),
        step_phi=steps(ts.step_phi),
        meta=meta,
    )


def ending_set(profiles: list[np.ndarray], outcomes: tuple[str, ...], dt: float = 0.1) -> TrajectorySet:
    """Straight drives with the given per-step speeds (m/s) and endings, no town (ui_sets.speed_set)."""
    return dataclasses.replace(speed_set(profiles, dt=dt), outcomes=tuple(outcomes))
