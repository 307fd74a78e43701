"""A trajectory-set folder, as `prefnav generate` writes it and studies refer to it: trajectories.npz, config.json
(how it was made, with the set's fingerprint), summary.csv (per kind: outcomes, mean length, mean Φ) and
trajectories.png (the first paths over the town's map, or on a plain canvas)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from prefnav import set_meta
from prefnav.fsio import atomic_write_bytes, atomic_write_csv, atomic_write_json
from prefnav.generation import GenerationConfig, generate_set, summary_rows
from prefnav.sim.render import GOAL_COLOR, START_COLOR, TRAJ_COLORS, trajectories_image
from prefnav.sim.towns import load_town, town_config
from prefnav.trajectory import TrajectorySet

TRAJECTORIES, CONFIG, SUMMARY, PNG = "trajectories.npz", "config.json", "summary.csv", "trajectories.png"


def write_set_folder(out: Path, config: GenerationConfig, seed: int, extra: Mapping[str, Any] | None = None,
                     png_trajectories: int = 8, progress: Callable[[int, int], None] | None = None,
                     workers: int | None = None, chunk: int | None = None) -> tuple[TrajectorySet, list[dict]]:
    """Generate config's set under seed into `out` (the set last, so a folder with trajectories.npz is whole);
    returns the set and its summary rows. `extra`: more config.json fields (e.g. the command line's). `workers`:
    rolled in that many processes, chunk by chunk (chunked_generation: resumable, the same set); None: in this
    process."""
    import cv2

    if workers is None:
        ts = generate_set(config, seed=seed, progress=progress)
    else:
        from prefnav.chunked_generation import CHUNK, generate_chunked

        ts = generate_chunked(Path(out), config, seed, workers, CHUNK if chunk is None else chunk, progress)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = ts.meta
    record = {**(extra or {}), "sim": config.sim, "protocol": config.protocol, "n": config.n, "seed": int(seed),
              "generation": meta["generation"], "town_config": meta.get("town_config"),
              "carla_config": meta.get("carla_config"), "fingerprint": ts.fingerprint()}
    atomic_write_json(out / CONFIG, record)
    rows = summary_rows(ts)
    atomic_write_csv(out / SUMMARY, rows)
    picks = list(range(min(png_trajectories, ts.n)))
    ok, png = cv2.imencode(".png", trajectories_png(ts, picks)[:, :, ::-1])
    if ok:
        atomic_write_bytes(out / PNG, png.tobytes())
    ts.save(out / TRAJECTORIES)
    if workers is not None:
        from prefnav.chunked_generation import remove_chunks

        remove_chunks(out)
    return ts, rows


def trajectories_png(ts: TrajectorySet, picks: list[int]) -> np.ndarray:
    """RGB image of the picked paths: over the town map, or (CARLA) on a plain canvas fitted to the paths."""

    paths = [ts.states[ts.steps(i), :2] for i in picks]
    starts = [np.asarray(set_meta.point(ts.meta, "start_xy", i)) for i in picks]
    goals = [np.asarray(set_meta.point(ts.meta, "goal_xy", i)) for i in picks]
    source = ts.meta["source"]
    if source in set_meta.TOWN_SOURCES:
        town_obj = load_town(source, town_config(source, ts.meta["town_config"]))
        return trajectories_image(town_obj, paths, starts, goals)
    return paths_canvas(paths, starts, goals)


def paths_canvas(paths, starts, goals, width_px: int = 768, margin_m: float = 10.0):
    """Paths (metres, right-handed) drawn on a dark canvas, y up, with start and goal markers."""
    import cv2

    pts = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in [*paths, *starts, *goals]]
    allp = np.vstack(pts) if pts else np.zeros((1, 2))
    lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
    scale = width_px / max(hi[0] - lo[0], 1.0)
    h = int(np.clip((hi[1] - lo[1]) * scale, 64, 4 * width_px))
    img = np.full((h, width_px, 3), 40, dtype=np.uint8)

    def px(xy):
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.stack([(xy[:, 0] - lo[0]) * scale, h - (xy[:, 1] - lo[1]) * scale], axis=1).astype(np.int32)

    for k, p in enumerate(paths):
        if len(p) > 1:
            cv2.polylines(img, [px(p)], False, TRAJ_COLORS[k % len(TRAJ_COLORS)], 2, cv2.LINE_AA)
    for xy, color in [*((s, START_COLOR) for s in starts), *((g, GOAL_COLOR) for g in goals)]:
        cv2.circle(img, tuple(int(v) for v in px(xy)[0]), 6, color, -1, cv2.LINE_AA)
    return img
