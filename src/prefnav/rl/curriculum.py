"""A curriculum toward the paper's task: start/goal pairs with longer routes and a tighter goal radius, stage by
stage, as the training success rate rises.

`CurriculumConfig` is the schedule (stages of a route-length bound and a goal radius, the last one usually the
town's whole draw at 0.5 m); `CurriculumPairs` is the env wrapper that draws a stage's pairs and sets its radius;
`advance` is the rule, a pure function of the stage's recent outcomes; `rl.callbacks.CurriculumCallback` applies
it to the training envs and keeps its state in checkpoints. Evaluation envs never wrap it: they
measure the final task from the first step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from prefnav.config import strict_from_dict
from prefnav.rl.wrappers import reset_among, route_lengths
from prefnav.sim.episode import pair_ok_matrix


@dataclass(frozen=True)
class Stage:
    """One stage: pairs whose route is at most max_route_m long (None: the env's own whole draw), and the radius
    within which the goal counts as reached."""

    max_route_m: float | None
    success_radius_m: float

    def __post_init__(self) -> None:
        if self.max_route_m is not None and not self.max_route_m > 0:
            raise ValueError(f"max_route_m must be > 0 or None, got {self.max_route_m}")
        if not self.success_radius_m > 0:
            raise ValueError(f"success_radius_m must be > 0, got {self.success_radius_m}")


@dataclass(frozen=True)
class CurriculumConfig:
    """The stages, in order, and when to leave one: `advance_at` success over its last `window` episodes."""

    stages: tuple[Stage, ...]
    advance_at: float = 0.6
    window: int = 50
    min_route_m: float = 0.0

    def __post_init__(self) -> None:
        stages = tuple(s if isinstance(s, Stage) else Stage(**s) for s in self.stages)
        object.__setattr__(self, "stages", stages)
        if not stages:
            raise ValueError("a curriculum needs at least one stage")
        bounds = [math.inf if s.max_route_m is None else s.max_route_m for s in stages]
        radii = [s.success_radius_m for s in stages]
        if any(b1 < b0 for b0, b1 in zip(bounds, bounds[1:], strict=False)) or \
                any(r1 > r0 for r0, r1 in zip(radii, radii[1:], strict=False)):
            raise ValueError("each stage must be at least as hard as the one before: route bounds that do not "
                             f"shrink and radii that do not grow, got {stages}")
        if not 0 < self.advance_at <= 1:
            raise ValueError(f"advance_at must be in (0, 1], got {self.advance_at}")
        if self.window < 1:
            raise ValueError(f"window must be >= 1, got {self.window}")
        if not 0 <= self.min_route_m < min(bounds):
            raise ValueError(f"min_route_m must be in [0, the first bound), got {self.min_route_m}")

    @property
    def final(self) -> Stage:
        return self.stages[-1]

    def to_dict(self) -> dict[str, Any]:
        return {"stages": [{"max_route_m": s.max_route_m, "success_radius_m": s.success_radius_m}
                           for s in self.stages],
                "advance_at": self.advance_at, "window": self.window, "min_route_m": self.min_route_m}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CurriculumConfig:
        return strict_from_dict(cls, {**d, "stages": tuple(Stage(**s) for s in d.get("stages", ()))})


class CurriculumState(NamedTuple):
    """Where training is: the stage, and the outcomes (success or not) of its episodes so far, newest last."""

    stage: int = 0
    outcomes: tuple[bool, ...] = ()


def advance(state: CurriculumState, success: bool, config: CurriculumConfig) -> CurriculumState:
    """The state after one more training episode: the next stage (with no outcomes yet) once the last `window`
    episodes of this one succeeded at `advance_at` or more; the last stage is kept."""
    outcomes = (*state.outcomes, bool(success))[-config.window:]
    last = len(config.stages) - 1
    if state.stage < last and len(outcomes) == config.window and np.mean(outcomes) >= config.advance_at:
        return CurriculumState(state.stage + 1, ())
    return CurriculumState(state.stage, outcomes)


class CurriculumPairs(gym.Wrapper):
    """Reset draws (start, goal) uniformly among the pairs of the current stage (route length in [min_route_m,
    max_route_m]) and sets the env's goal radius to the stage's; a stage with no bound resets as the env does
    (its whole draw). `set_stage(k)` moves on (the callback calls it through the vector env)."""

    def __init__(self, env: gym.Env, config: CurriculumConfig, stage: int = 0):
        super().__init__(env)
        self.curriculum = config
        self._lengths = route_lengths(env.unwrapped.town)
        self.stage = -1
        self.pairs = np.zeros((0, 2), dtype=np.int64)
        self.set_stage(stage)

    def set_stage(self, k: int) -> int:
        """Move to stage k (its pairs and radius, from the next reset on); returns the number of its pairs."""
        if not 0 <= k < len(self.curriculum.stages):
            raise ValueError(f"stage {k} is not one of the curriculum's {len(self.curriculum.stages)}")
        stage = self.curriculum.stages[k]
        base = self.env.unwrapped
        if stage.max_route_m is None:
            self.pairs = np.zeros((0, 2), dtype=np.int64)
        else:
            ok = (self._lengths >= self.curriculum.min_route_m) & (self._lengths <= stage.max_route_m)
            self.pairs = np.argwhere(ok)
            if len(self.pairs) == 0:
                raise ValueError(f"no spawn pair has a route of {self.curriculum.min_route_m}..{stage.max_route_m} "
                                 "m in this town")
        base.config = base.config.replace(success_radius_m=stage.success_radius_m)
        self.stage = k
        if stage.max_route_m is not None:
            return len(self.pairs)
        return int(pair_ok_matrix(base.town.spawn, base.config.min_start_goal_dist_m).sum())  # the env's own draw

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return reset_among(self.env, self.pairs, seed, options)  # no pairs (a whole-draw stage): the env's own


def parse_stages(text: str) -> tuple[Stage, ...]:
    """'40:2,70:2,70:1,all:0.5' → stages (route bound in metres or `all`, then the goal radius in metres)."""
    stages = []
    for item in text.split(","):
        bound, sep, radius = item.strip().partition(":")
        if not sep:
            raise ValueError(f"a stage is BOUND_M:RADIUS_M (BOUND_M may be 'all'), got {item!r}")
        try:
            stages.append(Stage(None if bound.strip() == "all" else float(bound), float(radius)))
        except ValueError as exc:
            raise ValueError(f"stage {item!r}: {exc}") from exc
    return tuple(stages)


def stages_text(stages: Sequence[Stage]) -> str:
    """The inverse of parse_stages."""
    return ",".join(f"{'all' if s.max_route_m is None else f'{s.max_route_m:g}'}:{s.success_radius_m:g}"
                    for s in stages)
