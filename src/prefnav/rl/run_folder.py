"""A `prefnav train` run folder: its config.json record (TrainConfig, reward weights, their source), reading it
back, loading its models with the backend they were trained with, and its latest checkpoint."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefnav.features import FEATURE_NAMES
from prefnav.rl.envs import EnvSpec
from prefnav.rl.models import load_model
from prefnav.rl.train_config import TrainConfig
from prefnav.weights_file import RewardWeights, weights_from_record


def run_record(config: TrainConfig, spec: EnvSpec, weights_source: str) -> dict[str, Any]:
    """What config.json holds: {"train": config, "w_raw", "feature_names" (null: the env's own reward),
    "weights_source"}."""
    own = spec.w_raw is None
    return {"train": config.to_dict(), "w_raw": None if own else list(spec.w_raw),
            "feature_names": None if own else list(spec.feature_names), "weights_source": weights_source}


def record_weights(record: Mapping[str, Any]) -> RewardWeights | None:
    """The reward weights a training folder's config.json names (None: the env's own reward)."""
    return weights_from_record(dict(record))


def named_weights(record: Mapping[str, Any]) -> dict[str, float] | None:
    """A record's weights by feature name (a record from before feature_names: the town's)."""
    if record.get("w_raw") is None:
        return None
    return dict(zip(record.get("feature_names") or FEATURE_NAMES, record["w_raw"], strict=True))


@dataclass(frozen=True)
class TrainedRun:
    """A run folder read back: its config and reward weights (None: the env's own reward)."""

    folder: Path
    config: TrainConfig
    weights: RewardWeights | None

    @property
    def spec(self) -> EnvSpec:
        return self.config.env_spec(self.weights)

    def load_model(self, path: Path, env=None):
        """A saved model of this run (e.g. folder / "best_model.zip") with the run's algorithm and backend."""
        return load_model(self.config.agent, Path(path), env=env)


def read_run(folder: Path) -> TrainedRun:
    """The run in `folder` (its config.json, nested or the flat layout of older runs); ValueError, KeyError or
    TypeError when it is not a readable training config."""
    record = json.loads((Path(folder) / "config.json").read_text())
    return TrainedRun(Path(folder), TrainConfig.from_dict(record["train"]), record_weights(record))


def latest_checkpoint(out: Path) -> Path | None:
    """The checkpoint folder checkpoints/latest.json names (None: no checkpoint yet)."""
    pointer = Path(out) / "checkpoints" / "latest.json"
    if not pointer.exists():
        return None
    return Path(out) / "checkpoints" / json.loads(pointer.read_text())["dir"]
