"""Helpers for the UI tests: small trajectory sets (driven in the town, or states only) and real sessions."""

from __future__ import annotations

import math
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
) -> PreferenceSession:
    trajset = trajset if trajset is not None else synthetic_set(12, 6, np.random.default_rng(seed))
    cfg = SessionConfig(
        n_queries=n_queries,
        optimizer="mutual_information",
        belief="nuts",
        batch_size=1,
        beta=1.0,
        weak=weak,
        n_samples=n_samples,
        seed=seed,
    )
    return PreferenceSession.create(run_dir, trajset, cfg)


def _controller(style: int, env, rng: np.random.Generator) -> np.ndarray:
    x, y, yaw, v = env.car_state
    gx, gy = env.goal_xy
    err = (math.atan2(gy - y, gx - x) - yaw + math.pi) % (2 * math.pi) - math.pi
    if style == 0:  # head for the goal
        return np.array([np.clip(2.0 * err, -1, 1), 0.5 if v < 8 else 0.0])
    if style == 1:  # wander
        return np.array([rng.uniform(-0.6, 0.6), rng.uniform(0.0, 0.8)])
    if style == 2:  # slow and careful toward the goal
        return np.array([np.clip(2.0 * err, -1, 1), 0.3 if v < 3 else -0.1])
    return np.array([0.0, -1.0])  # stand still (timeout)


def town_set(n: int = 8, max_steps: int = 150, seed: int = 0) -> TrajectorySet:
    """n trajectories of four driving styles in a seeded town; states are the poses before each action."""
    from prefnav.sim.env import TownConfig, TownEnv
    from prefnav.sim.vehicle import STATE_NAMES

    cfg = TownConfig(camera=False, max_steps=max_steps, min_start_goal_dist_m=30.0)
    env = TownEnv(cfg)
    rng = np.random.default_rng(seed)
    states, actions, step_phi, offsets, outcomes, kinds, starts, goals = [], [], [], [0], [], [], [], []
    names = ("modular", "random_uniform", "cautious", "stopped")
    for i in range(n):
        env.reset(seed=seed + i)
        style = i % 4
        starts.append(int(env.start_index))
        goals.append(int(env.goal_index))
        outcome = ""
        while True:
            a = _controller(style, env, rng)
            states.append(env.car_state)
            _, _, term, trunc, info = env.step(a)
            actions.append(a)
            step_phi.append(info["phi"])
            if term or trunc:
                outcome = info["outcome"]
                break
        offsets.append(len(states))
        outcomes.append(outcome)
        kinds.append(names[style])
    step_phi_arr = np.asarray(step_phi, np.float64)
    phi = np.stack([step_phi_arr[offsets[k] : offsets[k + 1]].sum(0) for k in range(n)])
    return TrajectorySet(
        phi=phi,
        kinds=tuple(kinds),
        outcomes=tuple(outcomes),
        offsets=np.asarray(offsets),
        states=np.asarray(states, np.float32),
        actions=np.asarray(actions, np.float32),
        step_phi=step_phi_arr,
        meta={
            "source": "ui-test",
            "town": cfg.to_dict(),
            "starts": starts,
            "goals": goals,
            "state_names": list(STATE_NAMES),
            "dt": 0.1,
        },
    )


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
        states.append(np.stack([x, y, yaw, v], 1))
        offsets.append(offsets[-1] + steps)
        goals.append([float(x[-1]) + 3.0, float(y[-1])])
    return TrajectorySet(
        phi=rng.standard_normal((n, 6)),
        offsets=np.asarray(offsets),
        states=np.concatenate(states).astype(np.float32),
        outcomes=("timeout",) * n,
        meta={"state_names": ["x_m", "y_m", "yaw_rad", "speed_mps"], "goals": goals},
    )
