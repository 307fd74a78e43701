"""`prefnav bench sim`: env steps per second (camera on / off, resets included) and modular success rate, on the
embedded town (per CPU-second) or, with `--sim carla`, against a CARLA server (wall and client CPU)."""

from __future__ import annotations

import argparse

from prefnav.commands.simargs import add_sim_arguments, carla_config, uses_carla
from prefnav.errors import UsageError
from prefnav.policies import outcome_counts
from prefnav.sim.carla_env import CarlaEnv
from prefnav.sim.carla_session import CarlaError
from prefnav.sim.towns import make_town_env, town_config

HELP = "simulator speed: env steps per CPU-second (town) or per second (CARLA), with and without the camera"

PRESETS = {"smoke": {"steps": 1500, "repeats": 2, "episodes": 4},
           "full": {"steps": 20000, "repeats": 5, "episodes": 100}}
# A CARLA server steps in tens to hundreds per second: fewer steps, or the full preset would take hours.
CARLA_PRESETS = {"smoke": {"steps": 200, "repeats": 1, "episodes": 1},
                 "full": {"steps": 2000, "repeats": 3, "episodes": 10}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    parser.add_argument("--steps", type=int, default=None, help="env steps per repeat")
    parser.add_argument("--repeats", type=int, default=None, help="repeats (the median is reported)")
    parser.add_argument("--episodes", type=int, default=None, help="modular-driver episodes (0 skips)")
    parser.add_argument("--camera-hw", type=int, nargs=2, default=(64, 64), metavar=("H", "W"))
    parser.add_argument("--town-seed", type=int, default=0)
    add_sim_arguments(parser)


def bench_actions(steps: int, seed: int = 0):
    """Smoothed random actions, drawn beforehand: AR(1) noise with a forward bias (episodes of tens to hundreds
    of steps)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((steps, 2))
    actions = np.empty((steps, 2), dtype=np.float32)
    state = np.zeros(2)
    for t in range(steps):
        state = 0.95 * state + 0.31 * noise[t] * np.array([0.6, 0.4])
        actions[t] = np.clip(state + np.array([0.0, 0.45]), -1, 1)
    return actions


def measure_rates(env, actions, seed: int = 0) -> tuple[float, float]:
    """(steps per wall-second, steps per CPU-second of this process) over `actions`, resets included."""
    import time

    env.reset(seed=seed)
    w0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return len(actions) / max(wall, 1e-9), len(actions) / max(cpu, 1e-9)


def measure_steps_per_cpu_s(config, steps: int, seed: int = 0, town: str = "town") -> float:
    """Steps per CPU-second of an embedded town's env under smoothed random actions (drawn beforehand), resets
    included."""

    env = make_town_env(town, config)
    try:
        return measure_rates(env, bench_actions(steps, seed), seed)[1]
    finally:
        env.close()


def measure_carla(config, steps: int, seed: int = 0) -> tuple[float, float]:
    """(steps per wall-second, client steps per CPU-second) of CarlaEnv against its server, resets included."""

    env = CarlaEnv(config)
    try:
        return measure_rates(env, bench_actions(steps, seed), seed)
    finally:
        env.close()


def modular_success_on(env, episodes: int, seed: int = 0) -> tuple[float, dict]:
    """Success rate and outcome counts of the modular driver over `episodes` seeded episodes of `env`."""
    c = outcome_counts(env, "modular", episodes, seed)
    return c.get("success", 0) / max(episodes, 1), c


def modular_success(config, episodes: int, seed: int = 0, town: str = "town") -> tuple[float, dict]:
    """The modular driver's success rate and outcome counts in an embedded town (camera off)."""

    return modular_success_on(make_town_env(town, config.replace(camera=False)), episodes, seed)


def _other_simulators() -> list[tuple[str, str]]:
    import importlib.util

    return [(name, "installed (not benchmarked here)" if importlib.util.find_spec(mod) else "not installed")
            for name, mod in (("MetaDrive", "metadrive"), ("highway-env", "highway_env"))]


def _counts(args: argparse.Namespace, presets: dict) -> tuple[int, int, int]:

    p = presets[args.preset]
    steps = args.steps if args.steps is not None else p["steps"]
    repeats = args.repeats if args.repeats is not None else p["repeats"]
    episodes = args.episodes if args.episodes is not None else p["episodes"]
    if steps < 1 or repeats < 1 or episodes < 0:
        raise UsageError("--steps and --repeats must be >= 1, --episodes >= 0")
    return steps, repeats, episodes


def run_carla(args: argparse.Namespace) -> int:
    """The CARLA variant: wall and client-CPU rates with and without the camera, then the modular driver."""
    import statistics

    from rich.console import Console
    from rich.table import Table

    steps, repeats, episodes = _counts(args, CARLA_PRESETS)
    cam_cfg = carla_config(args, camera=True, camera_hw=tuple(args.camera_hw))
    console = Console()
    table = Table(title=f"CarlaEnv on {cam_cfg.host}:{cam_cfg.port} ({cam_cfg.town}), median of {repeats} x "
                        f"{steps} steps, resets included")
    for col in ("config", "steps/s (wall)", "steps per client CPU-s", "wall min", "wall max"):
        table.add_column(col, justify="left" if col == "config" else "right")
    try:
        for label, cfg in ((f"camera {cam_cfg.camera_hw[0]}x{cam_cfg.camera_hw[1]}", cam_cfg),
                           ("no camera", cam_cfg.replace(camera=False))):
            rates = [measure_carla(cfg, steps, seed=r) for r in range(repeats)]
            wall = [r[0] for r in rates]
            table.add_row(label, f"{statistics.median(wall):,.1f}", f"{statistics.median(r[1] for r in rates):,.0f}",
                          f"{min(wall):,.1f}", f"{max(wall):,.1f}")
        console.print(table)
        if episodes:
            env = CarlaEnv(cam_cfg.replace(camera=False))
            try:
                rate, counts = modular_success_on(env, episodes)
            finally:
                env.close()
            console.print(f"modular driver: success rate {rate:.0%} over {episodes} episodes {counts} "
                          f"(success radius {cam_cfg.success_radius_m} m)")
    except (CarlaError, ImportError) as exc:
        raise UsageError(str(exc)) from exc
    return 0


def run(args: argparse.Namespace) -> int:
    import statistics

    import cv2
    from rich.console import Console
    from rich.table import Table

    if uses_carla(args):
        return run_carla(args)
    steps, repeats, episodes = _counts(args, PRESETS)
    town = args.sim
    if town != "town" and args.town_seed != 0:
        raise UsageError(f"--town-seed seeds the procedural town; --sim {town} has a fixed map")
    fields = {"camera": True, "camera_hw": tuple(args.camera_hw)} | ({"town_seed": args.town_seed}
                                                                      if town == "town" else {})
    try:
        cam_cfg = town_config(town, fields)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    cv2.setNumThreads(1)  # single-process, single-thread figures
    console = Console()
    name = {"town": "TownEnv", "town10hd": "Town10HDEnv"}[town]
    table = Table(title=f"{name} steps per CPU-second (median of {repeats} x {steps} steps, resets included)")
    for col in ("config", "median", "min", "max"):
        table.add_column(col, justify="left" if col == "config" else "right")
    for label, cfg in ((f"camera {cam_cfg.camera_hw[0]}x{cam_cfg.camera_hw[1]}", cam_cfg),
                       ("no camera", cam_cfg.replace(camera=False))):
        rates = [measure_steps_per_cpu_s(cfg, steps, seed=r, town=town) for r in range(repeats)]
        table.add_row(label, f"{statistics.median(rates):,.0f}", f"{min(rates):,.0f}", f"{max(rates):,.0f}")
    console.print(table)
    if episodes:
        rate, counts = modular_success(cam_cfg, episodes, town=town)
        console.print(f"modular driver: success rate {rate:.0%} over {episodes} episodes {counts}")
    for name, status in _other_simulators():
        console.print(f"{name}: {status}")
    return 0
