"""Named weight vectors: the one registry of presets (a simulated person's w*, an RL reward) and matching by name.

A weight vector always travels with the names of its features. `align` maps one onto another feature set by name
and says which names are missing or extra; nothing in prefnav compares feature sets by their count.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PAPER_LEARNED_WEIGHTS, PERSONAS_RAW

UNITS: tuple[str, ...] = ("raw", "scaled")

# highway-env's HighwayEnv default reward (collision_reward -1, right_lane_reward 0.1, high_speed_reward 0.4,
# normalize_reward True): r = lmap(Σ c_i r_i, [-1, 0.5], [0, 1]) · on_road. With the car on the road (always, under
# its default discrete meta-actions) that is linear in the four named terms: c_i / 1.5 each, and 1 / 1.5 for on_road.
HIGHWAY_FEATURES: tuple[str, ...] = ("collision_reward", "right_lane_reward", "high_speed_reward", "on_road_reward")
HIGHWAY_CONFIG_WEIGHTS: dict[str, float] = {"collision_reward": -1.0, "right_lane_reward": 0.1,
                                            "high_speed_reward": 0.4}


def highway_linear_weights(config: Mapping[str, float] = HIGHWAY_CONFIG_WEIGHTS) -> tuple[float, ...]:
    """HighwayEnv's normalised reward as weights over HIGHWAY_FEATURES (exact while on_road_reward is 1)."""
    lo = float(config["collision_reward"])
    hi = float(config["high_speed_reward"]) + float(config["right_lane_reward"])
    span = hi - lo
    if not span > 0:
        raise ValueError(f"highway reward range [{lo}, {hi}] is empty")
    return (lo / span, float(config["right_lane_reward"]) / span, float(config["high_speed_reward"]) / span,
            -lo / span)


def check_names(names: Sequence[str], what: str = "feature_names") -> tuple[str, ...]:
    """`names` as a tuple of distinct non-empty strings; ValueError otherwise."""
    if isinstance(names, str) or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"{what} must be a list of non-empty strings, got {names!r}")
    dup = sorted({n for n in names if list(names).count(n) > 1})
    if dup:
        raise ValueError(f"{what} name a feature twice: {dup}")
    return tuple(names)


def mismatch(have: Sequence[str], want: Sequence[str]) -> str:
    """'' when the two name sets are equal, else which of `want` are missing from `have` and which are extra."""
    missing = [n for n in want if n not in have]
    extra = [n for n in have if n not in want]
    parts = ([f"missing {missing}"] if missing else []) + ([f"extra {extra}"] if extra else [])
    return "; ".join(parts)


def align(values: Sequence[float], have: Sequence[str], want: Sequence[str], what: str = "weights") -> np.ndarray:
    """`values` (in the order `have`) reordered to the order `want`; ValueError naming missing / extra names."""
    problem = mismatch(have, want)
    if problem:
        raise ValueError(f"{what} are for the features {list(have)}, not {list(want)}: {problem}")
    index = {n: i for i, n in enumerate(have)}
    v = np.asarray(values, dtype=np.float64)
    return v[[index[n] for n in want]]


@dataclass(frozen=True)
class WeightPreset:
    """Named weights; `units` is how a simulated person reads them by default (RL applies them as raw weights)."""

    feature_names: tuple[str, ...]
    values: tuple[float, ...]
    units: str
    note: str

    def __post_init__(self) -> None:
        check_names(self.feature_names, "a preset's feature_names")
        if len(self.values) != len(self.feature_names):
            raise ValueError(f"{len(self.values)} values for the features {list(self.feature_names)}")
        if self.units not in UNITS:
            raise ValueError(f"units must be one of {UNITS}, got {self.units!r}")


def _preset(names: Sequence[str], values, units: str, note: str) -> WeightPreset:
    return WeightPreset(tuple(names), tuple(float(v) for v in values), units, note)


PRESETS: dict[str, WeightPreset] = {
    "hand": _preset(FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, "scaled", "the paper's hand-designed weights (Table 2)"),
    "paper": _preset(FEATURE_NAMES, PAPER_LEARNED_WEIGHTS, "scaled", "the paper's learned weights (Table 2)"),
    **{name: _preset(FEATURE_NAMES, w, "raw", f"the simulated person '{name}' (features.PERSONAS_RAW)")
       for name, w in PERSONAS_RAW.items()},
    "highway": _preset(HIGHWAY_FEATURES, highway_linear_weights(), "raw",
                       "highway-env's default HighwayEnv reward, as weights over its four named terms"),
}


def get_preset(name: str) -> WeightPreset:
    """The preset called `name`; ValueError naming the known ones."""
    if name not in PRESETS:
        raise ValueError(f"no weight preset {name!r}; known: {', '.join(sorted(PRESETS))}")
    return PRESETS[name]


def person_weights(spec: str, features: Sequence[str] | int, seed: int) -> tuple[np.ndarray, str]:
    """A simulated person's w* over `features` (feature names, or only their count) and the units it is given in by
    default ("raw" for a preset given in raw units, else "scaled"). spec: a preset (PRESETS), random, numbers in the
    features' order (w1,w2,...) or weights by name (name=w,...: every feature named once). ValueError otherwise."""
    names = None if isinstance(features, int | np.integer) else tuple(features)
    d = len(names) if names is not None else int(features)
    units = "scaled"
    if spec in PRESETS:
        preset = PRESETS[spec]
        units = preset.units
        w = preset.values if names is None else align(preset.values, preset.feature_names, names, what=spec)
    elif spec == "random":
        w = np.random.default_rng([seed, 3]).standard_normal(d)
    elif "=" in spec:
        if names is None:
            raise ValueError("name=value weights: the spec needs the trajectory set's feature names")
        pairs = [item.partition("=") for item in spec.split(",")]
        given = [k.strip() for k, _, _ in pairs]
        if len(set(given)) != len(given) or mismatch(given, names):
            problem = mismatch(given, names) or "a name is given twice"
            raise ValueError(f"the weights must name each feature of the set once: {problem} (features "
                             f"{list(names)})")
        try:
            w = align([float(v) for _, _, v in pairs], given, names)
        except ValueError as exc:
            raise ValueError(f"not name=number pairs: {exc}") from exc
    else:
        try:
            w = np.array([float(v) for v in spec.split(",")])
        except ValueError:
            raise ValueError(f"not a list of numbers, name=value pairs nor a preset ({', '.join(sorted(PRESETS))})"
                             ) from None
    w = np.asarray(w, np.float64)
    if w.shape != (d,):
        raise ValueError(f"it has {w.size} numbers but the trajectory set has {d} features"
                         + (f" ({', '.join(names)})" if names is not None else ""))
    if not np.all(np.isfinite(w)) or np.linalg.norm(w) == 0:
        raise ValueError("the weights must be finite and not all zero")
    return w, units
