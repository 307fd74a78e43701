"""Reward weights for RL: a preference learner's weights.json (its w_raw) or the "hand" / "paper" presets."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PAPER_LEARNED_WEIGHTS

PRESETS: dict[str, np.ndarray] = {"hand": HAND_DESIGNED_WEIGHTS, "paper": PAPER_LEARNED_WEIGHTS}


@dataclass(frozen=True)
class RewardWeights:
    """w_raw applied to the raw step features φ_t (FEATURE_NAMES order); `source` says where they came from."""

    w_raw: tuple[float, ...]
    source: str

    def __post_init__(self) -> None:
        w = np.asarray(self.w_raw, dtype=np.float64)
        if w.shape != (len(FEATURE_NAMES),):
            raise ValueError(f"need {len(FEATURE_NAMES)} weights ({', '.join(FEATURE_NAMES)}), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"weights must be finite, got {list(self.w_raw)}")

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self.w_raw, dtype=np.float64)

    def to_json(self) -> dict:
        return {"feature_names": list(FEATURE_NAMES), "w_raw": list(self.w_raw), "source": self.source}


def load_weights(spec: str | Path) -> RewardWeights:
    """`spec` is "hand", "paper" or the path of a weights.json; raises ValueError on a bad file."""
    spec_s = str(spec)
    if spec_s in PRESETS:
        return RewardWeights(tuple(float(x) for x in PRESETS[spec_s]), source=spec_s)
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"weights: {spec_s!r} is neither 'hand', 'paper' nor an existing file")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    names = data.get("feature_names")
    if names is None or list(names) != list(FEATURE_NAMES):
        raise ValueError(f"{path}: feature_names must be {list(FEATURE_NAMES)}, got {names}")
    if "w_raw" not in data:
        raise ValueError(f"{path}: no 'w_raw' field")
    try:
        w = tuple(float(x) for x in data["w_raw"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: w_raw must be a list of numbers: {exc}") from exc
    try:
        return RewardWeights(w, source=str(path))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
