"""TrainConfig: one training run as three parts — the agent (algorithm, backend, sizes), the env, and the evaluation
and checkpoint cadence — with its config.json form (the nested layout, and the flat layout of older run folders)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from prefnav.config import strict_from_dict
from prefnav.features import FEATURE_NAMES
from prefnav.rl.drlndt import TransformerConfig
from prefnav.rl.envs import EnvConfig, EnvSpec
from prefnav.weights_file import RewardWeights

ALGOS = ("sac", "drlndt", "dqn")
BACKENDS = ("sb3", "sbx")  # sb3: Stable-Baselines3 on torch; sbx: SBX, the same SAC in JAX / Flax (rl/sbx_sac.py)


@dataclass(frozen=True)
class DqnConfig:
    """DQN's own settings (SB3 names); the defaults are highway-env's documented DQN example."""

    target_update_interval: int = 50
    exploration_fraction: float = 0.1
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    tau: float = 1.0  # 1: the target network is copied every target_update_interval steps

    def __post_init__(self) -> None:
        if self.target_update_interval < 1:
            raise ValueError(f"target_update_interval must be >= 1, got {self.target_update_interval}")
        if not (0 < self.exploration_fraction <= 1 and 0 <= self.exploration_final_eps <= self.exploration_initial_eps
                <= 1 and 0 < self.tau <= 1):
            raise ValueError("need 0 < exploration_fraction <= 1, 0 <= final eps <= initial eps <= 1, 0 < tau <= 1")


@dataclass(frozen=True)
class AgentConfig:
    """The learner. Paper (Table 1): buffer 65,536, lr 1e-4..1e-3, γ 0.99, batch 128, 50 M steps.

    `backend` is the implementation of the algorithm, with the same hyperparameters: sb3 or sbx (sac and drlndt).
    A run folder records it and its models load with it; a config.json from before backends was sb3."""

    algo: str = "sac"
    backend: str = "sb3"
    steps: int = 20_000
    seed: int = 0
    n_envs: int = 1
    buffer_size: int = 65_536
    batch_size: int = 128
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    learning_starts: int = 1_000
    train_freq: int = 1
    gradient_steps: int = 1
    net_arch: tuple[int, ...] = (256, 256)
    transformer: TransformerConfig = TransformerConfig()
    reward_scale: float = 1.0
    dqn: DqnConfig = DqnConfig()
    relabel: float = 0.0  # share of each replay batch shown with a goal reached later (drive envs; rl.relabel)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.backend == "sbx" and self.algo == "dqn":  # sbx's DQN lacks SB3's gradient clipping (norm 10)
            raise ValueError("the sbx backend trains sac and drlndt; train dqn with the sb3 backend")
        for name in ("steps", "n_envs", "buffer_size", "batch_size", "train_freq", "gradient_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {self.learning_starts}")
        if not (self.learning_rate > 0 and 0 < self.gamma <= 1 and 0 < self.tau <= 1 and self.reward_scale > 0):
            raise ValueError("need learning_rate > 0, 0 < gamma <= 1, 0 < tau <= 1, reward_scale > 0")
        if not 0 <= self.relabel <= 1 or (self.relabel and self.algo == "dqn"):
            raise ValueError(f"relabel must be in [0, 1] (SAC and DRLNDT only), got {self.relabel} for {self.algo}")
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"net_arch must be positive layer widths, got {self.net_arch}")
        if isinstance(self.transformer, Mapping):
            object.__setattr__(self, "transformer", strict_from_dict(TransformerConfig, self.transformer))
        if isinstance(self.dqn, Mapping):
            object.__setattr__(self, "dqn", strict_from_dict(DqnConfig, self.dqn))
        object.__setattr__(self, "net_arch", tuple(int(x) for x in self.net_arch))

    @property
    def history_len(self) -> int:
        """Frames per observation window: DRLNDT's n, 0 (a flat state) for SAC and DQN."""
        return self.transformer.history_len if self.algo == "drlndt" else 0


@dataclass(frozen=True)
class EvalConfig:
    """Training metrics, periodic evaluation and checkpoints: how often, how many episodes, on which seeds."""

    metrics_window: int = 100  # episodes in the paper's mean_length / mean_reward window
    eval_freq: int = 5_000
    eval_episodes: int = 5
    eval_seed: int = 10_000  # evaluation episode k starts from reset(seed=eval_seed + k)
    checkpoint_freq: int = 5_000
    keep_candidates: int = 0  # the periodic evaluations' best snapshots kept in candidates/ for the validation choice
    select_episodes: int = 0  # > 0: after training, best_model.zip is chosen on this many validation episodes
    select_seed: int = 20_000  # validation episode k starts from reset(seed=select_seed + k)

    def __post_init__(self) -> None:
        for f in fields(self):
            least = 0 if f.name in ("keep_candidates", "select_episodes") else 1
            if f.name not in ("eval_seed", "select_seed") and getattr(self, f.name) < least:
                raise ValueError(f"{f.name} must be >= {least}, got {getattr(self, f.name)}")
        if self.select_episodes and seed_ranges_overlap((self.eval_seed, self.eval_episodes),
                                                        (self.select_seed, self.select_episodes)):
            raise ValueError(f"the validation episodes (seeds {self.select_seed} + 0..{self.select_episodes - 1}) "
                             f"overlap the periodic evaluation's ({self.eval_seed} + 0..{self.eval_episodes - 1})")


def seed_ranges_overlap(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether the episode seeds first + 0..n-1 of two (first, n) ranges share one."""
    return a[0] < b[0] + b[1] and b[0] < a[0] + a[1]


PARTS: dict[str, type] = {"agent": AgentConfig, "env": EnvConfig, "eval": EvalConfig}
# the flat config.json of older run folders: its env keys by their old names
LEGACY_ENV_NAMES = {"env_factory": "factory", "env_kind": "kind"}


@dataclass(frozen=True)
class TrainConfig:
    """One training run: `agent` (what learns), `env` (where: EnvConfig) and `eval` (metrics, evaluation,
    checkpoints). Unknown keys are errors; config.json holds `to_dict()`."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        for name, cls in PARTS.items():
            if isinstance(getattr(self, name), Mapping):
                object.__setattr__(self, name, strict_from_dict(cls, getattr(self, name), f"TrainConfig.{name}"))
        if self.agent.algo == "drlndt" and self.env.kind == "gym":
            raise ValueError("DRLNDT reads the town's state history: use sac or dqn on a Gymnasium env")
        if self.agent.relabel and self.env.kind == "gym":
            raise ValueError("goal relabelling recomputes the town's goal features: not for a Gymnasium env")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """The nested layout {agent, env, eval}, or the flat one that run folders from before the split hold."""
        if set(data) <= set(PARTS):
            return strict_from_dict(cls, data)
        return cls.from_flat(data)

    @classmethod
    def from_flat(cls, data: Mapping[str, Any]) -> TrainConfig:
        """A flat config.json (one key per setting, env keys as env_factory / env_kind): each key to its part."""
        owner = {f.name: part for part, c in PARTS.items() for f in fields(c)}
        parts: dict[str, dict[str, Any]] = {part: {} for part in PARTS}
        unknown = []
        for key, value in data.items():
            name = LEGACY_ENV_NAMES.get(key, key)
            if name not in owner:
                unknown.append(key)
            else:
                parts[owner[name]][name] = value
        if unknown:
            raise ValueError(f"unknown TrainConfig keys {sorted(unknown)}; known: the parts {sorted(PARTS)} or "
                             f"the flat keys {sorted([*owner, *LEGACY_ENV_NAMES])}")
        return cls(**parts)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready nested layout (tuples as lists)."""
        return json.loads(json.dumps(asdict(self)))

    @property
    def history_len(self) -> int:
        return self.agent.history_len

    def env_spec(self, weights: RewardWeights | Sequence[float] | None) -> EnvSpec:
        """The env of this run with reward weights (numbers: over FEATURE_NAMES; None: the env's own reward)."""
        if weights is not None and not isinstance(weights, RewardWeights):
            weights = RewardWeights(tuple(float(x) for x in weights), feature_names=FEATURE_NAMES)
        w_raw, names = (None, ()) if weights is None else (weights.w_raw, weights.feature_names)
        return EnvSpec(self.env, w_raw=w_raw, feature_names=names or FEATURE_NAMES,
                       reward_scale=self.agent.reward_scale, history_len=self.history_len)

    def same_run(self, other: TrainConfig) -> bool:
        """Equal except for the step budget (what a resume may change)."""
        def key(c: TrainConfig) -> dict[str, Any]:
            return replace(c, agent=replace(c.agent, steps=1)).to_dict()

        return key(self) == key(other)


def with_overrides(config: TrainConfig, **parts: Mapping[str, Any]) -> TrainConfig:
    """`config` with fields of its parts changed, e.g. `agent={"steps": 10}`; None values (CLI flags left unset)
    are ignored."""
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown TrainConfig parts {unknown}; known: {sorted(PARTS)}")
    changed = {name: replace(getattr(config, name), **{k: v for k, v in changes.items() if v is not None})
               for name, changes in parts.items()}
    return replace(config, **changed)
