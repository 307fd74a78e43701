"""Gymnasium env `prefnav/Carla-v0`: the town env's contract (prefnav.sim.env) on a CARLA 0.9.16 server.

Observation, action, reward, info and outcome order are those of TownEnv. CARLA runs in synchronous mode with a
fixed 0.1 s step; start and goal are two of the map's spawn points. Positions and headings in `info` and the
ego vector are in the town env's right-handed frame: (x, −y) of CARLA's left-handed world, yaw_rad = −yaw.
"""

from __future__ import annotations

import math
import os
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from prefnav.config import resolve_config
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
from prefnav.sim.episode import (
    EGO_NAMES,
    MPS_TO_KMH,
    EpisodeState,
    Motion,
    check_index_range,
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

__all__ = ["CarlaConfig", "CarlaEnv", "CarlaError", "CarlaConnectionError", "CarlaSensorError", "CarlaSpawnError",
           "CarlaVersionError", "ENV_ID", "make_carla", "register"]

ENV_ID = "prefnav/Carla-v0"
ENV_VARS: tuple[tuple[str, str, Any], ...] = (("CARLA_HOST", "host", str), ("CARLA_PORT", "port", int),
                                              ("CARLA_TOWN", "town", str), ("CARLA_TIMEOUT_S", "timeout_s", float))
# Generous physical bounds (the ego vector is clipped to them); the goal direction and actions lie in [-1, 1].
_EGO_LOW = {"speed_kmh": 0.0, "displacement_m": 0.0, "accel_mps2": -100.0, "dist_to_goal_m": 0.0}
_EGO_HIGH = {"speed_kmh": 400.0, "displacement_m": 50.0, "accel_mps2": 100.0, "dist_to_goal_m": 20_000.0}


@dataclass(frozen=True)
class CarlaConfig(EpisodeConfig):
    """Server settings on top of the camera and episode fields both simulators share (EpisodeConfig)."""

    host: str = "localhost"
    port: int = 2000
    timeout_s: float = 10.0
    town: str = "Town10HD_Opt"
    spawn_retries: int = 10
    vehicle_filter: str = "vehicle.tesla.model3"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.host, str) or not self.host:
            raise ValueError(f"host must be a non-empty string, got {self.host!r}")
        if not isinstance(self.port, int | np.integer) or not 0 < int(self.port) < 65536:
            raise ValueError(f"port must be an int in 1..65535, got {self.port!r}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s}")
        if not isinstance(self.town, str) or not self.town:
            raise ValueError(f"town must be a non-empty string, got {self.town!r}")
        if self.spawn_retries < 1:
            raise ValueError(f"spawn_retries must be >= 1, got {self.spawn_retries}")
        if not isinstance(self.vehicle_filter, str) or not self.vehicle_filter.startswith("vehicle."):
            raise ValueError(f"vehicle_filter must match vehicle blueprints (vehicle.*), got {self.vehicle_filter!r}")

    def session_spec(self) -> SessionSpec:
        return SessionSpec(host=self.host, port=int(self.port), timeout_s=float(self.timeout_s), town=self.town,
                           camera=bool(self.camera), camera_hw=self.camera_hw, fov_deg=float(self.camera_fov_deg),
                           vehicle_filter=self.vehicle_filter, spawn_retries=int(self.spawn_retries))

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, **overrides: Any) -> CarlaConfig:
        """Defaults < CARLA_HOST, CARLA_PORT, CARLA_TOWN, CARLA_TIMEOUT_S < explicit overrides (e.g. CLI flags)."""
        environ = os.environ if environ is None else environ
        d: dict[str, Any] = {}
        for var, key, conv in ENV_VARS:
            if environ.get(var):
                try:
                    d[key] = conv(environ[var])
                except ValueError as e:
                    raise ValueError(f"{var}={environ[var]!r} is not a valid {key}") from e
        d.update({k: v for k, v in overrides.items() if v is not None})
        return cls.from_dict(d)


def pose_rh(transform: Any) -> tuple[float, float, float]:
    """CARLA transform → (x_m, y_m, yaw_rad) in the right-handed frame (y left, yaw counter-clockwise)."""
    loc = transform.location
    yaw_rad = -math.radians(transform.rotation.yaw)
    return float(loc.x), -float(loc.y), (yaw_rad + math.pi) % (2.0 * math.pi) - math.pi


class CarlaEnv(gym.Env):
    """Drive between two spawn points of a CARLA map; see the module docstring and prefnav.sim.env for the contract.

    steer +1 is a full left turn as in the town env (CARLA's steer sign is the opposite; the env sends −steer).
    The env connects on the first reset and keeps the connection. An error in reset or step destroys its actors,
    restores the server's world settings and drops the connection (the next reset reconnects).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / FIXED_DELTA_S))}

    def __init__(self, config: CarlaConfig | Mapping[str, Any] | None = None,
                 reward_weights: np.ndarray | None = None, render_mode: str | None = None, **overrides: Any):
        config = resolve_config(CarlaConfig, config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config, self.render_mode = config, render_mode
        self.reward_weights, self._w = reward_weights_tuple(reward_weights)
        self.ego_names = EGO_NAMES
        self._ego_low = np.array([_EGO_LOW.get(n, -1.0) for n in EGO_NAMES], dtype=np.float32)
        self._ego_high = np.array([_EGO_HIGH.get(n, 1.0) for n in EGO_NAMES], dtype=np.float32)
        self.action_space, self.observation_space = env_spaces(config.camera_hw if config.camera else None,
                                                               self._ego_low, self._ego_high)
        self.session: CarlaSession | None = None
        self._camera: np.ndarray | None = None
        self._state = (0.0, 0.0, 0.0, 0.0)
        self.start_index = self.goal_index = -1
        self.goal_xy = (0.0, 0.0)
        self.frame = -1
        self.path: list[tuple[float, float]] = []
        self.map_cache: dict[str, Any] = {}  # per-connection map data for policies (e.g. the road graph)
        self.dt_s = FIXED_DELTA_S
        self._episode = EpisodeState(done=True)

    @property
    def carla_map(self) -> Any:
        """The connected server's carla.Map (privileged state for query-generating policies)."""
        if self.session is None or self.session.map is None:
            raise RuntimeError("the env is not connected; call reset() first")
        return self.session.map

    @property
    def car_state(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, yaw_rad, speed_mps) of the vehicle's origin, right-handed frame."""
        return self._state

    # --- connection and spawning ----------------------------------------------------------------------------------

    def _ensure_session(self) -> CarlaSession:
        if self.session is None:
            session = CarlaSession(self.config.session_spec())
            session.connect()
            self.session = session
            self.map_cache = {}
            self._finalizer = weakref.finalize(self, session.close)  # restores the server if close() is forgotten
            xy = np.array([pose_rh(t)[:2] for t in session.spawn_points], dtype=np.float64)
            self._spawn_xy = xy
            self._pair_ok = pair_ok_matrix(xy, self.config.min_start_goal_dist_m)
        return self.session

    def _fail(self) -> None:
        """Tear down after an error or on close (actors, settings, connection); never raises."""
        if self.session is not None:
            self._finalizer()  # session.close(), at most once
            self.session = None
        self._episode = self._episode._replace(done=True)

    def _draw_pair(self, start: int | None, goal: int | None) -> tuple[int, int]:
        """(start, goal) spawn indices: the given ones, else drawn from np_random among pairs far enough apart."""
        return draw_start_goal(self.np_random, self._pair_ok, start, goal, self.config.min_start_goal_dist_m,
                               CarlaSpawnError)

    # --- gymnasium API --------------------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        req_start, req_goal = parse_reset_options(options)  # before connecting: a bad option leaves the server be
        try:
            session = self._ensure_session()
            check_index_range(req_start, req_goal, len(session.spawn_points))
            session.destroy_actors()
            self.start_index, self.goal_index = self._draw_pair(req_start, req_goal)

            def transform_at(attempt: int) -> Any:
                if attempt > 0 and req_start is None:  # that start was blocked: draw another pair
                    self.start_index, self.goal_index = self._draw_pair(None, req_goal)
                return session.spawn_points[self.start_index]

            frame = session.spawn_ego(transform_at)
            if self.config.camera:
                frame, self._camera = session.first_image(frame)
            transform, velocity, _ = session.ego_state()
        except ValueError:
            raise  # a bad option: nothing was spawned, the connection stays usable
        except BaseException:
            self._fail()
            raise
        self.frame = frame
        self.goal_xy = tuple(self._spawn_xy[self.goal_index])
        x, y, yaw = pose_rh(transform)
        self._state = (x, y, yaw, float(velocity.length()))
        self._episode = ep = reset_state(x, y, self.goal_xy)
        self.path = [(x, y)]
        info = episode_info("", x, y, yaw, self._state[3] * MPS_TO_KMH, ep.dist_to_goal_m, self.start_index,
                            self.goal_index, 0)
        return self._obs(), info

    def step(self, action):
        if self._episode.done or self.session is None:
            raise RuntimeError("step() called after the episode ended (or the env failed); call reset()")
        steer, tb = act = clip_action(action)
        session = self.session
        try:
            session.apply_control(steer=-steer, throttle=max(tb, 0.0), brake=max(-tb, 0.0))
            frame = session.tick()
            if self.config.camera:
                self._camera = session.image_for(frame)
            collisions = session.take_collisions(frame)
            transform, velocity, _ = session.ego_state()
        except BaseException:
            self._fail()
            raise
        self.frame = frame
        x, y, _, v = self._state
        nx, ny, nyaw = pose_rh(transform)
        nv = float(velocity.length())
        self._state = (nx, ny, nyaw, nv)
        self.path.append((nx, ny))
        self._episode, outcome, terminated, truncated, phi, reward = step_episode(
            self._episode, Motion(x, y, v, nx, ny, nv), act, self.goal_xy, bool(collisions), FIXED_DELTA_S, self.config,
            self._w)
        info = episode_info(outcome, nx, ny, nyaw, nv * MPS_TO_KMH, self._episode.dist_to_goal_m, self.start_index,
                            self.goal_index, self._episode.steps, phi)
        info["collision_with"] = [getattr(e.other_actor, "type_id", "") for e in collisions]
        return self._obs(), reward, terminated, truncated, info

    def _ego(self) -> np.ndarray:
        return ego_vector(self._state, self.goal_xy, self._episode, self._ego_low, self._ego_high)

    def _obs(self) -> dict[str, np.ndarray]:
        if not self.config.camera:
            return {"ego": self._ego()}
        return {"camera": self._camera, "ego": self._ego()}

    def render(self):
        if self.render_mode != "rgb_array" or self._camera is None:
            return None
        return self._camera.copy()

    def close(self) -> None:
        self._fail()
        super().close()


def make_carla(config: Mapping[str, Any], render_mode: str | None = None) -> CarlaEnv:
    """Env factory for prefnav.rl.envs (`factory="prefnav.sim.carla_env:make_carla"`): CarlaConfig keywords."""
    return CarlaEnv(CarlaConfig.from_dict(dict(config)), render_mode=render_mode)


# One world per server: a second env would share the training car's world (rl.envs.EnvConfig.one_world).
make_carla.one_world = True  # type: ignore[attr-defined]


def register() -> None:
    """Register `prefnav/Carla-v0` with gymnasium (idempotent; importing `carla` waits for the first reset)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="prefnav.sim.carla_env:CarlaEnv")
