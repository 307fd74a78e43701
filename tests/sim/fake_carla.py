"""An in-process stand-in for the `carla` 0.9.16 API subset that prefnav uses (install via sys.modules)."""

from __future__ import annotations

import bisect
import fnmatch
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

DEFAULT_MAPS = ("/Game/Carla/Maps/Town01", "/Game/Carla/Maps/Town02", "/Game/Carla/Maps/Town10HD_Opt")
TIMEOUT_MESSAGE = "time-out of 10000ms while waiting for the simulator, make sure the simulator is ready and connected"
WHEELBASE_M = 2.9
MAX_STEER_RAD = math.radians(35.0)
MAX_ACCEL_MPS2 = 4.0
MAX_BRAKE_MPS2 = 8.0


# --- geometry (CARLA: left-handed, x forward, y right, z up; angles in degrees, yaw from +x towards +y) -------------

class Vector3D:
    def __init__(self, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> None:
        self.x, self.y, self.z = float(x), float(y), float(z)

    def length(self) -> float:
        return math.sqrt(self.x * self.x + self.y * self.y + self.z * self.z)

    def __add__(self, other: Vector3D) -> Vector3D:
        return type(self)(self.x + other.x, self.y + other.y, self.z + other.z)

    def __sub__(self, other: Vector3D) -> Vector3D:
        return type(self)(self.x - other.x, self.y - other.y, self.z - other.z)

    def __mul__(self, k: float) -> Vector3D:
        return type(self)(self.x * k, self.y * k, self.z * k)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Vector3D) and (self.x, self.y, self.z) == (other.x, other.y, other.z)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(x={self.x:.6f}, y={self.y:.6f}, z={self.z:.6f})"


class Location(Vector3D):
    def distance(self, other: Location) -> float:
        return (self - other).length()


class Rotation:
    def __init__(self, pitch: float = 0.0, yaw: float = 0.0, roll: float = 0.0) -> None:
        self.pitch, self.yaw, self.roll = float(pitch), float(yaw), float(roll)

    def get_forward_vector(self) -> Vector3D:
        cp, sp = math.cos(math.radians(self.pitch)), math.sin(math.radians(self.pitch))
        cy, sy = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
        return Vector3D(cp * cy, cp * sy, sp)

    def get_right_vector(self) -> Vector3D:  # roll assumed 0 here
        cy, sy = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
        return Vector3D(-sy, cy, 0.0)


class Transform:
    def __init__(self, location: Location | None = None, rotation: Rotation | None = None) -> None:
        self.location = location if location is not None else Location()
        self.rotation = rotation if rotation is not None else Rotation()

    def get_forward_vector(self) -> Vector3D:
        return self.rotation.get_forward_vector()

    def get_right_vector(self) -> Vector3D:
        return self.rotation.get_right_vector()

    def transform(self, loc: Location) -> Location:
        """Local (x forward, y right) to world, yaw only (enough for rigid attachments here)."""
        f, r = self.get_forward_vector(), self.get_right_vector()
        return Location(self.location.x + f.x * loc.x + r.x * loc.y, self.location.y + f.y * loc.x + r.y * loc.y,
                        self.location.z + loc.z)

    def __repr__(self) -> str:
        return f"Transform({self.location!r}, yaw={self.rotation.yaw:.3f})"


# --- control, settings, sensor data ----------------------------------------------------------------------------------

class VehicleControl:
    def __init__(self, throttle: float = 0.0, steer: float = 0.0, brake: float = 0.0, hand_brake: bool = False,
                 reverse: bool = False, manual_gear_shift: bool = False, gear: int = 0) -> None:
        self.throttle, self.steer, self.brake = float(throttle), float(steer), float(brake)
        self.hand_brake, self.reverse, self.manual_gear_shift, self.gear = hand_brake, reverse, manual_gear_shift, gear


class WheelPhysicsControl:
    def __init__(self, max_steer_angle: float = 70.0, position: Vector3D | None = None) -> None:
        self.max_steer_angle = float(max_steer_angle)
        self.position = position if position is not None else Vector3D()


class VehiclePhysicsControl:
    def __init__(self, wheels: list[WheelPhysicsControl] | None = None, mass: float = 1845.0) -> None:
        self.wheels = list(wheels or [])
        self.mass = mass


class WorldSettings:
    def __init__(self, synchronous_mode: bool = False, no_rendering_mode: bool = False,
                 fixed_delta_seconds: float | None = None) -> None:
        self.synchronous_mode = synchronous_mode
        self.no_rendering_mode = no_rendering_mode
        self.fixed_delta_seconds = fixed_delta_seconds

    def _copy(self) -> WorldSettings:
        return WorldSettings(self.synchronous_mode, self.no_rendering_mode, self.fixed_delta_seconds)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, WorldSettings) and (
            (self.synchronous_mode, self.no_rendering_mode, self.fixed_delta_seconds)
            == (other.synchronous_mode, other.no_rendering_mode, other.fixed_delta_seconds))

    def __repr__(self) -> str:
        return (f"WorldSettings(synchronous_mode={self.synchronous_mode}, "
                f"fixed_delta_seconds={self.fixed_delta_seconds})")


class Image:
    def __init__(self, frame: int, timestamp: float, width: int, height: int, fov: float, raw_data: bytes) -> None:
        self.frame, self.timestamp, self.width, self.height, self.fov = frame, timestamp, width, height, fov
        self.raw_data = raw_data


class CollisionEvent:
    def __init__(self, frame: int, timestamp: float, actor: Actor, other_actor: Actor | None) -> None:
        self.frame, self.timestamp, self.actor, self.other_actor = frame, timestamp, actor, other_actor
        self.normal_impulse = Vector3D()


# --- blueprints ------------------------------------------------------------------------------------------------------

class ActorAttribute:
    def __init__(self, value: str) -> None:
        self._value = value

    def as_str(self) -> str:
        return self._value

    def as_int(self) -> int:
        return int(self._value)

    def as_float(self) -> float:
        return float(self._value)


class ActorBlueprint:
    def __init__(self, bp_id: str, attributes: dict[str, str]) -> None:
        self.id = bp_id
        self._attributes = dict(attributes)

    def has_attribute(self, key: str) -> bool:
        return key in self._attributes

    def get_attribute(self, key: str) -> ActorAttribute:
        if key not in self._attributes:
            raise IndexError(f"no such attribute {key!r}")
        return ActorAttribute(self._attributes[key])

    def set_attribute(self, key: str, value: str) -> None:
        if key not in self._attributes:
            raise IndexError(f"no such attribute {key!r}")
        if not isinstance(value, str):
            raise TypeError("attribute values are strings")
        self._attributes[key] = value

    def _copy(self) -> ActorBlueprint:
        return ActorBlueprint(self.id, self._attributes)


_CAMERA_ATTRS = {"image_size_x": "800", "image_size_y": "600", "fov": "90", "sensor_tick": "0.0"}
_BLUEPRINTS = (
    ActorBlueprint("vehicle.tesla.model3", {"role_name": "autopilot", "color": "0,0,0"}),
    ActorBlueprint("vehicle.lincoln.mkz_2020", {"role_name": "autopilot"}),
    ActorBlueprint("sensor.camera.rgb", _CAMERA_ATTRS),
    ActorBlueprint("sensor.other.collision", {"role_name": "front"}),
)


class BlueprintLibrary:
    def __init__(self, blueprints: list[ActorBlueprint]) -> None:
        self._bps = blueprints

    def filter(self, wildcard_pattern: str) -> BlueprintLibrary:
        return BlueprintLibrary([bp._copy() for bp in self._bps if fnmatch.fnmatch(bp.id, wildcard_pattern)])

    def find(self, bp_id: str) -> ActorBlueprint:
        for bp in self._bps:
            if bp.id == bp_id:
                return bp._copy()
        raise IndexError(f"blueprint {bp_id!r} not found")

    def __getitem__(self, i: int) -> ActorBlueprint:
        return self._bps[i]

    def __len__(self) -> int:
        return len(self._bps)

    def __iter__(self):
        return iter(self._bps)


# --- the server ------------------------------------------------------------------------------------------------------

class LaneType:
    """The subset of carla.LaneType used here (a flag enum in CARLA)."""

    NONE = 1
    Driving = 2
    Any = -2


class LaneChange:
    """carla.LaneChange: which way a lane change is allowed (flags, relative to the waypoint's direction)."""

    NONE = 0
    Right = 1
    Left = 2
    Both = 3


class LaneMarkingType:
    """The subset of carla.LaneMarkingType used here (CARLA's values)."""

    Other = 0
    Broken = 1
    Solid = 2
    SolidSolid = 3
    NONE = 10


class LaneMarkingColor:
    Standard = 0
    White = 0
    Yellow = 4


class LaneMarking:
    """carla.LaneMarking: type, colour, lane_change (whether it may be crossed) and width."""

    def __init__(self, type: int, color: int = LaneMarkingColor.Standard, lane_change: int = LaneChange.NONE,
                 width: float = 0.15) -> None:
        self.type, self.color, self.lane_change, self.width = type, color, lane_change, width


_CROSSABLE = {LaneMarkingType.Broken}


class _Lane:
    """One lane of one road (a single lane section) as a polyline in driving direction, CARLA coordinates."""

    def __init__(self, road_id: int, lane_id: int, pts: list[tuple[float, float]], junction_id: int = -1,
                 width_m: float = 3.5) -> None:
        self.road_id, self.lane_id, self.junction_id, self.width_m = road_id, lane_id, junction_id, width_m
        self.pts = pts
        self.cum = [0.0]
        for (ax, ay), (bx, by) in zip(pts, pts[1:], strict=False):
            self.cum.append(self.cum[-1] + math.hypot(bx - ax, by - ay))
        self.length = self.cum[-1]
        self.successors: list[_Lane] = []
        self.road: _Road | None = None  # None for a junction's connecting lane

    def pose(self, u: float) -> tuple[float, float, float]:
        """(x, y, yaw_deg) at driven distance u along the lane."""
        u = min(max(u, 0.0), self.length)
        k = max(0, min(bisect.bisect_right(self.cum, u) - 1, len(self.pts) - 2))
        (ax, ay), (bx, by) = self.pts[k], self.pts[k + 1]
        seg = self.cum[k + 1] - self.cum[k]
        t = 0.0 if seg <= 0 else (u - self.cum[k]) / seg
        return ax + t * (bx - ax), ay + t * (by - ay), math.degrees(math.atan2(by - ay, bx - ax))

    def s_of(self, u: float) -> float:
        """OpenDRIVE s: along the road's reference line, so it decreases while driving a positive (left) lane."""
        return self.length - u if self.lane_id > 0 else u


class _Road:
    """The lanes of one ordinary road by lane id (−1, −2, ... along the reference line, +1, +2, ... against it) and
    its centre-line marking; lanes of one road are parallel and equally long, so u ↔ s is shared."""

    def __init__(self, lanes: dict[int, _Lane], centre: int, solid_lines_m: float = 0.0) -> None:
        self.lanes, self.centre, self.n = lanes, centre, max(abs(i) for i in lanes)
        self.solid_lines_m = solid_lines_m
        for lane in lanes.values():
            lane.road = self

    def side(self, lane: _Lane, left: bool, u: float) -> tuple[LaneMarking, _Lane | None]:
        """The marking on a lane's left or right (in its driving direction) at driven distance u, and the lane
        beyond it, if any. Lanes of one direction are divided by a broken line, solid in the last solid_lines_m."""
        k, sign = abs(lane.lane_id), 1 if lane.lane_id > 0 else -1
        divider = LaneMarkingType.Solid if u > lane.length - self.solid_lines_m else LaneMarkingType.Broken
        if left:
            if k == 1:
                return _marking(self.centre), self.lanes.get(-lane.lane_id)
            return _marking(divider), self.lanes.get(sign * (k - 1))
        if k == self.n:
            return _marking(LaneMarkingType.Solid), None  # the road's edge (the fake has no shoulders)
        return _marking(divider), self.lanes.get(sign * (k + 1))


def _marking(kind: int) -> LaneMarking:
    color = LaneMarkingColor.Yellow if kind == LaneMarkingType.SolidSolid else LaneMarkingColor.Standard
    return LaneMarking(kind, color, LaneChange.Both if kind in _CROSSABLE else LaneChange.NONE)


class Waypoint:
    """A point on a lane centre (carla.Waypoint): road/section/lane ids, s, transform, next/previous."""

    def __init__(self, lane: _Lane, u: float) -> None:
        self._lane, self._u = lane, min(max(u, 0.0), lane.length)
        x, y, yaw = lane.pose(self._u)
        self.transform = Transform(Location(x, y, 0.0), Rotation(yaw=yaw))
        self.road_id, self.section_id, self.lane_id = lane.road_id, 0, lane.lane_id
        self.s = lane.s_of(self._u)
        self.junction_id = lane.junction_id
        self.is_junction = lane.junction_id >= 0
        self.lane_width = lane.width_m
        self.lane_type = LaneType.Driving
        self.id = hash((self.road_id, self.section_id, self.lane_id, round(self.s, 3))) & 0xFFFFFFFFFFFF
        if lane.road is None:  # junction lanes: no markings, no lane change
            self.left_lane_marking = self.right_lane_marking = LaneMarking(LaneMarkingType.NONE)
            self.lane_change = LaneChange.NONE
        else:
            self.left_lane_marking = lane.road.side(lane, True, self._u)[0]
            self.right_lane_marking = lane.road.side(lane, False, self._u)[0]
            self.lane_change = ((LaneChange.Left if self.left_lane_marking.lane_change else 0)
                                | (LaneChange.Right if self.right_lane_marking.lane_change else 0))

    def _beside(self, left: bool) -> Waypoint | None:
        if self._lane.road is None:
            return None
        nb = self._lane.road.side(self._lane, left, self._u)[1]
        if nb is None:
            return None
        same_way = (nb.lane_id > 0) == (self._lane.lane_id > 0)
        return Waypoint(nb, self._u if same_way else nb.length - self._u)  # the same s on the neighbour

    def get_left_lane(self) -> Waypoint | None:
        """The waypoint at the same s on the lane to the left (in this lane's direction; across the centre line,
        the opposite lane), or None if there is none. Like CARLA, it does not check `lane_change`."""
        return self._beside(left=True)

    def get_right_lane(self) -> Waypoint | None:
        return self._beside(left=False)

    def next(self, distance: float) -> list[Waypoint]:
        """Waypoints about `distance` ahead, one per branch; empty where the lane ends without a successor."""
        if not distance > 0:
            raise RuntimeError("distance must be positive")
        return _advance(self._lane, self._u + distance)

    def previous(self, distance: float) -> list[Waypoint]:
        if not distance > 0:
            raise RuntimeError("distance must be positive")
        return _retreat(self._lane, self._u - distance)

    def next_until_lane_end(self, distance: float) -> list[Waypoint]:
        out, u = [], self._u + distance
        while u < self._lane.length:
            out.append(Waypoint(self._lane, u))
            u += distance
        out.append(Waypoint(self._lane, self._lane.length))
        return out

    def __repr__(self) -> str:
        return f"Waypoint(road_id={self.road_id}, lane_id={self.lane_id}, s={self.s:.2f})"


def _advance(lane: _Lane, u: float, depth: int = 0) -> list[Waypoint]:
    if u <= lane.length or depth > 20:
        return [Waypoint(lane, u)]
    return [w for nxt in lane.successors for w in _advance(nxt, u - lane.length, depth + 1)]


def _retreat(lane: _Lane, u: float, depth: int = 0) -> list[Waypoint]:
    if u >= 0 or depth > 20:
        return [Waypoint(lane, u)]
    preds = [ln for ln in SERVER.road_map.lanes if lane in ln.successors]
    return [w for p in preds for w in _retreat(p, p.length + u, depth + 1)]


class RoadMap:
    """A grid town of roads with `lanes_per_side` lanes each way (right-hand traffic) meeting at junctions of
    connecting lanes (no U-turns).

    Junction nodes lie at (i, j)·block_m; each road runs between two neighbouring nodes, starting and ending
    junction_m from their centres. Lanes −1, −2, ... drive along the road's reference line, +1, +2, ... against it
    (as in OpenDRIVE), lane ±1 next to the centre line. Every connecting lane inside a junction is its own road with
    is_junction True. With several lanes a side, straight ahead and round a corner keep the lane; at a junction a
    left turn goes from and to the lane next to the centre line, a right turn from and to the outermost lane. Lanes
    of one direction are divided by broken lines (a lane change is allowed), solid over the last `solid_lines_m` before
    a junction (no lane change, as on real approaches), the road's edge is solid, and the centre line is
    `centre_marking` (carla.LaneMarkingType: SolidSolid, or Broken, which allows a change into the opposite lane).
    """

    def __init__(self, nx: int = 3, ny: int = 3, block_m: float = 60.0, junction_m: float = 10.0,
                 lane_width_m: float = 3.5, lanes_per_side: int = 1,
                 centre_marking: int = LaneMarkingType.SolidSolid, solid_lines_m: float = 0.0) -> None:
        self.lanes: list[_Lane] = []
        self.road_lanes: list[tuple[_Lane, ...]] = []
        self.lanes_per_side = lanes_per_side
        road_id = 0
        ends: dict[tuple[int, int], tuple[list[_Lane], list[_Lane]]] = {}  # node -> (lanes in, lanes out)
        for i in range(nx):
            for j in range(ny):
                for di, dj in ((1, 0), (0, 1)):
                    if i + di >= nx or j + dj >= ny:
                        continue
                    ux, uy = float(di), float(dj)
                    rx, ry = -uy, ux  # CARLA's right of the reference direction
                    ax, ay = i * block_m + junction_m * ux, j * block_m + junction_m * uy
                    bx, by = (i + di) * block_m - junction_m * ux, (j + dj) * block_m - junction_m * uy
                    by_id: dict[int, _Lane] = {}
                    for k in range(1, lanes_per_side + 1):
                        off = (k - 0.5) * lane_width_m
                        by_id[-k] = _Lane(road_id, -k, _line(ax + off * rx, ay + off * ry, bx + off * rx,
                                                             by + off * ry), width_m=lane_width_m)
                        by_id[k] = _Lane(road_id, k, _line(bx - off * rx, by - off * ry, ax - off * rx,
                                                           ay - off * ry), width_m=lane_width_m)
                    _Road(by_id, centre_marking, solid_lines_m)
                    road_id += 1
                    road = tuple(by_id[sign * k] for k in range(1, lanes_per_side + 1) for sign in (-1, 1))
                    self.lanes += list(road)
                    self.road_lanes.append(road)
                    for k in range(1, lanes_per_side + 1):
                        fwd, back = by_id[-k], by_id[k]
                        for node, lane_in, lane_out in (((i + di, j + dj), fwd, back), ((i, j), back, fwd)):
                            ins, outs = ends.setdefault(node, ([], []))
                            ins.append(lane_in)
                            outs.append(lane_out)
        for (i, j), (ins, outs) in sorted(ends.items()):
            junction_id = 1000 + i * ny + j
            corner = len({lane.road_id for lane in ins}) <= 2  # one way on: every lane turns, keeping its lane
            for lane_in in ins:
                for lane_out in outs:
                    if lane_out.road_id == lane_in.road_id or not _connects(lane_in, lane_out, lanes_per_side, corner):
                        continue  # no U-turns; turns only from and to their lanes
                    conn = _Lane(road_id, -1, _connector(lane_in, lane_out), junction_id=junction_id)
                    road_id += 1
                    conn.successors = [lane_out]
                    lane_in.successors.append(conn)
                    self.lanes.append(conn)

    def spawn_points(self) -> list[Transform]:
        """Mid-road on every lane, 0.6 m above the road (CARLA's spawn points are lifted the same way)."""
        out = []
        for road in self.road_lanes:
            for lane in road:
                x, y, yaw = lane.pose(lane.length / 2)
                out.append(Transform(Location(x, y, 0.6), Rotation(yaw=yaw)))
        return out

    def nearest(self, x: float, y: float) -> tuple[_Lane, float, float]:
        """(lane, u, distance) of the lane-centre point nearest to (x, y) (projected onto the polylines)."""
        best = (self.lanes[0], 0.0, math.inf)
        for lane in self.lanes:
            for k, ((ax, ay), (bx, by)) in enumerate(zip(lane.pts, lane.pts[1:], strict=False)):
                dx, dy = bx - ax, by - ay
                n2 = dx * dx + dy * dy
                t = 0.0 if n2 == 0 else min(max(((x - ax) * dx + (y - ay) * dy) / n2, 0.0), 1.0)
                d = math.hypot(ax + t * dx - x, ay + t * dy - y)
                if d < best[2] - 1e-9:
                    best = (lane, lane.cum[k] + t * (lane.cum[k + 1] - lane.cum[k]), d)
        return best


def _turn(lane_in: _Lane, lane_out: _Lane) -> float:
    """> 0 for a right turn from lane_in's end into lane_out (CARLA's y points right), < 0 left, 0 straight."""
    (ax, ay), (px, py) = lane_in.pts[-1], lane_in.pts[-2]
    (bx, by), (qx, qy) = lane_out.pts[0], lane_out.pts[1]
    return (ax - px) * (qy - by) - (ay - py) * (qx - bx)


def _connects(lane_in: _Lane, lane_out: _Lane, lanes_per_side: int, corner: bool) -> bool:
    """Straight on (or round a corner) keeps the lane; at a junction a left turn goes from and to the lanes next to
    the centre line, a right turn from and to the outermost lanes."""
    k_in, k_out = abs(lane_in.lane_id), abs(lane_out.lane_id)
    turn = _turn(lane_in, lane_out)
    if corner or abs(turn) < 1e-6:
        return k_in == k_out
    k = lanes_per_side if turn > 0 else 1
    return k_in == k_out == k


def _line(ax: float, ay: float, bx: float, by: float, step_m: float = 5.0) -> list[tuple[float, float]]:
    n = max(1, int(math.ceil(math.hypot(bx - ax, by - ay) / step_m)))
    return [(ax + (bx - ax) * k / n, ay + (by - ay) * k / n) for k in range(n + 1)]


def _connector(lane_in: _Lane, lane_out: _Lane, n: int = 24) -> list[tuple[float, float]]:
    """A straight line or a quadratic Bezier turn from lane_in's end to lane_out's start."""
    (ax, ay), (px, py) = lane_in.pts[-1], lane_in.pts[-2]
    (bx, by), (qx, qy) = lane_out.pts[0], lane_out.pts[1]
    dax, day = ax - px, ay - py
    dbx, dby = qx - bx, qy - by
    na, nb = math.hypot(dax, day), math.hypot(dbx, dby)
    dax, day, dbx, dby = dax / na, day / na, dbx / nb, dby / nb
    cross = dax * dby - day * dbx
    if abs(cross) < 1e-6:
        return _line(ax, ay, bx, by, step_m=1.0)
    t = ((bx - ax) * dby - (by - ay) * dbx) / cross  # a + t·da meets b + s·db
    cx, cy = ax + t * dax, ay + t * day
    return [((1 - k / n) ** 2 * ax + 2 * (1 - k / n) * (k / n) * cx + (k / n) ** 2 * bx,
             (1 - k / n) ** 2 * ay + 2 * (1 - k / n) * (k / n) * cy + (k / n) ** 2 * by) for k in range(n + 1)]


@dataclass
class FakeServer:
    """State of one simulator; tests configure and inspect it. Knobs: see the fields below."""

    host: str = "localhost"
    port: int = 2000
    version: str = "0.9.16"
    client_version: str = "0.9.16"
    map_name: str = "Carla/Maps/Town10HD_Opt"
    available_maps: tuple[str, ...] = DEFAULT_MAPS
    road_map: RoadMap = field(default_factory=lambda: RoadMap())
    spawn_points: list[Transform] | None = None  # None: two per road (one per lane, mid-road) of road_map
    # injections
    fail_spawns: int = 0                     # the next k try_spawn_actor calls for vehicles return None
    fail_sensor_spawn: bool = False          # spawn_actor for sensors raises RuntimeError
    collision_frames: set[int] = field(default_factory=set)   # emit a CollisionEvent in these frames
    drop_camera_frames: set[int] = field(default_factory=set)  # no image for these frames
    camera_latency_s: float = 0.0            # deliver images from a thread after this delay
    stale_image_first: bool = False          # resend the previous frame's image before the current one
    stamp_frame: bool = False                # write the frame id into pixel (0, 0) as R = frame % 256, G = frame // 256
    disconnect_after_ticks: int | None = None  # disconnect after this many more ticks
    # state
    connected: bool = True
    calls_while_down: int = 0                # RPCs attempted after disconnect (each would wait timeout_s for real)
    frame: int = 1000
    elapsed_s: float = 0.0
    world_id: int = 1
    settings: WorldSettings = field(default_factory=WorldSettings)
    actors: dict[int, Actor] = field(default_factory=dict)
    next_actor_id: int = 100
    settings_log: list[WorldSettings] = field(default_factory=list)
    load_log: list[str] = field(default_factory=list)
    destroyed_ids: list[int] = field(default_factory=list)
    threads: list[threading.Thread] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.spawn_points is None:
            self.spawn_points = self.road_map.spawn_points()

    def disconnect(self) -> None:
        self.connected = False

    def check(self) -> None:
        if not self.connected:
            self.calls_while_down += 1
            raise RuntimeError(f"{TIMEOUT_MESSAGE} to {self.host}:{self.port}")

    def alive_actors(self) -> list[Actor]:
        return [a for a in self.actors.values() if a.is_alive]

    def _spawn(self, blueprint: ActorBlueprint, transform: Transform, attach_to: Actor | None) -> Actor:
        cls = Vehicle if blueprint.id.startswith("vehicle.") else Sensor if blueprint.id.startswith("sensor.") \
            else Actor
        actor = cls(self, self.next_actor_id, blueprint, transform, attach_to)
        self.next_actor_id += 1
        self.actors[actor.id] = actor
        return actor

    def tick(self) -> int:
        self.check()
        dt = self.settings.fixed_delta_seconds or 0.05
        self.frame += 1
        self.elapsed_s += dt
        if self.settings.synchronous_mode:
            for a in self.alive_actors():
                if isinstance(a, Vehicle):
                    a._integrate(dt)
        for a in self.alive_actors():
            if isinstance(a, Sensor) and a._callback is not None:
                a._emit(self.frame)
        if self.disconnect_after_ticks is not None:
            self.disconnect_after_ticks -= 1
            if self.disconnect_after_ticks <= 0:
                self.disconnect()
        return self.frame

    def join_threads(self) -> None:
        for t in self.threads:
            t.join()
        self.threads.clear()


SERVER = FakeServer()


def reset_server(**kwargs: Any) -> FakeServer:
    """Start a fresh simulator state (tests call this through a fixture)."""
    global SERVER
    SERVER.join_threads()
    SERVER = FakeServer(**kwargs)
    return SERVER


class Actor:
    def __init__(self, server: FakeServer, actor_id: int, blueprint: ActorBlueprint, transform: Transform,
                 parent: Actor | None) -> None:
        self._server = server
        self.id = actor_id
        self.type_id = blueprint.id
        self.attributes = dict(blueprint._attributes)
        self.parent = parent
        self._local = transform
        self._transform = Transform(Location(transform.location.x, transform.location.y, transform.location.z),
                                    Rotation(transform.rotation.pitch, transform.rotation.yaw, transform.rotation.roll))
        self._velocity = Vector3D()
        self._acceleration = Vector3D()
        self.is_alive = True

    def get_transform(self) -> Transform:
        self._server.check()
        if self.parent is not None:
            p = self.parent.get_transform()
            return Transform(p.transform(self._local.location),
                             Rotation(self._local.rotation.pitch, p.rotation.yaw + self._local.rotation.yaw,
                                      self._local.rotation.roll))
        t = self._transform
        return Transform(Location(t.location.x, t.location.y, t.location.z),
                         Rotation(t.rotation.pitch, t.rotation.yaw, t.rotation.roll))

    def get_location(self) -> Location:
        return self.get_transform().location

    def get_velocity(self) -> Vector3D:
        self._server.check()
        return Vector3D(self._velocity.x, self._velocity.y, self._velocity.z)

    def get_acceleration(self) -> Vector3D:
        self._server.check()
        return Vector3D(self._acceleration.x, self._acceleration.y, self._acceleration.z)

    def destroy(self) -> bool:
        self._server.check()
        if not self.is_alive:
            return False
        self.is_alive = False
        self._server.destroyed_ids.append(self.id)
        return True


class Vehicle(Actor):
    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self._control = VehicleControl()
        self._speed_mps = 0.0
        self.controls: list[VehicleControl] = []

    def apply_control(self, control: VehicleControl) -> None:
        self._server.check()
        if not self.is_alive:
            raise RuntimeError(f"trying to operate on a destroyed actor; an actor's function was called, "
                               f"but the actor is already destroyed. (id {self.id})")
        if not (-1.0 <= control.steer <= 1.0 and 0.0 <= control.throttle <= 1.0 and 0.0 <= control.brake <= 1.0):
            raise ValueError("control out of range")  # real CARLA clamps; the fake is strict to catch env bugs
        self._control = control
        self.controls.append(control)

    def get_control(self) -> VehicleControl:
        return self._control

    def get_physics_control(self) -> VehiclePhysicsControl:
        """Four wheels (front ones steering MAX_STEER_RAD); positions in world centimetres as in CARLA 0.9."""
        self._server.check()
        t = self._transform
        wheels = []
        for fwd_m, steer in ((WHEELBASE_M / 2, math.degrees(MAX_STEER_RAD)), (-WHEELBASE_M / 2, 0.0)):
            for side_m in (-0.8, 0.8):
                loc = t.transform(Location(fwd_m, side_m, 0.3))
                wheels.append(WheelPhysicsControl(max_steer_angle=steer,
                                                  position=Vector3D(loc.x * 100, loc.y * 100, loc.z * 100)))
        return VehiclePhysicsControl(wheels=wheels)

    def _integrate(self, dt: float) -> None:
        """Kinematic bicycle; positive steer turns right (yaw increases) as in CARLA."""
        c = self._control
        accel = MAX_ACCEL_MPS2 * c.throttle - MAX_BRAKE_MPS2 * c.brake * (1.0 if self._speed_mps > 0 else 0.0)
        new_speed = max(self._speed_mps + accel * dt, 0.0)
        accel = (new_speed - self._speed_mps) / dt
        t = self._transform
        yaw_rad = math.radians(t.rotation.yaw)
        mean_speed = 0.5 * (self._speed_mps + new_speed)
        yaw_rad += mean_speed / WHEELBASE_M * math.tan(c.steer * MAX_STEER_RAD) * dt
        t.location.x += mean_speed * math.cos(yaw_rad) * dt
        t.location.y += mean_speed * math.sin(yaw_rad) * dt
        t.rotation.yaw = (math.degrees(yaw_rad) + 180.0) % 360.0 - 180.0
        fwd = t.get_forward_vector()
        self._speed_mps = new_speed
        self._velocity = fwd * new_speed
        self._acceleration = fwd * accel


class Sensor(Actor):
    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self._callback = None
        self._last_raw: tuple[int, bytes] | None = None

    def is_listening(self) -> bool:
        return self._callback is not None

    def listen(self, callback) -> None:
        self._server.check()
        self._callback = callback

    def stop(self) -> None:
        self._server.check()
        self._callback = None

    def destroy(self) -> bool:
        ok = super().destroy()
        self._callback = None
        return ok

    def _render(self, frame: int) -> bytes:
        """A BGRA image determined by the parent's pose (so that equal states give equal images)."""
        w, h = int(self.attributes["image_size_x"]), int(self.attributes["image_size_y"])
        t = self.get_transform()
        b = int(abs(t.location.x) * 7) % 256
        g = int(abs(t.location.y) * 7) % 256
        r = int((t.rotation.yaw + 360.0) * 3) % 256
        px = bytearray(bytes((b, g, r, 255)) * (w * h))
        # a left-right gradient in blue so that channel order and layout are testable
        for col in range(w):
            px[4 * col] = col % 256
        if self._server.stamp_frame:
            px[0:4] = bytes((0, (frame // 256) % 256, frame % 256, 255))
        return bytes(px)

    def _emit(self, frame: int) -> None:
        srv = self._server
        cb = self._callback
        if self.type_id == "sensor.other.collision":
            if frame in srv.collision_frames:
                cb(CollisionEvent(frame, srv.elapsed_s, self.parent, None))
            return
        if self.type_id != "sensor.camera.rgb" or frame in srv.drop_camera_frames:
            return
        w, h = int(self.attributes["image_size_x"]), int(self.attributes["image_size_y"])
        fov = float(self.attributes["fov"])
        images = []
        if srv.stale_image_first and self._last_raw is not None:
            images.append(Image(self._last_raw[0], srv.elapsed_s, w, h, fov, self._last_raw[1]))
        raw = self._render(frame)
        images.append(Image(frame, srv.elapsed_s, w, h, fov, raw))
        self._last_raw = (frame, raw)
        if srv.camera_latency_s > 0:
            def later() -> None:
                time.sleep(srv.camera_latency_s)
                for im in images:
                    cb(im)
            th = threading.Thread(target=later, daemon=True)
            srv.threads.append(th)
            th.start()
        else:
            for im in images:
                cb(im)


class ActorList(list):
    def filter(self, wildcard_pattern: str) -> ActorList:
        return ActorList(a for a in self if fnmatch.fnmatch(a.type_id, wildcard_pattern))


class Map:
    def __init__(self, server: FakeServer) -> None:
        self._server = server
        self.name = server.map_name

    def get_spawn_points(self) -> list[Transform]:
        self._server.check()
        return [Transform(Location(t.location.x, t.location.y, t.location.z),
                          Rotation(t.rotation.pitch, t.rotation.yaw, t.rotation.roll))
                for t in self._server.spawn_points]

    def get_topology(self) -> list[tuple[Waypoint, Waypoint]]:
        """(lane entry, successor lane entry) for every lane and successor, as carla.Map.get_topology."""
        self._server.check()
        out = []
        for lane in self._server.road_map.lanes:
            for nxt in lane.successors:
                out.append((Waypoint(lane, 0.0), Waypoint(nxt, 0.0)))
            if not lane.successors:
                out.append((Waypoint(lane, 0.0), Waypoint(lane, lane.length)))
        return out

    def get_waypoint(self, location: Location, project_to_road: bool = True,
                     lane_type: int = LaneType.Driving) -> Waypoint | None:
        """The nearest lane-centre waypoint; without projection None unless the location is on that lane."""
        self._server.check()
        lane, u, d = self._server.road_map.nearest(location.x, location.y)
        if not project_to_road and d > lane.width_m / 2:
            return None
        return Waypoint(lane, u)

    def generate_waypoints(self, distance: float) -> list[Waypoint]:
        self._server.check()
        return [w for lane in self._server.road_map.lanes for w in [Waypoint(lane, 0.0)]
                + lane_waypoints(lane, distance)]


def lane_waypoints(lane: _Lane, distance: float) -> list[Waypoint]:
    out, u = [], distance
    while u < lane.length:
        out.append(Waypoint(lane, u))
        u += distance
    return out


class WorldSnapshot:
    def __init__(self, frame: int, elapsed_s: float) -> None:
        self.frame = frame
        self.timestamp = elapsed_s


class World:
    def __init__(self, server: FakeServer) -> None:
        self._server = server
        self.id = server.world_id

    def _check(self) -> None:
        self._server.check()
        if self.id != self._server.world_id:
            raise RuntimeError("trying to access an episode that is no longer valid (a new map was loaded)")

    def get_settings(self) -> WorldSettings:
        self._check()
        return self._server.settings._copy()

    def apply_settings(self, settings: WorldSettings) -> int:
        self._check()
        self._server.settings = settings._copy()
        self._server.settings_log.append(settings._copy())
        return self._server.frame

    def tick(self, seconds: float = 10.0) -> int:
        self._check()
        return self._server.tick()

    def get_map(self) -> Map:
        self._check()
        return Map(self._server)

    def get_blueprint_library(self) -> BlueprintLibrary:
        self._check()
        return BlueprintLibrary([bp._copy() for bp in _BLUEPRINTS])

    def try_spawn_actor(self, blueprint: ActorBlueprint, transform: Transform, attach_to: Actor | None = None):
        self._check()
        if blueprint.id.startswith("sensor.") and self._server.fail_sensor_spawn:
            return None
        if blueprint.id.startswith("vehicle."):
            if self._server.fail_spawns > 0:
                self._server.fail_spawns -= 1
                return None
            for a in self._server.alive_actors():
                if isinstance(a, Vehicle) and a.get_location().distance(transform.location) < 2.5:
                    return None
        return self._server._spawn(blueprint, transform, attach_to)

    def spawn_actor(self, blueprint: ActorBlueprint, transform: Transform, attach_to: Actor | None = None,
                    attachment_type: Any = None) -> Actor:
        actor = self.try_spawn_actor(blueprint, transform, attach_to)
        if actor is None:
            raise RuntimeError("Spawn failed because of collision at spawn position")
        return actor

    def get_snapshot(self) -> WorldSnapshot:
        self._check()
        return WorldSnapshot(self._server.frame, self._server.elapsed_s)

    def get_actors(self, actor_ids: list[int] | None = None) -> ActorList:
        self._check()
        alive = self._server.alive_actors()
        return ActorList(a for a in alive if actor_ids is None or a.id in actor_ids)


class Client:
    def __init__(self, host: str, port: int, worker_threads: int = 0) -> None:
        self.host, self.port = host, port
        self.timeout_s = 5.0

    def _server(self) -> FakeServer:
        srv = SERVER
        if (self.host, self.port) != (srv.host, srv.port) or not srv.connected:
            srv.calls_while_down += 1
            raise RuntimeError(f"{TIMEOUT_MESSAGE} to {self.host}:{self.port}")
        return srv

    def set_timeout(self, seconds: float) -> None:
        self.timeout_s = float(seconds)

    def get_client_version(self) -> str:
        return SERVER.client_version

    def get_server_version(self) -> str:
        return self._server().version

    def get_world(self) -> World:
        return World(self._server())

    def get_available_maps(self) -> list[str]:
        return list(self._server().available_maps)

    def load_world(self, map_name: str, reset_settings: bool = True, map_layers: Any = None) -> World:
        srv = self._server()
        full = next((m for m in srv.available_maps if m == map_name or m.split("/")[-1] == map_name), None)
        if full is None:
            raise RuntimeError(f"map '{map_name}' not found")
        for a in srv.alive_actors():
            a.is_alive = False
        srv.map_name = full.removeprefix("/Game/")
        srv.world_id += 1
        srv.load_log.append(map_name)
        if reset_settings:
            srv.settings = WorldSettings()
        return World(srv)
