"""Replay a town episode from its start, goal and actions: top-down and forward-camera frames per step."""

from __future__ import annotations

import numpy as np

from prefnav.sim.episode_config import EpisodeConfig
from prefnav.sim.render import GOAL_COLOR, START_COLOR, base_image, draw_car, draw_marker, draw_path
from prefnav.sim.towns import make_town_env, town_config


def render_trajectory_frames(town_cfg, start: int, goal: int, actions: np.ndarray, width_px: int = 384,
                             camera_hw: tuple[int, int] | None = None, source: str = "town"):
    """Re-simulate an episode from its start/goal indices and actions; returns (topdown_frames, camera_frames).

    Frame 0 is the start pose; frame t + 1 follows action t. The dynamics are deterministic, so this
    reproduces the stored trajectory exactly. town_cfg is the config of the embedded town `source` (a set's
    meta source: "town" or "town10hd") or its dict.
    """
    cfg = town_cfg if isinstance(town_cfg, EpisodeConfig) else town_config(source, town_cfg)
    cfg = cfg.replace(camera=True, camera_hw=tuple(camera_hw or cfg.camera_hw))
    env = make_town_env(source, cfg)
    obs, _ = env.reset(options={"start": int(start), "goal": int(goal)})
    base, scale = base_image(env.town, width_px)
    sxy = env.town.spawn[start][:2]

    def frame() -> np.ndarray:
        img = base.copy()
        draw_path(img, env.town, scale, np.array(env.path))
        draw_marker(img, env.town, scale, sxy, START_COLOR)
        draw_marker(img, env.town, scale, env.goal_xy, GOAL_COLOR)
        draw_car(img, env.town, scale, env.car_state)
        return img

    top, cam = [frame()], [obs["camera"]]
    for a in np.asarray(actions, dtype=np.float64).reshape(-1, 2):
        obs, _, term, trunc, _ = env.step(a)
        top.append(frame())
        cam.append(obs["camera"])
        if term or trunc:
            break
    env.close()
    return top, cam
