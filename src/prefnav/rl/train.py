"""Train SAC (flat [latent, ego]), DRLNDT (SAC over a transformer on the history) or DQN (a discrete action
space, e.g. highway-env's meta-actions) on the w_raw·φ reward, or on a Gymnasium env's own reward.

`train` runs four steps: setup (refusals, envs, callbacks), a fresh model, a warm start or resume (checkpoint model,
replay buffer and callback states), learn, finish (final evaluation and checkpoint, final model, final.json). A warm
start continues another finished run's policy on this run's reward: its network and replay buffer, every stored
reward recomputed from the buffer's φ_t (goal-relabelling buffers keep them), for this run's own step budget.

The run folder holds config.json, metrics.csv/jsonl (one row per finished training episode: mean_length and
mean_reward over the last 100 episodes, success_rate over all so far), eval.csv/jsonl (periodic evaluation on
fixed seeded start/goal draws), best_model.zip (best evaluation reward; with EvalConfig.select_episodes, the
model rl.select chose on validation episodes among candidates/ and final_model.zip, see selection.csv), tb/
(TensorBoard), checkpoints/ (model + replay buffer + callback state, switched atomically through latest.json) and
final.json when done.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from prefnav.fsio import atomic_write_json
from prefnav.rl.callbacks import (
    Checkpointer,
    CurriculumCallback,
    EpisodeMetrics,
    PeriodicEval,
    Progress,
    load_states,
)
from prefnav.rl.envs import EnvSpec, make_env, make_vec_env
from prefnav.rl.models import build_model, goal_layout, load_model, save_model
from prefnav.rl.run_folder import latest_checkpoint, named_weights, read_run, run_record
from prefnav.rl.select import select_model
from prefnav.rl.train_config import TrainConfig
from prefnav.weights_file import RewardWeights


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


@dataclass
class Run:
    """The live pieces of one training run, from setup to finish."""

    out: Path
    config: TrainConfig
    spec: EnvSpec
    one_world: bool
    env: Any
    eval_env: Any
    metrics: EpisodeMetrics
    evaluator: PeriodicEval
    checkpointer: Checkpointer
    curriculum: CurriculumCallback | None = None
    model: Any = None
    resumed_from: int = 0

    def close(self) -> None:
        self.env.close()
        if self.eval_env is not None:
            self.eval_env.close()


def train(config: TrainConfig, w_raw: RewardWeights | Sequence[float] | None, out: Path, *, resume: bool = False,
          weights_source: str = "", extra_callbacks: Sequence[BaseCallback] = (),
          progress: Callable[[int, int], None] | None = None, warm_start: Path | None = None) -> TrainResult:
    """Train (or resume) one run in `out` on the weights `w_raw` (numbers over FEATURE_NAMES, RewardWeights over
    any names, None: the env's own reward); raises FileExistsError when `out` holds a run and resume is off.
    `warm_start`: a finished run folder whose policy and replay this run continues (see warm_from)."""
    out = Path(out)
    spec = config.env_spec(w_raw)
    record = run_record(config, spec, weights_source)
    warm = None
    if warm_start is not None:
        warm = warm_checkpoint(Path(warm_start), config)
        record["warm_start"] = str(warm_start)
    check_folder(out, record, resume)
    checkpoint = latest_checkpoint(out)
    run = setup(config, spec, out)
    try:
        if checkpoint is not None:
            resume_from(run, checkpoint)
        elif warm is not None:
            warm_from(run, warm)
        else:
            new_model(run)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "config.json", record)  # once the run can start: a refused one leaves nothing
        remaining = config.agent.steps - run.resumed_from
        wall_s = learn(run, remaining, extra_callbacks, progress)
        return finish(run, remaining, wall_s)
    finally:
        run.close()


def check_folder(out: Path, record: Mapping[str, Any], resume: bool) -> None:
    """Refuse a folder that holds a run, unless resuming that same run (only the step budget may change)."""
    if not (out / "config.json").exists():
        return
    if not resume:
        raise FileExistsError(f"{out} already holds a run; pass resume to continue it")
    old = json.loads((out / "config.json").read_text())
    same = TrainConfig.from_dict(old["train"]).same_run(TrainConfig.from_dict(record["train"]))
    if not same or named_weights(old) != named_weights(record) or old.get("warm_start") != record.get("warm_start"):
        raise ValueError(f"{out}: config differs from the run there (only steps may change on resume)")


def setup(config: TrainConfig, spec: EnvSpec, out: Path) -> Run:
    """Envs and callbacks. On a one-world simulator (a CARLA server) a second env would share the training car's
    world: evaluation waits until training is over and the training env is closed."""
    import torch

    torch.set_num_threads(1)
    one_world = config.env.one_world
    if one_world and config.agent.n_envs > 1:
        raise ValueError("a CARLA server has one world: train with n_envs = 1")
    env = make_vec_env(spec, config.agent.n_envs)
    eval_env = None if one_world else make_env(spec)
    ev, scale = config.eval, config.agent.reward_scale
    metrics = EpisodeMetrics(out, scale, ev.metrics_window)
    evaluator = PeriodicEval(out, eval_env, ev.eval_freq, ev.eval_episodes, ev.eval_seed, scale, save=save_model,
                             keep=ev.keep_candidates)
    stateful: list = [metrics, evaluator]
    curriculum = None
    if config.env.curriculum is not None:
        curriculum = CurriculumCallback(config.env.curriculum, out=out)
        stateful.append(curriculum)
    checkpointer = Checkpointer(out, ev.checkpoint_freq, stateful)
    return Run(out, config, spec, one_world, env, eval_env, metrics, evaluator, checkpointer, curriculum)


def new_model(run: Run) -> None:
    """A fresh model; the logs of an earlier, refused or empty attempt are cleared."""
    layout = goal_layout(run.spec, run.env.observation_space) if run.config.agent.relabel else None
    run.model = build_model(run.config.agent, run.env, tensorboard_log=str(run.out / "tb"), goal_layout=layout)
    _clear_logs(run)


def _clear_logs(run: Run) -> None:
    """The logs of an earlier, refused or empty attempt in the run folder."""
    run.metrics.log.clear()
    run.evaluator.log.clear()
    if run.curriculum is not None:
        (run.out / "curriculum.jsonl").unlink(missing_ok=True)


def warm_checkpoint(folder: Path, config: TrainConfig) -> Path:
    """The last checkpoint of the finished run in `folder`, checked to be one this config can continue (the same
    algorithm and backend, a buffer that keeps φ_t; loading it into this run's env checks the spaces); ValueError
    otherwise. The buffer keeps its own size."""

    if not (folder / "final.json").is_file():
        raise ValueError(f"a warm start continues a finished run; {folder} holds none (no final.json)")
    checkpoint = latest_checkpoint(folder)
    if checkpoint is None:
        raise ValueError(f"{folder} kept no checkpoint to continue")
    old = read_run(folder).config
    mine, theirs = config.agent, old.agent
    if (mine.algo, mine.backend) != (theirs.algo, theirs.backend) or not (mine.relabel and theirs.relabel):
        raise ValueError(f"{folder} trained {theirs.algo} on {theirs.backend} (relabel {theirs.relabel}); a warm start "
                         f"needs the same algorithm and backend ({mine.algo}, {mine.backend}) and goal relabelling "
                         "in both (its buffer keeps the φ_t from which the rewards are recomputed)")
    return checkpoint


def warm_from(run: Run, checkpoint: Path) -> None:
    """Another run's checkpointed model and replay buffer, the buffer's rewards recomputed for this run's reward
    and its open episodes ended; learning starts at once (no random warm-up: the buffer is full of experience)."""
    run.model = load_model(run.config.agent, checkpoint / "model.zip", env=run.env,
                           tensorboard_log=str(run.out / "tb"))
    run.model.load_replay_buffer(checkpoint / "replay.pkl")
    kept = tuple(run.model.replay_buffer.layout.feature_names)
    if kept != tuple(run.spec.feature_names):
        raise ValueError(f"{checkpoint}: its replay keeps the features {list(kept)}, this run's reward weighs "
                         f"{list(run.spec.feature_names)}")
    run.model.replay_buffer.reweight(run.spec.w_raw, run.spec.reward_scale)
    run.model.learning_starts = 0
    _clear_logs(run)


def resume_from(run: Run, checkpoint: Path) -> None:
    """The checkpoint's model, replay buffer and callback states (logs cut back to the checkpoint)."""
    run.model = load_model(run.config.agent, checkpoint / "model.zip", env=run.env,
                           tensorboard_log=str(run.out / "tb"))
    run.model.load_replay_buffer(checkpoint / "replay.pkl")
    load_states(checkpoint, run.checkpointer.stateful)
    run.resumed_from = int(run.model.num_timesteps)


def learn(run: Run, remaining: int, extra_callbacks: Sequence[BaseCallback],
          progress: Callable[[int, int], None] | None) -> float:
    """model.learn for the remaining steps with the run's callbacks; returns the wall seconds it took."""
    callbacks: list[BaseCallback] = [run.metrics, run.evaluator, run.checkpointer, *extra_callbacks]
    if run.curriculum is not None:
        callbacks.insert(0, run.curriculum)
    if progress is not None:
        callbacks.append(Progress(progress, run.config.agent.steps))
    t0 = time.perf_counter()
    if remaining > 0:
        run.model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                        reset_num_timesteps=run.resumed_from == 0, tb_log_name="run", log_interval=10)
    return time.perf_counter() - t0


def finish(run: Run, remaining: int, wall_s: float) -> TrainResult:
    """Evaluate and checkpoint at the last step (on a one-world simulator: the only evaluation), save
    final_model.zip, choose best_model.zip on validation episodes when the config asks (rl.select), and write
    final.json."""
    model = run.model
    if run.one_world:
        run.env.close()
        run.evaluator.eval_env = run.eval_env = make_env(run.spec)
    if remaining > 0:
        rows = run.evaluator.rows
        if not rows or rows[-1]["timestep"] != model.num_timesteps:
            run.evaluator.evaluate()
        run.checkpointer.save()
    save_model(model, run.out / "final_model.zip")
    if run.config.eval.select_episodes:  # before final.json: a run stopped while choosing chooses again on resume
        ev = run.config.eval
        select_model(run.out, ev.select_episodes, ev.select_seed, int(model.num_timesteps), env=run.eval_env)
    done_steps = int(model.num_timesteps) - run.resumed_from
    result = TrainResult(out=str(run.out), num_timesteps=int(model.num_timesteps), wall_s=round(wall_s, 3),
                         steps_per_s=round(done_steps / wall_s, 2) if wall_s > 0 else 0.0,
                         episodes=run.metrics.episodes, resumed_from=run.resumed_from,
                         best_eval_reward=float(run.evaluator.best_reward), final=run.metrics.final())
    atomic_write_json(run.out / "final.json", asdict(result))
    return result
