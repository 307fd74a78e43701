"""`prefnav bench state`: how well each candidate state sees the free space around the car (kerbs, walls): a
probe network learns the free distance in 13 directions from the state alone, on held-out poses of an embedded town.

Poses are drawn on the town's lanes (a uniform lane point, up to 1.5 m off the centre, heading the lane's ± 20°,
never inside a kerb), each seen by every candidate: the camera grids the presets use (`rl.wrappers.PixelEncoder` of
a 32×32 or 64×64 camera) and the grid with range beams (`sim.ranges`). The targets are exact free distances over the
half plane ahead (every 15° from −90° to +90°, up to 40 m). Reported per state: R² over the held-out poses per
direction, its mean ahead (|angle| ≤ 45°) and to the sides (|angle| ≥ 60°), and the mean absolute error in metres
overall and at junctions (`sim.roads`), where most crashes happen.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from prefnav.errors import UsageError

HELP = "what each candidate state sees of the free space around the car: a probe's R² per direction"

PRESETS = {"smoke": {"poses": 300, "epochs": 2}, "full": {"poses": 20_000, "epochs": 40}}
TARGET_ANGLES_DEG = tuple(range(-90, 91, 15))
LATERAL_M, HEADING_SD_DEG = 1.5, 20.0


@dataclass(frozen=True)
class Candidate:
    """One state: the camera side it is rendered at, the grid it is pooled to (0: none), and its range beams."""

    name: str
    camera_px: int
    grid: int
    ranges: int = 0


CANDIDATES: tuple[Candidate, ...] = (
    Candidate("grid12 cam32 (cpu-town10hd)", 32, 12),
    Candidate("grid24 cam32", 32, 24),
    Candidate("grid32 cam32", 32, 32),
    Candidate("grid24 cam64", 64, 24),
    Candidate("grid32 cam64", 64, 32),
    Candidate("grid12 cam32 + 9 beams", 32, 12, 9),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    parser.add_argument("--poses", type=int, default=None, help="poses drawn (80%% train the probe, 20%% test it)")
    parser.add_argument("--epochs", type=int, default=None, help="probe training epochs")
    parser.add_argument("--sim", choices=("town10hd", "town"), default="town10hd")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/bench-state", help="run folder: config.json, results.csv, summary.json")


def sample_poses(town, n: int, rng: np.random.Generator, footprint: np.ndarray) -> np.ndarray:
    """(n, 3) poses (x, y, yaw) on the town's lanes: a uniform point of a uniform lane segment, off its centre by up to
    LATERAL_M, heading the lane's plus N(0, HEADING_SD_DEG); poses whose footprint touches a kerb are drawn again."""
    from prefnav.sim.roads import lane_index
    from prefnav.sim.town import footprint_blocked

    idx = lane_index(town)
    length = np.linalg.norm(idx.seg_d, axis=1)
    segments = np.flatnonzero(length > 1e-6)
    poses: list[tuple[float, float, float]] = []
    while len(poses) < n:
        j = int(rng.choice(segments))
        d = idx.seg_d[j]
        normal = np.array([-d[1], d[0]]) / length[j]
        x, y = idx.seg_a[j] + rng.random() * d + normal * rng.uniform(-LATERAL_M, LATERAL_M)
        yaw = math.atan2(d[1], d[0]) + rng.normal(0.0, math.radians(HEADING_SD_DEG))
        if not footprint_blocked(town.blocked, town.mpp, float(x), float(y), yaw, footprint):
            poses.append((float(x), float(y), yaw))
    return np.array(poses)


def state_features(envs: dict[int, object], poses: np.ndarray, candidate: Candidate) -> np.ndarray:
    """(n, d) what the candidate state holds of each pose: the pooled camera grid, then the scaled range beams."""
    from prefnav.rl.wrappers import PixelEncoder
    from prefnav.sim.ranges import RANGE_MAX_M, beam_angles, free_ranges_m

    env = envs[candidate.camera_px]
    town = env.town
    encode = PixelEncoder(candidate.grid) if candidate.grid else None
    angles = beam_angles(candidate.ranges) if candidate.ranges else None
    rows = []
    for x, y, yaw in poses:
        parts = [encode(env.camera.render(x, y, yaw))] if encode is not None else []
        if angles is not None:
            parts.append(free_ranges_m(town.blocked, town.mpp, x, y, yaw, angles) / RANGE_MAX_M)
        rows.append(np.concatenate(parts).astype(np.float32))
    return np.stack(rows)


def free_space(town, poses: np.ndarray) -> np.ndarray:
    """(n, len(TARGET_ANGLES_DEG)) exact free distances (m) from each pose in the target directions."""
    from prefnav.sim.ranges import free_ranges_m

    angles = np.deg2rad(TARGET_ANGLES_DEG)
    return np.stack([free_ranges_m(town.blocked, town.mpp, x, y, yaw, angles) for x, y, yaw in poses])


def probe(features: np.ndarray, targets_m: np.ndarray, n_train: int, epochs: int, seed: int) -> np.ndarray:
    """Held-out predictions (m) of an MLP probe (two hidden layers of 256, Adam, squared error on targets / 40 m)
    trained on the first n_train rows; one torch thread, seeded."""
    import torch

    from prefnav.sim.ranges import RANGE_MAX_M

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    x = torch.as_tensor(features)
    y = torch.as_tensor(targets_m / RANGE_MAX_M, dtype=torch.float32)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                              torch.nn.ReLU(), torch.nn.Linear(256, y.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        order = torch.randperm(n_train, generator=gen)
        for b in range(0, n_train, 128):
            i = order[b:b + 128]
            loss = ((net(x[i]) - y[i]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        return net(x[n_train:]).numpy().astype(np.float64) * RANGE_MAX_M


def scores(pred_m: np.ndarray, true_m: np.ndarray, at_junction: np.ndarray) -> dict[str, object]:
    """R² per direction (against the held-out mean), its means ahead and to the sides, and the mean absolute error
    overall and at junctions."""
    r2 = 1.0 - ((pred_m - true_m) ** 2).sum(0) / np.maximum(((true_m - true_m.mean(0)) ** 2).sum(0), 1e-12)
    angles = np.abs(np.array(TARGET_ANGLES_DEG))
    err = np.abs(pred_m - true_m)
    return {"r2": r2.round(4).tolist(), "r2_ahead": float(r2[angles <= 45].mean()),
            "r2_sides": float(r2[angles >= 60].mean()), "mae_m": float(err.mean()),
            "mae_junction_m": float(err[at_junction].mean()) if at_junction.any() else math.nan}


def run(args: argparse.Namespace) -> int:
    import cv2
    from rich.console import Console
    from rich.table import Table

    from prefnav.fsio import atomic_write_csv, atomic_write_json
    from prefnav.sim.roads import road_place
    from prefnav.sim.town import footprint_offsets
    from prefnav.sim.towns import make_town_env

    poses_n = args.poses if args.poses is not None else PRESETS[args.preset]["poses"]
    epochs = args.epochs if args.epochs is not None else PRESETS[args.preset]["epochs"]
    if poses_n < 10 or epochs < 1:
        raise UsageError("need --poses >= 10 and --epochs >= 1")
    cv2.setNumThreads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = {"sim": args.sim, "poses": poses_n, "epochs": epochs, "seed": args.seed,
              "target_angles_deg": list(TARGET_ANGLES_DEG), "candidates": [asdict(c) for c in CANDIDATES]}
    atomic_write_json(out / "config.json", config)
    envs = {px: make_town_env(args.sim, {"camera": True, "camera_hw": (px, px)})
            for px in sorted({c.camera_px for c in CANDIDATES})}
    any_env = next(iter(envs.values()))
    town = any_env.town
    rng = np.random.default_rng(args.seed)
    poses = sample_poses(town, poses_n, rng, footprint_offsets(any_env.vehicle))
    targets = free_space(town, poses)
    n_train = int(0.8 * poses_n)
    at_junction = np.array([road_place(town, x, y, yaw).kind == "junction" for x, y, yaw in poses[n_train:]])
    console = Console()
    table = Table(title=f"What the state sees of the free space on {args.sim}: a probe on {poses_n - n_train} held-out "
                        f"poses ({at_junction.sum()} at junctions), {epochs} epochs")
    for col in ("state", "dims", "R² ahead", "R² sides", "MAE m", "MAE junction m", "CPU s"):
        table.add_column(col, justify="left" if col == "state" else "right")
    rows = []
    for cand in CANDIDATES:
        c0 = time.process_time()
        feats = state_features(envs, poses, cand)
        result = scores(probe(feats, targets, n_train, epochs, args.seed), targets[n_train:], at_junction)
        row = {"state": cand.name, "dims": feats.shape[1], **result, "cpu_s": time.process_time() - c0}
        rows.append(row)
        table.add_row(cand.name, str(row["dims"]), f"{row['r2_ahead']:.2f}", f"{row['r2_sides']:.2f}",
                      f"{row['mae_m']:.1f}", f"{row['mae_junction_m']:.1f}", f"{row['cpu_s']:.0f}")
    flat = [{k: v for k, v in r.items() if k != "r2"}
            | {f"r2_{a:+d}deg": v for a, v in zip(TARGET_ANGLES_DEG, r["r2"], strict=True)} for r in rows]
    atomic_write_csv(out / "results.csv", flat, lineterminator="\n")
    atomic_write_json(out / "summary.json", {"config": config, "rows": rows})
    console.print(table)
    console.print(f"R² per direction ({', '.join(f'{a:+d}°' for a in TARGET_ANGLES_DEG)}) in {out}/results.csv")
    console.print(json.dumps({r["state"]: [round(v, 2) for v in r["r2"]] for r in rows}), markup=False)
    return 0
