"""A trajectory set rolled in chunks, in parallel processes, resumable: `prefnav generate --workers K`.

The drives are cut into consecutive chunks of about `chunk` drives that never split a group of route variants
(generation.group_bounds). Each chunk is rolled by generation.generate_drives in its own process and saved to
OUT/.chunks/drives-LLLLLLL-HHHHHHH.npz as soon as it is done (atomically, so a file there is whole); a rerun of the
same command finds the chunks already made and rolls only the rest. When every chunk is there they are joined in
order (generation.join_sets) into the set generate_set(config, seed) would have made in one process, drive for
drive. OUT/.chunks/plan.json records what the chunks belong to: chunks of another plan (config, seed or chunk size)
are removed, not mixed in.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from prefnav.fsio import atomic_write_json
from prefnav.generation import GenerationConfig, generate_drives, group_bounds, join_sets, plan_episodes
from prefnav.trajectory import TrajectorySet

CHUNKS = ".chunks"
PLAN = "plan.json"
CHUNK = 600  # drives per chunk (a multiple of the six route variants of a designed group)


def chunk_ranges(config: GenerationConfig, chunk: int = CHUNK) -> list[tuple[int, int]]:
    """Consecutive [lo, hi) ranges covering the config.n drives, each at least `chunk` drives (the last one may be
    shorter) and ending at a group boundary."""
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    bounds = sorted(group_bounds(plan_episodes(config)))
    out, lo = [], 0
    while lo < config.n:
        hi = next((b for b in bounds if b >= lo + chunk), config.n)
        out.append((lo, hi))
        lo = hi
    return out


def chunk_file(lo: int, hi: int) -> str:
    return f"drives-{lo:07d}-{hi:07d}.npz"


def _roll(config: GenerationConfig, seed: int, lo: int, hi: int, path: str) -> tuple[int, int]:
    """Roll drives lo..hi−1 and save them to path (in a worker process)."""
    generate_drives(config, seed, lo, hi).save(path)
    return lo, hi


def _load(path: Path) -> TrajectorySet | None:
    try:
        return TrajectorySet.load(path)
    except Exception:  # unreadable: rolled again
        return None


def generate_chunked(out: Path, config: GenerationConfig, seed: int, workers: int, chunk: int = CHUNK,
                     progress: Callable[[int, int], None] | None = None) -> TrajectorySet:
    """generate_set(config, seed), rolled chunk by chunk in `workers` processes, each chunk kept under
    out/.chunks until the set is written (remove_chunks); a rerun rolls only the chunks still missing."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if config.sim == "carla":
        raise ValueError("a CARLA server drives one episode at a time: generate on CARLA without --workers")
    folder = Path(out) / CHUNKS
    folder.mkdir(parents=True, exist_ok=True)
    record = {"config": json.loads(json.dumps(dataclasses.asdict(config))), "seed": int(seed), "chunk": int(chunk)}
    try:
        old = json.loads((folder / PLAN).read_text())
    except (OSError, ValueError):
        old = None
    if old != record:  # chunks of another set (or none): start afresh
        for p in folder.glob("drives-*.npz"):
            p.unlink()
        atomic_write_json(folder / PLAN, record)
    ranges = chunk_ranges(config, chunk)
    parts: dict[tuple[int, int], TrajectorySet] = {}
    for r in ranges:
        if (folder / chunk_file(*r)).is_file() and (ts := _load(folder / chunk_file(*r))) is not None:
            parts[r] = ts
    done = sum(hi - lo for lo, hi in parts)
    if progress is not None:
        progress(done, config.n)
    todo = [r for r in ranges if r not in parts]
    if workers == 1 or len(todo) <= 1:
        for lo, hi in todo:
            _roll(config, seed, lo, hi, str(folder / chunk_file(lo, hi)))
            done += hi - lo
            if progress is not None:
                progress(done, config.n)
    else:
        # spawn: a fresh interpreter per worker (no forked JAX or simulator state)
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_roll, config, seed, lo, hi, str(folder / chunk_file(lo, hi))) for lo, hi in todo]
            for f in as_completed(futures):
                lo, hi = f.result()
                done += hi - lo
                if progress is not None:
                    progress(done, config.n)
    for r in todo:
        parts[r] = TrajectorySet.load(folder / chunk_file(*r))
    return join_sets([parts[r] for r in ranges])


def remove_chunks(out: Path) -> None:
    """Remove out/.chunks once the set they made is written."""
    shutil.rmtree(Path(out) / CHUNKS, ignore_errors=True)
