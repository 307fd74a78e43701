"""The declared schema of `TrajectorySet.meta`: the keys generation writes, and the only ones readers use.

Version 2 (META_VERSION), every key optional unless said:

- `meta_version` (int, required after `upgrade`), `source` (one of SOURCES, required after `upgrade`).
- `dt_s` (float > 0): seconds per step. Readers that need a step time and find none use DEFAULT_DT_S.
- `state_names` (list of str): the names of the `states` columns. Readers look a column up by its exact name
  (X_M, Y_M, YAW_RAD, SPEED_KMH, DIST_TO_GOAL_M); any other name is a column they do not read.
- `action_names` (list of str).
- Per trajectory (lists of length N): `start_xy`, `goal_xy` ([x, y] metres in the env's frame, or null),
  `start`, `goal` (spawn indices of a town source), `group` (designed route group, −1 alone), `episode_seed`,
  `length` (steps).
- The env: `town_config` (a town source's env config dict: TownConfig for "town", Town10HDConfig for "town10hd"),
  `carla_config` ("carla"), `env` and `env_kwargs` ("gym": the factory and its keyword arguments).
- What the features mean (the verdict's sign warnings): `implied_signs` ({feature: +1 or −1}: the sign a weight
  must have for the reward to mean what the feature's definition says) and `wrong_sign_means` ({feature: what a
  reward with the other sign does, e.g. "pays for a crash"}) and `feature_notes` ({feature: one plain line on
  what the feature counts and what a positive weight does}, for the page). A set that names none gets the town's
  (prefnav.features.IMPLIED_SIGNS) for the features of the town's names, and no warning for the others.
  `settle_signs` (list of feature names): the weights whose sign a study's target must settle (a wrong sign there
  ruins the reward); a set that names none gets the town's (prefnav.features.SETTLE_SIGNS) among its names.
- Provenance: `seed`, `generation` (the generation config), `resimulate` (how to replay, or null).

Sets written before the schema (no `meta_version`) are brought to it by `upgrade` when a file is read: their
step time was 0.1 s in every simulator prefnav had (LEGACY_DT_S), their positions were named as above, and a
CARLA set's `goal_xy` was already per trajectory.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from prefnav.features import FEATURE_NOTES, IMPLIED_SIGNS, SETTLE_SIGNS, WRONG_SIGN_MEANS

META_VERSION = 2
TOWN_SOURCES: tuple[str, ...] = ("town", "town10hd")  # embedded towns: spawn indices, replayable from the actions
DRIVE_SOURCES: tuple[str, ...] = (*TOWN_SOURCES, "carla")
SOURCES: tuple[str, ...] = (*DRIVE_SOURCES, "gym", "synthetic", "custom")  # custom: a set built by the caller

X_M, Y_M, YAW_RAD, SPEED_KMH, ACCEL_MPS2, DIST_TO_GOAL_M = (
    "x_m", "y_m", "yaw_rad", "speed_kmh", "accel_mps2", "dist_to_goal_m")
DRIVE_STATE_NAMES: tuple[str, ...] = (X_M, Y_M, YAW_RAD, SPEED_KMH, ACCEL_MPS2, DIST_TO_GOAL_M)
DRIVE_ACTION_NAMES: tuple[str, ...] = ("steer", "throttle_brake")

DEFAULT_DT_S = 0.1
LEGACY_DT_S = 0.1
PER_TRAJECTORY: tuple[str, ...] = ("start_xy", "goal_xy", "start", "goal", "group", "episode_seed", "length")
# what makes two sets' drives comparable in one study (TrajectorySet.concat): the same simulator, world and records
WORLD_KEYS: tuple[str, ...] = ("source", "dt_s", "state_names", "action_names", "town_config", "carla_config", "env",
                               "env_kwargs", "implied_signs", "wrong_sign_means", "settle_signs")


def upgrade(meta: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of `meta` in the declared form: a pre-schema meta gets its source, step time and version."""
    out = dict(meta)
    if "meta_version" in out:
        return out
    source = out.get("source")
    out["source"] = source if source in SOURCES else "custom"
    if out["source"] in DRIVE_SOURCES and "dt_s" not in out:
        out["dt_s"] = LEGACY_DT_S
    out["meta_version"] = META_VERSION
    return out


def validate(meta: Mapping[str, Any], n: int) -> None:
    """ValueError naming the first key of `meta` (declared form) that breaks the schema for n trajectories."""
    if meta.get("meta_version") != META_VERSION:
        raise ValueError(f"meta_version is {meta.get('meta_version')!r}, this prefnav reads {META_VERSION}")
    if meta.get("source") not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {meta.get('source')!r}")
    dt = meta.get("dt_s")
    if dt is not None and not (isinstance(dt, int | float) and not isinstance(dt, bool) and dt > 0):
        raise ValueError(f"dt_s must be a number > 0, got {dt!r}")
    for key in ("state_names", "action_names"):
        names = meta.get(key)
        if names is not None and not (isinstance(names, list) and all(isinstance(s, str) for s in names)):
            raise ValueError(f"{key} must be a list of strings, got {names!r}")
    for key in PER_TRAJECTORY:
        seq = meta.get(key)
        if seq is not None and not (isinstance(seq, list) and len(seq) == n):
            raise ValueError(f"{key} must be a list with one entry per trajectory ({n}), got "
                             f"{type(seq).__name__} of {len(seq) if isinstance(seq, list) else '?'}")
    for key in ("start_xy", "goal_xy"):
        for i, p in enumerate(meta.get(key) or ()):
            if p is not None and not _is_xy(p):
                raise ValueError(f"{key}[{i}] must be [x, y] in metres or null, got {p!r}")
    signs = meta.get("implied_signs")
    if signs is not None and not (isinstance(signs, dict) and all(isinstance(k, str) and v in (-1, 0, 1)
                                                                  and not isinstance(v, bool)
                                                                  for k, v in signs.items())):
        raise ValueError(f"implied_signs must map feature names to -1, 0 or 1, got {signs!r}")
    settle = meta.get("settle_signs")
    if settle is not None and not (isinstance(settle, list) and all(isinstance(k, str) for k in settle)):
        raise ValueError(f"settle_signs must be a list of feature names, got {settle!r}")
    for key in ("wrong_sign_means", "feature_notes"):
        table = meta.get(key)
        if table is not None and not (isinstance(table, dict) and all(isinstance(k, str) and isinstance(v, str)
                                                                      for k, v in table.items())):
            raise ValueError(f"{key} must map feature names to sentences, got {table!r}")
    if meta["source"] in TOWN_SOURCES and not isinstance(meta.get("town_config"), dict):
        raise ValueError(f"a {meta['source']!r} set needs its town_config (a dict)")


def _is_xy(p: Any) -> bool:
    return (isinstance(p, list) and len(p) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p))


def dt_s(meta: Mapping[str, Any]) -> float:
    """Seconds per step: meta's dt_s, else DEFAULT_DT_S."""
    return float(meta.get("dt_s") or DEFAULT_DT_S)


def column(meta: Mapping[str, Any], name: str) -> int | None:
    """Index of the states column called `name` (exactly), or None."""
    names = meta.get("state_names") or ()
    return list(names).index(name) if name in names else None


def point(meta: Mapping[str, Any], key: str, i: int) -> tuple[float, float] | None:
    """Trajectory i's `start_xy` or `goal_xy` as (x, y), or None where the set does not say."""
    seq = meta.get(key)
    if not isinstance(seq, list) or i >= len(seq) or seq[i] is None:
        return None
    return float(seq[i][0]), float(seq[i][1])


def implied_signs(meta: Mapping[str, Any], names: Sequence[str]) -> dict[str, int]:
    """The sign each of `names` must have (0: none): the set's implied_signs, else the town's by name."""

    declared = meta.get("implied_signs")
    table = declared if isinstance(declared, dict) else IMPLIED_SIGNS
    return {n: int(table.get(n, 0)) for n in names}


def settle_signs(meta: Mapping[str, Any], names: Sequence[str]) -> tuple[str, ...]:
    """The features of `names` whose sign a study's target must settle: the set's settle_signs, else the town's."""
    declared = meta.get("settle_signs")
    return tuple(n for n in (declared if isinstance(declared, list) else SETTLE_SIGNS) if n in names)


def wrong_sign_means(meta: Mapping[str, Any], names: Sequence[str]) -> dict[str, str]:
    """What a reward with the wrong sign on each of `names` does: the set's wrong_sign_means, else the town's."""

    return _sentences(meta, "wrong_sign_means", WRONG_SIGN_MEANS, names)


def feature_notes(meta: Mapping[str, Any], names: Sequence[str]) -> dict[str, str]:
    """The page's plain line per feature of `names`: the set's feature_notes, else the town's."""

    return _sentences(meta, "feature_notes", FEATURE_NOTES, names)


def _sentences(meta: Mapping[str, Any], key: str, town: Mapping[str, str], names: Sequence[str]) -> dict[str, str]:
    declared = meta.get(key)
    table = declared if isinstance(declared, dict) else town
    return {n: table[n] for n in names if n in table}
