"""`prefnav bench sim`: town env steps per CPU-second (camera on / off, resets included) and modular success rate."""

from __future__ import annotations

import argparse

HELP = "simulator speed: env steps per CPU-second with and without the camera; modular driver success rate"

PRESETS = {"smoke": {"steps": 1500, "repeats": 2, "episodes": 4},
           "full": {"steps": 20000, "repeats": 5, "episodes": 100}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    parser.add_argument("--steps", type=int, default=None, help="env steps per repeat")
    parser.add_argument("--repeats", type=int, default=None, help="repeats (the median is reported)")
    parser.add_argument("--episodes", type=int, default=None, help="modular-driver episodes (0 skips)")
    parser.add_argument("--camera-hw", type=int, nargs=2, default=(64, 64), metavar=("H", "W"))
    parser.add_argument("--town-seed", type=int, default=0)


def measure_steps_per_cpu_s(config, steps: int, seed: int = 0) -> float:
    """Steps per CPU-second of TownEnv under smoothed random actions (drawn beforehand), resets included."""
    import time

    import numpy as np

    from prefnav.sim.env import TownEnv

    env = TownEnv(config)
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((steps, 2))
    actions = np.empty((steps, 2), dtype=np.float32)
    state = np.zeros(2)
    for t in range(steps):  # AR(1) noise with forward bias: episodes of tens to hundreds of steps
        state = 0.95 * state + 0.31 * noise[t] * np.array([0.6, 0.4])
        actions[t] = np.clip(state + np.array([0.0, 0.45]), -1, 1)
    env.reset(seed=seed)
    t0 = time.process_time()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    dt = time.process_time() - t0
    env.close()
    return steps / max(dt, 1e-9)


def modular_success(town_seed: int, episodes: int, seed: int = 0) -> tuple[float, dict]:
    from collections import Counter

    import numpy as np

    from prefnav.policies import make_policy, run_episode
    from prefnav.sim.env import TownEnv

    env = TownEnv(town_seed=town_seed, camera=False)
    policy = make_policy("modular", np.random.default_rng(seed))
    c = Counter(run_episode(env, policy, seed=seed + ep)[2] for ep in range(episodes))
    return c["success"] / max(episodes, 1), dict(c)


def _other_simulators() -> list[tuple[str, str]]:
    import importlib.util

    return [(name, "installed (not benchmarked here)" if importlib.util.find_spec(mod) else "not installed")
            for name, mod in (("MetaDrive", "metadrive"), ("highway-env", "highway_env"))]


def run(args: argparse.Namespace) -> int:
    import statistics

    import cv2
    from rich.console import Console
    from rich.table import Table

    from prefnav.cli import CliError
    from prefnav.sim.env import TownConfig

    p = PRESETS[args.preset]
    steps = args.steps if args.steps is not None else p["steps"]
    repeats = args.repeats if args.repeats is not None else p["repeats"]
    episodes = args.episodes if args.episodes is not None else p["episodes"]
    if steps < 1 or repeats < 1 or episodes < 0:
        raise CliError("--steps and --repeats must be >= 1, --episodes >= 0")
    try:
        cam_cfg = TownConfig(town_seed=args.town_seed, camera=True, camera_hw=tuple(args.camera_hw))
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    cv2.setNumThreads(1)  # single-process, single-thread figures
    console = Console()
    table = Table(title=f"TownEnv steps per CPU-second (median of {repeats} x {steps} steps, resets included)")
    for col in ("config", "median", "min", "max"):
        table.add_column(col, justify="left" if col == "config" else "right")
    for label, cfg in ((f"camera {cam_cfg.camera_hw[0]}x{cam_cfg.camera_hw[1]}", cam_cfg),
                       ("no camera", cam_cfg.replace(camera=False))):
        rates = [measure_steps_per_cpu_s(cfg, steps, seed=r) for r in range(repeats)]
        table.add_row(label, f"{statistics.median(rates):,.0f}", f"{min(rates):,.0f}", f"{max(rates):,.0f}")
    console.print(table)
    if episodes:
        rate, counts = modular_success(args.town_seed, episodes)
        console.print(f"modular driver: success rate {rate:.0%} over {episodes} episodes {counts}")
    for name, status in _other_simulators():
        console.print(f"{name}: {status}")
    return 0
