"""The episode contract shared by TownEnv and CarlaEnv: counters, outcome, φ_t and reward, ego vector, start/goal.

φ_t is the driving feature set `FEATURE_NAMES`, named in every step's info (`info["rewards"]`, HighwayEnv's
convention, read by prefnav's reward wrapper and trajectory recorder like any env's named reward terms).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from operator import mul
from typing import Any, NamedTuple, Protocol

import gymnasium as gym
import numpy as np

from prefnav.features import (
    FEATURE_NAMES,
    HAND_DESIGNED_WEIGHTS,
    R_COLLISION,
    R_LONG_TIME,
    R_SUCCESS,
    R_TIMEOUT,
)
from prefnav.named_weights import align

EGO_NAMES: tuple[str, ...] = ("speed_kmh", "displacement_m", "accel_mps2", "dist_to_goal_m", "goal_cos",
                              "goal_sin", "prev_steer", "prev_throttle_brake")
OUTCOMES: tuple[str, ...] = ("", "success", "collision", "long_time", "timeout")
MPS_TO_KMH = 3.6


class EpisodeRules(Protocol):
    """The episode fields of TownConfig and CarlaConfig (same names, same meaning)."""

    max_steps: int
    timeout_steps: int
    timeout_speed_kmh: float
    success_radius_m: float
    v_low_kmh: float
    v_high_kmh: float


class EpisodeState(NamedTuple):
    """Per-episode bookkeeping; `dist_to_goal_m` is the distance after the last step (the next step's d(t−1))."""

    steps: int = 0
    slow_steps: int = 0  # consecutive steps below timeout_speed_kmh
    prev_action: tuple[float, float] = (0.0, 0.0)  # (steer, throttle_brake) of the last step, clipped
    accel_mps2: float = 0.0
    disp_m: float = 0.0
    dist_to_goal_m: float = 0.0
    done: bool = False


def reset_state(x_m: float, y_m: float, goal_xy: tuple[float, float]) -> EpisodeState:
    """The state right after a reset at (x_m, y_m): counters zero, distance to the goal."""
    return EpisodeState(dist_to_goal_m=math.hypot(goal_xy[0] - x_m, goal_xy[1] - y_m))


def reward_weights_tuple(reward_weights: np.ndarray | Mapping[str, float] | None
                         ) -> tuple[np.ndarray, tuple[float, ...]]:
    """Validated (copy of w as float64, w as Python floats for the per-step reward) in FEATURE_NAMES order.

    reward_weights: None → HAND_DESIGNED_WEIGHTS; a mapping name → weight (every feature named once); or numbers
    in FEATURE_NAMES order."""
    if isinstance(reward_weights, Mapping):
        w = align(list(reward_weights.values()), list(reward_weights), FEATURE_NAMES, what="reward_weights")
    else:
        w = HAND_DESIGNED_WEIGHTS if reward_weights is None else np.asarray(reward_weights, dtype=np.float64)
    if w.shape != (len(FEATURE_NAMES),) or not np.all(np.isfinite(w)):
        raise ValueError(f"reward_weights must be finite numbers for the features {list(FEATURE_NAMES)}, got {w}")
    return w.copy(), tuple(float(v) for v in w)


def linear_reward(w: tuple[float, ...], phi: tuple[float, ...]) -> float:
    """Σ_i w_i · φ_i over two equally long tuples (scalar Python: the env's hot path)."""
    return sum(map(mul, w, phi))


class Motion(NamedTuple):
    """The car's position and speed before and after one step."""

    x0_m: float
    y0_m: float
    v0_mps: float
    x1_m: float
    y1_m: float
    v1_mps: float


class StepResult(NamedTuple):
    """What one step gives: the new state, the outcome, the Gymnasium flags, φ_t (FEATURE_NAMES order), w · φ_t."""

    state: EpisodeState
    outcome: str
    terminated: bool
    truncated: bool
    phi: tuple[float, ...]
    reward: float


def clip_action(action: Any) -> tuple[float, float]:
    """(steer, throttle_brake) clipped to [-1, 1]; ValueError when not finite."""
    a0, a1 = float(action[0]), float(action[1])
    if not (math.isfinite(a0) and math.isfinite(a1)):
        raise ValueError(f"action must be finite, got {action}")
    return (-1.0 if a0 < -1.0 else (1.0 if a0 > 1.0 else a0)), (-1.0 if a1 < -1.0 else (1.0 if a1 > 1.0 else a1))


def seg_point_dist(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> float:
    """Distance from point p to the segment a-b."""
    dx, dy = bx - ax, by - ay
    n2 = dx * dx + dy * dy
    t = 0.0 if n2 < 1e-12 else min(max(((px - ax) * dx + (py - ay) * dy) / n2, 0.0), 1.0)
    return math.hypot(ax + t * dx - px, ay + t * dy - py)


def step_episode(state: EpisodeState, motion: Motion, action: tuple[float, float], goal_xy: tuple[float, float],
                 collided: bool, dt_s: float, rules: EpisodeRules, w: tuple[float, ...]) -> StepResult:
    """One step from (x0, y0, v0) to (x1, y1, v1) → StepResult (state, outcome, flags, φ_t, reward = w · φ_t).

    success: the segment (x0, y0)-(x1, y1) passes within success_radius_m of the goal. Outcome order: collision,
    success, timeout (slow_steps >= timeout_steps), long_time (steps >= max_steps); only that feature is set.
    Scalar Python, no arrays (the town env's hot path): φ_t is a tuple in FEATURE_NAMES order.
    """
    x0_m, y0_m, v0_mps, x1_m, y1_m, v1_mps = motion
    gx, gy = goal_xy
    prev_dist = state.dist_to_goal_m
    dist = math.hypot(gx - x1_m, gy - y1_m)
    steps = state.steps + 1
    speed_kmh = v1_mps * MPS_TO_KMH
    slow = state.slow_steps + 1 if speed_kmh < rules.timeout_speed_kmh else 0
    collision = bool(collided)
    success = not collision and seg_point_dist(x0_m, y0_m, x1_m, y1_m, gx, gy) < rules.success_radius_m
    timeout = not (collision or success) and slow >= rules.timeout_steps
    long_time = not (collision or success or timeout) and steps >= rules.max_steps
    outcome = ("collision" if collision else "success" if success else "timeout" if timeout
               else "long_time" if long_time else "")
    lo, hi = rules.v_low_kmh, rules.v_high_kmh
    phi = (R_SUCCESS * float(success), R_COLLISION * float(collision), R_LONG_TIME * float(long_time),
         R_TIMEOUT * float(timeout), prev_dist - dist,
         speed_kmh - lo if speed_kmh < lo else (hi - speed_kmh if speed_kmh > hi else 0.0))
    terminated = collision or success
    truncated = timeout or long_time
    new = EpisodeState(steps, slow, action, (v1_mps - v0_mps) / dt_s, math.hypot(x1_m - x0_m, y1_m - y0_m), dist,
                       terminated or truncated)
    return StepResult(new, outcome, terminated, truncated, phi, linear_reward(w, phi))


def episode_info(outcome: str, x_m: float, y_m: float, yaw_rad: float, speed_kmh: float, dist_to_goal_m: float,
                 start: int, goal: int, step: int, phi: tuple[float, ...] | None = None) -> dict[str, Any]:
    """The contract's `info`: on a step (phi given) the named φ_t (`features`, and the same dict as `rewards`) and
    phi (float64, FEATURE_NAMES order) come first."""
    info: dict[str, Any] = {"features": None, "rewards": None, "phi": phi, "outcome": outcome,
                            "pos_m": np.array([x_m, y_m]), "yaw_rad": yaw_rad, "speed_kmh": speed_kmh,
                            "dist_to_goal_m": dist_to_goal_m, "start": start, "goal": goal, "step": step}
    if phi is None:  # reset
        del info["features"], info["rewards"], info["phi"]
    else:  # features_dict(np.array(phi)), without going through numpy scalars
        info["features"] = info["rewards"] = dict(zip(FEATURE_NAMES, phi, strict=True))
        info["phi"] = np.array(phi)
    return info


def ego_vector(car_state: tuple[float, float, float, float], goal_xy: tuple[float, float], state: EpisodeState,
               low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """float32 ego vector in EGO_NAMES order, clipped to [low, high]; goal direction in the car frame."""
    x, y, yaw, v = car_state
    dx, dy = goal_xy[0] - x, goal_xy[1] - y
    d = state.dist_to_goal_m
    if d > 1e-9:
        c, s = math.cos(yaw), math.sin(yaw)
        gc, gs = (dx * c + dy * s) / d, (-dx * s + dy * c) / d
    else:
        gc, gs = 1.0, 0.0
    ego = np.array([v * MPS_TO_KMH, state.disp_m, state.accel_mps2, d, gc, gs, *state.prev_action], dtype=np.float32)
    np.minimum(np.maximum(ego, low, out=ego), high, out=ego)
    return ego


def env_spaces(camera_hw: tuple[int, int] | None, ego_low: np.ndarray,
               ego_high: np.ndarray) -> tuple[gym.spaces.Box, gym.spaces.Dict]:
    """(action space [steer, throttle_brake] in [-1, 1]^2, observation Dict(camera (when camera_hw), ego))."""
    spaces: dict[str, gym.Space] = {}
    if camera_hw is not None:
        spaces["camera"] = gym.spaces.Box(0, 255, shape=(*camera_hw, 3), dtype=np.uint8)
    spaces["ego"] = gym.spaces.Box(ego_low, ego_high, dtype=np.float32)
    return gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32), gym.spaces.Dict(spaces)


def pair_ok_matrix(xy: np.ndarray, min_dist_m: float) -> np.ndarray:
    """(n, n) bool: spawn points i, j (columns 0, 1 of xy) are at least min_dist_m (and 1e-6 m) apart."""
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    return d >= max(min_dist_m, 1e-6)


def parse_reset_options(options: Mapping[str, Any] | None, n: int | None = None) -> tuple[int | None, int | None]:
    """Reset options {"start", "goal"} → spawn indices or None; checks [0, n) when n is given, then start != goal."""
    opts = dict(options or {})
    unknown = set(opts) - {"start", "goal"}
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; known: ['goal', 'start']")
    start = None if opts.get("start") is None else int(opts["start"])
    goal = None if opts.get("goal") is None else int(opts["goal"])
    if n is not None:
        check_index_range(start, goal, n)
    if start is not None and start == goal:
        raise ValueError("start and goal must differ")
    return start, goal


def check_index_range(start: int | None, goal: int | None, n: int) -> None:
    for name, v in (("start", start), ("goal", goal)):
        if v is not None and not 0 <= v < n:
            raise ValueError(f"{name} index {v} out of range [0, {n})")


def draw_start_goal(rng: np.random.Generator, pair_ok: np.ndarray, start: int | None, goal: int | None,
                    min_dist_m: float, error: type[Exception] = ValueError) -> tuple[int, int]:
    """(start, goal) spawn indices: the given ones, else drawn from rng among the pairs that pair_ok allows."""
    if start is not None and goal is not None:
        return start, goal
    if start is None and goal is None:
        starts, goals = np.nonzero(pair_ok)
        if len(starts) == 0:
            raise error(f"no spawn pair is {min_dist_m} m apart on this map")
        k = int(rng.integers(len(starts)))
        return int(starts[k]), int(goals[k])
    fixed = start if start is not None else goal
    cands = np.flatnonzero(pair_ok[fixed] if start is not None else pair_ok[:, fixed])
    if len(cands) == 0:
        raise error(f"no spawn point is {min_dist_m} m from point {fixed}")
    other = int(cands[rng.integers(len(cands))])
    return (fixed, other) if start is not None else (other, fixed)
