"""Train SB3 SAC (flat [latent, ego]), DRLNDT (SAC over a transformer on the history) or DQN (a discrete action
space, e.g. highway-env's meta-actions) on the w_raw·φ reward, or on a Gymnasium env's own reward.

The run folder holds config.json, metrics.csv/jsonl (one row per finished training episode: mean_length and
mean_reward over the last 100 episodes, success_rate over all so far), eval.csv/jsonl (periodic evaluation on
fixed seeded start/goal draws), best_model.zip (best evaluation reward), tb/ (TensorBoard), checkpoints/
(model + replay buffer + callback state, switched atomically through latest.json) and final.json when done.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import DQN, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from prefnav.features import FEATURE_NAMES
from prefnav.fsio import append_jsonl, atomic_write_bytes, atomic_write_csv, atomic_write_json, read_jsonl
from prefnav.rl import drlndt
from prefnav.rl.drlndt import TransformerConfig
from prefnav.rl.envs import DEFAULT_FACTORY, KINDS, ONE_WORLD_FACTORIES, EnvSpec, make_env, make_vec_env
from prefnav.rl.replay import HistoryReplayBuffer
from prefnav.rl.weights_io import RewardWeights, weights_from_record

ALGOS = ("sac", "drlndt", "dqn")
METRIC_FIELDS = ("timestep", "episodes", "mean_length", "mean_reward", "success_rate", "ep_length", "ep_reward",
                 "outcome", "steps_per_s")
EVAL_FIELDS = ("timestep", "mean_length", "mean_reward", "success_rate", "collision_rate", "mean_env_return", "best")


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


def algo_class(algo: str) -> type[BaseAlgorithm]:
    """The SB3 class that trains and loads `algo` (DRLNDT is SAC with its own policy and buffer)."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return DQN if algo == "dqn" else SAC


def auto_algo(action_space) -> str:
    """sac for a continuous (Box) action space, dqn for a Discrete one."""
    import gymnasium as gym

    if isinstance(action_space, gym.spaces.Box):
        return "sac"
    if isinstance(action_space, gym.spaces.Discrete):
        return "dqn"
    raise ValueError(f"no algorithm for the action space {action_space}: SAC needs a Box, DQN a Discrete space")


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Paper (Table 1): buffer 65,536, lr 1e-4..1e-3, γ 0.99, batch 128, 50 M steps."""

    algo: str = "sac"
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
    metrics_window: int = 100
    eval_freq: int = 5_000
    eval_episodes: int = 5
    eval_seed: int = 10_000
    checkpoint_freq: int = 5_000
    town: Mapping[str, Any] = field(default_factory=dict)
    vae_path: str | None = None
    env_factory: str = DEFAULT_FACTORY
    pixels: int = 0
    max_route_m: float | None = None
    min_route_m: float = 0.0
    min_throttle: float = -1.0
    env_kind: str = "drive"  # "drive": the town / CARLA; "gym": env_factory(**env_kwargs), any Gymnasium env
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    dqn: DqnConfig = DqnConfig()

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        for name in ("steps", "n_envs", "buffer_size", "batch_size", "train_freq", "gradient_steps",
                     "metrics_window", "eval_freq", "eval_episodes", "checkpoint_freq"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {self.learning_starts}")
        if not (self.learning_rate > 0 and 0 < self.gamma <= 1 and 0 < self.tau <= 1 and self.reward_scale > 0):
            raise ValueError("need learning_rate > 0, 0 < gamma <= 1, 0 < tau <= 1, reward_scale > 0")
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"net_arch must be positive layer widths, got {self.net_arch}")
        if isinstance(self.transformer, Mapping):
            object.__setattr__(self, "transformer", TransformerConfig(**self.transformer))
        if isinstance(self.dqn, Mapping):
            from prefnav.config import strict_from_dict

            object.__setattr__(self, "dqn", strict_from_dict(DqnConfig, self.dqn))
        if self.env_kind not in KINDS:
            raise ValueError(f"env_kind must be one of {KINDS}, got {self.env_kind!r}")
        if self.algo == "drlndt" and self.env_kind == "gym":
            raise ValueError("DRLNDT reads the town's state history: use sac or dqn on a Gymnasium env")
        object.__setattr__(self, "net_arch", tuple(int(x) for x in self.net_arch))
        object.__setattr__(self, "town", dict(self.town))
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown TrainConfig keys: {unknown}")
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @property
    def history_len(self) -> int:
        return self.transformer.history_len if self.algo == "drlndt" else 0

    def env_spec(self, weights: RewardWeights | Sequence[float] | None) -> EnvSpec:
        """The env of this run with reward weights (numbers: over FEATURE_NAMES; None: the env's own reward)."""
        if weights is not None and not isinstance(weights, RewardWeights):
            weights = RewardWeights(tuple(float(x) for x in weights), feature_names=FEATURE_NAMES)
        w_raw, names = (None, ()) if weights is None else (weights.w_raw, weights.feature_names)
        return EnvSpec(w_raw=w_raw, feature_names=names or FEATURE_NAMES, town=self.town,
                       reward_scale=self.reward_scale, vae_path=self.vae_path, history_len=self.history_len,
                       factory=self.env_factory, pixels=self.pixels, max_route_m=self.max_route_m,
                       min_route_m=self.min_route_m, min_throttle=self.min_throttle, kind=self.env_kind,
                       env_kwargs=self.env_kwargs)


def record_weights(record: Mapping[str, Any]) -> RewardWeights | None:
    """The reward weights a training folder's config.json names (None: the env's own reward)."""
    return weights_from_record(dict(record))


def _named(record: Mapping[str, Any]) -> dict[str, float] | None:
    """A run record's weights by feature name (a record from before feature_names: the town's)."""
    if record.get("w_raw") is None:
        return None
    return dict(zip(record.get("feature_names") or FEATURE_NAMES, record["w_raw"], strict=True))


def build_model(config: TrainConfig, env, tensorboard_log: str | None = None) -> BaseAlgorithm:
    """SB3 SAC; for DRLNDT with the history transformer and the single-frame history replay buffer; DQN."""
    import gymnasium as gym

    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    if discrete != (config.algo == "dqn"):
        need = "DQN (--algo dqn)" if discrete else "SAC (--algo sac)"
        raise ValueError(f"{config.algo} cannot act in the action space {env.action_space}: use {need}")
    if config.algo == "dqn":
        d = config.dqn
        return DQN("MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
                   learning_starts=config.learning_starts, batch_size=config.batch_size, tau=d.tau,
                   gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.gradient_steps,
                   target_update_interval=d.target_update_interval, exploration_fraction=d.exploration_fraction,
                   exploration_initial_eps=d.exploration_initial_eps, exploration_final_eps=d.exploration_final_eps,
                   policy_kwargs={"net_arch": list(config.net_arch)}, tensorboard_log=tensorboard_log,
                   seed=config.seed, device="cpu", verbose=0)
    kwargs: dict[str, Any] = {}
    if config.algo == "drlndt":
        kwargs["policy_kwargs"] = drlndt.policy_kwargs(config.transformer, list(config.net_arch))
        kwargs["replay_buffer_class"] = HistoryReplayBuffer
        kwargs["replay_buffer_kwargs"] = {"seed": config.seed}
    else:
        kwargs["policy_kwargs"] = {"net_arch": list(config.net_arch)}
    return SAC("MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
               learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
               gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.gradient_steps,
               tensorboard_log=tensorboard_log, seed=config.seed, device="cpu", verbose=0, **kwargs)


def window_metrics(lengths: Sequence[float], rewards: Sequence[float], successes: int, episodes: int,
                   window: int = 100) -> dict[str, float]:
    """The paper's metrics: means over the last `window` episodes, success rate over all episodes so far."""
    return {"mean_length": float(np.mean(list(lengths)[-window:])),
            "mean_reward": float(np.mean(list(rewards)[-window:])),
            "success_rate": successes / episodes}


def _write_csv(path: Path, names: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    atomic_write_csv(path, rows, names, lineterminator="\n", extrasaction="ignore")


def _append_csv(path: Path, names: Sequence[str], row: Mapping[str, Any]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(names), extrasaction="ignore", lineterminator="\n")
        if new:
            w.writeheader()
        w.writerow(row)
        f.flush()
        os.fsync(f.fileno())


class StatefulCallback(BaseCallback):
    """A callback whose state goes into checkpoints (so a resumed run continues its metrics exactly)."""

    def state_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        raise NotImplementedError


class EpisodeMetrics(StatefulCallback):
    """One metrics row per finished training episode, to metrics.csv/jsonl and the SB3 logger (TensorBoard)."""

    def __init__(self, out: Path, reward_scale: float, window: int = 100):
        super().__init__()
        self.out, self.reward_scale, self.window = Path(out), reward_scale, window
        self.lengths: deque[float] = deque(maxlen=window)
        self.rewards: deque[float] = deque(maxlen=window)
        self.episodes = 0
        self.successes = 0
        self.rows: list[dict[str, Any]] = []
        self._t0 = 0.0
        self._ts0 = 0

    def _on_training_start(self) -> None:
        self._t0, self._ts0 = time.perf_counter(), self.num_timesteps

    def steps_per_s(self) -> float:
        dt = time.perf_counter() - self._t0
        return (self.num_timesteps - self._ts0) / dt if dt > 0 else 0.0

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if not done or "episode" not in info:
                continue
            ep = info["episode"]
            self.episodes += 1
            outcome = str(ep.get("outcome", info.get("outcome", "")))
            self.successes += outcome == "success"
            self.lengths.append(float(ep["l"]))
            self.rewards.append(float(ep["r"]) / self.reward_scale)
            row = {"timestep": int(self.num_timesteps), "episodes": self.episodes,
                   **window_metrics(self.lengths, self.rewards, self.successes, self.episodes, self.window),
                   "ep_length": int(ep["l"]), "ep_reward": float(ep["r"]) / self.reward_scale,
                   "outcome": outcome, "steps_per_s": round(self.steps_per_s(), 2)}
            self.rows.append(row)
            append_jsonl(self.out / "metrics.jsonl", row)
            _append_csv(self.out / "metrics.csv", METRIC_FIELDS, row)
            for key in ("mean_length", "mean_reward", "success_rate"):
                self.logger.record(f"train/{key}", row[key])
        return True

    def state_dict(self) -> dict[str, Any]:
        return {"lengths": list(self.lengths), "rewards": list(self.rewards), "episodes": self.episodes,
                "successes": self.successes, "n_rows": len(self.rows)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.lengths.extend(state["lengths"])
        self.rewards.extend(state["rewards"])
        self.episodes, self.successes = int(state["episodes"]), int(state["successes"])
        rows, _ = read_jsonl(self.out / "metrics.jsonl")
        self.rows = rows[: int(state["n_rows"])]  # drop rows written after the checkpoint
        _rewrite(self.out, "metrics", METRIC_FIELDS, self.rows)


def _rewrite(out: Path, stem: str, names: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    atomic_write_bytes(out / f"{stem}.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows).encode())
    _write_csv(out / f"{stem}.csv", names, rows)


class PeriodicEval(StatefulCallback):
    """Every `eval_freq` steps: deterministic episodes on fixed seeds; keeps best_model.zip by mean reward."""

    def __init__(self, out: Path, eval_env, eval_freq: int, n_episodes: int, seed: int, reward_scale: float):
        super().__init__()
        self.out, self.eval_env, self.eval_freq = Path(out), eval_env, eval_freq
        self.n_episodes, self.seed, self.reward_scale = n_episodes, seed, reward_scale
        self.next_eval = eval_freq
        self.best_reward = -np.inf
        self.rows: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        if self.eval_env is None:  # one-world simulator: evaluated once, after training (see train())
            return True
        if self.num_timesteps >= self.next_eval:
            while self.next_eval <= self.num_timesteps:
                self.next_eval += self.eval_freq
            self.evaluate()
        return True

    def evaluate(self) -> dict[str, Any]:
        from prefnav.rl.evaluate import run_episodes, summarize

        episodes = run_episodes(self.model, self.eval_env, self.n_episodes, self.seed, self.reward_scale)
        row = {"timestep": int(self.num_timesteps), **summarize(episodes), "best": False}
        if row["mean_reward"] > self.best_reward:
            self.best_reward = row["mean_reward"]
            row["best"] = True
            _save_model(self.model, self.out / "best_model.zip")
        self.rows.append(row)
        append_jsonl(self.out / "eval.jsonl", row)
        _append_csv(self.out / "eval.csv", EVAL_FIELDS, row)
        for key in ("mean_length", "mean_reward", "success_rate"):
            self.logger.record(f"eval/{key}", row[key])
        return row

    def state_dict(self) -> dict[str, Any]:
        return {"next_eval": self.next_eval, "best_reward": float(self.best_reward), "n_rows": len(self.rows)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.next_eval, self.best_reward = int(state["next_eval"]), float(state["best_reward"])
        rows, _ = read_jsonl(self.out / "eval.jsonl")
        self.rows = rows[: int(state["n_rows"])]
        _rewrite(self.out, "eval", EVAL_FIELDS, self.rows)


def _save_model(model: BaseAlgorithm, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    model.save(tmp)
    os.replace(tmp, path)


class Checkpointer(BaseCallback):
    """Every `freq` steps: model, replay buffer and callback states into checkpoints/step_N, then latest.json."""

    def __init__(self, out: Path, freq: int, stateful: Sequence[StatefulCallback]):
        super().__init__()
        self.folder, self.freq, self.stateful = Path(out) / "checkpoints", freq, list(stateful)
        self.next_save = freq

    def _on_training_start(self) -> None:
        while self.next_save <= self.num_timesteps:
            self.next_save += self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_save:
            while self.next_save <= self.num_timesteps:
                self.next_save += self.freq
            self.save()
        return True

    def save(self) -> Path:
        step = int(self.num_timesteps)
        target = self.folder / f"step_{step:010d}"
        tmp = self.folder / f".tmp_step_{step:010d}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        self.model.save(tmp / "model.zip")
        self.model.save_replay_buffer(tmp / "replay.pkl")
        atomic_write_json(tmp / "callbacks.json", {"step": step, "states": [c.state_dict() for c in self.stateful]})
        shutil.rmtree(target, ignore_errors=True)
        os.replace(tmp, target)
        atomic_write_json(self.folder / "latest.json", {"step": step, "dir": target.name})
        for old in self.folder.glob("step_*"):
            if old.name != target.name:
                shutil.rmtree(old, ignore_errors=True)
        return target


def latest_checkpoint(out: Path) -> Path | None:
    pointer = Path(out) / "checkpoints" / "latest.json"
    if not pointer.exists():
        return None
    return Path(out) / "checkpoints" / json.loads(pointer.read_text())["dir"]


@dataclass(frozen=True)
class TrainResult:
    out: str
    num_timesteps: int
    wall_s: float
    steps_per_s: float
    episodes: int
    resumed_from: int
    best_eval_reward: float
    final: Mapping[str, float]


def train(config: TrainConfig, w_raw: RewardWeights | Sequence[float] | None, out: Path, *, resume: bool = False,
          weights_source: str = "", extra_callbacks: Sequence[BaseCallback] = (),
          progress: Callable[[int, int], None] | None = None) -> TrainResult:
    """Train (or resume) one run in `out` on the weights `w_raw` (numbers over FEATURE_NAMES, RewardWeights over
    any names, None: the env's own reward); raises FileExistsError when `out` holds a run and resume is off."""
    import torch

    out = Path(out)
    spec = config.env_spec(w_raw)
    record = json.loads(json.dumps({"train": config.to_dict(), "w_raw": None if spec.w_raw is None else
                                    list(spec.w_raw), "feature_names": None if spec.w_raw is None else
                                    list(spec.feature_names), "weights_source": weights_source}))
    ckpt = latest_checkpoint(out)
    if (out / "config.json").exists():
        if not resume:
            raise FileExistsError(f"{out} already holds a run; pass resume to continue it")
        old = json.loads((out / "config.json").read_text())
        new = record["train"]  # a field an older run lacks has its default there
        if {**new, **old["train"], "steps": 0} != {**new, "steps": 0} or _named(old) != _named(record):
            raise ValueError(f"{out}: config differs from the run there (only steps may change on resume)")
    torch.set_num_threads(1)

    # On a one-world simulator (a CARLA server) a second env would share the training car's world: evaluate only
    # after training, once the training env is closed.
    one_world = spec.factory in ONE_WORLD_FACTORIES
    if one_world and config.n_envs > 1:
        raise ValueError("a CARLA server has one world: train with n_envs = 1")
    env = make_vec_env(spec, config.n_envs)
    eval_env = None if one_world else make_env(spec)
    try:
        metrics = EpisodeMetrics(out, config.reward_scale, config.metrics_window)
        evaluator = PeriodicEval(out, eval_env, config.eval_freq, config.eval_episodes, config.eval_seed,
                                 config.reward_scale)
        resumed_from = 0
        if ckpt is not None:
            model = algo_class(config.algo).load(ckpt / "model.zip", env=env, device="cpu",
                                                 tensorboard_log=str(out / "tb"))
            model.load_replay_buffer(ckpt / "replay.pkl")
            states = json.loads((ckpt / "callbacks.json").read_text())["states"]
            metrics.load_state_dict(states[0])
            evaluator.load_state_dict(states[1])
            resumed_from = int(model.num_timesteps)
        else:
            model = build_model(config, env, tensorboard_log=str(out / "tb"))
            for stem in ("metrics", "eval"):
                for ext in ("csv", "jsonl"):
                    (out / f"{stem}.{ext}").unlink(missing_ok=True)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "config.json", record)  # once the run can start: a refused one leaves nothing
        checkpointer = Checkpointer(out, config.checkpoint_freq, [metrics, evaluator])
        callbacks: list[BaseCallback] = [metrics, evaluator, checkpointer, *extra_callbacks]
        if progress is not None:
            callbacks.append(_Progress(progress, config.steps))
        remaining = config.steps - resumed_from
        t0 = time.perf_counter()
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(callbacks), reset_num_timesteps=ckpt is None,
                        tb_log_name="run", log_interval=10)
        wall = time.perf_counter() - t0
        done_steps = int(model.num_timesteps) - resumed_from
        if one_world:
            env.close()
            evaluator.eval_env = eval_env = make_env(spec)
        if remaining > 0:
            if not evaluator.rows or evaluator.rows[-1]["timestep"] != model.num_timesteps:
                evaluator.evaluate()
            checkpointer.save()
        _save_model(model, out / "final_model.zip")
        final = dict(window_metrics(metrics.lengths, metrics.rewards, metrics.successes, metrics.episodes)
                     if metrics.episodes else {"mean_length": float("nan"), "mean_reward": float("nan"),
                                               "success_rate": float("nan")})
        result = TrainResult(out=str(out), num_timesteps=int(model.num_timesteps), wall_s=round(wall, 3),
                             steps_per_s=round(done_steps / wall, 2) if wall > 0 else 0.0,
                             episodes=metrics.episodes, resumed_from=resumed_from,
                             best_eval_reward=float(evaluator.best_reward), final=final)
        atomic_write_json(out / "final.json", asdict(result))
        return result
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()


class _Progress(BaseCallback):
    def __init__(self, fn: Callable[[int, int], None], total: int):
        super().__init__()
        self.fn, self.total = fn, total

    def _on_step(self) -> bool:
        self.fn(int(self.num_timesteps), self.total)
        return True


def with_overrides(config: TrainConfig, **overrides: Any) -> TrainConfig:
    """`replace` that ignores None values (CLI flags left unset)."""
    return replace(config, **{k: v for k, v in overrides.items() if v is not None})
