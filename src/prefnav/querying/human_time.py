"""A person's time per query: watching both drives as the page plays them, plus a decision time.

The page plays the two drives of a query side by side on one clock at `playback_speed` × real time; while every
drive still playing stands still or crawls (below `crawl_speed_kmh`; a drive that has ended counts as still),
the clock runs `fast_forward` times faster and the page says so. A pair's modelled cost is

    seconds(a, b) = Σ_{t < max(T_a, T_b)} dt_s / playback_speed × (1 / fast_forward if crawl_a[t] ∧ crawl_b[t])
                    + decision_s

computed for all pairs at once from one matrix product of the per-step crawl masks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefnav.states import speed_kmh, step_dt
from prefnav.trajectory import TrajectorySet


@dataclass(frozen=True)
class TimeModel:
    """How the page plays a query and how long a person takes to decide after watching it."""

    playback_speed: float = 2.0  # simulated seconds per wall second (the page's default speed)
    decision_s: float = 4.0
    crawl_speed_kmh: float = 5.0  # steps below this speed are fast-forwarded when both drives crawl
    fast_forward: float = 8.0  # extra speed-up of such stretches

    def __post_init__(self) -> None:
        for name in ("playback_speed", "fast_forward"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v}")
        if not (np.isfinite(self.decision_s) and self.decision_s >= 0):
            raise ValueError(f"decision_s must be >= 0, got {self.decision_s}")
        if not (np.isfinite(self.crawl_speed_kmh) and self.crawl_speed_kmh >= 0):
            raise ValueError(f"crawl_speed_kmh must be >= 0, got {self.crawl_speed_kmh}")


def crawl_masks(ts: TrajectorySet, model: TimeModel) -> list[np.ndarray] | None:
    """Per drive, a bool (T_i,) mask of the steps below the crawl speed; None when the set has no speeds."""
    out = []
    for i in range(ts.n):
        v = speed_kmh(ts, i)
        if v is None:
            return None
        out.append(np.asarray(v) < model.crawl_speed_kmh)
    return out


def pair_seconds(ts: TrajectorySet, pairs: np.ndarray, model: TimeModel = TimeModel()) -> np.ndarray:
    """(Q,) modelled seconds a person spends on each pair (a, b) of `pairs` (Q, 2): watching plus deciding.

    A set without per-step records costs decision_s per pair (every pair equal)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    masks = crawl_masks(ts, model)
    if masks is None:
        return np.full(len(pairs), model.decision_s)
    lengths = np.array([len(m) for m in masks], dtype=np.int64)
    t_max = int(lengths.max(initial=0))
    crawl = np.ones((ts.n, t_max), dtype=np.float32)  # after its end a drive stands still
    for i, m in enumerate(masks):
        crawl[i, : len(m)] = m
    both = crawl @ crawl.T  # (N, N): steps < t_max where both crawl
    a, b = pairs[:, 0], pairs[:, 1]
    span = np.maximum(lengths[a], lengths[b])
    both_slow = both[a, b] - (t_max - span)  # drop the padded tail past the longer drive
    fast = span - both_slow
    sim_s = step_dt(ts) * (fast + both_slow / model.fast_forward)
    return sim_s / model.playback_speed + model.decision_s


def crawl_intervals_s(mask: np.ndarray, dt_s: float) -> list[list[float]]:
    """[[t0, t1], ...] simulated-second intervals where a drive crawls (what the page fast-forwards)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [[round(float(s) * dt_s, 3), round(float(e) * dt_s, 3)] for s, e in zip(starts, ends, strict=True)]
