"""Gather camera frames in the town (or another drive factory) and train the VAE into a run folder.

vae.pt, recon.png, metrics.json and config.json; the model itself is rl/vae.py's."""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from prefnav.fsio import atomic_write_bytes, atomic_write_json
from prefnav.rl.envs import DEFAULT_FACTORY, ego_names, resolve
from prefnav.rl.vae import VaeConfig, reconstruction_grid, save_vae, train_vae
from prefnav.rollout import run_episode


def scripted_action(ego: dict[str, float], rng: np.random.Generator, style: str) -> np.ndarray:
    """Frame-gathering drivers: "random" (uniform) or "seek" (steer towards the goal with noise)."""
    if style == "random":
        return rng.uniform(-1.0, 1.0, size=2).astype(np.float32)
    sin = ego.get("goal_sin", 0.0)
    cos = ego.get("goal_cos", 1.0)
    steer = np.clip(2.0 * math.atan2(sin, cos) / math.pi + rng.normal(0, 0.3), -1, 1)
    speed = ego.get("speed_kmh", 0.0)
    throttle = np.clip((35.0 - speed) / 20.0 + rng.normal(0, 0.3), -1, 1)
    return np.array([steer, throttle], dtype=np.float32)


class FrameGatherer:
    """A scripted_action driver (a policies.Policy) that keeps each camera frame it acts on in `frames`."""

    def __init__(self, ego_names: tuple[str, ...], rng: np.random.Generator, style: str, frames: list[np.ndarray],
                 progress: Callable[[int], None] | None = None):
        self.kind = f"vae_{style}"
        self.ego_names, self.rng, self.style, self.frames, self.progress = ego_names, rng, style, frames, progress

    def reset(self, env: Any) -> None:
        pass

    def act(self, obs: Any, env: Any) -> np.ndarray:
        self.frames.append(np.asarray(obs["camera"], dtype=np.uint8))
        if self.progress is not None:
            self.progress(len(self.frames))
        ego = dict(zip(self.ego_names, np.asarray(obs["ego"], dtype=np.float64).tolist(), strict=True))
        return scripted_action(ego, self.rng, self.style)


def collect_frames(make_env: Callable[[], gym.Env], ego_names: tuple[str, ...], n_frames: int, seed: int,
                   progress: Callable[[int], None] | None = None) -> np.ndarray:
    """Drive the town with alternating random and goal-seeking drivers; returns uint8 (n_frames, H, W, 3)."""
    rng = np.random.default_rng(seed)
    env = make_env()
    frames: list[np.ndarray] = []
    episode = 0
    try:
        while len(frames) < n_frames:
            driver = FrameGatherer(ego_names, rng, "random" if episode % 2 else "seek", frames, progress)
            run_episode(env, driver, seed=int(rng.integers(2**31)),
                        on_step=lambda env, obs, info: len(frames) >= n_frames)
            episode += 1
    finally:
        env.close()
    return np.stack(frames)


def vae_run(config: VaeConfig, out: Path, seed: int, town: dict | None = None, factory: str | None = None,
            collect_progress: Callable[[int], None] | None = None,
            train_progress: Callable[[int, int, float], None] | None = None) -> dict:
    """Gather frames in the town, train, and write vae.pt, recon.png, metrics.json and config.json to `out`."""
    import imageio.v3 as iio

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    make = resolve(factory or DEFAULT_FACTORY)
    town_kwargs = {**(town or {}), "camera": True}
    atomic_write_json(out / "config.json", {"vae": asdict(config), "seed": seed, "town": town_kwargs,
                                            "factory": factory or DEFAULT_FACTORY})
    probe = make(town_kwargs)
    names = ego_names(probe)
    shape = probe.observation_space["camera"].shape
    probe.close()
    if shape[:2] != (config.image_size, config.image_size):
        raise ValueError(f"the town camera is {shape[0]}x{shape[1]} but the VAE expects {config.image_size}")
    frames = collect_frames(lambda: make(town_kwargs), names, config.n_frames, seed, progress=collect_progress)
    model, metrics = train_vae(frames, config, seed, progress=train_progress)
    save_vae(out / "vae.pt", model, config)
    pick = np.random.default_rng(seed + 1).choice(len(frames), size=min(8, len(frames)), replace=False)
    buf = io.BytesIO()
    iio.imwrite(buf, reconstruction_grid(model, frames[np.sort(pick)]), extension=".png")
    atomic_write_bytes(out / "recon.png", buf.getvalue())
    atomic_write_json(out / "metrics.json", metrics)
    return metrics
