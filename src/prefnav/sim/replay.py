"""Replay a stored town drive from its start, goal and actions: the pose after each step (`replay_poses`), or
top-down and forward-camera frames per step (`render_trajectory_frames`). One replay (`replay`) under both."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from prefnav.rollout import Episode, run_episode
from prefnav.sim.episode_config import EpisodeConfig
from prefnav.sim.render import GOAL_COLOR, START_COLOR, base_image, draw_car, draw_marker, draw_path
from prefnav.sim.towns import make_town_env, town_config


class ActionReplay:
    """A stored drive's actions as a policy: action t at step t, float64 (as a stored drive is replayed)."""

    kind = "replay"

    def __init__(self, actions: np.ndarray):
        self.actions = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
        self._t = 0

    def reset(self, env: Any) -> None:
        self._t = 0

    def act(self, obs: Any, env: Any) -> np.ndarray:
        a = self.actions[self._t]
        self._t += 1
        return a


def replay(env: Any, start: int, goal: int, actions: np.ndarray,
           on_pose: Callable[[Any, Any], None] | None = None) -> Episode:
    """Drive `env` from spawn `start` towards `goal` with the stored actions (policies.run_episode) until they run out
    or the episode ends; on_pose(env, obs) at the start pose and after each step. The dynamics are deterministic,
    so this reproduces the stored drive exactly."""
    policy = ActionReplay(actions)

    def pose(env: Any, obs: Any, info: dict) -> None:
        if on_pose is not None:
            on_pose(env, obs)

    return run_episode(env, policy, options={"start": int(start), "goal": int(goal)}, on_step=pose,
                       max_steps=len(policy.actions), dtype=None)


def replay_poses(env: Any, start: int, goal: int, actions: np.ndarray) -> np.ndarray:
    """(T + 1, 4) float64 car states (x, y, yaw, speed m/s) of the replayed drive: pose 0 is the start, pose k + 1
    follows action k."""
    poses: list[Any] = []
    replay(env, start, goal, actions, lambda env, obs: poses.append(env.car_state))
    return np.asarray(poses, dtype=np.float64)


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
    base, scale = base_image(env.town, width_px)
    sxy = env.town.spawn[start][:2]
    top, cam = [], []

    def frame(env: Any, obs: Any) -> None:
        img = base.copy()
        draw_path(img, env.town, scale, np.array(env.path))
        draw_marker(img, env.town, scale, sxy, START_COLOR)
        draw_marker(img, env.town, scale, env.goal_xy, GOAL_COLOR)
        draw_car(img, env.town, scale, env.car_state)
        top.append(img)
        cam.append(obs["camera"])

    replay(env, start, goal, actions, frame)
    env.close()
    return top, cam
