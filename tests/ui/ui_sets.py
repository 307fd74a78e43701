"""Helpers for the UI tests: real sessions, and a trajectory set with states but no town."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from prefnav.session import PreferenceSession, SessionConfig
from prefnav.trajectory import TrajectorySet, synthetic_set

TOKEN = "test-token-123"


def make_session(
    run_dir: Path,
    trajset: TrajectorySet | None = None,
    *,
    n_queries: int = 4,
    weak: bool = False,
    n_samples: int = 200,
    seed: int = 0,
    stop_at: float | None = None,
    instructions_seen: bool = True,
    person_model: str = "fixed",
    check_every: int = 0,
    settle_signs: tuple[str, ...] | None = (),  # (): the target is the expected cosine alone
    belief: str = "nuts",
    ref_proposals: int = SessionConfig.ref_proposals,
) -> PreferenceSession:
    trajset = trajset if trajset is not None else synthetic_set(12, 6, np.random.default_rng(seed))
    cfg = SessionConfig(
        n_queries=n_queries,
        stop_at=stop_at,
        optimizer="mutual_information",
        belief=belief,
        batch_size=1,
        beta=1.0,
        weak=weak,
        n_samples=n_samples,
        seed=seed,
        person_model=person_model,
        check_every=check_every,
        settle_signs=settle_signs,
        ref_proposals=ref_proposals,
    )
    session = PreferenceSession.create(run_dir, trajset, cfg)
    if instructions_seen:  # the page's card shows before a study's first query; most tests start past it
        (Path(run_dir) / "page.json").write_text('{"instructions_seen": true}')
    return session


def path_set(n: int = 6, steps: int = 40, seed: int = 0) -> TrajectorySet:
    """States only (x, y, yaw, speed), no town: the page draws the bare path."""
    rng = np.random.default_rng(seed)
    states, offsets, goals = [], [0], []
    for _ in range(n):
        t = np.arange(steps) * 0.1
        yaw = 0.3 * np.sin(t + rng.uniform(0, 3))
        v = np.full(steps, rng.uniform(3, 12))
        x = np.cumsum(v * np.cos(yaw) * 0.1)
        y = np.cumsum(v * np.sin(yaw) * 0.1)
        states.append(np.stack([x, y, yaw, v * 3.6], 1))
        offsets.append(offsets[-1] + steps)
        goals.append([float(x[-1]) + 3.0, float(y[-1])])
    return TrajectorySet(
        phi=rng.standard_normal((n, 6)),
        offsets=np.asarray(offsets),
        states=np.concatenate(states).astype(np.float32),
        outcomes=("timeout",) * n,
        meta={"state_names": ["x_m", "y_m", "yaw_rad", "speed_kmh"], "goal_xy": goals},
    )


def speed_set(profiles: list[np.ndarray], dt: float = 0.1, seed: int = 0) -> TrajectorySet:
    """Straight drives with the given per-step speeds (m/s), no town: for the page's fast-forward."""
    rng = np.random.default_rng(seed)
    states, offsets = [], [0]
    for k, v in enumerate(profiles):
        v = np.asarray(v, dtype=np.float64)
        x = np.cumsum(v * dt)
        y = np.full(len(v), 5.0 * k)
        states.append(np.stack([x, y, np.zeros(len(v)), v * 3.6], 1))
        offsets.append(offsets[-1] + len(v))
    return TrajectorySet(
        phi=rng.standard_normal((len(profiles), 6)),
        offsets=np.asarray(offsets),
        states=np.concatenate(states).astype(np.float32),
        outcomes=("timeout",) * len(profiles),
        meta={"state_names": ["x_m", "y_m", "yaw_rad", "speed_kmh"], "dt_s": dt,
              "goal_xy": [[float(s[-1, 0]) + 3.0, float(s[-1, 1])] for s in states]},
    )
