"""Evaluate a policy: the paper's mean_length, mean_reward, success_rate and response_time, plus episode videos."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

SPEED_KEYS: tuple[str, ...] = ("speed_kmh", "speed")  # the first that a step's info has is averaged per episode


def run_episodes(model, env, n_episodes: int, seed: int, reward_scale: float = 1.0, *,
                 deterministic: bool = True, time_decisions: bool = False,
                 record: int = 0) -> list[dict[str, Any]]:
    """Episode k starts from `env.reset(seed=seed + k)` (a fixed seeded start/goal draw).

    Returns per-episode {length, reward (unscaled w_raw·Φ), outcome, success, collision, env_return (the env's
    own reward summed, when the reward wrapper recorded it), mean_speed_kmh or mean_speed (the mean of info's
    speed_kmh, else speed: the env's unit), decision_s?, frames?}; with `time_decisions`, each `model.predict`
    call is timed; the first `record` episodes keep their camera frames.
    """
    episodes = []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=int(seed + k))
        total, length, outcome = 0.0, 0, ""
        env_return, speeds, speed_key = 0.0, [], None
        times: list[float] = []
        frames: list[np.ndarray] = []
        keep = k < record
        done = False
        while not done:
            if keep:
                frame = _frame(env)
                if frame is not None:
                    frames.append(frame)
            t = time.perf_counter()
            action, _ = model.predict(obs, deterministic=deterministic)
            if time_decisions:
                times.append(time.perf_counter() - t)
            obs, r, terminated, truncated, info = env.step(action)
            total += float(r)
            env_return += float(info.get("env_reward", np.nan))
            speed_key = speed_key or next((key for key in SPEED_KEYS if key in info), None)
            if speed_key is not None:
                speeds.append(float(info[speed_key]))
            length += 1
            outcome = str(info.get("outcome", ""))
            done = terminated or truncated
        ep: dict[str, Any] = {"seed": int(seed + k), "length": length, "reward": total / reward_scale,
                              "outcome": outcome, "success": outcome == "success",
                              "collision": outcome == "collision"}
        if np.isfinite(env_return):
            ep["env_return"] = env_return
        if speeds:
            ep[f"mean_{speed_key}"] = float(np.mean(speeds))
        if time_decisions:
            ep["decision_s"] = times
        if keep:
            ep["frames"] = frames
        episodes.append(ep)
    return episodes


def _frame(env) -> np.ndarray | None:
    """The top-down render (env built with render_mode="rgb_array") beside the camera frame, when present."""
    top = env.render()
    try:
        cam = env.get_wrapper_attr("last_frame")
    except AttributeError:
        cam = None
    if top is None or cam is None:
        frame = top if top is not None else cam
        return None if frame is None else np.asarray(frame, dtype=np.uint8)
    from prefnav.sim.render import side_by_side

    return side_by_side([np.asarray(top)], [np.asarray(cam)])[0]


def summarize(episodes: Sequence[dict[str, Any]]) -> dict[str, float]:
    """mean_length, mean_reward, success_rate; collision_rate, mean_env_return and the mean speed where every
    episode has them; response_time (median seconds per decision) where decisions were timed."""
    out = {"mean_length": float(np.mean([e["length"] for e in episodes])),
           "mean_reward": float(np.mean([e["reward"] for e in episodes])),
           "success_rate": float(np.mean([e["success"] for e in episodes]))}
    for key, name in (("collision", "collision_rate"), ("env_return", "mean_env_return"),
                      *((f"mean_{k}", f"mean_{k}") for k in SPEED_KEYS)):
        if episodes and all(key in e for e in episodes):
            out[name] = float(np.mean([e[key] for e in episodes]))
    times = [t for e in episodes for t in e.get("decision_s", [])]
    if times:
        out["response_time"] = float(np.median(times))
    return out


def response_time(model, obs: np.ndarray, n: int = 200, warmup: int = 20) -> float:
    """Median seconds of one `model.predict` on one observation, on one torch thread."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(warmup):
            model.predict(obs, deterministic=True)
        times = []
        for _ in range(n):
            t = time.perf_counter()
            model.predict(obs, deterministic=True)
            times.append(time.perf_counter() - t)
    finally:
        torch.set_num_threads(threads)
    return float(np.median(times))


def write_video(path: Path, frames: Sequence[np.ndarray], fps: int = 10) -> Path:
    """Write frames as a GIF (imageio), atomically."""
    import io

    import imageio.v3 as iio

    from prefnav.fsio import atomic_write_bytes

    buf = io.BytesIO()
    iio.imwrite(buf, np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


def pick_video_episodes(episodes: Sequence[dict[str, Any]], n: int) -> list[int]:
    """Which episodes to film: a success first when there is one, then one of each other ending, then in order."""
    picked: list[int] = []
    seen: set[str] = set()
    order = sorted(range(len(episodes)), key=lambda k: (not episodes[k]["success"], k))
    for k in order:
        if len(picked) < n and episodes[k]["outcome"] not in seen:
            picked.append(k)
            seen.add(episodes[k]["outcome"])
    picked += [k for k in range(len(episodes)) if k not in picked][: n - len(picked)]
    return sorted(picked)


def evaluate_model(model, env, n_episodes: int, seed: int, reward_scale: float = 1.0, videos: int = 0,
                   video_dir: Path | None = None) -> dict[str, Any]:
    """Run `n_episodes` (decisions timed on one torch thread), then film `videos` of them as GIFs in video_dir.

    The filmed episodes (a success and each other ending where there are some) are replayed from their seeds; the
    policy is deterministic and the env seeded, so a replay is the same drive (its outcome is checked).
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        episodes = run_episodes(model, env, n_episodes, seed, reward_scale, time_decisions=True)
        paths = []
        if video_dir is not None:
            for k in pick_video_episodes(episodes, videos):
                replay = run_episodes(model, env, 1, episodes[k]["seed"], reward_scale, record=1)[0]
                if (replay["outcome"], replay["length"]) != (episodes[k]["outcome"], episodes[k]["length"]):
                    raise RuntimeError(f"episode {k} replayed differently ({replay['outcome']}, {replay['length']} "
                                       f"steps vs {episodes[k]['outcome']}, {episodes[k]['length']}): "
                                       "the env or policy is not deterministic")
                if replay.get("frames"):
                    name = f"episode_{k:02d}_{episodes[k]['outcome'] or 'none'}.gif"
                    paths.append(str(write_video(Path(video_dir) / name, replay["frames"])))
    finally:
        torch.set_num_threads(threads)
    summary = summarize(episodes)
    rows = [{k: v for k, v in ep.items() if k not in ("frames", "decision_s")} for ep in episodes]
    return {**summary, "n_episodes": n_episodes, "episodes": rows, "videos": paths}


def evaluate_run(model_path, episodes: int, seed: int, out, videos: int = 0, spec=None) -> dict:
    """A model of a `train` run folder on `episodes` seeded episodes of its own env (or of `spec`, a changed copy
    of the run's EnvSpec), with GIFs in `out`; writes and returns out/evaluation.json's content."""
    from pathlib import Path

    from prefnav.fsio import atomic_write_json
    from prefnav.rl.envs import make_env
    from prefnav.rl.run_folder import read_run

    model_path, out = Path(model_path), Path(out)
    run = read_run(model_path.parent)
    spec = run.spec if spec is None else spec
    env = make_env(spec, render_mode="rgb_array" if videos else None)
    try:
        result = evaluate_model(run.load_model(model_path), env, episodes, seed, spec.reward_scale, videos=videos,
                                video_dir=out)
    finally:
        env.close()
    record = {"model": str(model_path), "seed": seed, "unbounded": spec.env.max_route_m is None
              and run.spec.env.max_route_m is not None,
              "success_radius_m": spec.env.town.get("success_radius_m"), **result}
    atomic_write_json(out / "evaluation.json", record)
    return record
