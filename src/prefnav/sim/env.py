"""Gymnasium env `prefnav/Town-v0`: drive from a spawn point to a goal in the embedded town.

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

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from prefnav.config import resolve_config
from prefnav.sim.camera import CameraParams, ForwardCamera
from prefnav.sim.episode import (
    EGO_NAMES,
    MPS_TO_KMH,
    OUTCOMES,
    EpisodeState,
    Motion,
    clip_action,
    draw_start_goal,
    ego_vector,
    env_spaces,
    episode_info,
    pair_ok_matrix,
    parse_reset_options,
    reset_state,
    reward_weights_tuple,
    step_episode,
)
from prefnav.sim.episode_config import EpisodeConfig
from prefnav.sim.render import topdown_image
from prefnav.sim.town import Town, TownSpec, build_town, footprint_blocked
from prefnav.sim.vehicle import DEFAULT_VEHICLE, VehicleParams, footprint_offsets, step_scalar

__all__ = ["EGO_NAMES", "MPS_TO_KMH", "OUTCOMES", "TownConfig", "TownEnv"]


@dataclass(frozen=True)
class TownConfig(EpisodeConfig):
    """Configuration of one TownEnv: the shared camera and episode fields (EpisodeConfig), the town's seed and
    size in blocks. JSON-able through to_dict / from_dict (a flat dict)."""

    town_seed: int = 0
    blocks: tuple[int, int] = (4, 4)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "blocks", tuple(int(v) for v in self.blocks))
        if not isinstance(self.town_seed, int | np.integer) or self.town_seed < 0:
            raise ValueError(f"town_seed must be an int >= 0, got {self.town_seed!r}")
        if len(self.blocks) != 2 or min(self.blocks) < 2 or max(self.blocks) > 12:
            raise ValueError(f"blocks must be (nx, ny) with 2 <= n <= 12, got {self.blocks}")

    @property
    def town_spec(self) -> TownSpec:
        return TownSpec(seed=int(self.town_seed), blocks_x=self.blocks[0], blocks_y=self.blocks[1])


class TownEnv(gym.Env):
    """The embedded town as a Gymnasium env; see the module docstring for the contract."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    ego_names: tuple[str, ...] = EGO_NAMES  # the names of the ego vector (Town10HDEnv inherits them)
    config_class: type[EpisodeConfig] = TownConfig  # a subclass with another town names its config and make_town

    def __init__(self, config: TownConfig | dict | None = None, reward_weights: np.ndarray | None = None,
                 render_mode: str | None = None, vehicle: VehicleParams = DEFAULT_VEHICLE, **overrides: Any):
        config = resolve_config(self.config_class, config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config, self.vehicle, self.render_mode = config, vehicle, render_mode
        self.reward_weights, self._w = reward_weights_tuple(reward_weights)
        self.town: Town = self.make_town(config)
        self._footprint = footprint_offsets(vehicle)
        self.camera = ForwardCamera(self.town, config.camera_hw, CameraParams(fov_deg=config.camera_fov_deg)) \
            if config.camera else None

        diag = float(math.hypot(*self.town.extent_m))
        vmax = vehicle.max_speed_mps
        self._ego_low = np.array([0.0, 0.0, -vehicle.max_brake_mps2 - 1.0, 0.0, -1.0, -1.0, -1.0, -1.0],
                                 dtype=np.float32)
        self._ego_high = np.array([vmax * MPS_TO_KMH + 1.0, vmax * vehicle.dt_s + 1.0,
                                   vehicle.max_accel_mps2 + 1.0, diag + 1.0, 1.0, 1.0, 1.0, 1.0], dtype=np.float32)
        self.action_space, self.observation_space = env_spaces(config.camera_hw if config.camera else None,
                                                               self._ego_low, self._ego_high)
        self._pair_ok = pair_ok_matrix(self.town.spawn, config.min_start_goal_dist_m)
        if not self._pair_ok.any():
            raise ValueError(f"no spawn pair is {config.min_start_goal_dist_m} m apart in this town")
        self._state = (0.0, 0.0, 0.0, 0.0)
        self.start_index = self.goal_index = -1
        self.goal_xy = (0.0, 0.0)
        self.path: list[tuple[float, float]] = []
        self._episode = EpisodeState(done=True)  # step() before reset() is refused

    def make_town(self, config) -> Town:
        """The town this env drives in (the procedural town of config.town_spec; Town10HDEnv: the packaged map)."""
        return build_town(config.town_spec)

    @property
    def dt_s(self) -> float:
        """Seconds per step."""
        return self.vehicle.dt_s

    # ------------------------------------------------------------------ privileged state (policies, renderers)
    @property
    def car_state(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, yaw_rad, speed_mps) of the rear axle."""
        return self._state

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        start, goal = parse_reset_options(options, self.town.n_spawn)
        self.start_index, self.goal_index = draw_start_goal(self.np_random, self._pair_ok, start, goal,
                                                            self.config.min_start_goal_dist_m)
        sx, sy, syaw = (float(v) for v in self.town.spawn[self.start_index])
        gx, gy, _ = (float(v) for v in self.town.spawn[self.goal_index])
        self._state = (sx, sy, syaw, 0.0)
        self.goal_xy = (gx, gy)
        self._episode = ep = reset_state(sx, sy, self.goal_xy)
        self.path = [(sx, sy)]
        return self._obs(), episode_info("", sx, sy, syaw, 0.0, ep.dist_to_goal_m, self.start_index, self.goal_index, 0)

    def _ego(self) -> np.ndarray:
        return ego_vector(self._state, self.goal_xy, self._episode, self._ego_low, self._ego_high)

    def _obs(self) -> dict[str, np.ndarray]:
        if self.camera is None:
            return {"ego": self._ego()}
        x, y, yaw, _ = self._state
        return {"camera": self.camera.render(x, y, yaw), "ego": self._ego()}

    def step(self, action):
        if self._episode.done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        steer, tb = act = clip_action(action)
        x, y, yaw, v = self._state
        nx, ny, nyaw, nv = self._state = step_scalar(x, y, yaw, v, steer, tb, self.vehicle)
        self.path.append((nx, ny))
        collision = footprint_blocked(self.town.blocked, self.town.mpp, nx, ny, nyaw, self._footprint)
        self._episode, outcome, terminated, truncated, phi, reward = step_episode(
            self._episode, Motion(x, y, v, nx, ny, nv), act, self.goal_xy, collision, self.vehicle.dt_s, self.config,
            self._w)
        info = episode_info(outcome, nx, ny, nyaw, nv * MPS_TO_KMH, self._episode.dist_to_goal_m, self.start_index,
                            self.goal_index, self._episode.steps, phi)
        return self._obs(), reward, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return topdown_image(self.town, path=np.array(self.path), car_state=self._state,
                             start=self.town.spawn[self.start_index] if self.start_index >= 0 else None,
                             goal=self.goal_xy if self.goal_index >= 0 else None)
