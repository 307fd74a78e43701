"""Forward camera: the ground as a homography of the town's colour map, obstacles as walls by column ray casting.

The ground plane (roads, markings, sidewalks, grass, roof colours) is one `cv2.warpPerspective` of the
precomputed top-down colour map; buildings and trees are drawn as vertical walls found by casting one ray per
image column through the height map (vectorised over all columns and samples); the sky fills the rows above
the horizon. Everything that does not depend on the car pose is computed once per camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from prefnav.sim.episode_config import FOV_DEG
from prefnav.sim.town import CLASS_COLORS, GRASS, TREE, Town

SKY_TOP = np.array([110, 160, 215], dtype=np.float32)
SKY_HORIZON = np.array([200, 220, 235], dtype=np.float32)
TRUNK_COLOR = np.array([95, 70, 45], dtype=np.uint8)


@dataclass(frozen=True)
class CameraParams:
    """Mounting and optics of the forward camera (metres from the rear axle, degrees)."""

    fov_deg: float = 90.0
    height_m: float = 1.6
    pitch_down_deg: float = 8.0
    forward_m: float = 1.6
    max_range_m: float = 70.0

    def __post_init__(self) -> None:
        if not FOV_DEG[0] <= self.fov_deg <= FOV_DEG[1]:
            raise ValueError(f"fov_deg must be in [{FOV_DEG[0]:g}, {FOV_DEG[1]:g}], got {self.fov_deg}")
        if not 0.3 <= self.height_m <= 10.0:
            raise ValueError(f"height_m must be in [0.3, 10], got {self.height_m}")
        if not 0.0 <= self.pitch_down_deg <= 45.0:
            raise ValueError(f"pitch_down_deg must be in [0, 45], got {self.pitch_down_deg}")
        if not self.max_range_m > 5.0:
            raise ValueError(f"max_range_m must be > 5, got {self.max_range_m}")


class ForwardCamera:
    """Renders H x W x 3 uint8 forward views of one town from a car pose (x_m, y_m, yaw_rad)."""

    def __init__(self, town: Town, hw: tuple[int, int] = (64, 64), params: CameraParams = CameraParams(),
                 cv2_threads: int | None = 1):
        # OpenCV's default thread pool splits each small warp over every core: a training process would burn a second
        # core for nothing (measured 2,712 against 5,949 steps per CPU-second). One thread unless told otherwise
        # (None: leave OpenCV's setting alone). cv2's setting is process-wide.
        if cv2_threads is not None:
            cv2.setNumThreads(int(cv2_threads))
        h, w = int(hw[0]), int(hw[1])
        self.town, self.hw, self.params = town, (h, w), params
        # A coarser colour map for small images (less aliasing, faster warps).
        factor = 2 if w <= 160 else 1
        if factor > 1:
            mh, mw = town.color.shape[0] // factor, town.color.shape[1] // factor
            self._ground = cv2.resize(np.ascontiguousarray(town.color), (mw, mh), interpolation=cv2.INTER_AREA)
        else:
            self._ground = np.ascontiguousarray(town.color)
        gm = town.mpp * factor
        self._ground_mpp = gm
        self._hom = np.zeros((3, 3), dtype=np.float64)
        self._S = np.array([[gm, 0.0, 0.5 * gm], [0.0, gm, 0.5 * gm], [0.0, 0.0, 1.0]])
        self.f_px = (w / 2.0) / math.tan(math.radians(params.fov_deg) / 2.0)
        self.cx, self.cy = (w - 1) / 2.0, (h - 1) / 2.0
        self._K = np.array([[self.f_px, 0.0, self.cx], [0.0, self.f_px, self.cy], [0.0, 0.0, 1.0]])
        th = math.radians(params.pitch_down_deg)
        self._cos_th, self._sin_th = math.cos(th), math.sin(th)
        self.horizon_row = self.cy - self.f_px * math.tan(th)
        self._border = tuple(int(v) for v in CLASS_COLORS[GRASS])

        rows = np.arange(h, dtype=np.float32)[:, None]
        t = np.clip(rows / max(self.horizon_row, 1.0), 0.0, 1.0)[..., None]
        sky = (SKY_TOP * (1 - t) + SKY_HORIZON * t).astype(np.uint8)
        self._sky = np.ascontiguousarray(np.broadcast_to(sky, (h, w, 3)))
        self._sky_mask = np.ascontiguousarray(np.broadcast_to(rows < self.horizon_row, (h, w))).astype(np.uint8)
        self._rows = rows  # (H, 1)

        # Rays: one per column, samples along the horizontal direction of that column, in padded-map pixels.
        step = min(1.0, max(0.25, 64.0 / w))
        self._r = np.arange(0.5, params.max_range_m, step)
        az = np.arctan((np.arange(w) - self.cx) / (self.f_px * self._cos_th))
        self._cos_az = np.cos(az)
        fwd = self._r[None, :] * np.cos(az)[:, None]
        left = -self._r[None, :] * np.sin(az)[:, None]
        self._local = np.ascontiguousarray(np.stack([fwd, left], axis=-1).astype(np.float32).reshape(-1, 1, 2))
        self._n_rays, self._n_samples = w, len(self._r)
        d_tab = (self._r[None, :] * self._cos_az[:, None])  # forward distance of each (column, sample)
        self._d_flat = d_tab.ravel()
        self._vbot_flat = (self.cy + self.f_px * (-d_tab * self._sin_th + params.height_m * self._cos_th)
                           / (d_tab * self._cos_th + params.height_m * self._sin_th)).astype(np.float32).ravel()
        self._shade_flat = (1.0 - 0.55 * d_tab / params.max_range_m).ravel()[:, None]
        self._col_base = np.arange(w) * len(self._r)
        self._color_flat = town.color.reshape(-1, 3)
        self._tree_flat = (town.semantic == TREE).ravel()
        self._hmap = np.ascontiguousarray(np.ceil(town.height_m).astype(np.uint8))
        self._M = np.zeros((2, 3), dtype=np.float64)
        self._arange_w = np.arange(w)
        self._out = np.empty((h, w, 3), dtype=np.uint8)
        self._wall_color = np.empty((1, w, 3), dtype=np.uint8)
        self._wall_img = np.empty((h, w, 3), dtype=np.uint8)

    def homography(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """Ground-map pixel (col, row, 1) -> image pixel (u, v, 1), as used by warpPerspective."""
        p = self.params
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        px, py, pz = x_m + p.forward_m * c, y_m + p.forward_m * s, p.height_m
        ct, st = self._cos_th, self._sin_th
        # World -> camera rotation rows: right (s, -c, 0), down (-st c, -st s, -ct), forward (ct c, ct s, -st).
        m = ((s, -c, -(s * px - c * py)),
             (-st * c, -st * s, st * c * px + st * s * py + ct * pz),
             (ct * c, ct * s, -(ct * c * px + ct * s * py - st * pz)))
        f, cx, cy, g = self.f_px, self.cx, self.cy, self._ground_mpp
        hom = self._hom
        for j in range(3):
            k0 = f * m[0][j] + cx * m[2][j]
            k1 = f * m[1][j] + cy * m[2][j]
            k2 = m[2][j]
            if j < 2:
                hom[0, j], hom[1, j], hom[2, j] = g * k0, g * k1, g * k2
            else:
                hom[0, 2] = 0.5 * (hom[0, 0] + hom[0, 1]) + k0
                hom[1, 2] = 0.5 * (hom[1, 0] + hom[1, 1]) + k1
                hom[2, 2] = 0.5 * (hom[2, 0] + hom[2, 1]) + k2
        return hom

    def homography_reference(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """The same homography by explicit matrix products (for tests)."""
        p = self.params
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        cam = np.array([x_m + p.forward_m * c, y_m + p.forward_m * s, p.height_m])
        ct, st = self._cos_th, self._sin_th
        rcw = np.array([[s, -c, 0.0], [-st * c, -st * s, -ct], [ct * c, ct * s, -st]])
        m = np.column_stack([rcw[:, 0], rcw[:, 1], -rcw @ cam])
        return self._K @ m @ self._S

    def render(self, x_m: float, y_m: float, yaw_rad: float, out: np.ndarray | None = None) -> np.ndarray:
        h, w = self.hw
        img = self._out if out is None else out
        cv2.warpPerspective(self._ground, self.homography(x_m, y_m, yaw_rad), (w, h), dst=img,
                            flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=self._border)
        cv2.copyTo(self._sky, self._sky_mask, img)
        self._draw_walls(img, x_m, y_m, yaw_rad)
        return img.copy() if out is None else img

    def _draw_walls(self, img: np.ndarray, x_m: float, y_m: float, yaw_rad: float) -> None:
        p = self.params
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        inv = 1.0 / self.town.mpp
        m = self._M  # car frame (metres) -> map pixel coordinates; -0.5 because remap rounds to nearest
        m[0, 0], m[0, 1], m[0, 2] = c * inv, -s * inv, (x_m + p.forward_m * c) * inv - 0.5
        m[1, 0], m[1, 1], m[1, 2] = s * inv, c * inv, (y_m + p.forward_m * s) * inv - 0.5
        pts = cv2.transform(self._local, m).reshape(self._n_rays, self._n_samples, 2)
        hts = cv2.remap(self._hmap, pts, None, interpolation=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0)
        hit = hts > 0
        first = hit.argmax(axis=1)
        fi = self._col_base + first
        has = hit.ravel()[fi]
        if not has.any():
            return
        hit_px = pts.reshape(-1, 2)[fi]
        hit_px += 0.5
        hp = hit_px.astype(np.intp)
        mh, mw = self._hmap.shape
        flat = hp[:, 1] * mw + hp[:, 0]
        np.minimum(flat, mh * mw - 1, out=flat)
        np.maximum(flat, 0, out=flat)
        d = self._d_flat[fi]
        top_h = hts.ravel()[fi] - p.height_m
        ct, st, f = self._cos_th, self._sin_th, self.f_px
        z_top = np.maximum(d * ct - top_h * st, 1e-3)
        v_top = (self.cy + f * (-d * st - top_h * ct) / z_top).astype(np.float32)
        v_bot = self._vbot_flat[fi]
        v_bot[~has] = -1e9
        wall = self._wall_color
        np.multiply(self._color_flat[flat], self._shade_flat[fi], out=wall[0], casting="unsafe")
        np.copyto(self._wall_img, wall)
        rows = self._rows
        mask = (rows >= v_top) & (rows < v_bot)  # (H, W)
        tree = self._tree_flat[flat] & has
        if tree.any():  # trunks: the lower third of a tree's wall
            trunk = mask & tree & (rows >= v_bot - (v_bot - v_top) * np.float32(0.3))
            self._wall_img[trunk] = TRUNK_COLOR
        cv2.copyTo(self._wall_img, mask.view(np.uint8), img)
