"""A trained policy's own drives as a trajectory set of a study's world: what the policy does, for a person to judge."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from prefnav import set_meta
from prefnav.generation import Drive, drives_set, resimulate_meta
from prefnav.rl.envs import EnvSpec, make_env
from prefnav.rollout import roll_steps
from prefnav.sim.episode import MPS_TO_KMH
from prefnav.sim.towns import town_config


def world_of(town: Mapping[str, Any]) -> dict[str, Any]:
    """A town config without its camera fields: what makes two drives' worlds the same."""
    return {k: v for k, v in town.items() if not k.startswith("camera")}


def check_world(meta: Mapping[str, Any], spec: EnvSpec) -> None:
    """ValueError unless the env `spec` drives in is the world of a set with `meta` (an embedded town, same config
    up to the camera)."""

    source = meta.get("source")
    if source not in set_meta.TOWN_SOURCES:
        raise ValueError(f"the pool's drives are from {source!r}; a policy's drives join a pool of an embedded town "
                         f"({', '.join(set_meta.TOWN_SOURCES)})")
    mine = world_of(town_config(source, {**spec.env.town, "camera": False}).to_dict())
    theirs = world_of(town_config(source, {**meta["town_config"], "camera": False}).to_dict())
    differ = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
    if differ:
        raise ValueError(f"the policy drives in another world than the pool: {', '.join(differ)} differ "
                         f"(policy {[mine.get(k) for k in differ]}, pool {[theirs.get(k) for k in differ]})")


def _model_drive(env, model, seed: int, dt_s: float, deterministic: bool) -> Drive:
    """One episode of `model` from env.reset(seed=seed): the actions the env received (info["env_action"]), the
    infos, the acceleration per step."""
    base = env.unwrapped
    obs, reset_info = env.reset(seed=seed)
    actions, infos, accel = [], [], []
    v_prev = float(reset_info["speed_kmh"]) / MPS_TO_KMH

    def record(a: Any, obs: Any, info: dict) -> None:
        nonlocal v_prev
        v = float(info["speed_kmh"]) / MPS_TO_KMH
        actions.append(info["env_action"])
        accel.append((v - v_prev) / dt_s)
        infos.append(info)
        v_prev = v

    end = roll_steps(env, obs, lambda o: model.predict(o, deterministic=deterministic)[0], after_step=record)
    return Drive(np.array(actions, np.float32).reshape(-1, 2), infos, np.array(accel, np.float32),
                 end.info["outcome"], int(base.start_index), int(base.goal_index),
                 [float(v) for v in reset_info["pos_m"]], [float(v) for v in base.goal_xy], seed)


def policy_drives(model, spec: EnvSpec, seeds: Sequence[int], kind: str, meta: Mapping[str, Any],
                  deterministic: bool = True) -> Any:
    """`model` driving one episode per seed in its evaluation env (reset(seed=s)), as a TrajectorySet whose world
    keys are those of `meta` (the pool it joins; check_world first). Kind `kind` for every drive."""
    env = make_env(spec, monitor=False)
    base = env.unwrapped
    dt_s = float(base.dt_s)
    try:
        drives = [_model_drive(env, model, int(s), dt_s, deterministic) for s in seeds]
    finally:
        env.close()
    world = {k: meta[k] for k in set_meta.WORLD_KEYS if k in meta}
    return drives_set(drives, [kind] * len(drives),
                      {**world, "dt_s": dt_s, "seed": int(seeds[0]) if len(seeds) else 0,
                       "generation": {"policy": kind, "seeds": [int(s) for s in seeds]},
                       "resimulate": resimulate_meta(str(meta.get("source")))})
