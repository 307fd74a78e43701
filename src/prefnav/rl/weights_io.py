"""Reward weights for RL: a preference learner's weights.json (its w_raw and feature_names) or a named preset."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prefnav.features import FEATURE_NAMES
from prefnav.named_weights import PRESETS, align, check_names

DEFAULT = "default"  # `train --weights default`: the env's own reward


@dataclass(frozen=True)
class RewardWeights:
    """w_raw applied to the raw step features φ_t named `feature_names`; `source` says where they came from."""

    w_raw: tuple[float, ...]
    source: str = ""
    feature_names: tuple[str, ...] = FEATURE_NAMES

    def __post_init__(self) -> None:
        names = check_names(self.feature_names)
        object.__setattr__(self, "feature_names", names)
        w = np.asarray(self.w_raw, dtype=np.float64)
        if w.shape != (len(names),):
            raise ValueError(f"{w.size} weights for the {len(names)} features {list(names)}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"weights must be finite, got {list(self.w_raw)}")
        if not np.any(w):
            raise ValueError("weights are all zero: the reward would be 0 for everything")
        object.__setattr__(self, "w_raw", tuple(float(x) for x in w))

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self.w_raw, dtype=np.float64)

    def aligned(self, feature_names: Sequence[str]) -> RewardWeights:
        """The same weights in the order of `feature_names`; ValueError naming missing / extra features."""
        w = align(self.w_raw, self.feature_names, tuple(feature_names), what=f"the weights ({self.source})")
        return RewardWeights(tuple(w), self.source, tuple(feature_names))

    def to_json(self) -> dict:
        return {"feature_names": list(self.feature_names), "w_raw": list(self.w_raw), "source": self.source}


def weights_from_record(record: dict) -> RewardWeights | None:
    """The reward weights a training folder's config.json holds (None: the env's own reward); ValueError / KeyError /
    TypeError when they are unusable. A record from before feature_names is over FEATURE_NAMES."""
    if record["w_raw"] is None:
        return None
    return RewardWeights(tuple(record["w_raw"]), source=str(record.get("weights_source") or "config.json"),
                         feature_names=tuple(record.get("feature_names") or FEATURE_NAMES))


def load_weights(spec: str | Path, allow_incomplete: bool = False,
                 feature_names: Sequence[str] | None = None) -> RewardWeights:
    """`spec` is a preset name (named_weights.PRESETS) or the path of a weights.json; with `feature_names`, the
    weights are matched to them by name. Raises ValueError on a bad file, on names that do not match, and on a
    study that is not complete (`complete` false or no answers) unless allow_incomplete."""
    weights = _read(spec, allow_incomplete)
    return weights if feature_names is None else weights.aligned(feature_names)


def _read(spec: str | Path, allow_incomplete: bool) -> RewardWeights:
    spec_s = str(spec)
    if spec_s in PRESETS:
        p = PRESETS[spec_s]
        return RewardWeights(p.values, source=spec_s, feature_names=p.feature_names)
    if spec_s == DEFAULT:
        raise ValueError("'default' is the env's own reward, not a weight vector")
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"weights: {spec_s!r} is neither a preset ({', '.join(sorted(PRESETS))}) nor an existing "
                         "file")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    if "w_raw" not in data:
        raise ValueError(f"{path}: no 'w_raw' field")
    names, raw = data.get("feature_names"), data["w_raw"]
    if not isinstance(names, list):
        raise ValueError(f"{path}: feature_names must be a list of names, got {names!r}")
    if not isinstance(raw, list) or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in raw):
        raise ValueError(f"{path}: w_raw must be a list of {len(names)} numbers, one per feature of feature_names, "
                         f"got {raw!r}")
    if not allow_incomplete and (data.get("complete") is False or data.get("n_answers") == 0):
        raise ValueError(f"{path}: the study is not complete ({data.get('n_answers')} answers): finish it, or "
                         "pass --allow-incomplete to train on its current estimate")
    try:
        return RewardWeights(tuple(float(x) for x in raw), source=str(path), feature_names=tuple(names))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
