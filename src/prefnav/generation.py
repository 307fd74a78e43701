"""Collect a query-trajectory set in the town or on a CARLA server.

Protocols: `paper` (20% modular, 5% special, the rest random policies, each over its own random start/goal pair)
and `designed` (the default): groups of counterfactual variants of one modular route (policies.designed: arrive
inside / below / above the speed band, crash, stop short, run out of steps) that share their start and goal, so
that pairs differ in one or two sub-rewards, plus the paper's kinds for the rest of the set."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from prefnav import set_meta
from prefnav.features import FEATURE_NAMES, trajectory_features
from prefnav.policies import RANDOM_KINDS, SPECIAL_KINDS, make_policy, run_episode
from prefnav.policies.designed import DESIGNED_KINDS
from prefnav.policies.modular import ModularDriver
from prefnav.set_meta import DRIVE_ACTION_NAMES, DRIVE_STATE_NAMES
from prefnav.sim.carla_env import CarlaConfig, CarlaEnv
from prefnav.sim.env import EGO_NAMES
from prefnav.sim.episode import OUTCOMES
from prefnav.sim.towns import make_town_env, town_config
from prefnav.trajectory import TrajectorySet

STATE_NAMES: tuple[str, ...] = DRIVE_STATE_NAMES
SIMS: tuple[str, ...] = ("town", "town10hd", "carla")
PROTOCOLS: tuple[str, ...] = ("designed", "paper")


@dataclass(frozen=True)
class GenerationConfig:
    """How many trajectories of which kinds, in which simulator (the town, or a CARLA server)."""

    n: int = 50
    modular_frac: float = 0.20  # of the paper-kind part of the set
    special_frac: float = 0.05
    protocol: str = "designed"
    designed_frac: float = 0.6  # designed protocol: the share of the set in groups of route variants
    designed_route_m: tuple[float, float] = (40.0, 120.0)  # route length of a group (short clips cost less time)
    town: dict | None = None  # the town's config fields (TownConfig, Town10HDConfig; camera forced off)
    sim: str = "town"
    carla: dict | None = None  # CarlaConfig fields when sim == "carla" (camera forced off)

    def __post_init__(self) -> None:
        if self.sim not in SIMS:
            raise ValueError(f"sim must be one of {SIMS}, got {self.sim!r}")
        if self.n < 2:
            raise ValueError(f"n must be >= 2, got {self.n}")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if not 0 <= self.designed_frac <= 1:
            raise ValueError(f"designed_frac must be in [0, 1], got {self.designed_frac}")
        lo, hi = self.designed_route_m
        if not 0 <= lo < hi:
            raise ValueError(f"designed_route_m must be (min, max) with 0 <= min < max, got {self.designed_route_m}")
        if not (0 <= self.modular_frac <= 1 and 0 <= self.special_frac <= 1
                and self.modular_frac + self.special_frac <= 1):
            raise ValueError(f"bad fractions modular={self.modular_frac}, special={self.special_frac}")


def plan_kinds(n: int, modular_frac: float, special_frac: float) -> list[str]:
    """The kind of each trajectory: round(n·modular) modular, round(n·special) special, the rest random kinds."""

    n_mod = int(round(n * modular_frac))
    n_spec = min(int(round(n * special_frac)), n - n_mod)
    n_rand = n - n_mod - n_spec
    kinds = ["modular"] * n_mod
    kinds += [SPECIAL_KINDS[k % len(SPECIAL_KINDS)] for k in range(n_spec)]
    kinds += [RANDOM_KINDS[k % len(RANDOM_KINDS)] for k in range(n_rand)]
    return kinds


def plan_episodes(config: GenerationConfig) -> list[tuple[str, int]]:
    """(kind, group) per trajectory: members of one group >= 0 share the first member's start and goal; -1 alone.

    designed: floor(n · designed_frac / 6) groups of the six route variants first, then the paper's kinds."""

    n_groups = int(config.n * config.designed_frac) // len(DESIGNED_KINDS) if config.protocol == "designed" else 0
    plan = [(kind, g) for g in range(n_groups) for kind in DESIGNED_KINDS]
    rest = plan_kinds(config.n - len(plan), config.modular_frac, config.special_frac)
    return plan + [(kind, -1) for kind in rest]


class Drive(NamedTuple):
    """One drive as a trajectory set stores it: the env's actions and step infos, how it ended, where."""

    actions: np.ndarray  # (T, 2) float32: the actions the env itself received
    infos: list[dict]  # the env's info per step (pos_m, yaw_rad, speed_kmh, dist_to_goal_m, phi)
    accel_mps2: np.ndarray  # (T,) the car's acceleration over each step
    outcome: str
    start: int  # spawn indices of an embedded town (or CARLA's)
    goal: int
    start_xy: list[float]
    goal_xy: list[float]
    episode_seed: int


def drives_set(drives: Sequence[Drive], kinds: Sequence[str], meta: dict, groups: Sequence[int] | None = None
               ) -> TrajectorySet:
    """The drives as a TrajectorySet with per-step records; `meta` gives the simulator's and provenance keys, the
    per-drive keys are filled in here."""
    states, actions, step_phi, offsets = [], [], [], [0]
    for d in drives:
        for info, accel in zip(d.infos, d.accel_mps2, strict=True):
            x, y = info["pos_m"]
            states.append((x, y, info["yaw_rad"], info["speed_kmh"], float(accel), info["dist_to_goal_m"]))
            step_phi.append(info["phi"])
        actions.extend(d.actions)
        offsets.append(len(actions))
    step_phi_arr = np.array(step_phi, dtype=np.float64).reshape(-1, len(FEATURE_NAMES))
    off = np.array(offsets, dtype=np.int64)
    phi = np.stack([trajectory_features(step_phi_arr[off[i]:off[i + 1]]) for i in range(len(drives))])
    meta = {
        "meta_version": set_meta.META_VERSION,
        **meta,
        "group": list(groups) if groups is not None else [-1] * len(drives),
        "state_names": list(STATE_NAMES),
        "action_names": list(DRIVE_ACTION_NAMES),
        "start": [d.start for d in drives],
        "goal": [d.goal for d in drives],
        "start_xy": [d.start_xy for d in drives],
        "goal_xy": [d.goal_xy for d in drives],
        "episode_seed": [d.episode_seed for d in drives],
        "length": [int(off[i + 1] - off[i]) for i in range(len(drives))],
    }
    return TrajectorySet(phi=phi, feature_names=FEATURE_NAMES, kinds=tuple(kinds),
                         outcomes=tuple(d.outcome for d in drives), offsets=off,
                         states=np.array(states, dtype=np.float32).reshape(-1, len(STATE_NAMES)),
                         actions=np.array(actions, dtype=np.float32).reshape(-1, 2), step_phi=step_phi_arr, meta=meta)


def resimulate_meta(source: str) -> str | None:
    """How a set's drives replay: from the actions in an embedded town, else (CARLA) not bit-exactly at all."""
    if source in set_meta.TOWN_SOURCES:
        return ("prefnav.sim.replay.render_trajectory_frames(meta['town_config'], start[i], goal[i], "
                "actions[offsets[i]:offsets[i+1]], source=meta['source'])")
    return None  # replaying needs the server (and CARLA physics is not bit-exact): draw from the recorded states


def generate_set(config: GenerationConfig | None = None, seed: int = 0,
                 progress: Callable[[int, int], None] | None = None) -> TrajectorySet:
    """Roll config.n episodes (deterministic under seed) and return them as a TrajectorySet with per-step records."""

    config = config or GenerationConfig()
    return generate_drives(config, seed, 0, config.n, progress)


def generate_drives(config: GenerationConfig, seed: int, lo: int, hi: int,
                    progress: Callable[[int, int], None] | None = None) -> TrajectorySet:
    """Drives lo..hi−1 of generate_set(config, seed), as a set whose per-drive meta covers them alone (its other meta
    is the whole set's): each drive depends only on its own seed and its group's route, so sets of consecutive
    ranges joined in order (join_sets) are generate_set's. lo and hi must not split a group of route variants
    (group_bounds)."""

    env, sim_meta = _make_env(config)
    accel_i = EGO_NAMES.index("accel_mps2")
    plan = plan_episodes(config)
    if not 0 <= lo < hi <= config.n or lo not in group_bounds(plan) or (hi < config.n and hi not in group_bounds(plan)):
        raise ValueError(f"drives {lo}..{hi} are not a range of whole groups of the {config.n}")
    kinds = [k for k, _ in plan[lo:hi]]
    groups = [g for _, g in plan[lo:hi]]
    group_pair: dict[int, dict[str, int]] = {}
    children = np.random.SeedSequence(seed).spawn(config.n)[lo:hi]
    drives = []
    try:
        for i, (kind, group, ss) in enumerate(zip(kinds, groups, children, strict=True)):
            rng = np.random.default_rng(ss)
            ep_seed = int(rng.integers(2**31))
            policy = make_policy(kind, rng)
            if group >= 0 and group not in group_pair:
                group_pair[group] = route_pair(env, ep_seed, config.designed_route_m)
            ep = run_episode(env, policy, seed=ep_seed, options=group_pair.get(group))
            drives.append(Drive(ep.actions, ep.infos, ep.ego[:, accel_i], ep.outcome, ep.start, ep.goal,
                                [float(v) for v in ep.reset_info["pos_m"]], [float(v) for v in env.goal_xy],
                                ep_seed))
            if progress is not None:
                progress(i + 1, hi - lo)
        if config.sim == "carla":
            sim_meta["carla_map"] = str(env.carla_map.name)
    finally:
        env.close()  # on CARLA: destroys the actors and restores the server's settings
    meta = {
        **sim_meta,
        "dt_s": float(env.dt_s),
        "seed": int(seed),
        "generation": {"n": config.n, "modular_frac": config.modular_frac, "special_frac": config.special_frac,
                       "sim": config.sim, "protocol": config.protocol, "designed_frac": config.designed_frac},
        "resimulate": resimulate_meta(config.sim),
    }
    return drives_set(drives, kinds, meta, groups)


def group_bounds(plan: Sequence[tuple[str, int]]) -> set[int]:
    """The drive indices a range of drives may start at without splitting a group of route variants (whose first
    member chooses the route)."""
    return {i for i in range(len(plan)) if i == 0 or plan[i][1] < 0 or plan[i][1] != plan[i - 1][1]}


def join_sets(parts: Sequence[TrajectorySet]) -> TrajectorySet:
    """generate_drives' sets of consecutive ranges joined in order into one set: the arrays concatenated once, the
    per-drive meta lists joined, the rest of the meta the first part's (TrajectorySet.concat's result, without
    copying the growing set once per part)."""
    first = parts[0]
    meta = dict(set_meta.upgrade(first.meta))
    for key in set_meta.PER_TRAJECTORY:
        if key in meta:
            meta[key] = [v for ts in parts for v in set_meta.upgrade(ts.meta)[key]]
    lengths = np.concatenate([np.diff(ts.offsets) for ts in parts])
    return TrajectorySet(phi=np.concatenate([ts.phi for ts in parts]), feature_names=first.feature_names,
                         kinds=tuple(k for ts in parts for k in ts.kinds),
                         outcomes=tuple(o for ts in parts for o in ts.outcomes),
                         offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(first.offsets.dtype),
                         states=np.concatenate([ts.states for ts in parts]),
                         actions=np.concatenate([ts.actions for ts in parts]),
                         step_phi=np.concatenate([ts.step_phi for ts in parts]), meta=meta)


ROUTE_TRIES = 100


def route_pair(env, seed: int, route_m: tuple[float, float]) -> dict[str, int]:
    """A start/goal pair whose modular route is route_m long and which the modular driver drives to the goal
    (the first of ROUTE_TRIES draws that fits; else the one whose length comes closest, or any driven one)."""

    planner = ModularDriver(np.random.default_rng(seed))
    best, best_gap = None, (True, np.inf)
    for k in range(ROUTE_TRIES):
        env.reset(seed=seed + k)
        pair = {"start": int(env.start_index), "goal": int(env.goal_index)}
        _, goal_s = planner.plan(env)
        length = float(goal_s or 0.0)
        gap = (False, max(route_m[0] - length, length - route_m[1], 0.0))  # (not driven?, length gap)
        if gap >= best_gap:
            continue
        if run_episode(env, planner, seed=seed + k, options=pair)[2] != "success":
            gap = (True, gap[1])
            if gap >= best_gap:
                continue
        best, best_gap = pair, gap
        if gap == (False, 0.0):
            break
    return best


def _make_env(config: GenerationConfig):
    """(env with the camera off, meta describing the simulator) for config.sim."""
    if config.sim == "carla":
        carla_cfg = CarlaConfig.from_dict({**(config.carla or {}), "camera": False})
        return CarlaEnv(carla_cfg), {"source": "carla", "carla_config": carla_cfg.to_dict()}

    town_cfg = town_config(config.sim, {**(config.town or {}), "camera": False})
    return make_town_env(config.sim, town_cfg), {"source": config.sim, "town_config": town_cfg.to_dict()}


def summary_rows(ts: TrajectorySet) -> list[dict]:
    """One row per kind: count, outcome counts (the town's four endings; for another env, those in the set), mean
    length and mean Φ (for summary.csv)."""

    if ts.meta.get("source") == "gym":
        order = ("success", "collision", "terminated", "truncated")
        seen = {o for o in ts.outcomes if o}
        names = [o for o in order if o in seen] + sorted(seen - set(order))
    else:
        names = [o for o in OUTCOMES if o]
    rows = []
    for kind in sorted(set(ts.kinds), key=ts.kinds.index):
        idx = [i for i, k in enumerate(ts.kinds) if k == kind]
        c = Counter(ts.outcomes[i] for i in idx)
        row = {"kind": kind, "n": len(idx)}
        row.update({o: c.get(o, 0) for o in names})
        row["success_rate"] = c.get("success", 0) / len(idx)
        row["mean_length"] = float(np.mean([ts.length(i) for i in idx])) if ts.offsets is not None else float("nan")
        for j, name in enumerate(ts.feature_names):
            row[f"mean_{name}"] = float(ts.phi[idx, j].mean())
        rows.append(row)
    return rows


def modular_success_rate(ts: TrajectorySet) -> float:
    idx = [i for i, k in enumerate(ts.kinds) if k == "modular"]
    return float(np.mean([ts.outcomes[i] == "success" for i in idx])) if idx else float("nan")
