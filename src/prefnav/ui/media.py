"""Per-trajectory media for the page, cached on disk: the drive's track and the camera frames as a sprite sheet.

Each manifest holds
- `track`: the pose at each step (or at >= 10 Hz of simulated time): t_s, x_m, y_m, yaw_rad, speed_kmh arrays; the
  page draws the top-down view from it every animation frame (zoomed to the query's two drives), over the town's
  background (`MediaCache.town_info` / `town_file`) or a plain ground;
- `start_m`, `goal_m` ([x, y] or None), `bounds_m` ([x0, y0, x1, y1] of the path, start and goal) and `ending`
  ({kind: the outcome, t_s, x_m, y_m, yaw_rad}: where and why the drive ends);
- `views`: sprite sheets, `camera` (the forward camera) when the set names a town; `topdown` only when there is
  no track (a custom renderer);
- `crawl_s`, the simulated-second intervals where the drive crawls (querying.human_time): the page fast-forwards
  while every drive of a query crawls or has ended, as the time model assumes."""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from prefnav import set_meta
from prefnav.fsio import atomic_write_bytes
from prefnav.querying.human_time import TimeModel, crawl_intervals_s, crawl_masks
from prefnav.trajectory import TrajectorySet
from prefnav.ui import summary

log = logging.getLogger(__name__)

MEDIA_VERSION = 6  # 4: crawl_s (and the crawl speed it was cut at); 5: track, start/goal, bounds, ending;
# 6: the fingerprint is the drive's own (a pool that grows keeps the media of its earlier drives)
MAX_FRAMES = 120  # camera frames per drive: a 1000-step drive plays at 1.2 frames per simulated second
TOPDOWN_MAX_FRAMES = 60  # the top-down view changes slowly and its sheet is the big one to decode
SPRITE_COLS = 10
PATH_VIEW_PX = 240
TRACK_DT_S = 0.1  # the track keeps every step, or every k-th step where steps are shorter than this
TOWN_MIN_PX_PER_M = 4.0  # the town background's resolution (the town raster's own when finer)
WARM_ALL_MAX = 200  # a pool of more drives renders ahead only the drives of its pending queries (MediaCache.warm)

# (topdown_frames, camera_frames) of trajectory i, each (T, H, W, 3) uint8 or None; None: nothing to show.
Renderer = Callable[[TrajectorySet, int], tuple[np.ndarray | None, np.ndarray | None] | None]


def frame_indices(n_steps: int, max_frames: int | None = None) -> np.ndarray:
    """Evenly spaced step indices, first and last included, at most max_frames (MAX_FRAMES) of them."""
    max_frames = MAX_FRAMES if max_frames is None else max_frames
    if n_steps <= 0:
        return np.zeros(0, dtype=np.int64)
    if n_steps <= max_frames:
        return np.arange(n_steps)
    return np.unique(np.round(np.linspace(0, n_steps - 1, max_frames)).astype(np.int64))

def sprite_sheet(frames: np.ndarray, cols: int = SPRITE_COLS) -> tuple[np.ndarray, int]:
    """Tile (n, h, w, 3) frames row-major into one image; returns (image, cols)."""
    n, h, w = frames.shape[:3]
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    sheet = np.zeros((rows * h, cols * w, 3), dtype=np.uint8)
    for k in range(n):
        r, c = divmod(k, cols)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = frames[k, :, :, :3]
    return sheet, cols


def encode(image: np.ndarray, fmt: str) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    img = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    if fmt == "jpeg":
        img.save(buf, format="JPEG", quality=85)
    else:
        img.save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def _as_frames(frames: Any) -> np.ndarray | None:
    if frames is None:
        return None
    arr = np.asarray(frames)
    if arr.ndim == 3:  # grey frames
        arr = np.repeat(arr[..., None], 3, axis=-1)
    if arr.ndim != 4 or arr.shape[0] == 0:
        return None
    if arr.dtype != np.uint8:
        arr = np.clip(arr * (255.0 if arr.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    return arr


# ----------------------------------------------------------------------------- tracks
class Track(NamedTuple):
    """The poses of one drive: at t_s simulated seconds from its start, (x, y) metres, heading, speed."""

    t_s: np.ndarray  # (n,)
    xy: np.ndarray  # (n, 2)
    yaw: np.ndarray  # (n,) radians, unwrapped (linear interpolation turns the short way)
    speed_kmh: np.ndarray | None  # (n,) or None where unknown

    def to_json(self, max_dt_s: float = TRACK_DT_S) -> dict[str, list[float]]:
        """Arrays for the manifest, every step or every k-th one (>= 1 / max_dt_s poses per simulated second)."""
        n = len(self.t_s)
        dt = float(np.median(np.diff(self.t_s))) if n > 1 else max_dt_s
        stride = max(1, int(math.floor(max_dt_s / dt + 1e-9))) if dt > 0 else 1
        idx = np.arange(0, n, stride)
        if n and idx[-1] != n - 1:
            idx = np.append(idx, n - 1)
        out = {
            "t_s": _rounded(self.t_s[idx], 3),
            "x_m": _rounded(self.xy[idx, 0], 2),
            "y_m": _rounded(self.xy[idx, 1], 2),
            "yaw_rad": _rounded(self.yaw[idx], 3),
        }
        if self.speed_kmh is not None:
            out["speed_kmh"] = _rounded(self.speed_kmh[idx], 1)
        return out


def _rounded(a: np.ndarray, digits: int) -> list[float]:
    return [round(float(v), digits) for v in np.asarray(a, dtype=np.float64)]


def heading_from_motion(xy: np.ndarray, yaw0: float = 0.0, min_step_m: float = 1e-3) -> np.ndarray:
    """Heading (rad, unwrapped) toward the next position; held while standing still; yaw0 before any motion."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    if n == 0:
        return np.zeros(0)
    d = np.diff(xy, axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) > min_step_m
    yaw = np.full(n, np.nan)
    yaw[:-1][moving] = np.arctan2(d[moving, 1], d[moving, 0])
    known = np.flatnonzero(~np.isnan(yaw))
    if known.size == 0:
        return np.full(n, float(yaw0))
    # hold the last heading forward, and the first one backward (a drive that starts standing still)
    k = np.maximum.accumulate(np.where(~np.isnan(yaw), np.arange(n), -1))
    yaw = np.where(k >= 0, yaw[np.maximum(k, 0)], yaw[known[0]])
    return np.unwrap(yaw)


def track_from_states(ts: TrajectorySet, i: int) -> Track | None:
    """Trajectory i's track from its stored states (x, y columns; yaw, else heading from the motion)."""
    jx, jy = summary.column(ts, summary.X_M), summary.column(ts, summary.Y_M)
    if ts.states is None or ts.offsets is None or jx is None or jy is None or ts.length(i) == 0:
        return None
    st = np.asarray(ts.states[ts.steps(i)], dtype=np.float64)
    xy = st[:, [jx, jy]]
    jyaw = summary.column(ts, summary.YAW_RAD)
    yaw = np.unwrap(st[:, jyaw]) if jyaw is not None else heading_from_motion(xy)
    v = summary.speed_kmh(ts, i)
    t = np.arange(len(xy)) * summary.step_dt(ts)  # step k covers [k dt, (k + 1) dt), as the crawl intervals
    return Track(t, xy, yaw, None if v is None else np.asarray(v, dtype=np.float64))


# ----------------------------------------------------------------------------- renderers
TOPDOWN_PX = 280
CAMERA_HW = (128, 128)


def _point(ts: TrajectorySet, i: int, name: str) -> Any:
    """Start or goal of trajectory i as the set declares it: a spawn index (an embedded town's set), else its
    `start_xy` / `goal_xy` (x, y), else None."""
    seq = ts.meta.get(name)
    if ts.meta.get("source") in set_meta.TOWN_SOURCES and isinstance(seq, list) and i < len(seq):
        return int(seq[i])
    return set_meta.point(ts.meta, f"{name}_xy", i)


class TownScene:
    """The embedded town a trajectory set was driven in (when its meta holds the town config)."""

    def __init__(self, cfg: Any, town: Any, source: str = "town"):
        self.cfg, self.town, self.source = cfg, town, source
        self._camera = None

    @classmethod
    def from_set(cls, ts: TrajectorySet) -> TownScene | None:
        """The embedded town the set names (source town / town10hd and its town_config), else None."""
        source = ts.meta.get("source")
        if source not in set_meta.TOWN_SOURCES or not isinstance(ts.meta.get("town_config"), dict):
            return None
        try:
            from prefnav.sim import towns  # cv2 (the sim extra): the page draws paths without it
        except ImportError:  # the sim extra is not installed: draw paths only
            return None
        cfg = towns.town_config(source, ts.meta["town_config"])
        return cls(cfg, towns.load_town(source, cfg), source)

    def xy(self, point: Any) -> tuple[float, float] | None:
        if (
            isinstance(point, int | np.integer)
            and not isinstance(point, bool)
            and 0 <= point < len(self.town.spawn)
        ):
            return float(self.town.spawn[point][0]), float(self.town.spawn[point][1])
        return None if point is None else (float(point[0]), float(point[1]))

    def camera(self) -> Any:
        if self._camera is None:
            from prefnav.sim.camera import CameraParams, ForwardCamera  # cv2 (the sim extra): paths without it

            self._camera = ForwardCamera(self.town, CAMERA_HW, CameraParams(fov_deg=self.cfg.camera_fov_deg))
        return self._camera

    # ------------------------------------------------------------ the town's top-down background
    @property
    def px_per_m(self) -> float:
        return max(1.0, math.ceil(TOWN_MIN_PX_PER_M * self.town.mpp)) / self.town.mpp

    def background_shape(self) -> tuple[int, int]:
        """(height_px, width_px) of background()."""
        f = int(round(self.px_per_m * self.town.mpp))
        return self.town.color.shape[0] * f, self.town.color.shape[1] * f

    def background(self) -> np.ndarray:
        """The town's top-down colour map, y up (row 0 is the town's top edge), at px_per_m pixels per metre."""
        img = np.ascontiguousarray(self.town.color[::-1, :, :3])
        f = int(round(self.px_per_m * self.town.mpp))
        return np.repeat(np.repeat(img, f, axis=0), f, axis=1) if f > 1 else img

    def key(self) -> str:
        """Names the background: the same town spec and resolution give the same key."""
        spec = getattr(self.cfg, "town_spec", None)
        return hashlib.sha1(f"{self.source}|{spec!r}|{self.px_per_m}|{self.town.color.shape}".encode()).hexdigest()[:12]

    # ------------------------------------------------------------ frames
    def frames_from_track(self, track: Track, start: Any, goal: Any, topdown: bool = True
                          ) -> tuple[np.ndarray | None, np.ndarray]:
        """Camera frames at sampled poses of the track and, if topdown, the whole-town top-down frames."""
        from prefnav.sim import render  # cv2 (the sim extra): the page draws paths without it

        xy, yaw = track.xy, track.yaw
        start = self.xy(start) or (float(xy[0, 0]), float(xy[0, 1]))
        goal = self.xy(goal)
        cam = self.camera()
        if topdown:
            base, scale = render.base_image(self.town, TOPDOWN_PX)
        top, front = [], []
        for k in frame_indices(len(xy)):
            if topdown:
                img = base.copy()
                render.draw_path(img, self.town, scale, xy[: k + 1], thickness=3)
                render.draw_marker(img, self.town, scale, start, render.START_COLOR, radius_px=7)
                if goal is not None:
                    render.draw_marker(img, self.town, scale, goal, render.GOAL_COLOR, radius_px=7)
                render.draw_car(img, self.town, scale, (xy[k, 0], xy[k, 1], yaw[k]))
                render.draw_marker(img, self.town, scale, xy[k], render.CAR_COLOR, radius_px=9)  # find the car
                top.append(img)
            front.append(cam.render(float(xy[k, 0]), float(xy[k, 1]), float(yaw[k])).copy())
        return (np.stack(top) if topdown else None), np.stack(front)

    def resimulate(self, ts: TrajectorySet, i: int) -> Track | None:
        """Trajectory i's track re-simulated from its start/goal spawn indices and actions (deterministic
        dynamics: the stored drive exactly); pose 0 is the start, pose k + 1 follows action k."""
        from prefnav.sim.replay import replay_poses  # cv2 (the sim extra): the page draws paths without it
        from prefnav.sim.towns import make_town_env  # cv2 (the sim extra): the page draws paths without it

        start, goal = _point(ts, i, "start"), _point(ts, i, "goal")
        if (
            ts.actions is None
            or ts.offsets is None
            or not isinstance(start, int)
            or not isinstance(goal, int)
        ):
            return None
        env = make_town_env(self.source, self.cfg.replace(camera=False))
        try:
            p = replay_poses(env, start, goal, ts.actions[ts.steps(i)])
        finally:
            env.close()
        return Track(np.arange(len(p)) * summary.step_dt(ts), p[:, :2], np.unwrap(p[:, 2]), p[:, 3] * 3.6)


def path_frames(ts: TrajectorySet, i: int, px: int = PATH_VIEW_PX) -> tuple[np.ndarray, None] | None:
    """Top-down frames from the stored states when there is no town: path so far, car, start, goal."""
    track = track_from_states(ts, i)
    if track is None:
        return None
    from PIL import Image, ImageDraw

    xy = track.xy
    has_yaw = summary.column(ts, summary.YAW_RAD) is not None  # else a dot: no heading to draw
    start = summary.start_xy(ts, i) or (float(xy[0, 0]), float(xy[0, 1]))
    goal = summary.goal_xy(ts, i)
    pts = np.vstack([xy, [start]] + ([[goal]] if goal else []))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(max(hi - lo)) * 1.2 + 10.0
    centre = (lo + hi) / 2

    def to_px(p: np.ndarray) -> np.ndarray:
        q = (np.asarray(p, dtype=np.float64) - centre) / span + 0.5
        return np.stack([q[..., 0] * px, (1.0 - q[..., 1]) * px], axis=-1)

    path_px = to_px(xy)
    base = Image.new("RGB", (px, px), (236, 238, 232))
    draw = ImageDraw.Draw(base)
    draw.line([tuple(p) for p in path_px], fill=(170, 180, 200), width=2)
    sx, sy = to_px(np.array(start))
    draw.ellipse([sx - 6, sy - 6, sx + 6, sy + 6], fill=(46, 160, 67), outline=(255, 255, 255))
    if goal:
        gx, gy = to_px(np.array(goal))
        draw.rectangle([gx - 6, gy - 6, gx + 6, gy + 6], fill=(214, 51, 51), outline=(255, 255, 255))
    frames = []
    for k in frame_indices(len(xy)):
        img = base.copy()
        d = ImageDraw.Draw(img)
        if k > 0:
            d.line([tuple(p) for p in path_px[: k + 1]], fill=(37, 99, 235), width=3)
        cx, cy = path_px[k]
        if has_yaw:
            yaw = float(track.yaw[k])
            c, s = math.cos(yaw), -math.sin(yaw)  # image y points down
            tri = [
                (cx + 9 * c, cy + 9 * s),
                (cx - 6 * c - 5 * s, cy - 6 * s + 5 * c),
                (cx - 6 * c + 5 * s, cy - 6 * s - 5 * c),
            ]
            d.polygon(tri, fill=(20, 20, 20))
        else:
            d.ellipse([cx - 5, cy - 5, cx + 5, cy + 5], fill=(20, 20, 20))
        frames.append(np.asarray(img))
    return np.stack(frames), None


class DefaultRenderer:
    """The town's renders when the set names its town (from states, else by re-simulating the actions);
    otherwise the path drawn from the states; otherwise nothing (features only).

    topdown=False: camera frames only where there is a track (the page draws the top-down view from the track);
    the media cache renders so."""

    def __init__(self, ts: TrajectorySet, topdown: bool = True):
        self.topdown = topdown
        self._resimulated: dict[int, Track | None] = {}  # tracks from actions, until their frames are drawn
        self._lock = threading.Lock()
        try:
            self.scene = TownScene.from_set(ts)
        except Exception:  # a town that cannot be built must not take the page down
            log.exception("could not build the town named in the trajectory set; drawing paths only")
            self.scene = None

    def goal_xy(self, ts: TrajectorySet, i: int) -> tuple[float, float] | None:
        return self.scene.xy(_point(ts, i, "goal")) if self.scene is not None else summary.goal_xy(ts, i)

    def start_xy(self, ts: TrajectorySet, i: int) -> tuple[float, float] | None:
        return self.scene.xy(_point(ts, i, "start")) if self.scene is not None else summary.start_xy(ts, i)

    def track(self, ts: TrajectorySet, i: int) -> Track | None:
        """Trajectory i's poses: its states, else (in its town) re-simulated from its actions."""
        t = track_from_states(ts, i)
        if t is None and self.scene is not None:
            with self._lock:
                known = i in self._resimulated
            if not known:
                t = self.scene.resimulate(ts, i)
                with self._lock:
                    self._resimulated[i] = t
            with self._lock:
                t = self._resimulated[i]
        return t

    def __call__(self, ts: TrajectorySet, i: int) -> tuple[np.ndarray | None, np.ndarray | None] | None:
        if self.scene is not None:
            try:
                track = self.track(ts, i)
                with self._lock:
                    self._resimulated.pop(i, None)
                if track is not None:
                    return self.scene.frames_from_track(track, _point(ts, i, "start"), _point(ts, i, "goal"),
                                                        topdown=self.topdown)
            except Exception:
                log.exception("rendering trajectory %d in the town failed; drawing its path only", i)
        if not self.topdown and track_from_states(ts, i) is not None:
            return None  # the page draws the path from the track
        return path_frames(ts, i)

# ----------------------------------------------------------------------------- cache
_UNSET = object()


def bounds_m(points: np.ndarray) -> list[float]:
    """[x0, y0, x1, y1] of (n, 2) points."""
    lo, hi = np.min(points, axis=0), np.max(points, axis=0)
    return [round(float(lo[0]), 2), round(float(lo[1]), 2), round(float(hi[0]), 2), round(float(hi[1]), 2)]


def drive_fingerprint(ts: TrajectorySet, i: int) -> str:
    """A content hash of drive i (its features, per-step records, ending and world): what its media depend on."""
    h = hashlib.sha256(np.ascontiguousarray(ts.phi[i]).tobytes())
    if ts.offsets is not None:
        for arr in (ts.states, ts.actions):
            if arr is not None:
                h.update(np.ascontiguousarray(arr[ts.steps(i)]).tobytes())
    h.update((ts.kinds[i] if ts.kinds else "").encode() + b"|" + (ts.outcomes[i] if ts.outcomes else "").encode())
    meta = set_meta.upgrade(ts.meta)  # as a file would hold it: a set read back or grown has the same fingerprint
    world = {k: meta.get(k) for k in ("source", "town_config", "carla_config", "dt_s")}
    drive = {k: (meta.get(k) or [None] * ts.n)[i] for k in ("start", "goal", "start_xy", "goal_xy")}
    h.update(json.dumps([world, drive], sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


class MediaCache:
    """Renders trajectory media on first use (or in a background warmer) into folder/NNNN/, then serves it."""

    def __init__(self, ts: TrajectorySet, folder: Path | None, renderer: Renderer | None = None,
                 time_model: TimeModel | None = None):
        self.ts = ts
        self.folder = Path(folder) if folder is not None else None
        self.renderer = renderer if renderer is not None else DefaultRenderer(ts, topdown=False)
        self.time_model = time_model if time_model is not None else TimeModel()
        self._masks: list[np.ndarray] | None = None
        self._masks_lock = threading.Lock()
        self._locks = [threading.Lock() for _ in range(ts.n)]
        self._manifests: dict[int, dict[str, Any]] = {}
        self._files: dict[tuple[int, str], bytes] = {}  # used only when there is no folder
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._scene: Any = _UNSET
        self._town_lock = threading.Lock()
        self._town_png: bytes | None = None  # used only when there is no folder

    def goal_xy(self, i: int) -> tuple[float, float] | None:
        """Where trajectory i's goal is (metres), when the set or its town says."""
        f = getattr(self.renderer, "goal_xy", None)
        return f(self.ts, i) if f is not None else summary.goal_xy(self.ts, i)

    def start_xy(self, i: int) -> tuple[float, float] | None:
        """Where trajectory i starts (metres), when the set or its town says."""
        f = getattr(self.renderer, "start_xy", None)
        return f(self.ts, i) if f is not None else summary.start_xy(self.ts, i)

    def track(self, i: int) -> Track | None:
        """Trajectory i's poses (the renderer's, else from the stored states); None where unknown."""
        f = getattr(self.renderer, "track", None)
        try:
            return f(self.ts, i) if f is not None else track_from_states(self.ts, i)
        except Exception:
            log.exception("the track of trajectory %d could not be read; no top-down view", i)
            return None

    def scene(self) -> TownScene | None:
        """The town the set names (the renderer's), or None."""
        with self._town_lock:
            if self._scene is _UNSET:
                s = getattr(self.renderer, "scene", _UNSET)
                if s is _UNSET:
                    try:
                        s = TownScene.from_set(self.ts)
                    except Exception:
                        log.exception("could not build the town named in the trajectory set")
                        s = None
                self._scene = s if isinstance(s, TownScene) else None
            return self._scene

    def town_info(self) -> dict[str, Any] | None:
        """Where the page gets the town's top-down background and how its pixels map to metres; None: no town.

        Pixel (px, py) of the image is world (px / px_per_m, extent_m[1] - py / px_per_m): x right, y up."""
        scene = self.scene()
        if scene is None:
            return None
        h, w = scene.background_shape()
        ppm = scene.px_per_m
        return {
            "url": f"media/town.png?v={scene.key()}",  # a new town is a new address (the image is cached an hour)
            "px_per_m": round(ppm, 6),
            "width_px": int(w),
            "height_px": int(h),
            "extent_m": [round(w / ppm, 3), round(h / ppm, 3)],
            "origin": "pixel (0, 0) is world (0, extent_m[1]); x right, y up",
        }

    def town_file(self) -> bytes | Path | None:
        """The town's top-down background PNG (see town_info), or None; rendered once, kept in the folder."""
        scene = self.scene()
        if scene is None:
            return None
        path = self.folder / f"town-{scene.key()}.png" if self.folder is not None else None
        with self._town_lock:
            if path is not None and path.is_file():
                return path
            if path is None and self._town_png is not None:
                return self._town_png
            data = encode(scene.background(), "png")
            if path is None:
                self._town_png = data
                return data
            atomic_write_bytes(path, data)
            return path

    def crawl_s(self, i: int) -> list[list[float]]:
        """[[t0, t1], ...] simulated seconds where trajectory i crawls; [] when the set has no speeds."""
        with self._masks_lock:
            if self._masks is None:
                self._masks = crawl_masks(self.ts, self.time_model) or []
        if i >= len(self._masks):
            return []
        return crawl_intervals_s(self._masks[i], summary.step_dt(self.ts))

    def _dir(self, i: int) -> Path:
        assert self.folder is not None
        return self.folder / f"{i:04d}"

    def manifest(self, i: int) -> dict[str, Any]:
        """The media description of trajectory i (rendering it first if needed)."""
        if not 0 <= i < self.ts.n:
            raise IndexError(i)
        if i in self._manifests:
            return self._manifests[i]
        with self._locks[i]:
            if i not in self._manifests:
                self._manifests[i] = self._load(i) or self._render(i)
        return self._manifests[i]

    def file(self, i: int, name: str) -> bytes | Path | None:
        if name not in ("topdown.png", "camera.jpg") or not 0 <= i < self.ts.n:
            return None
        if self.folder is None:
            return self._files.get((i, name))
        path = self._dir(i) / name
        return path if path.is_file() else None

    def _load(self, i: int) -> dict[str, Any] | None:
        if self.folder is None:
            return None
        path = self._dir(i) / "manifest.json"
        try:
            m = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if m.get("version") != MEDIA_VERSION or m.get("fingerprint") != drive_fingerprint(self.ts, i):
            return None
        if m.get("crawl_speed_kmh") != self.time_model.crawl_speed_kmh:
            return None
        if any(self.file(i, v["file"]) is None for v in m.get("views", {}).values()):
            return None
        return m

    def _track_fields(self, i: int, track: Track, duration_s: float) -> dict[str, Any]:
        """The manifest's track, start_m, goal_m, bounds_m and ending of trajectory i."""
        end = track.xy[-1]
        start = self.start_xy(i) or (float(track.xy[0, 0]), float(track.xy[0, 1]))
        goal = self.goal_xy(i)
        pts = np.vstack([track.xy, [start]] + ([[goal]] if goal is not None else []))
        return {
            "track": track.to_json(),
            "start_m": [round(float(start[0]), 2), round(float(start[1]), 2)],
            "goal_m": None if goal is None else [round(float(goal[0]), 2), round(float(goal[1]), 2)],
            "bounds_m": bounds_m(pts),
            "ending": {
                "kind": self.ts.outcomes[i] if self.ts.outcomes else "",
                "t_s": round(duration_s, 3),
                "x_m": round(float(end[0]), 2),
                "y_m": round(float(end[1]), 2),
                "yaw_rad": round(float(track.yaw[-1]), 3),
            },
        }

    def _render(self, i: int) -> dict[str, Any]:
        track = self.track(i)
        try:
            out = self.renderer(self.ts, i)
        except Exception:
            log.exception("rendering media for trajectory %d failed; showing its features only", i)
            out = None
        n_steps = self.ts.length(i) if self.ts.offsets is not None else 0
        m: dict[str, Any] = {
            "version": MEDIA_VERSION,
            "fingerprint": drive_fingerprint(self.ts, i),
            "index": i,
            "views": {},
            "n_frames": 0,
            "frame_dt_s": 0.0,
            "crawl_speed_kmh": self.time_model.crawl_speed_kmh,
            "crawl_s": self.crawl_s(i),
        }
        views = {}
        for name, frames, fmt, fname in (
            ("topdown", out[0] if out else None, "png", "topdown.png"),
            ("camera", out[1] if out else None, "jpeg", "camera.jpg"),
        ):
            frames = _as_frames(frames)
            if frames is None:
                continue
            limit = TOPDOWN_MAX_FRAMES if name == "topdown" else MAX_FRAMES
            if len(frames) > limit:
                frames = frames[frame_indices(len(frames), limit)]
            sheet, cols = sprite_sheet(frames)
            self._put(i, fname, encode(sheet, fmt))
            views[name] = {
                "file": fname,
                "n": int(len(frames)),
                "w": int(frames.shape[2]),
                "h": int(frames.shape[1]),
                "cols": cols,
            }
        n_frames = max((v["n"] for v in views.values()), default=0)
        duration = n_steps * summary.step_dt(self.ts) if n_steps else n_frames * summary.DEFAULT_DT_S
        if views:
            m.update(views=views, n_frames=n_frames, frame_dt_s=round(duration / max(1, n_frames), 4))
        if views or track is not None:
            m["duration_s"] = round(duration, 3)
        if track is not None:
            m.update(self._track_fields(i, track, duration))
        if self.folder is not None:
            atomic_write_bytes(self._dir(i) / "manifest.json", json.dumps(m).encode())
        return m

    def _put(self, i: int, name: str, data: bytes) -> None:
        if self.folder is None:
            self._files[(i, name)] = data
        else:
            atomic_write_bytes(self._dir(i) / name, data)

    # ---------------------------------------------------------------- background warming
    def warm(self, order: Iterable[int]) -> None:
        """Render the given trajectories, then (a pool of at most WARM_ALL_MAX drives) all others, in a daemon thread
        (queries show at once). A larger pool renders only the given ones here; any other drive on first use."""
        first = [int(i) for i in order]
        taken = set(first)
        rest = [i for i in range(self.ts.n) if i not in taken] if self.ts.n <= WARM_ALL_MAX else []

        def work() -> None:
            for i in first + rest:
                if self._stop.is_set():
                    return
                try:
                    self.manifest(i)
                except Exception:  # already logged by _render; keep warming the rest
                    log.exception("warming media for trajectory %d failed", i)

        self._thread = threading.Thread(target=work, name="prefnav-media-warm", daemon=True)
        self._thread.start()

    def wait_warm(self, timeout: float | None = None) -> bool:
        """Wait until the background warmer has rendered everything; True if it has."""
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
