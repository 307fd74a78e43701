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
        if not np.any(w):
            raise ValueError("weights are all zero: the reward would be 0 for everything")

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self.w_raw, dtype=np.float64)

    def to_json(self) -> dict:
        return {"feature_names": list(FEATURE_NAMES), "w_raw": list(self.w_raw), "source": self.source}


def load_weights(spec: str | Path, allow_incomplete: bool = False) -> RewardWeights:
    """`spec` is "hand", "paper" or the path of a weights.json; raises ValueError on a bad file, and on a study
    that is not complete (`complete` false or no answers) unless allow_incomplete."""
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
    raw = data["w_raw"]
    if not isinstance(raw, list) or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in raw):
        raise ValueError(f"{path}: w_raw must be a list of {len(FEATURE_NAMES)} numbers, got {raw!r}")
    w = tuple(float(x) for x in raw)
    if not allow_incomplete and (data.get("complete") is False or data.get("n_answers") == 0):
        raise ValueError(f"{path}: the study is not complete ({data.get('n_answers')} answers): finish it, or "
                         "pass --allow-incomplete to train on its current estimate")
    try:
        return RewardWeights(w, source=str(path))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
