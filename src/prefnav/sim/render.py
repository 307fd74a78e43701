"""Top-down renders of the town with a car, its path, start and goal; side-by-side frames and GIF writing."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import imageio.v2 as imageio
import numpy as np

from prefnav.sim.town import Town
from prefnav.sim.vehicle import DEFAULT_VEHICLE, VehicleParams

PATH_COLOR = (255, 210, 0)
CAR_COLOR = (220, 30, 30)
START_COLOR = (30, 120, 255)
GOAL_COLOR = (255, 40, 200)
TRAJ_COLORS = [(255, 210, 0), (0, 220, 255), (255, 90, 90), (160, 255, 80), (255, 140, 0), (200, 120, 255),
               (255, 255, 255), (0, 160, 120)]


def _to_px(xy_m: np.ndarray, town: Town, scale: float) -> np.ndarray:
    """World metres -> display pixels (x right, y up), for an image of the town scaled by `scale`."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    h = town.color.shape[0] * scale
    return np.stack([xy[:, 0] / town.mpp * scale, h - xy[:, 1] / town.mpp * scale], axis=1)


def base_image(town: Town, width_px: int = 512) -> tuple[np.ndarray, float]:
    """The town's top-down colour map, flipped to y-up and resized to width_px; returns (image, scale)."""
    scale = width_px / town.color.shape[1]
    h = int(round(town.color.shape[0] * scale))
    img = cv2.resize(np.ascontiguousarray(town.color[::-1]), (width_px, h), interpolation=cv2.INTER_AREA)
    return img, scale


def draw_car(img: np.ndarray, town: Town, scale: float, car_state: Sequence[float],
             vehicle: VehicleParams = DEFAULT_VEHICLE, color=CAR_COLOR) -> None:
    x, y, yaw = float(car_state[0]), float(car_state[1]), float(car_state[2])
    c, s = math.cos(yaw), math.sin(yaw)
    fx = np.array([-vehicle.rear_overhang_m, vehicle.length_m - vehicle.rear_overhang_m])
    corners = np.array([[fx[0], -vehicle.width_m / 2], [fx[1], -vehicle.width_m / 2],
                        [fx[1], vehicle.width_m / 2], [fx[0], vehicle.width_m / 2]])
    world = np.stack([x + corners[:, 0] * c - corners[:, 1] * s, y + corners[:, 0] * s + corners[:, 1] * c], 1)
    px = np.round(_to_px(world, town, scale) * 4).astype(np.int32)
    cv2.fillConvexPoly(img, px, color, lineType=cv2.LINE_AA, shift=2)


def draw_path(img: np.ndarray, town: Town, scale: float, path_m: np.ndarray, color=PATH_COLOR,
              thickness: int = 2) -> None:
    path_m = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
    if len(path_m) >= 2:
        px = np.round(_to_px(path_m, town, scale) * 4).astype(np.int32)
        cv2.polylines(img, [px], False, color, thickness=thickness, lineType=cv2.LINE_AA, shift=2)


def draw_marker(img: np.ndarray, town: Town, scale: float, xy_m, color, radius_px: int = 6) -> None:
    p = _to_px(np.asarray(xy_m, dtype=np.float64)[:2], town, scale)[0]
    cv2.circle(img, (int(round(p[0])), int(round(p[1]))), radius_px, color, thickness=2, lineType=cv2.LINE_AA)


def topdown_image(town: Town, path: np.ndarray | None = None, car_state: Sequence[float] | None = None,
                  start=None, goal=None, width_px: int = 512) -> np.ndarray:
    """RGB uint8 top-down view of the whole town with an optional path, car, start and goal."""
    img, scale = base_image(town, width_px)
    if path is not None:
        draw_path(img, town, scale, path)
    if start is not None:
        draw_marker(img, town, scale, start, START_COLOR)
    if goal is not None:
        draw_marker(img, town, scale, goal, GOAL_COLOR)
    if car_state is not None:
        draw_car(img, town, scale, car_state)
    return img


def trajectories_image(town: Town, paths: Sequence[np.ndarray], starts=(), goals=(), width_px: int = 768):
    """Several paths in distinct colours, with their starts and goals."""
    img, scale = base_image(town, width_px)
    for k, path in enumerate(paths):
        color = TRAJ_COLORS[k % len(TRAJ_COLORS)]
        draw_path(img, town, scale, path, color=color)
        if k < len(starts):
            draw_marker(img, town, scale, starts[k], color, radius_px=5)
        if k < len(goals):
            draw_marker(img, town, scale, goals[k], color, radius_px=9)
    return img


def side_by_side(topdown: Sequence[np.ndarray], camera: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Join each top-down frame with its camera frame (scaled to the same height)."""
    out = []
    for t, c in zip(topdown, camera, strict=True):
        h = t.shape[0]
        cw = int(round(c.shape[1] * h / c.shape[0]))
        out.append(np.concatenate([t, cv2.resize(c, (cw, h), interpolation=cv2.INTER_NEAREST)], axis=1))
    return out


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 10.0) -> Path:
    """Write RGB frames as a looping GIF (imageio); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, [np.asarray(f, dtype=np.uint8) for f in frames], duration=1.0 / fps, loop=0)
    return path
