"""Collect a query-trajectory set in the town or on a CARLA server: modular, special and random policies over
random start/goal pairs."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from prefnav.features import FEATURE_NAMES, trajectory_features
from prefnav.trajectory import TrajectorySet

STATE_NAMES: tuple[str, ...] = ("x_m", "y_m", "yaw_rad", "speed_kmh", "accel_mps2", "dist_to_goal_m")
SIMS: tuple[str, ...] = ("town", "carla")


@dataclass(frozen=True)
class GenerationConfig:
    """How many trajectories of which kinds, in which simulator (the town, or a CARLA server)."""

    n: int = 50
    modular_frac: float = 0.20
    special_frac: float = 0.05
    town: dict | None = None  # TownConfig fields (camera is forced off while generating)
    sim: str = "town"
    carla: dict | None = None  # CarlaConfig fields when sim == "carla" (camera forced off)

    def __post_init__(self) -> None:
        if self.sim not in SIMS:
            raise ValueError(f"sim must be one of {SIMS}, got {self.sim!r}")
        if self.n < 2:
            raise ValueError(f"n must be >= 2, got {self.n}")
        if not (0 <= self.modular_frac <= 1 and 0 <= self.special_frac <= 1
                and self.modular_frac + self.special_frac <= 1):
            raise ValueError(f"bad fractions modular={self.modular_frac}, special={self.special_frac}")


def plan_kinds(n: int, modular_frac: float, special_frac: float) -> list[str]:
    """The kind of each trajectory: round(n·modular) modular, round(n·special) special, the rest random kinds."""
    from prefnav.policies import RANDOM_KINDS, SPECIAL_KINDS

    n_mod = int(round(n * modular_frac))
    n_spec = min(int(round(n * special_frac)), n - n_mod)
    n_rand = n - n_mod - n_spec
    kinds = ["modular"] * n_mod
    kinds += [SPECIAL_KINDS[k % len(SPECIAL_KINDS)] for k in range(n_spec)]
    kinds += [RANDOM_KINDS[k % len(RANDOM_KINDS)] for k in range(n_rand)]
    return kinds


def generate_set(config: GenerationConfig | None = None, seed: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> TrajectorySet:
    """Roll config.n episodes (deterministic under seed) and return them as a TrajectorySet with per-step records."""
    from prefnav.policies import make_policy
    from prefnav.sim.env import EGO_NAMES

    config = config or GenerationConfig()
    env, sim_meta = _make_env(config)
    accel_i = EGO_NAMES.index("accel_mps2")
    kinds = plan_kinds(config.n, config.modular_frac, config.special_frac)
    children = np.random.SeedSequence(seed).spawn(config.n)
    states, actions, step_phi, offsets = [], [], [], [0]
    outcomes, starts, goals, ep_seeds, lengths, goal_xy = [], [], [], [], [], []
    try:
        for i, (kind, ss) in enumerate(zip(kinds, children, strict=True)):
            rng = np.random.default_rng(ss)
            ep_seed = int(rng.integers(2**31))
            policy = make_policy(kind, rng)
            obs, info = env.reset(seed=ep_seed)
            policy.reset(env)
            done = False
            while not done:
                a = np.asarray(policy.act(obs, env), dtype=np.float32)
                obs, _, term, trunc, info = env.step(a)
                done = term or trunc
                x, y = info["pos_m"]
                states.append((x, y, info["yaw_rad"], info["speed_kmh"], float(obs["ego"][accel_i]),
                               info["dist_to_goal_m"]))
                actions.append(a)
                step_phi.append(info["phi"])
            offsets.append(len(actions))
            outcomes.append(info["outcome"])
            starts.append(env.start_index)
            goals.append(env.goal_index)
            goal_xy.append([float(v) for v in env.goal_xy] if config.sim == "carla" else None)
            ep_seeds.append(ep_seed)
            lengths.append(offsets[-1] - offsets[-2])
            if progress is not None:
                progress(i + 1, config.n)
        if config.sim == "carla":
            sim_meta["carla_map"] = str(env.carla_map.name)
    finally:
        env.close()  # on CARLA: destroys the actors and restores the server's settings
    step_phi_arr = np.array(step_phi, dtype=np.float64).reshape(-1, len(FEATURE_NAMES))
    off = np.array(offsets, dtype=np.int64)
    phi = np.stack([trajectory_features(step_phi_arr[off[i]:off[i + 1]]) for i in range(config.n)])
    meta = {
        **sim_meta,
        "seed": int(seed),
        "generation": {"n": config.n, "modular_frac": config.modular_frac, "special_frac": config.special_frac,
                       "sim": config.sim},
        "state_names": list(STATE_NAMES),
        "action_names": ["steer", "throttle_brake"],
        "start": starts,
        "goal": goals,
        "episode_seed": ep_seeds,
        "length": lengths,
    }
    if config.sim == "town":
        meta["resimulate"] = ("prefnav.sim.render.render_trajectory_frames(meta['town_config'], start[i], goal[i], "
                              "actions[offsets[i]:offsets[i+1]])")
    else:  # replaying needs the server (and CARLA physics is not bit-exact): draw from the recorded states
        meta["resimulate"] = None
        meta["goal_xy"] = goal_xy
    return TrajectorySet(phi=phi, feature_names=FEATURE_NAMES, kinds=tuple(kinds), outcomes=tuple(outcomes),
                         offsets=off, states=np.array(states, dtype=np.float32).reshape(-1, len(STATE_NAMES)),
                         actions=np.array(actions, dtype=np.float32).reshape(-1, 2), step_phi=step_phi_arr, meta=meta)


def _make_env(config: GenerationConfig):
    """(env with the camera off, meta describing the simulator) for config.sim."""
    if config.sim == "carla":
        from prefnav.sim.carla_env import CarlaConfig, CarlaEnv

        carla_cfg = CarlaConfig.from_dict({**(config.carla or {}), "camera": False})
        return CarlaEnv(carla_cfg), {"source": "carla", "carla_config": carla_cfg.to_dict()}
    from prefnav.sim.env import TownConfig, TownEnv

    town_cfg = TownConfig.from_dict({**(config.town or {}), "camera": False})
    return TownEnv(town_cfg), {"source": "town", "town_config": town_cfg.to_dict()}


def summary_rows(ts: TrajectorySet) -> list[dict]:
    """One row per kind: count, outcome counts, mean length and mean Φ (for summary.csv)."""
    from prefnav.sim.env import OUTCOMES

    rows = []
    for kind in sorted(set(ts.kinds), key=ts.kinds.index):
        idx = [i for i, k in enumerate(ts.kinds) if k == kind]
        c = Counter(ts.outcomes[i] for i in idx)
        row = {"kind": kind, "n": len(idx)}
        row.update({o: c.get(o, 0) for o in OUTCOMES if o})
        row["success_rate"] = c.get("success", 0) / len(idx)
        row["mean_length"] = float(np.mean([ts.length(i) for i in idx])) if ts.offsets is not None else float("nan")
        for j, name in enumerate(ts.feature_names):
            row[f"mean_{name}"] = float(ts.phi[idx, j].mean())
        rows.append(row)
    return rows


def modular_success_rate(ts: TrajectorySet) -> float:
    idx = [i for i, k in enumerate(ts.kinds) if k == "modular"]
    return float(np.mean([ts.outcomes[i] == "success" for i in idx])) if idx else float("nan")
