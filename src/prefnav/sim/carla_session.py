"""Connection, world settings, actors and sensor queues of one CARLA client (the `carla` module is imported lazily)."""

from __future__ import annotations

import contextlib
import queue
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

FIXED_DELTA_S = 0.1
CAMERA_LOCATION_M = (1.5, 0.0, 2.4)  # x forward, y right, z up, relative to the vehicle
INSTALL_HINT = "pip install -e '.[carla]' (needs the client matching the server, carla==0.9.16)"


class CarlaError(RuntimeError):
    """Base of the CARLA backend's errors."""


class CarlaConnectionError(CarlaError):
    """The server is unreachable, timed out or failed an RPC."""


class CarlaVersionError(CarlaError):
    """Client and server versions differ."""


class CarlaSpawnError(CarlaError):
    """The ego vehicle or its sensors could not be spawned."""


class CarlaSensorError(CarlaError):
    """A sensor produced no (or malformed) data for a frame."""


def import_carla() -> Any:
    try:
        import carla
    except ImportError as e:
        raise ImportError(f"the CARLA backend needs the `carla` client module: {INSTALL_HINT}") from e
    return carla


def is_timeout(error: BaseException) -> bool:
    """The client's message when the server does not answer (then further RPCs would only wait again)."""
    return re.search(r"time-?out", str(error), flags=re.IGNORECASE) is not None


def _version_key(version: str) -> str:
    m = re.match(r"\d+\.\d+\.\d+", version.strip())
    return m.group(0) if m else version.strip()


def versions_match(client_version: str, server_version: str) -> bool:
    """Compare the leading x.y.z (a server built from source may append a git suffix)."""
    return _version_key(client_version) == _version_key(server_version)


def bgra_to_rgb(raw_data: Any, height: int, width: int) -> np.ndarray:
    """CARLA's BGRA image buffer to a contiguous RGB uint8 (H, W, 3) array."""
    buf = np.frombuffer(raw_data, dtype=np.uint8)
    if buf.size != height * width * 4:
        raise CarlaSensorError(f"camera image has {buf.size} bytes, expected {height}x{width}x4")
    return np.ascontiguousarray(buf.reshape(height, width, 4)[:, :, 2::-1])


@dataclass(frozen=True)
class SessionSpec:
    """What a session needs from the env's configuration."""

    host: str
    port: int
    timeout_s: float
    town: str
    camera: bool
    camera_hw: tuple[int, int]
    fov_deg: float
    vehicle_filter: str
    spawn_retries: int


class CarlaSession:
    """One client: synchronous world, the ego vehicle with an RGB camera and a collision sensor.

    Every RPC runs under `translate_errors`, so RuntimeError from the client becomes CarlaConnectionError naming
    the server. `close` destroys the actors and restores the original world settings; it never raises.
    """

    def __init__(self, spec: SessionSpec) -> None:
        self.spec = spec
        self.carla = import_carla()
        self.client: Any = None
        self.world: Any = None
        self.original_settings: Any = None
        self.vehicle: Any = None
        self.camera: Any = None
        self.collision_sensor: Any = None
        self.spawn_points: list[Any] = []
        self.map: Any = None
        self._images: queue.Queue = queue.Queue()
        self._collisions: queue.Queue = queue.Queue()
        self._pending_images: dict[int, Any] = {}
        self._pending_collisions: list[Any] = []
        self._server_lost = False

    @property
    def address(self) -> str:
        return f"{self.spec.host}:{self.spec.port}"

    @contextlib.contextmanager
    def translate_errors(self, doing: str) -> Iterator[None]:
        try:
            yield
        except CarlaError:
            raise
        except RuntimeError as e:
            self._server_lost = self._server_lost or is_timeout(e)
            raise CarlaConnectionError(f"CARLA server at {self.address} failed while {doing}: {e}") from e

    # --- lifecycle -------------------------------------------------------------------------------------------------

    def connect(self) -> None:
        """Client, version check, town, synchronous settings; on any error closes what it opened and re-raises."""
        try:
            with self.translate_errors("connecting (is CarlaUE4 0.9.16 running there?)"):
                self.client = self.carla.Client(self.spec.host, self.spec.port)
                self.client.set_timeout(self.spec.timeout_s)
                client_version = self.client.get_client_version()
                server_version = self.client.get_server_version()
            if not versions_match(client_version, server_version):
                raise CarlaVersionError(
                    f"CARLA client {client_version} does not match server {server_version} at {self.address}; "
                    f"install the matching client (prefnav pins carla==0.9.16)")
            with self.translate_errors(f"loading {self.spec.town}"):
                self.world = self._world_with_town()
            with self.translate_errors("applying synchronous settings"):
                self.original_settings = self.world.get_settings()
                settings = self.world.get_settings()
                settings.synchronous_mode = True
                settings.fixed_delta_seconds = FIXED_DELTA_S
                self.world.apply_settings(settings)
                self.map = self.world.get_map()
                self.spawn_points = list(self.map.get_spawn_points())
            if len(self.spawn_points) < 2:
                raise CarlaSpawnError(f"map {self.spec.town} has {len(self.spawn_points)} spawn points, need 2")
        except BaseException:
            self.close()
            raise

    def _world_with_town(self) -> Any:
        world = self.client.get_world()
        if world.get_map().name.endswith(self.spec.town):
            return world
        available = self.client.get_available_maps()
        if not any(m.endswith(self.spec.town) for m in available):
            names = ", ".join(sorted(m.split("/")[-1] for m in available))
            raise CarlaError(f"town {self.spec.town!r} is not on the server at {self.address} (has: {names})")
        return self.client.load_world(self.spec.town)

    def close(self) -> None:
        """Destroy the actors, restore the settings; best effort, stops at the first RPC failure (server gone)."""
        self.destroy_actors()
        if self.world is not None and self.original_settings is not None and not self._server_lost:
            try:
                self.world.apply_settings(self.original_settings)
            except RuntimeError as e:
                self._server_lost = is_timeout(e)
        self.original_settings = None

    def destroy_actors(self) -> None:
        for name in ("camera", "collision_sensor", "vehicle"):
            actor = getattr(self, name)
            setattr(self, name, None)
            if actor is None or self._server_lost:
                continue
            try:
                if name != "vehicle":
                    actor.stop()
                actor.destroy()
            except RuntimeError as e:
                self._server_lost = is_timeout(e)
        self._drain_all()

    def _drain_all(self) -> None:
        for q in (self._images, self._collisions):
            while True:
                try:
                    q.get_nowait()
                except queue.Empty:
                    break
        self._pending_images.clear()
        self._pending_collisions.clear()

    # --- ego -------------------------------------------------------------------------------------------------------

    def spawn_ego(self, transform_at: Any) -> int:
        """Spawn the vehicle (retrying `transform_at(attempt)`), attach the sensors, tick once; returns the frame."""
        with self.translate_errors("spawning the ego vehicle"):
            lib = self.world.get_blueprint_library()
            candidates = sorted(lib.filter(self.spec.vehicle_filter), key=lambda bp: bp.id)
            if not candidates:
                raise CarlaSpawnError(f"no vehicle blueprint matches {self.spec.vehicle_filter!r}")
            vehicle_bp = candidates[0]
            if vehicle_bp.has_attribute("role_name"):
                vehicle_bp.set_attribute("role_name", "hero")
            tried = []
            for attempt in range(self.spec.spawn_retries):
                transform = transform_at(attempt)
                tried.append(transform)
                self.vehicle = self.world.try_spawn_actor(vehicle_bp, transform)
                if self.vehicle is not None:
                    break
                self.world.tick(self.spec.timeout_s)  # let whatever blocks the point move on
            if self.vehicle is None:
                raise CarlaSpawnError(f"could not spawn {vehicle_bp.id} after {self.spec.spawn_retries} tries "
                                      f"(spawn points blocked) on {self.address}")
            self._spawn_sensors(lib)
            frame = self.world.tick(self.spec.timeout_s)
        self.take_collisions(frame)  # contacts while settling on the road do not count
        return frame

    def _spawn_sensors(self, lib: Any) -> None:
        carla = self.carla
        h, w = self.spec.camera_hw
        cam_bp = lib.find("sensor.camera.rgb")
        cam_bp.set_attribute("image_size_x", str(w))
        cam_bp.set_attribute("image_size_y", str(h))
        cam_bp.set_attribute("fov", str(self.spec.fov_deg))
        if cam_bp.has_attribute("sensor_tick"):
            cam_bp.set_attribute("sensor_tick", "0.0")
        if self.spec.camera:
            x, y, z = CAMERA_LOCATION_M
            self.camera = self._spawn_sensor(cam_bp, carla.Transform(carla.Location(x=x, y=y, z=z)))
            self.camera.listen(self._images.put)
        col_bp = lib.find("sensor.other.collision")
        self.collision_sensor = self._spawn_sensor(col_bp, carla.Transform())
        self.collision_sensor.listen(self._collisions.put)

    def _spawn_sensor(self, bp: Any, transform: Any) -> Any:
        actor = self.world.try_spawn_actor(bp, transform, attach_to=self.vehicle)
        if actor is None:
            raise CarlaSpawnError(f"could not attach {bp.id} to the ego vehicle on {self.address}")
        return actor

    # --- stepping --------------------------------------------------------------------------------------------------

    def tick(self) -> int:
        with self.translate_errors("ticking the world"):
            return int(self.world.tick(self.spec.timeout_s))

    def apply_control(self, steer: float, throttle: float, brake: float) -> None:
        with self.translate_errors("applying the vehicle control"):
            self.vehicle.apply_control(self.carla.VehicleControl(throttle=throttle, steer=steer, brake=brake))

    def first_image(self, frame: int, tries: int = 3) -> tuple[int, np.ndarray]:
        """After spawning: the image of `frame`, ticking again (up to `tries` frames) if a fresh camera skips one."""
        for attempt in range(tries):
            try:
                return frame, self.image_for(frame, wait_s=min(self.spec.timeout_s, 2.0))
            except CarlaSensorError:
                if attempt == tries - 1:
                    raise
            frame = self.tick()
            self.take_collisions(frame)
        raise AssertionError("unreachable")

    def image_for(self, frame: int, wait_s: float | None = None) -> np.ndarray:
        """The camera image of exactly `frame` as RGB; older images are dropped, newer ones kept for later."""
        wait_s = self.spec.timeout_s if wait_s is None else wait_s
        deadline = time.monotonic() + wait_s
        while frame not in self._pending_images:
            remaining = deadline - time.monotonic()
            try:
                if remaining <= 0:
                    raise queue.Empty
                image = self._images.get(timeout=remaining)
            except queue.Empty:
                raise CarlaSensorError(f"no camera image for frame {frame} within {wait_s:g} s "
                                       f"from {self.address}") from None
            if image.frame >= frame:
                self._pending_images[image.frame] = image
        image = self._pending_images.pop(frame)
        for f in [f for f in self._pending_images if f < frame]:
            del self._pending_images[f]
        h, w = self.spec.camera_hw
        if (image.height, image.width) != (h, w):
            raise CarlaSensorError(f"camera image is {image.height}x{image.width}, expected {h}x{w}")
        return bgra_to_rgb(image.raw_data, h, w)

    def take_collisions(self, frame: int) -> list[Any]:
        """Collision events of frames up to `frame` (later ones are kept for their own frame)."""
        while True:
            try:
                self._pending_collisions.append(self._collisions.get_nowait())
            except queue.Empty:
                break
        now = [e for e in self._pending_collisions if e.frame <= frame]
        self._pending_collisions = [e for e in self._pending_collisions if e.frame > frame]
        return now

    def ego_state(self) -> tuple[Any, Any, Any]:
        """(transform, velocity, acceleration) of the ego vehicle at the last tick."""
        with self.translate_errors("reading the ego state"):
            v = self.vehicle
            return v.get_transform(), v.get_velocity(), v.get_acceleration()
