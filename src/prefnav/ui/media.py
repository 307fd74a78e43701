"""Per-trajectory media for the page: top-down and camera frames as sprite sheets, cached on disk.

Each manifest also holds `crawl_s`, the simulated-second intervals where the drive crawls (querying.human_time):
the page fast-forwards while every drive of a query crawls or has ended, as the time model assumes."""

from __future__ import annotations

import io
import json
import logging
import math
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from prefnav.fsio import atomic_write_bytes
from prefnav.querying.human_time import TimeModel, crawl_intervals_s, crawl_masks
from prefnav.trajectory import TrajectorySet
from prefnav.ui import summary

log = logging.getLogger(__name__)

MEDIA_VERSION = 4  # 4: crawl_s (and the crawl speed it was cut at) in the manifest
MAX_FRAMES = 120  # camera frames per drive: a 1000-step drive plays at 1.2 frames per simulated second
TOPDOWN_MAX_FRAMES = 60  # the top-down view changes slowly and its sheet is the big one to decode
SPRITE_COLS = 10
PATH_VIEW_PX = 240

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


# ----------------------------------------------------------------------------- renderers
TOWN_KEYS = ("town", "town_config", "town_cfg", "env_config", "env")
TOPDOWN_PX = 280
CAMERA_HW = (128, 128)


def _point(ts: TrajectorySet, i: int, name: str) -> Any:
    """Start or goal of trajectory i as stored in meta: a spawn index, or (x, y); None if absent."""
    for key in (f"{name}s", name):
        v = summary.per_trajectory(ts, key, i)
        if v is not None:
            return v
    rows = ts.meta.get("trajectories")
    if isinstance(rows, list) and len(rows) == ts.n and isinstance(rows[i], dict):
        return rows[i].get(name)
    return None


class TownScene:
    """The embedded town a trajectory set was driven in (when its meta holds the town config)."""

    def __init__(self, cfg: Any, town: Any):
        self.cfg, self.town = cfg, town
        self._camera = None

    @classmethod
    def from_set(cls, ts: TrajectorySet) -> TownScene | None:
        try:
            from prefnav.sim.env import TownConfig
            from prefnav.sim.town import build_town
        except ImportError:
            return None
        for key in TOWN_KEYS:
            d = ts.meta.get(key)
            if isinstance(d, dict):
                try:
                    cfg = TownConfig.from_dict(d)
                except (TypeError, ValueError):
                    continue
                return cls(cfg, build_town(cfg.town_spec))
        return None

    def xy(self, point: Any) -> tuple[float, float] | None:
        if (
            isinstance(point, int | np.integer)
            and not isinstance(point, bool)
            and 0 <= point < len(self.town.spawn)
        ):
            return float(self.town.spawn[point][0]), float(self.town.spawn[point][1])
        return summary._xy(point)

    def camera(self) -> Any:
        if self._camera is None:
            from prefnav.sim.camera import CameraParams, ForwardCamera

            self._camera = ForwardCamera(self.town, CAMERA_HW, CameraParams(fov_deg=self.cfg.camera_fov_deg))
        return self._camera

    def frames_from_states(self, ts: TrajectorySet, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Top-down (town, path so far, start, goal, car) and camera frames at sampled steps of the states."""
        from prefnav.sim import render

        jx, jy = summary.column(ts, summary.X_NAMES), summary.column(ts, summary.Y_NAMES)
        if ts.states is None or ts.offsets is None or jx is None or jy is None or ts.length(i) == 0:
            return None
        st = np.asarray(ts.states[ts.steps(i)], dtype=np.float64)
        xy = st[:, [jx, jy]]
        jyaw = summary.column(ts, summary.YAW_NAMES)
        if jyaw is not None:
            yaw = st[:, jyaw]
        else:  # heading from the motion, held while standing still
            d = np.diff(xy, axis=0, prepend=xy[:1])
            yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        start = self.xy(_point(ts, i, "start")) or (float(xy[0, 0]), float(xy[0, 1]))
        goal = self.xy(_point(ts, i, "goal"))
        base, scale = render.base_image(self.town, TOPDOWN_PX)
        cam = self.camera()
        top, front = [], []
        for k in frame_indices(len(xy)):
            img = base.copy()
            render.draw_path(img, self.town, scale, xy[: k + 1], thickness=3)
            render.draw_marker(img, self.town, scale, start, render.START_COLOR, radius_px=7)
            if goal is not None:
                render.draw_marker(img, self.town, scale, goal, render.GOAL_COLOR, radius_px=7)
            render.draw_car(img, self.town, scale, (xy[k, 0], xy[k, 1], yaw[k]))
            render.draw_marker(img, self.town, scale, xy[k], render.CAR_COLOR, radius_px=9)  # find the car
            top.append(img)
            front.append(cam.render(float(xy[k, 0]), float(xy[k, 1]), float(yaw[k])).copy())
        return np.stack(top), np.stack(front)

    def frames_from_actions(self, ts: TrajectorySet, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Re-simulate trajectory i from its start/goal spawn indices and actions (prefnav.sim.render)."""
        from prefnav.sim.render import render_trajectory_frames

        start, goal = _point(ts, i, "start"), _point(ts, i, "goal")
        if (
            ts.actions is None
            or ts.offsets is None
            or not isinstance(start, int)
            or not isinstance(goal, int)
        ):
            return None
        top, cam = render_trajectory_frames(
            self.cfg, start, goal, np.asarray(ts.actions[ts.steps(i)]), width_px=TOPDOWN_PX
        )
        idx = frame_indices(len(top))
        return np.stack([top[k] for k in idx]), np.stack([cam[k] for k in idx])


def path_frames(ts: TrajectorySet, i: int, px: int = PATH_VIEW_PX) -> tuple[np.ndarray, None] | None:
    """Top-down frames from the stored states when there is no town: path so far, car, start, goal."""
    jx, jy = summary.column(ts, summary.X_NAMES), summary.column(ts, summary.Y_NAMES)
    if ts.states is None or ts.offsets is None or jx is None or jy is None or ts.length(i) == 0:
        return None
    from PIL import Image, ImageDraw

    st = np.asarray(ts.states[ts.steps(i)], dtype=np.float64)
    xy = st[:, [jx, jy]]
    jyaw = summary.column(ts, summary.YAW_NAMES)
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
        if jyaw is not None:
            yaw = float(st[k, jyaw])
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
    otherwise the path drawn from the states; otherwise nothing (features only)."""

    def __init__(self, ts: TrajectorySet):
        try:
            self.scene = TownScene.from_set(ts)
        except Exception:  # a town that cannot be built must not take the page down
            log.exception("could not build the town named in the trajectory set; drawing paths only")
            self.scene = None

    def goal_xy(self, ts: TrajectorySet, i: int) -> tuple[float, float] | None:
        return self.scene.xy(_point(ts, i, "goal")) if self.scene is not None else summary.goal_xy(ts, i)

    def __call__(self, ts: TrajectorySet, i: int) -> tuple[np.ndarray | None, np.ndarray | None] | None:
        if self.scene is not None:
            try:
                out = self.scene.frames_from_states(ts, i) or self.scene.frames_from_actions(ts, i)
                if out is not None:
                    return out
            except Exception:
                log.exception("rendering trajectory %d in the town failed; drawing its path only", i)
        return path_frames(ts, i)


# ----------------------------------------------------------------------------- cache
class MediaCache:
    """Renders trajectory media on first use (or in a background warmer) into folder/NNNN/, then serves it."""

    def __init__(self, ts: TrajectorySet, folder: Path | None, renderer: Renderer | None = None,
                 time_model: TimeModel | None = None):
        self.ts = ts
        self.folder = Path(folder) if folder is not None else None
        self.renderer = renderer if renderer is not None else DefaultRenderer(ts)
        self.time_model = time_model if time_model is not None else TimeModel()
        self._masks: list[np.ndarray] | None = None
        self._masks_lock = threading.Lock()
        self._locks = [threading.Lock() for _ in range(ts.n)]
        self._manifests: dict[int, dict[str, Any]] = {}
        self._files: dict[tuple[int, str], bytes] = {}  # used only when there is no folder
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def goal_xy(self, i: int) -> tuple[float, float] | None:
        """Where trajectory i's goal is (metres), when the set or its town says."""
        f = getattr(self.renderer, "goal_xy", None)
        return f(self.ts, i) if f is not None else summary.goal_xy(self.ts, i)

    def town_info(self) -> dict[str, Any] | None:
        """Where the page gets the town's top-down background and how its pixels map to metres; None: no town."""
        return None

    def town_file(self) -> bytes | Path | None:
        """The town's top-down background PNG (see town_info), or None."""
        return None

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
        if m.get("version") != MEDIA_VERSION or m.get("fingerprint") != self.ts.fingerprint():
            return None
        if m.get("crawl_speed_kmh") != self.time_model.crawl_speed_kmh:
            return None
        if any(self.file(i, v["file"]) is None for v in m.get("views", {}).values()):
            return None
        return m

    def _render(self, i: int) -> dict[str, Any]:
        try:
            out = self.renderer(self.ts, i)
        except Exception:
            log.exception("rendering media for trajectory %d failed; showing its features only", i)
            out = None
        n_steps = self.ts.length(i) if self.ts.offsets is not None else 0
        m: dict[str, Any] = {
            "version": MEDIA_VERSION,
            "fingerprint": self.ts.fingerprint(),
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
        if views:
            n_frames = max(v["n"] for v in views.values())
            duration = n_steps * summary.step_dt(self.ts) if n_steps else n_frames * summary.DEFAULT_DT_S
            m.update(
                views=views,
                n_frames=n_frames,
                duration_s=round(duration, 3),
                frame_dt_s=round(duration / max(1, n_frames), 4),
            )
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
        """Render the given trajectories, then all others, in a daemon thread (queries show at once)."""
        first = [int(i) for i in order]
        rest = [i for i in range(self.ts.n) if i not in first]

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
