"""Gymnasium env `prefnav/Town-v0`: drive from a spawn point to a goal in the embedded town (DESIGN §4).

Observation: Dict(camera = H x W x 3 uint8 forward view (omitted when camera=False), ego = float32 EGO_NAMES).
Action: [steer, throttle_brake] in [-1, 1]^2. Reward: w · φ_t with φ_t the six named features.
Termination: success (the rear axle passes within success_radius_m of the goal during the step) or
collision (a footprint sample point off the drivable area). Truncation: long_time at max_steps, timeout after
timeout_steps consecutive steps below timeout_speed_kmh. When several fire on one step the outcome is the
first of collision, success, timeout, long_time, and only that feature is set.
info: features (named φ_t), phi ((6,) float64), outcome ("" | "success" | "collision" | "long_time" |
"timeout"), pos_m, yaw_rad, speed_kmh, dist_to_goal_m, start, goal, step.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from prefnav.features import (
    FEATURE_NAMES,
    HAND_DESIGNED_WEIGHTS,
    R_COLLISION,
    R_LONG_TIME,
    R_SUCCESS,
    R_TIMEOUT,
    FeatureConfig,
    features_dict,
)
from prefnav.sim.camera import CameraParams, ForwardCamera
from prefnav.sim.town import Town, TownSpec, build_town, footprint_blocked
from prefnav.sim.vehicle import DEFAULT_VEHICLE, VehicleParams, footprint_offsets, step_scalar

EGO_NAMES: tuple[str, ...] = ("speed_kmh", "displacement_m", "accel_mps2", "dist_to_goal_m", "goal_cos",
                              "goal_sin", "prev_steer", "prev_throttle_brake")
OUTCOMES: tuple[str, ...] = ("", "success", "collision", "long_time", "timeout")
MPS_TO_KMH = 3.6


@dataclass(frozen=True)
class TownConfig:
    """Configuration of one TownEnv (JSON-able through to_dict / from_dict)."""

    town_seed: int = 0
    camera: bool = True
    camera_hw: tuple[int, int] = (64, 64)
    camera_fov_deg: float = 90.0
    max_steps: int = 1000
    timeout_steps: int = 50
    timeout_speed_kmh: float = 0.05
    success_radius_m: float = 0.5
    min_start_goal_dist_m: float = 40.0
    v_low_kmh: float = 25.0
    v_high_kmh: float = 50.0
    blocks: tuple[int, int] = (4, 4)

    def __post_init__(self) -> None:
        hw = tuple(int(v) for v in self.camera_hw)
        object.__setattr__(self, "camera_hw", hw)
        object.__setattr__(self, "blocks", tuple(int(v) for v in self.blocks))
        if len(hw) != 2 or not all(16 <= v <= 640 for v in hw):
            raise ValueError(f"camera_hw must be (H, W) with 16 <= H, W <= 640, got {self.camera_hw}")
        if not isinstance(self.town_seed, int | np.integer) or self.town_seed < 0:
            raise ValueError(f"town_seed must be an int >= 0, got {self.town_seed!r}")
        if self.max_steps < 1 or self.timeout_steps < 1:
            raise ValueError(f"max_steps and timeout_steps must be >= 1, got {self.max_steps}, {self.timeout_steps}")
        if self.timeout_speed_kmh < 0:
            raise ValueError(f"timeout_speed_kmh must be >= 0, got {self.timeout_speed_kmh}")
        if self.min_start_goal_dist_m < 0:
            raise ValueError(f"min_start_goal_dist_m must be >= 0, got {self.min_start_goal_dist_m}")
        if len(self.blocks) != 2 or min(self.blocks) < 2 or max(self.blocks) > 12:
            raise ValueError(f"blocks must be (nx, ny) with 2 <= n <= 12, got {self.blocks}")
        FeatureConfig(self.success_radius_m, self.v_low_kmh, self.v_high_kmh)  # validates those three
        CameraParams(fov_deg=self.camera_fov_deg)

    @property
    def feature_config(self) -> FeatureConfig:
        return FeatureConfig(self.success_radius_m, self.v_low_kmh, self.v_high_kmh)

    @property
    def town_spec(self) -> TownSpec:
        return TownSpec(seed=int(self.town_seed), blocks_x=self.blocks[0], blocks_y=self.blocks[1])

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["camera_hw"] = list(self.camera_hw)
        d["blocks"] = list(self.blocks)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TownConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown TownConfig keys {unknown}; known: {sorted(known)}")
        return cls(**d)

    def replace(self, **changes: Any) -> TownConfig:
        return dataclasses.replace(self, **changes)


def _velocity(v: float, lo: float, hi: float) -> float:
    return v - lo if v < lo else (hi - v if v > hi else 0.0)


def _seg_point_dist(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> float:
    dx, dy = bx - ax, by - ay
    n2 = dx * dx + dy * dy
    t = 0.0 if n2 < 1e-12 else min(max(((px - ax) * dx + (py - ay) * dy) / n2, 0.0), 1.0)
    return math.hypot(ax + t * dx - px, ay + t * dy - py)


class TownEnv(gym.Env):
    """The embedded town as a Gymnasium env; see the module docstring for the contract."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: TownConfig | dict | None = None, reward_weights: np.ndarray | None = None,
                 render_mode: str | None = None, vehicle: VehicleParams = DEFAULT_VEHICLE, **overrides: Any):
        if config is None:
            config = TownConfig(**overrides)
        elif isinstance(config, dict):
            config = TownConfig.from_dict({**config, **overrides})
        elif overrides:
            config = config.replace(**overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config, self.vehicle, self.render_mode = config, vehicle, render_mode
        w = HAND_DESIGNED_WEIGHTS if reward_weights is None else np.asarray(reward_weights, dtype=np.float64)
        if w.shape != (len(FEATURE_NAMES),) or not np.all(np.isfinite(w)):
            raise ValueError(f"reward_weights must be {len(FEATURE_NAMES)} finite numbers, got {w}")
        self.reward_weights = w.copy()
        self._w = tuple(float(v) for v in w)
        self.town: Town = build_town(config.town_spec)
        self._footprint = footprint_offsets(vehicle)
        self.camera = ForwardCamera(self.town, config.camera_hw, CameraParams(fov_deg=config.camera_fov_deg)) \
            if config.camera else None

        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        diag = float(math.hypot(*self.town.extent_m))
        vmax = vehicle.max_speed_mps
        self._ego_low = np.array([0.0, 0.0, -vehicle.max_brake_mps2 - 1.0, 0.0, -1.0, -1.0, -1.0, -1.0],
                                 dtype=np.float32)
        self._ego_high = np.array([vmax * MPS_TO_KMH + 1.0, vmax * vehicle.dt_s + 1.0,
                                   vehicle.max_accel_mps2 + 1.0, diag + 1.0, 1.0, 1.0, 1.0, 1.0], dtype=np.float32)
        spaces: dict[str, gym.Space] = {}
        if config.camera:
            spaces["camera"] = gym.spaces.Box(0, 255, shape=(*config.camera_hw, 3), dtype=np.uint8)
        spaces["ego"] = gym.spaces.Box(self._ego_low, self._ego_high, dtype=np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

        spawn = self.town.spawn
        d = np.hypot(spawn[:, None, 0] - spawn[None, :, 0], spawn[:, None, 1] - spawn[None, :, 1])
        self._pair_ok = d >= max(config.min_start_goal_dist_m, 1e-6)
        if not self._pair_ok.any():
            raise ValueError(f"no spawn pair is {config.min_start_goal_dist_m} m apart in this town")
        self._state = (0.0, 0.0, 0.0, 0.0)
        self.start_index = self.goal_index = -1
        self.goal_xy = (0.0, 0.0)
        self.path: list[tuple[float, float]] = []
        self._reset_counters()

    # ------------------------------------------------------------------ privileged state (policies, renderers)
    @property
    def car_state(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, yaw_rad, speed_mps) of the rear axle."""
        return self._state

    def _reset_counters(self) -> None:
        self._steps = 0
        self._slow = 0
        self._prev_action = (0.0, 0.0)
        self._accel = 0.0
        self._disp = 0.0
        self._done = False

    def _draw_pair(self, options: dict | None) -> tuple[int, int]:
        n = self.town.n_spawn
        opts = dict(options or {})
        unknown = set(opts) - {"start", "goal"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; known: ['goal', 'start']")
        start, goal = opts.get("start"), opts.get("goal")
        for name, v in (("start", start), ("goal", goal)):
            if v is not None and not 0 <= int(v) < n:
                raise ValueError(f"{name} index {v} out of range [0, {n})")
        if start is not None and goal is not None:
            if int(start) == int(goal):
                raise ValueError("start and goal must differ")
            return int(start), int(goal)
        if start is None and goal is None:
            starts, goals = np.nonzero(self._pair_ok)
            k = int(self.np_random.integers(len(starts)))
            return int(starts[k]), int(goals[k])
        if start is not None:
            cands = np.flatnonzero(self._pair_ok[int(start)])
            fixed, free_is_goal = int(start), True
        else:
            cands = np.flatnonzero(self._pair_ok[:, int(goal)])
            fixed, free_is_goal = int(goal), False
        if len(cands) == 0:
            raise ValueError(f"no spawn point is {self.config.min_start_goal_dist_m} m from point {fixed}")
        other = int(cands[self.np_random.integers(len(cands))])
        return (fixed, other) if free_is_goal else (other, fixed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.start_index, self.goal_index = self._draw_pair(options)
        sx, sy, syaw = (float(v) for v in self.town.spawn[self.start_index])
        gx, gy, _ = (float(v) for v in self.town.spawn[self.goal_index])
        self._state = (sx, sy, syaw, 0.0)
        self.goal_xy = (gx, gy)
        self._dist = math.hypot(gx - sx, gy - sy)
        self._reset_counters()
        self.path = [(sx, sy)]
        info = {"outcome": "", "pos_m": np.array([sx, sy]), "yaw_rad": syaw, "speed_kmh": 0.0,
                "dist_to_goal_m": self._dist, "start": self.start_index, "goal": self.goal_index, "step": 0}
        return self._obs(), info

    def _ego(self) -> np.ndarray:
        x, y, yaw, v = self._state
        dx, dy = self.goal_xy[0] - x, self.goal_xy[1] - y
        d = self._dist
        if d > 1e-9:
            c, s = math.cos(yaw), math.sin(yaw)
            gc, gs = (dx * c + dy * s) / d, (-dx * s + dy * c) / d
        else:
            gc, gs = 1.0, 0.0
        ego = np.array([v * MPS_TO_KMH, self._disp, self._accel, d, gc, gs, *self._prev_action], dtype=np.float32)
        np.minimum(np.maximum(ego, self._ego_low, out=ego), self._ego_high, out=ego)
        return ego

    def _obs(self) -> dict[str, np.ndarray]:
        if self.camera is None:
            return {"ego": self._ego()}
        x, y, yaw, _ = self._state
        return {"camera": self.camera.render(x, y, yaw), "ego": self._ego()}

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a0, a1 = float(action[0]), float(action[1])
        if not (math.isfinite(a0) and math.isfinite(a1)):
            raise ValueError(f"action must be finite, got {action}")
        steer = -1.0 if a0 < -1.0 else (1.0 if a0 > 1.0 else a0)
        tb = -1.0 if a1 < -1.0 else (1.0 if a1 > 1.0 else a1)
        x, y, yaw, v = self._state
        cfg = self.config
        nx, ny, nyaw, nv = step_scalar(x, y, yaw, v, steer, tb, self.vehicle)
        self._state = (nx, ny, nyaw, nv)
        self._disp = math.hypot(nx - x, ny - y)
        self._accel = (nv - v) / self.vehicle.dt_s
        self._prev_action = (steer, tb)
        gx, gy = self.goal_xy
        prev_dist = self._dist
        dist = math.hypot(gx - nx, gy - ny)
        self._dist = dist
        self._steps += 1
        speed_kmh = nv * MPS_TO_KMH
        self._slow = self._slow + 1 if speed_kmh < cfg.timeout_speed_kmh else 0
        self.path.append((nx, ny))

        collision = footprint_blocked(self.town.blocked, self.town.mpp, nx, ny, nyaw, self._footprint)
        success = not collision and _seg_point_dist(x, y, nx, ny, gx, gy) < cfg.success_radius_m
        timeout = not (collision or success) and self._slow >= cfg.timeout_steps
        long_time = not (collision or success or timeout) and self._steps >= cfg.max_steps
        outcome = ("collision" if collision else "success" if success else "timeout" if timeout
                   else "long_time" if long_time else "")
        phi = np.array([R_SUCCESS * float(success), R_COLLISION * float(collision), R_LONG_TIME * float(long_time),
                        R_TIMEOUT * float(timeout), prev_dist - dist,
                        _velocity(speed_kmh, cfg.v_low_kmh, cfg.v_high_kmh)])
        w = self._w
        reward = (w[0] * phi[0] + w[1] * phi[1] + w[2] * phi[2] + w[3] * phi[3] + w[4] * phi[4] + w[5] * phi[5])
        terminated = collision or success
        truncated = timeout or long_time
        self._done = terminated or truncated
        info = {"features": features_dict(phi), "phi": phi, "outcome": outcome, "pos_m": np.array([nx, ny]),
                "yaw_rad": nyaw, "speed_kmh": speed_kmh, "dist_to_goal_m": dist, "start": self.start_index,
                "goal": self.goal_index, "step": self._steps}
        return self._obs(), float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from prefnav.sim.render import topdown_image

        return topdown_image(self.town, path=np.array(self.path), car_state=self._state,
                             start=self.town.spawn[self.start_index] if self.start_index >= 0 else None,
                             goal=self.goal_xy if self.goal_index >= 0 else None)
