"""Evaluate a policy: the paper's mean_length, mean_reward, success_rate and response_time, plus episode videos, and
where each episode ended (distance to the goal, fraction of the route driven, the kind of road: `describe_ending`,
`summarize_endings`)."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prefnav.fsio import atomic_write_bytes, atomic_write_json
from prefnav.policies.modular import arc_lengths_m
from prefnav.rl.envs import make_env
from prefnav.rl.route_guidance import nearest_on_path
from prefnav.rl.routes import route_path
from prefnav.rl.run_folder import read_run
from prefnav.rollout import roll_steps
from prefnav.sim.render import side_by_side
from prefnav.sim.roads import ROAD_KINDS, road_place

SPEED_KEYS: tuple[str, ...] = ("speed_kmh", "speed")  # the first that a step's info has is averaged per episode


def run_episodes(model, env, n_episodes: int, seed: int, reward_scale: float = 1.0, *,
                 deterministic: bool = True, time_decisions: bool = False,
                 record: int = 0) -> list[dict[str, Any]]:
    """Episode k starts from `env.reset(seed=seed + k)` (a fixed seeded start/goal draw).

    Returns per-episode {length, reward (unscaled w_raw·Φ), outcome, success, collision, env_return (the env's
    own reward summed, when the reward wrapper recorded it), mean_speed_kmh or mean_speed (the mean of info's
    speed_kmh, else speed: the env's unit), ending (where a drive env's episode ended: `describe_ending`),
    decision_s?, frames?}; with `time_decisions`, each `model.predict` call is timed; the first `record` episodes
    keep their camera frames.
    """
    return [_run_episode(model, env, int(seed + k), reward_scale, deterministic=deterministic,
                         time_decisions=time_decisions, record=k < record) for k in range(n_episodes)]


class _EpisodeRecord:
    """What run_episodes keeps of one episode as it is rolled (rollout.roll_steps' act and after_step)."""

    def __init__(self, model, env, deterministic: bool, time_decisions: bool, keep_frames: bool, reset_info: Any):
        self.model, self.env, self.deterministic = model, env, deterministic
        self.time_decisions, self.keep_frames = time_decisions, keep_frames
        self.pos = reset_info.get("pos_m") if isinstance(reset_info, dict) else None
        self.driven_m, self.env_return = 0.0, 0.0
        self.speeds: list[float] = []
        self.speed_key: str | None = None
        self.times: list[float] = []
        self.frames: list[np.ndarray] = []

    def act(self, obs: Any) -> Any:
        if self.keep_frames:
            frame = _frame(self.env)
            if frame is not None:
                self.frames.append(frame)
        t = time.perf_counter()
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        if self.time_decisions:
            self.times.append(time.perf_counter() - t)
        return action

    def after_step(self, action: Any, obs: Any, info: dict) -> None:
        self.env_return += float(info.get("env_reward", np.nan))
        self.speed_key = self.speed_key or next((key for key in SPEED_KEYS if key in info), None)
        if self.speed_key is not None:
            self.speeds.append(float(info[self.speed_key]))
        if self.pos is not None and "pos_m" in info:
            self.driven_m += float(np.hypot(*(np.asarray(info["pos_m"], dtype=np.float64) - self.pos)))
            self.pos = np.asarray(info["pos_m"], dtype=np.float64)


def _run_episode(model, env, seed: int, reward_scale: float, *, deterministic: bool, time_decisions: bool,
                 record: bool) -> dict[str, Any]:
    """One episode of run_episodes, from env.reset(seed=seed), through the one rollout loop."""
    obs, reset_info = env.reset(seed=seed)
    start_dist_m = reset_info.get("dist_to_goal_m") if isinstance(reset_info, dict) else None
    rec = _EpisodeRecord(model, env, deterministic, time_decisions, record, reset_info)
    end = roll_steps(env, obs, rec.act, after_step=rec.after_step)
    info = end.info if end.info is not None else {}
    outcome = str(info.get("outcome", ""))
    ep: dict[str, Any] = {"seed": seed, "length": end.steps, "reward": end.reward / reward_scale,
                          "outcome": outcome, "success": outcome == "success", "collision": outcome == "collision"}
    if np.isfinite(rec.env_return):
        ep["env_return"] = rec.env_return
    if rec.speeds:
        ep[f"mean_{rec.speed_key}"] = float(np.mean(rec.speeds))
    if rec.pos is not None and "pos_m" in info:
        ep["ending"] = describe_ending(getattr(env.unwrapped, "town", None), info, rec.driven_m, start_dist_m)
    if time_decisions:
        ep["decision_s"] = rec.times
    if record:
        ep["frames"] = rec.frames
    return ep


OUTCOMES: tuple[str, ...] = ("success", "collision", "timeout", "long_time")  # the endings, in the contract's order


def describe_ending(town, info: dict[str, Any], driven_m: float | None = None,
                    start_dist_m: float | None = None) -> dict[str, Any]:
    """Where an episode ended, from its last step's info (`pos_m`, `yaw_rad`, `dist_to_goal_m`, `start`, `goal`):

    dist_to_goal_m (straight line, at the end); driven_m (the car's odometer) and start_dist_to_goal_m (straight
    line, at the start) when given, and then goal_progress (1 − end distance / start distance: the straight-line
    share of the way covered, negative when the car moved away); with the town (None: a CARLA or other env, these
    are left out) the road there (`sim.roads.road_place`: road_kind — junction, lane_change, curve, straight —,
    edge, lane_offset_m, heading_error_rad, change_allowed; wrong_way: heading more than 90° off the nearest lane's)
    and the route (the modular driver's lane path from start to goal): route_m, route_progress (the arc length of the
    end's nearest point on the route over the route's length, in [0, 1]: the fraction of the route driven) and
    off_route_m (how far the end lies from the route; a policy that left the route, e.g. against the lanes'
    direction, is far from it, and its route_progress then says little: read goal_progress)."""
    out: dict[str, Any] = {}
    if "dist_to_goal_m" in info:
        out["dist_to_goal_m"] = float(info["dist_to_goal_m"])
    if driven_m is not None:
        out["driven_m"] = float(driven_m)
    if start_dist_m is not None:
        out["start_dist_to_goal_m"] = float(start_dist_m)
        if "dist_to_goal_m" in out and start_dist_m > 0:  # the straight-line share of the way covered
            out["goal_progress"] = 1.0 - out["dist_to_goal_m"] / float(start_dist_m)
    x, y = (float(v) for v in np.asarray(info["pos_m"], dtype=np.float64)[:2])
    out["pos_m"] = [x, y]
    if town is None:
        return out

    place = road_place(town, x, y, float(info.get("yaw_rad", 0.0)))
    out.update(place.to_dict())
    out["wrong_way"] = bool(abs(place.heading_error_rad) > math.pi / 2)
    if "start" in info and "goal" in info:
        path = route_path(town, int(info["start"]), int(info["goal"]))
        if path is not None:
            cum = arc_lengths_m(path)
            s_m, gap = nearest_on_path(path, cum, np.array([x, y]))
            route_m = float(cum[-1])
            out["route_m"] = route_m
            out["route_progress"] = float(np.clip(s_m / route_m, 0.0, 1.0)) if route_m > 0 else 1.0
            out["off_route_m"] = gap
    return out


def summarize_endings(episodes: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per outcome (in OUTCOMES order, then any other; only those that occurred): n, share of the episodes, and over
    the episodes with an `ending`: the median and mean of dist_to_goal_m, route_progress (the fraction of the route
    driven), goal_progress and off_route_m at the end, mean route_m, the count per road kind where they ended
    (`road_kinds`, in sim.roads.ROAD_KINDS order) and how many ended facing against their lane (`wrong_way`)."""

    outcomes = [str(e.get("outcome", "")) for e in episodes]
    order = [o for o in OUTCOMES if o in outcomes] + sorted({o for o in outcomes if o not in OUTCOMES})
    table: dict[str, dict[str, Any]] = {}
    for o in order:
        eps = [e for e, oe in zip(episodes, outcomes, strict=True) if oe == o]
        row: dict[str, Any] = {"n": len(eps), "share": len(eps) / len(episodes)}
        ends = [e["ending"] for e in eps if "ending" in e]
        for key in ("dist_to_goal_m", "route_progress", "goal_progress", "off_route_m"):
            vals = [end[key] for end in ends if key in end]
            if vals:
                row[f"median_{key}"] = float(np.median(vals))
                row[f"mean_{key}"] = float(np.mean(vals))
        routes = [end["route_m"] for end in ends if "route_m" in end]
        if routes:
            row["mean_route_m"] = float(np.mean(routes))
        kinds = [end["road_kind"] for end in ends if "road_kind" in end]
        if kinds:
            row["road_kinds"] = {k: kinds.count(k) for k in ROAD_KINDS if k in kinds}
            row["wrong_way"] = sum(bool(end.get("wrong_way")) for end in ends)
        table[o] = row
    return table


def ending_cell(row: Mapping[str, Any], key: str, fmt: str) -> str:
    """One figure of a `summarize_endings` row, formatted, or "-" where the row has none."""
    return format(row[key], fmt) if key in row else "-"


def endings_table(endings: dict[str, dict[str, Any]]) -> list[str]:
    """`summarize_endings` as text lines: per outcome its count and share, the medians of the distance to the goal,
    the share of the straight-line way covered, the fraction of the route driven and the distance off the route at
    the end, the mean route length, the road kinds where the episodes ended and how many ended facing against their
    lane."""
    num = ending_cell
    lines = [f"{'ending':<10} {'n':>4} {'share':>6} {'to goal m':>9} {'way done':>8} {'route done':>10} "
             f"{'off route m':>11} {'route m':>8}  "
             + " ".join(f"{k:>11}" for k in ROAD_KINDS) + f" {'wrong way':>9}"]
    for outcome, row in endings.items():
        kinds = row.get("road_kinds", {})
        lines.append(f"{outcome or 'none':<10} {row['n']:>4} {row['share']:>6.2f} "
                     f"{num(row, 'median_dist_to_goal_m', '.1f'):>9} {num(row, 'median_goal_progress', '.2f'):>8} "
                     f"{num(row, 'median_route_progress', '.2f'):>10} {num(row, 'median_off_route_m', '.1f'):>11} "
                     f"{num(row, 'mean_route_m', '.0f'):>8}  " + " ".join(f"{kinds.get(k, 0):>11}" for k in ROAD_KINDS)
                     + f" {num(row, 'wrong_way', 'd'):>9}")
    return lines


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
    endings = {"endings": summarize_endings(episodes)} if any("ending" in ep for ep in episodes) else {}
    return {**summary, "n_episodes": n_episodes, "episodes": rows, "videos": paths, **endings}


def evaluate_run(model_path, episodes: int, seed: int, out, videos: int = 0, spec=None, *, model=None,
                 members: Sequence[str] | None = None) -> dict:
    """A model of a `train` run folder on `episodes` seeded episodes of its own env (or of `spec`, a changed copy
    of the run's EnvSpec), with GIFs in `out`; writes and returns out/evaluation.json's content. `model`: an
    already loaded policy of the run to drive instead (rl.ensemble's snapshot ensemble), `members` the names the
    record lists for it."""
    from pathlib import Path

    model_path, out = Path(model_path), Path(out)
    run = read_run(model_path.parent)
    spec = run.spec if spec is None else spec
    model = run.load_model(model_path) if model is None else model
    env = make_env(spec, render_mode="rgb_array" if videos else None)
    try:
        result = evaluate_model(model, env, episodes, seed, spec.reward_scale, videos=videos, video_dir=out)
    finally:
        env.close()
    extra = {} if members is None else {"ensemble": list(members)}
    record = {"model": str(model_path), **extra, "seed": seed, "unbounded": spec.env.max_route_m is None
              and run.spec.env.max_route_m is not None,
              "success_radius_m": spec.env.town.get("success_radius_m"), **result}
    atomic_write_json(out / "evaluation.json", record)
    return record
