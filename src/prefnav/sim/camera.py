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
        if not 20.0 <= self.fov_deg <= 150.0:
            raise ValueError(f"fov_deg must be in [20, 150], got {self.fov_deg}")
        if not 0.3 <= self.height_m <= 10.0:
            raise ValueError(f"height_m must be in [0.3, 10], got {self.height_m}")
        if not 0.0 <= self.pitch_down_deg <= 45.0:
            raise ValueError(f"pitch_down_deg must be in [0, 45], got {self.pitch_down_deg}")
        if not self.max_range_m > 5.0:
            raise ValueError(f"max_range_m must be > 5, got {self.max_range_m}")


class ForwardCamera:
    """Renders H x W x 3 uint8 forward views of one town from a car pose (x_m, y_m, yaw_rad)."""

    def __init__(self, town: Town, hw: tuple[int, int] = (64, 64), params: CameraParams = CameraParams()):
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
        self._sky_mask = np.ascontiguousarray(np.broadcast_to((rows < self.horizon_row)[..., None], (h, w, 3)))
        self._rows = rows  # (H, 1)

        # Rays: one per column, samples along the horizontal direction of that column.
        step = min(0.75, max(0.25, 48.0 / w))
        self._r = np.arange(0.5, params.max_range_m, step)
        az = np.arctan((np.arange(w) - self.cx) / (self.f_px * self._cos_th))
        self._cos_az = np.cos(az)
        fwd = self._r[None, :] * np.cos(az)[:, None]
        left = -self._r[None, :] * np.sin(az)[:, None]
        self._ray_f, self._ray_l = fwd.ravel(), left.ravel()
        self._n_rays, self._n_samples = w, len(self._r)
        self._height_flat = town.height_m.ravel()
        self._color_flat = town.color.reshape(-1, 3)
        self._is_tree_flat = (town.semantic == TREE).ravel()
        self._arange_w = np.arange(w)
        self._out = np.empty((h, w, 3), dtype=np.uint8)

    def homography(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """Ground-map pixel (col, row, 1) -> image pixel (u, v, 1), as used by warpPerspective."""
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
        np.copyto(img, self._sky, where=self._sky_mask)
        self._draw_walls(img, x_m, y_m, yaw_rad)
        return img.copy() if out is None else img

    def _draw_walls(self, img: np.ndarray, x_m: float, y_m: float, yaw_rad: float) -> None:
        p, town = self.params, self.town
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        camx, camy = x_m + p.forward_m * c, y_m + p.forward_m * s
        inv = 1.0 / town.mpp
        mh, mw = town.height_m.shape
        col = ((camx + self._ray_f * c - self._ray_l * s) * inv).astype(np.intp)
        row = ((camy + self._ray_f * s + self._ray_l * c) * inv).astype(np.intp)
        np.clip(col, 0, mw - 1, out=col)
        np.clip(row, 0, mh - 1, out=row)
        idx = (row * mw + col).reshape(self._n_rays, self._n_samples)
        hts = self._height_flat[idx]
        hit = hts > 0.0
        first = hit.argmax(axis=1)
        has = hit[self._arange_w, first]
        if not has.any():
            return
        cols = self._arange_w[has]
        first = first[has]
        hit_idx = idx[cols, first]
        d = self._r[first] * self._cos_az[cols]
        top_h = hts[cols, first] - p.height_m
        ct, st, f = self._cos_th, self._sin_th, self.f_px
        z_top = d * ct - top_h * st
        with np.errstate(divide="ignore"):
            v_top = np.where(z_top > 1e-6, self.cy + f * (-d * st - top_h * ct) / np.maximum(z_top, 1e-6), -1e9)
        z_bot = d * ct + p.height_m * st
        v_bot = self.cy + f * (-d * st + p.height_m * ct) / z_bot
        shade = 1.0 - 0.55 * (d / p.max_range_m)
        color = self._color_flat[hit_idx].astype(np.float32) * shade[:, None]
        tree = self._is_tree_flat[hit_idx]
        rows = self._rows
        mask = (rows >= v_top[None, :]) & (rows < v_bot[None, :])  # (H, n_hit)
        sub = img[:, cols]
        np.copyto(sub, color.astype(np.uint8)[None, :, :], where=mask[..., None])
        if tree.any():  # trunks: the lower third of a tree's wall
            v_trunk = v_bot - (v_bot - v_top) * 0.3
            tmask = mask & tree[None, :] & (rows >= v_trunk[None, :])
            np.copyto(sub, TRUNK_COLOR, where=tmask[..., None])
        img[:, cols] = sub
