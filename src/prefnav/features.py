"""The six named driving sub-rewards (paper Section 6.2): per-step features φ_t, trajectory features Φ(ξ) = Σ_t φ_t,
and per-feature scaling for learning (weights export on the unit sphere in scaled units and in raw units).

Each feature carries its own sign as in the paper: success +1, collision −3, long_time −1, timeout −1,
potential = d(t−1) − d(t) in metres (positive when approaching the goal, Eq. 8), velocity (Eq. 9, km/h).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

FEATURE_NAMES: tuple[str, ...] = ("success", "collision", "long_time", "timeout", "potential", "velocity")
D_FEATURES = len(FEATURE_NAMES)

R_SUCCESS = 1.0
R_COLLISION = -3.0
R_LONG_TIME = -1.0
R_TIMEOUT = -1.0
V_LOW_KMH = 25.0
V_HIGH_KMH = 50.0

# Table 2 of the paper, in the order of FEATURE_NAMES.
PAPER_LEARNED_WEIGHTS = np.array([0.4099, 0.038, 0.5687, -0.1763, 0.6869, 0.0643])
HAND_DESIGNED_WEIGHTS = np.array([0.20, 0.40, 0.50, 0.50, 0.40, 0.30])
# Simulated people, in raw units (reward per unit of each feature; the features carry their signs), so a person is
# the same person whatever pool or scaling a study uses. Per drive: arriving, a crash (feature −3), running out of
# steps, timing out, each metre of progress, each km/h·step outside the 25-50 km/h band. Only differences between
# the endings reach a preference (prefnav.identify); for each person a crash is the worst ending.
# navigator wants to arrive: +1 for arriving, −1 a crash, −0.5 the step limit, −0.7 a timeout, +1 per 100 m.
# cautious fears a crash above all (−2.5) and hardly minds slowness; hurried wants progress and hates stalling.
# The paper's Table 2 weights, read in scaled units, *reward* a timeout (−0.1763 × −1): SAC trained on weights
# learned from them stands still.
PERSONAS_RAW: dict[str, np.ndarray] = {
    "navigator": np.array([1.0, 1.0 / 3.0, 0.5, 0.7, 0.01, 4e-5]),
    "cautious": np.array([0.6, 2.5 / 3.0, 0.2, 0.5, 0.005, 1e-4]),
    "hurried": np.array([1.0, 0.5, 1.0, 1.2, 0.02, 1e-4]),
}


# The sign each weight must have for the reward to mean what the feature definitions say (every feature already
# carries its sign: a positive collision weight penalises a crash), and what a reward with the opposite sign does.
IMPLIED_SIGNS: dict[str, int] = {name: 1 for name in FEATURE_NAMES}
# The weights a study's target must settle the sign of: a reward that does not reward arriving, or pays for a
# crash, trains a policy that does neither what the person wanted nor anything safe.
SETTLE_SIGNS: tuple[str, ...] = ("success", "collision")
WRONG_SIGN_MEANS: dict[str, str] = {
    "success": "does not reward arriving",
    "collision": "pays for a crash",
    "long_time": "pays for running out of time",
    "timeout": "pays for standing still",
    "potential": "pays for driving away from the goal",
    "velocity": "pays for driving outside the 25-50 km/h band",
}


# What a positive weight on each feature means, in one plain line (the page shows it beside the weight's sign).
FEATURE_NOTES: dict[str, str] = {
    "success": "+1 when the car reaches the goal, so a positive weight rewards arriving",
    "collision": "−3 per crash, so a positive weight penalises crashes",
    "long_time": "−1 when the drive runs out of steps, so a positive weight penalises running out of time",
    "timeout": "−1 when the car stands still too long, so a positive weight penalises standing still",
    "potential": "metres gained toward the goal each step, so a positive weight rewards progress",
    "velocity": "km/h outside the 25–50 km/h band, counted negative, so a positive weight penalises driving too "
                "slow or too fast",
}


@dataclass(frozen=True)
class FeatureConfig:
    """Thresholds of the step features (paper defaults)."""

    success_radius_m: float = 0.5
    v_low_kmh: float = V_LOW_KMH
    v_high_kmh: float = V_HIGH_KMH

    def __post_init__(self) -> None:
        if not self.success_radius_m > 0:
            raise ValueError(f"success_radius_m must be > 0, got {self.success_radius_m}")
        if not 0 <= self.v_low_kmh <= self.v_high_kmh:
            raise ValueError(f"need 0 <= v_low_kmh <= v_high_kmh, got {self.v_low_kmh}, {self.v_high_kmh}")


def velocity_reward(speed_kmh: np.ndarray | float, v_low_kmh: float = V_LOW_KMH,
                    v_high_kmh: float = V_HIGH_KMH) -> np.ndarray:
    """Eq. 9: v − 25 below the band, 0 inside [25, 50] km/h, 50 − v above it."""
    v = np.asarray(speed_kmh, dtype=np.float64)
    return np.where(v < v_low_kmh, v - v_low_kmh, np.where(v > v_high_kmh, v_high_kmh - v, 0.0))


def step_features(*, prev_dist_m: np.ndarray | float, dist_m: np.ndarray | float, speed_kmh: np.ndarray | float,
                  success: np.ndarray | bool, collision: np.ndarray | bool, long_time: np.ndarray | bool,
                  timeout: np.ndarray | bool, config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """φ_t for one step or a batch of steps (all inputs broadcast); returns (..., 6) float64 in FEATURE_NAMES order."""
    success = np.asarray(success, dtype=bool)
    collision = np.asarray(collision, dtype=bool)
    long_time = np.asarray(long_time, dtype=bool)
    timeout = np.asarray(timeout, dtype=bool)
    potential = np.asarray(prev_dist_m, dtype=np.float64) - np.asarray(dist_m, dtype=np.float64)
    velocity = velocity_reward(speed_kmh, config.v_low_kmh, config.v_high_kmh)
    cols = np.broadcast_arrays(R_SUCCESS * success, R_COLLISION * collision, R_LONG_TIME * long_time,
                               R_TIMEOUT * timeout, potential, velocity)
    return np.stack([c.astype(np.float64) for c in cols], axis=-1)


def features_dict(phi: np.ndarray) -> dict[str, float]:
    """Name the columns of one φ_t (for `info["features"]`)."""
    return {name: float(v) for name, v in zip(FEATURE_NAMES, phi, strict=True)}


def trajectory_features(step_phi: np.ndarray) -> np.ndarray:
    """Φ(ξ) = Σ_t φ_t over the time axis (second to last)."""
    return np.asarray(step_phi, dtype=np.float64).sum(axis=-2)


class FeatureScaling(NamedTuple):
    """Per-feature divisors: learning uses Φ / scale; w_raw = w / scale so that w_raw·Φ = w·(Φ / scale)."""

    scale: np.ndarray  # (d,), > 0

    def apply(self, phi: np.ndarray) -> np.ndarray:
        return np.asarray(phi, dtype=np.float64) / self.scale

    def to_raw(self, w_scaled: np.ndarray) -> np.ndarray:
        return np.asarray(w_scaled, dtype=np.float64) / self.scale

    def to_scaled(self, w_raw: np.ndarray) -> np.ndarray:
        """Inverse of to_raw, renormalised onto the unit sphere."""
        w = np.asarray(w_raw, dtype=np.float64) * self.scale
        return w / np.linalg.norm(w)


SCALINGS: tuple[str, ...] = ("std", "terminal_max_std")


def is_terminal(column: np.ndarray) -> bool:
    """A terminal indicator over a set: every Φ value is 0 or one other value (e.g. collision: 0 or −3)."""
    vals = np.unique(np.asarray(column, dtype=np.float64))
    return len(vals) <= 2 and bool(np.any(vals == 0.0))


def fit_scaling(phi: np.ndarray, method: str = "std") -> FeatureScaling:
    """Per-feature divisors over the set (1 where a feature is constant).

    std: each feature's standard deviation over the set. terminal_max_std: the same for continuous features; a
    terminal indicator (values 0 or c only) is divided by |c|/2, the largest standard deviation it can have (an
    event in half the drives), which does not shrink when the event is rare. (Its std, |c|·sqrt(p(1 − p)), is
    0.14 |c| for a 1-in-50 event: its raw weight, and that weight's uncertainty, would be multiplied by 7.)
    """
    phi = np.asarray(phi, dtype=np.float64)
    if phi.ndim != 2:
        raise ValueError(f"Φ must be (N, d), got shape {phi.shape}")
    if method not in SCALINGS:
        raise ValueError(f"unknown scaling {method!r}; choose from {SCALINGS}")
    with np.errstate(over="ignore"):  # a spread too large for float64 is inf: callers refuse it
        scale = phi.std(axis=0)
    if method == "terminal_max_std":
        for j in range(phi.shape[1]):
            if is_terminal(phi[:, j]):
                scale[j] = np.abs(phi[:, j]).max() / 2.0
    return FeatureScaling(scale=np.where(scale > 1e-12, scale, 1.0))


def identity_scaling(d: int) -> FeatureScaling:
    return FeatureScaling(scale=np.ones(d))


def unit(w: np.ndarray) -> np.ndarray:
    """w / ‖w‖ along the last axis."""
    w = np.asarray(w, dtype=np.float64)
    return w / np.linalg.norm(w, axis=-1, keepdims=True)
