"""Training callbacks (SB3 lifecycle hooks): per-episode metrics, periodic evaluation, checkpoints, progress.

Two bases are shared (cooperative keyword-only __init__, so a callback may be both): `Periodic` fires once each
time the step count passes a multiple of its frequency; `RowCallback` appends rows to STEM.jsonl / STEM.csv and
the SB3 logger, and keeps its state for a checkpoint (under its `key`), cutting the logs back to the checkpoint's
rows on resume.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from prefnav.fsio import append_jsonl, atomic_write_bytes, atomic_write_csv, atomic_write_json, read_jsonl
from prefnav.rl.curriculum import CurriculumConfig, CurriculumState, advance
from prefnav.rl.evaluate import run_episodes, summarize

METRIC_FIELDS = ("timestep", "episodes", "mean_length", "mean_reward", "success_rate", "ep_length", "ep_reward",
                 "outcome", "steps_per_s")
EVAL_FIELDS = ("timestep", "mean_length", "mean_reward", "success_rate", "collision_rate", "mean_env_return", "best")
LOGGED = ("mean_length", "mean_reward", "success_rate")  # the keys each row also gives the SB3 logger
LEGACY_STATE_ORDER = ("metrics", "eval")  # callbacks.json of older checkpoints: a list in this order


def window_metrics(lengths: Sequence[float], rewards: Sequence[float], successes: int, episodes: int,
                   window: int = 100) -> dict[str, float]:
    """The paper's metrics: means over the last `window` episodes, success rate over all episodes so far."""
    return {"mean_length": float(np.mean(list(lengths)[-window:])),
            "mean_reward": float(np.mean(list(rewards)[-window:])),
            "success_rate": successes / episodes}


class RowLog:
    """Rows in STEM.jsonl and STEM.csv, each appended and fsynced; `truncate` rewrites both to the first n rows."""

    def __init__(self, out: Path, stem: str, names: Sequence[str]):
        self.jsonl, self.csv, self.names = Path(out) / f"{stem}.jsonl", Path(out) / f"{stem}.csv", tuple(names)
        self.rows: list[dict[str, Any]] = []

    def clear(self) -> None:
        self.rows = []
        self.jsonl.unlink(missing_ok=True)
        self.csv.unlink(missing_ok=True)

    def append(self, row: Mapping[str, Any]) -> None:
        self.rows.append(dict(row))
        append_jsonl(self.jsonl, row)
        new = not self.csv.exists()
        with open(self.csv, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(self.names), extrasaction="ignore", lineterminator="\n")
            if new:
                w.writeheader()
            w.writerow(row)
            f.flush()
            os.fsync(f.fileno())

    def truncate(self, n: int) -> None:
        """Keep the first n rows on disk (those a checkpoint counted): rows written after it are dropped."""
        rows, _ = read_jsonl(self.jsonl)
        self.rows = rows[:n]
        atomic_write_bytes(self.jsonl, "".join(json.dumps(r, sort_keys=True) + "\n" for r in self.rows).encode())
        atomic_write_csv(self.csv, self.rows, self.names, lineterminator="\n", extrasaction="ignore")


class StatefulCallback(BaseCallback):
    """A callback whose state goes into checkpoints under `key` (so a resumed run continues exactly)."""

    key: str = ""

    def state_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        raise NotImplementedError


class RowCallback(StatefulCallback):
    """Writes rows to OUT/STEM.{jsonl,csv} and `prefix/key` records to the SB3 logger (TensorBoard)."""

    stem: str = ""
    names: tuple[str, ...] = ()
    prefix: str = ""

    def __init__(self, *, out: Path, **kwargs: Any):
        super().__init__(**kwargs)
        self.out = Path(out)
        self.log = RowLog(self.out, self.stem, self.names)

    @property
    def rows(self) -> list[dict[str, Any]]:
        return self.log.rows

    def write(self, row: Mapping[str, Any]) -> None:
        self.log.append(row)
        for name in LOGGED:
            self.logger.record(f"{self.prefix}/{name}", row[name])

    def state_dict(self) -> dict[str, Any]:
        return {"n_rows": len(self.log.rows)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.log.truncate(int(state["n_rows"]))


class Periodic(BaseCallback):
    """Calls `fire()` once each time num_timesteps passes a multiple of `freq` (after a resume: the next one)."""

    def __init__(self, *, freq: int, **kwargs: Any):
        super().__init__(**kwargs)
        self.freq = freq
        self.next_at = freq

    def _advance(self) -> None:
        while self.next_at <= self.num_timesteps:
            self.next_at += self.freq

    def _on_training_start(self) -> None:
        self._advance()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_at:
            self._advance()
            self.fire()
        return True

    def fire(self) -> None:
        raise NotImplementedError


class EpisodeMetrics(RowCallback):
    """One metrics row per finished training episode (metrics.csv/jsonl): the window means and success rate."""

    key, stem, names, prefix = "metrics", "metrics", METRIC_FIELDS, "train"

    def __init__(self, out: Path, reward_scale: float, window: int = 100):
        super().__init__(out=out)
        self.reward_scale, self.window = reward_scale, window
        self.lengths: deque[float] = deque(maxlen=window)
        self.rewards: deque[float] = deque(maxlen=window)
        self.episodes = 0
        self.successes = 0
        self._t0 = 0.0
        self._ts0 = 0

    def _on_training_start(self) -> None:
        self._t0, self._ts0 = time.perf_counter(), self.num_timesteps

    def steps_per_s(self) -> float:
        dt = time.perf_counter() - self._t0
        return (self.num_timesteps - self._ts0) / dt if dt > 0 else 0.0

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done and "episode" in info:
                self._episode(info)
        return True

    def _episode(self, info: Mapping[str, Any]) -> None:
        ep = info["episode"]
        self.episodes += 1
        outcome = str(ep.get("outcome", info.get("outcome", "")))
        self.successes += outcome == "success"
        reward = float(ep["r"]) / self.reward_scale
        self.lengths.append(float(ep["l"]))
        self.rewards.append(reward)
        self.write({"timestep": int(self.num_timesteps), "episodes": self.episodes, **self.final(),
                    "ep_length": int(ep["l"]), "ep_reward": reward, "outcome": outcome,
                    "steps_per_s": round(self.steps_per_s(), 2)})

    def final(self) -> dict[str, float]:
        """The window metrics so far (NaN before the first episode)."""
        if not self.episodes:
            return dict.fromkeys(LOGGED, float("nan"))
        return window_metrics(self.lengths, self.rewards, self.successes, self.episodes, self.window)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "lengths": list(self.lengths), "rewards": list(self.rewards),
                "episodes": self.episodes, "successes": self.successes}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        self.lengths.extend(state["lengths"])
        self.rewards.extend(state["rewards"])
        self.episodes, self.successes = int(state["episodes"]), int(state["successes"])


class PeriodicEval(Periodic, RowCallback):
    """Every `eval_freq` steps: deterministic episodes on fixed seeds (eval.csv/jsonl); keeps best_model.zip and,
    with `keep` > 0, the `keep` best-scoring snapshots as candidates/step_N.zip (for rl.select's validation choice).

    `eval_env` None (a one-world simulator, see EnvConfig.one_world): no evaluation during training; the run
    evaluates once after it, with the training env closed."""

    key, stem, names, prefix = "eval", "eval", EVAL_FIELDS, "eval"

    def __init__(self, out: Path, eval_env, eval_freq: int, n_episodes: int, seed: int, reward_scale: float,
                 save: Callable[[Any, Path], None], keep: int = 0):
        super().__init__(freq=eval_freq, out=out)
        self.eval_env, self.n_episodes, self.seed, self.reward_scale = eval_env, n_episodes, seed, reward_scale
        self.save, self.keep = save, keep
        self.best_reward = -np.inf
        self.kept: list[tuple[float, int]] = []  # (mean_reward, step) of the snapshots in candidates/, best first
        self.displaced: list[int] = []  # steps of snapshots pushed out of `kept` since the last checkpoint

    def fire(self) -> None:
        if self.eval_env is not None:
            self.evaluate()

    def evaluate(self) -> dict[str, Any]:
        episodes = run_episodes(self.model, self.eval_env, self.n_episodes, self.seed, self.reward_scale)
        row = {"timestep": int(self.num_timesteps), **summarize(episodes), "best": False}
        if row["mean_reward"] > self.best_reward:
            self.best_reward = row["mean_reward"]
            row["best"] = True
            self.save(self.model, self.out / "best_model.zip")
        self._keep(float(row["mean_reward"]), row["timestep"])
        self.write(row)
        return row

    def _keep(self, reward: float, step: int) -> None:
        """The snapshot at `step` into candidates/ when it is among the `keep` best so far. The one it displaces
        is removed at the next checkpoint (state_dict), so that a resume from an earlier one still finds it."""
        if self.keep < 1:
            return
        ranked = sorted([c for c in self.kept if c[1] != step] + [(reward, step)], key=lambda c: (-c[0], -c[1]))
        if (reward, step) in ranked[:self.keep]:
            self.save(self.model, candidate_path(self.out, step))
        self.kept = ranked[:self.keep]
        self.displaced += [s for _, s in ranked[self.keep:] if s != step]

    def state_dict(self) -> dict[str, Any]:
        """For a checkpoint, which from now on is where a resume starts: the displaced snapshots go."""
        for step in self.displaced:
            candidate_path(self.out, step).unlink(missing_ok=True)
        self.displaced = []
        return {**super().state_dict(), "next_eval": self.next_at, "best_reward": float(self.best_reward),
                "kept": [[r, s] for r, s in self.kept]}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """The checkpoint's state. Snapshots saved after the checkpoint (by steps that will be trained again) are
        removed; one the state names but the folder lost (a stop between removing it and switching checkpoints)
        is forgotten."""
        super().load_state_dict(state)
        self.next_at, self.best_reward = int(state["next_eval"]), float(state["best_reward"])
        kept = [(float(r), int(s)) for r, s in state.get("kept", [])]
        self.kept = [(r, s) for r, s in kept if candidate_path(self.out, s).is_file()]
        self.displaced = []
        if self.keep < 1:  # candidates/ is rl.select's copy of the periodic best, if anything
            return
        names = {candidate_path(self.out, s).name for _, s in self.kept}
        for path in (Path(self.out) / "candidates").glob("step_*.zip"):
            if path.name not in names:
                path.unlink()


def candidate_path(out: Path, step: int) -> Path:
    """Where a run keeps its snapshot at `step` for the validation choice."""
    return Path(out) / "candidates" / f"step_{int(step):010d}.zip"


class Checkpointer(Periodic):
    """Every `freq` steps: model, replay buffer and callback states into checkpoints/step_N, then latest.json."""

    def __init__(self, out: Path, freq: int, stateful: Sequence[StatefulCallback]):
        super().__init__(freq=freq)
        self.folder, self.stateful = Path(out) / "checkpoints", list(stateful)

    def fire(self) -> None:
        self.save()

    def save(self) -> Path:
        step = int(self.num_timesteps)
        target = self.folder / f"step_{step:010d}"
        tmp = self.folder / f".tmp_step_{step:010d}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        self.model.save(tmp / "model.zip")
        self.model.save_replay_buffer(tmp / "replay.pkl")
        atomic_write_json(tmp / "callbacks.json", {"step": step, "states": {c.key: c.state_dict()
                                                                            for c in self.stateful}})
        shutil.rmtree(target, ignore_errors=True)
        os.replace(tmp, target)
        atomic_write_json(self.folder / "latest.json", {"step": step, "dir": target.name})
        for old in self.folder.glob("step_*"):
            if old.name != target.name:
                shutil.rmtree(old, ignore_errors=True)
        return target


def load_states(checkpoint: Path, stateful: Sequence[StatefulCallback]) -> None:
    """Give each callback its state from checkpoint/callbacks.json, by key (an older checkpoint's list: by
    LEGACY_STATE_ORDER)."""
    states = json.loads((Path(checkpoint) / "callbacks.json").read_text())["states"]
    if isinstance(states, list):
        states = dict(zip(LEGACY_STATE_ORDER, states, strict=False))
    for c in stateful:
        if c.key not in states:
            raise ValueError(f"{checkpoint}/callbacks.json holds no state for {c.key!r} (it has {sorted(states)})")
        c.load_state_dict(states[c.key])


class Progress(BaseCallback):
    """Calls fn(num_timesteps, total) after every step (a progress bar)."""

    def __init__(self, fn: Callable[[int, int], None], total: int):
        super().__init__()
        self.fn, self.total = fn, total

    def _on_step(self) -> bool:
        self.fn(int(self.num_timesteps), self.total)
        return True


class CurriculumCallback(StatefulCallback):
    """Applies `advance` to every finished training episode; on a new stage it moves the training envs on
    (`set_stage` through the vector env), logs it (curriculum.jsonl, the SB3 logger) and keeps its state for
    checkpoints (`key`)."""

    key = "curriculum"

    def __init__(self, config: CurriculumConfig, out=None):
        super().__init__()
        self.config = config
        self.state = CurriculumState()
        self.out = out
        self.log_rows: list[dict[str, Any]] = []

    def _on_training_start(self) -> None:
        self._apply(self.state.stage, log=not self.log_rows)

    def _apply(self, stage: int, log: bool = True) -> None:
        pairs = self.training_env.env_method("set_stage", stage)
        self.logger.record("curriculum/stage", stage)
        if log:
            s = self.config.stages[stage]
            row = {"timestep": int(self.num_timesteps), "stage": stage, "max_route_m": s.max_route_m,
                   "success_radius_m": s.success_radius_m, "pairs": int(pairs[0])}
            self.log_rows.append(row)
            if self.out is not None:
                append_jsonl(Path(self.out) / "curriculum.jsonl", row)

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if not done:
                continue
            before = self.state.stage
            self.state = advance(self.state, info.get("outcome") == "success", self.config)
            if self.state.stage != before:
                self._apply(self.state.stage)
        return True

    def state_dict(self) -> dict[str, Any]:
        return {"stage": self.state.stage, "outcomes": list(self.state.outcomes), "n_rows": len(self.log_rows)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.state = CurriculumState(int(state["stage"]), tuple(bool(v) for v in state["outcomes"]))
        if self.out is not None:
            rows, _ = read_jsonl(Path(self.out) / "curriculum.jsonl")
            self.log_rows = rows[: int(state["n_rows"])]  # rows written after the checkpoint are dropped
            atomic_write_bytes(Path(self.out) / "curriculum.jsonl",
                               "".join(json.dumps(r, sort_keys=True) + "\n" for r in self.log_rows).encode())
