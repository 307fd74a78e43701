"""`prefnav/Carla-v0`: the town env's observation/action/info contract on a CARLA 0.9.16 server (synchronous, 0.1 s)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from prefnav.features import HAND_DESIGNED_WEIGHTS, FeatureConfig, features_dict, step_features
from prefnav.sim.carla_session import (
    FIXED_DELTA_S,
    CarlaConnectionError,
    CarlaError,
    CarlaSensorError,
    CarlaSession,
    CarlaSpawnError,
    CarlaVersionError,
    SessionSpec,
)
from prefnav.sim.env import EGO_NAMES

__all__ = ["CarlaConfig", "CarlaEnv", "CarlaError", "CarlaConnectionError", "CarlaSensorError", "CarlaSpawnError",
           "CarlaVersionError", "ENV_ID", "register"]

ENV_ID = "prefnav/Carla-v0"
STALL_SPEED_KMH = 0.05
STALL_STEPS = 50


@dataclass(frozen=True)
class CarlaConfig:
    """Server, town, camera and episode settings of the CARLA backend."""

    host: str = "localhost"
    port: int = 2000
    timeout_s: float = 10.0
    town: str = "Town10HD_Opt"
    camera_hw: tuple[int, int] = (64, 64)
    fov_deg: float = 90.0
    max_steps: int = 1000
    success_radius_m: float = 0.5
    min_start_goal_dist_m: float = 20.0
    spawn_retries: int = 10
    vehicle_filter: str = "vehicle.tesla.model3"

    def __post_init__(self) -> None:
        object.__setattr__(self, "camera_hw", tuple(int(v) for v in self.camera_hw))
        if not self.host:
            raise ValueError("host must be non-empty")
        if not 0 < int(self.port) < 65536:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s}")
        if not self.town:
            raise ValueError("town must be non-empty")
        if len(self.camera_hw) != 2 or min(self.camera_hw) < 1:
            raise ValueError(f"camera_hw must be two positive ints, got {self.camera_hw}")
        if not 0 < self.fov_deg < 180:
            raise ValueError(f"fov_deg must be in (0, 180), got {self.fov_deg}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if not self.success_radius_m > 0:
            raise ValueError(f"success_radius_m must be > 0, got {self.success_radius_m}")
        if not self.min_start_goal_dist_m >= 0:
            raise ValueError(f"min_start_goal_dist_m must be >= 0, got {self.min_start_goal_dist_m}")
        if self.spawn_retries < 1:
            raise ValueError(f"spawn_retries must be >= 1, got {self.spawn_retries}")
        if not self.vehicle_filter.startswith("vehicle."):
            raise ValueError(f"vehicle_filter must match vehicle blueprints (vehicle.*), got {self.vehicle_filter!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CarlaConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown CarlaConfig keys {unknown}; known: {sorted(known)}")
        return cls(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["camera_hw"] = list(self.camera_hw)
        return d

    def session_spec(self) -> SessionSpec:
        return SessionSpec(host=self.host, port=int(self.port), timeout_s=float(self.timeout_s), town=self.town,
                           camera_hw=self.camera_hw, fov_deg=float(self.fov_deg),
                           vehicle_filter=self.vehicle_filter, spawn_retries=int(self.spawn_retries))


def _xy(loc: Any) -> np.ndarray:
    return np.array([loc.x, loc.y], dtype=np.float64)


def goal_direction(transform: Any, goal_xy: np.ndarray) -> tuple[float, float]:
    """(cos, sin) of the goal bearing in the car frame, positive sin = goal to the left (as in the town env).

    CARLA is left-handed (x forward, y right for yaw 0, yaw from +x towards +y), so left is −right.
    """
    d = goal_xy - _xy(transform.location)
    yaw = math.radians(transform.rotation.yaw)
    forward = d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
    right = -d[0] * math.sin(yaw) + d[1] * math.cos(yaw)
    norm = math.hypot(forward, right)
    if norm < 1e-9:
        return 1.0, 0.0
    return forward / norm, -right / norm


class CarlaEnv(gym.Env):
    """Drive from a random spawn point to another on a CARLA map with a forward RGB camera.

    Action [steer, throttle_brake] in [−1, 1]²; steer +1 turns fully left like the town env (CARLA's own steer
    sign is the opposite, so the env sends −steer); throttle_brake > 0 is throttle, < 0 brake.
    The env connects on the first reset and keeps the connection; any error in reset or step destroys its
    actors, restores the server's settings and drops the connection (the next reset reconnects).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / FIXED_DELTA_S))}

    def __init__(self, config: CarlaConfig | Mapping[str, Any] | None = None,
                 reward_weights: np.ndarray | None = None, render_mode: str | None = None, **overrides: Any):
        if config is None:
            config = CarlaConfig(**overrides)
        elif isinstance(config, Mapping):
            config = CarlaConfig.from_dict({**config, **overrides})
        elif overrides:
            config = CarlaConfig.from_dict({**config.to_dict(), **overrides})
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        w = HAND_DESIGNED_WEIGHTS if reward_weights is None else reward_weights
        self.reward_weights = np.asarray(w, dtype=np.float64)
        if self.reward_weights.shape != (6,):
            raise ValueError(f"reward_weights must have shape (6,), got {self.reward_weights.shape}")
        self.feature_config = FeatureConfig(success_radius_m=config.success_radius_m)
        h, w_px = config.camera_hw
        self.observation_space = spaces.Dict({
            "camera": spaces.Box(0, 255, shape=(h, w_px, 3), dtype=np.uint8),
            "ego": spaces.Box(-np.inf, np.inf, shape=(len(EGO_NAMES),), dtype=np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.session: CarlaSession | None = None
        self._camera = np.zeros((h, w_px, 3), dtype=np.uint8)
        self._done = True

    # --- episode ---------------------------------------------------------------------------------------------------

    def _ensure_session(self) -> CarlaSession:
        if self.session is None:
            session = CarlaSession(self.config.session_spec())
            session.connect()
            self.session = session
        return self.session

    def _fail(self) -> None:
        """Tear down after an error (actors, settings, connection); never raises."""
        if self.session is not None:
            self.session.close()
            self.session = None
        self._done = True

    def _choose_indices(self, points: list[Any], start: int | None, goal: int | None) -> tuple[int, int]:
        n = len(points)
        xy = np.array([[p.location.x, p.location.y] for p in points], dtype=np.float64)
        for name, i in (("start", start), ("goal", goal)):
            if i is not None and not 0 <= i < n:
                raise ValueError(f"options[{name!r}] = {i} is not a spawn point index in [0, {n})")
        if start is not None and goal is not None:
            if start == goal:
                raise ValueError(f"start and goal must differ, both are {start}")
            return start, goal
        rng = self.np_random
        if start is None:
            if goal is not None:
                far = np.linalg.norm(xy - xy[goal], axis=1) >= self.config.min_start_goal_dist_m
                far[goal] = False
                cands = np.flatnonzero(far)
            else:
                cands = np.arange(n)
            if cands.size == 0:
                raise CarlaSpawnError(f"no spawn point is {self.config.min_start_goal_dist_m} m from goal {goal}")
            start = int(rng.choice(cands))
        if goal is None:
            far = np.linalg.norm(xy - xy[start], axis=1) >= self.config.min_start_goal_dist_m
            far[start] = False
            cands = np.flatnonzero(far)
            if cands.size == 0:
                raise CarlaSpawnError(f"no spawn point is {self.config.min_start_goal_dist_m} m from start {start}")
            goal = int(rng.choice(cands))
        return start, goal

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"start", "goal"})
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; known: ['goal', 'start']")
        req_start = None if options.get("start") is None else int(options["start"])
        req_goal = None if options.get("goal") is None else int(options["goal"])
        try:
            session = self._ensure_session()
            session.destroy_actors()
            points = session.spawn_points
            self.start_index, self.goal_index = self._choose_indices(points, req_start, req_goal)
            explicit_start = req_start is not None

            def transform_at(attempt: int) -> Any:
                if attempt > 0 and not explicit_start:  # a blocked point: draw another pair
                    self.start_index, self.goal_index = self._choose_indices(points, None, req_goal)
                return points[self.start_index]

            frame = session.spawn_ego(transform_at)
            self.goal_xy = _xy(points[self.goal_index].location)
            self._camera = session.image_for(frame)
            transform, velocity, accel = session.ego_state()
        except BaseException:
            self._fail()
            raise
        self.frame = frame
        self.t = 0
        self._stall_steps = 0
        self._done = False
        self._pos_xy = _xy(transform.location)
        self._dist_m = float(np.linalg.norm(self.goal_xy - self._pos_xy))
        ego = self._ego(transform, velocity, accel, displacement_m=0.0)
        info = {"start": self.start_index, "goal": self.goal_index, "frame": frame,
                "dist_to_goal_m": self._dist_m, "pos_m": self._pos_info(), "outcome": None}
        return {"camera": self._camera, "ego": ego}, info

    def step(self, action):
        if self._done or self.session is None:
            raise RuntimeError("call reset() before step() (the episode is over or the env failed)")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        steer, throttle_brake = float(a[0]), float(a[1])
        session = self.session
        try:
            session.apply_control(steer=-steer, throttle=max(throttle_brake, 0.0), brake=max(-throttle_brake, 0.0))
            frame = session.tick()
            self._camera = session.image_for(frame)
            collisions = session.take_collisions(frame)
            transform, velocity, accel = session.ego_state()
        except BaseException:
            self._fail()
            raise
        self.frame = frame
        self.t += 1
        pos = _xy(transform.location)
        displacement_m = float(np.linalg.norm(pos - self._pos_xy))
        self._pos_xy = pos
        prev_dist_m, self._dist_m = self._dist_m, float(np.linalg.norm(self.goal_xy - pos))
        speed_kmh = 3.6 * float(velocity.length())
        self._stall_steps = self._stall_steps + 1 if speed_kmh < STALL_SPEED_KMH else 0
        success = self._dist_m < self.config.success_radius_m
        collision = bool(collisions) and not success
        terminated = success or collision
        long_time = not terminated and self.t >= self.config.max_steps
        timeout = not terminated and not long_time and self._stall_steps >= STALL_STEPS
        truncated = long_time or timeout
        phi = step_features(prev_dist_m=prev_dist_m, dist_m=self._dist_m, speed_kmh=speed_kmh, success=success,
                            collision=collision, long_time=long_time, timeout=timeout, config=self.feature_config)
        outcome = ("success" if success else "collision" if collision else "long_time" if long_time
                   else "timeout" if timeout else None)
        self._done = terminated or truncated
        info = {"phi": phi, "features": features_dict(phi), "outcome": outcome, "dist_to_goal_m": self._dist_m,
                "pos_m": self._pos_info(), "frame": frame, "t": self.t,
                "collision_with": [getattr(e.other_actor, "type_id", None) for e in collisions]}
        ego = self._ego(transform, velocity, accel, displacement_m=displacement_m)
        reward = float(self.reward_weights @ phi)
        return {"camera": self._camera, "ego": ego}, reward, terminated, truncated, info

    def _pos_info(self) -> np.ndarray:
        """(x, y) in a right-handed frame like the town env's: CARLA's x and −y."""
        return np.array([self._pos_xy[0], -self._pos_xy[1]], dtype=np.float64)

    def _ego(self, transform: Any, velocity: Any, accel: Any, displacement_m: float) -> np.ndarray:
        yaw = math.radians(transform.rotation.yaw)
        fwd = (math.cos(yaw), math.sin(yaw))
        goal_cos, goal_sin = goal_direction(transform, self.goal_xy)
        values = {
            "speed_kmh": 3.6 * float(velocity.length()),
            "displacement_m": displacement_m,
            "accel_mps2": float(accel.x * fwd[0] + accel.y * fwd[1]),
            "dist_to_goal_m": self._dist_m,
            "goal_cos": goal_cos,
            "goal_sin": goal_sin,
        }
        return np.array([values[n] for n in EGO_NAMES], dtype=np.float32)

    def render(self):
        if self.render_mode == "rgb_array":
            return self._camera.copy()
        return None

    def close(self) -> None:
        self._fail()
        super().close()


def register() -> None:
    """Register `prefnav/Carla-v0` with gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="prefnav.sim.carla_env:CarlaEnv")
