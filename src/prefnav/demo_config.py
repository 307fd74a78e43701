"""The demo's settings: its presets (the four stages' sizes) and DemoConfig, the choices `prefnav demo` takes.

Apart from the pipeline (prefnav.demo), so that `prefnav demo`'s parser reads the presets without importing it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

DEFAULT_BACKEND = "sbx"  # SAC on JAX: docs/benchmarks.md, `prefnav bench rl`
EVAL_SEED = 50_000  # evaluation episode k starts from reset(seed=EVAL_SEED + k), as `prefnav evaluate`
SIMS = ("town", "town10hd", "carla")


@dataclass(frozen=True)
class DemoPreset:
    """Sizes of the demo's four stages."""

    n_trajectories: int
    max_queries: int  # the budget; the study stops earlier once the expected cosine reaches stop_at
    stop_at: float
    samples: int
    train_preset: str
    train_steps: int | None  # None: the train preset's own budget
    eval_episodes: int
    videos: int
    drive_steps: int = 1000  # the pool's drives' step limit (`prefnav generate --max-steps`)
    relabel: float = 0.5  # share of SAC's replay batches relabelled with reached goals (docs/benchmarks.md)

    def __post_init__(self) -> None:
        if self.n_trajectories < 2 or self.max_queries < 1 or self.samples < 1 or self.eval_episodes < 1:
            raise ValueError("need n_trajectories >= 2, max_queries >= 1, samples >= 1 and eval_episodes >= 1")
        if not 0 <= self.videos <= self.eval_episodes or self.drive_steps < 1:
            raise ValueError("need 0 <= videos <= eval_episodes and drive_steps >= 1")


PRESETS = {
    "default": DemoPreset(n_trajectories=50, max_queries=150, stop_at=0.95, samples=1000, train_preset="cpu",
                          train_steps=30_000, eval_episodes=20, videos=2),
    "smoke": DemoPreset(n_trajectories=14, max_queries=4, stop_at=0.95, samples=200, train_preset="smoke",
                        train_steps=None, eval_episodes=2, videos=1, drive_steps=150),
}

# the loop's round sizes per demo preset (the study's budget, stopping rule and SAC budget are the demo's own)
LOOP_PRESETS = {
    "default": {"answers_per_round": 5, "drives": 8, "sample_policies": 1, "sample_drives": 4, "round_steps": 8_000},
    "smoke": {"answers_per_round": 2, "max_answers_per_round": 3, "drives": 2, "sample_policies": 0, "sample_drives": 2,
              "round_steps": 150},
}


@dataclass(frozen=True)
class DemoConfig:
    """One demo: a preset's sizes with the choices `prefnav demo` takes (None: the preset's)."""

    preset: str = "default"
    seed: int = 0
    true_weights: str = "navigator"  # the simulated person's w* (named_weights.person_weights)
    protocol: str = "designed"  # the query pool: designed or paper (generation.GenerationConfig)
    stop_at: float | None = None
    max_queries: int | None = None
    train_steps: int | None = None
    rounds: int = 0  # closed-loop rounds after the study (closed_loop.run_loop); 0: none
    backend: str | None = None  # SAC's backend (None: sbx; a resumed training stage keeps its own)
    sim: str = "town"  # where the drives and SAC run: town, town10hd or carla
    carla: Mapping[str, Any] = field(default_factory=dict)  # with sim carla: CarlaConfig fields over its env vars

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown demo preset {self.preset!r}; choose from {sorted(PRESETS)}")
        if not 0 < self.study_stop_at < 1 or self.study_budget < 1:
            raise ValueError("--stop-at must be in (0, 1) and --max-queries >= 1")
        if self.rounds < 0:
            raise ValueError("--rounds must be >= 0")
        if self.protocol not in ("designed", "paper") or self.sim not in SIMS:
            raise ValueError(f"protocol must be designed or paper and sim one of {SIMS}")
        if self.backend not in (None, "sb3", "sbx"):
            raise ValueError(f"backend must be sb3 or sbx, got {self.backend!r}")
        if self.rounds and (self.sim != "town" or self.protocol != "designed"):
            raise ValueError("--rounds runs on the embedded town with a designed pool (--sim town, --protocol "
                             "designed)")

    @property
    def sizes(self) -> DemoPreset:
        return PRESETS[self.preset]

    @property
    def study_stop_at(self) -> float:
        return self.stop_at if self.stop_at is not None else self.sizes.stop_at

    @property
    def study_budget(self) -> int:
        return self.max_queries if self.max_queries is not None else self.sizes.max_queries

    @property
    def sac_steps(self) -> int | None:
        """SAC's budget (None: the train preset's)."""
        return self.train_steps if self.train_steps is not None else self.sizes.train_steps
