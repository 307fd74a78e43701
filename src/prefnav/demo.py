"""The demo's pipeline: a designed pool, a simulated person's study, SAC on its weights, evaluation, report.md."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from prefnav.closed_loop import LoopConfig, LoopFolderError, run_loop
from prefnav.demo_config import (  # noqa: F401  (PRESETS, SIMS, DemoPreset: prefnav.demo's names too)
    DEFAULT_BACKEND,
    EVAL_SEED,
    LOOP_PRESETS,
    PRESETS,
    SIMS,
    DemoConfig,
    DemoPreset,
)
from prefnav.errors import UsageError
from prefnav.features import FEATURE_NAMES
from prefnav.generation import GenerationConfig, modular_success_rate
from prefnav.report import write_demo_report
from prefnav.rl.evaluate import evaluate_run
from prefnav.rl.presets import run_backend, simulator_env_fields, town_run_config
from prefnav.rl.train import train
from prefnav.session import RunFolderError, SessionConfig
from prefnav.set_folder import write_set_folder
from prefnav.sim.carla_env import CarlaConfig
from prefnav.simulated_person import simulated_study
from prefnav.trajectory import TrajectorySet
from prefnav.weights_file import load_weights


@dataclass(frozen=True)
class DemoResult:
    report: Path  # OUT/report.md
    wall_s: float


def _ignore(*_args: Any) -> None:
    return None


@dataclass(frozen=True)
class DemoHooks:
    """What the driver shows: `stage(title, done)` as a stage starts (done: it is skipped), `log(line)`,
    `progress(name, n, total, note)` and `studied(session)` once the study has its weights (its verdict)."""

    stage: Callable[[str, bool], None] = _ignore
    log: Callable[[str], None] = _ignore
    progress: Callable[..., None] = _ignore
    studied: Callable[[Any], None] = _ignore


def run_demo(out: Path, config: DemoConfig, hooks: DemoHooks = DemoHooks()) -> DemoResult:
    """Run (or resume) the demo in `out`: each stage writes its own sub-folder and is skipped once it has finished;
    with rounds, the closed loop in OUT/loop instead. UsageError for a stage's bad input (a folder of another
    study, bad weights or CARLA settings)."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if config.rounds:
        return _run_loop(out, config, hooks, t0)
    gen, pref, sac, ev = out / "trajectories", out / "preference", out / "sac", out / "evaluate"
    if _stage(hooks, "1/4 generate query trajectories in the town", (gen / "trajectories.npz").is_file()):
        _generate(config, gen, hooks)
    if _stage(hooks, "2/4 learn reward weights (information rate + NUTS, simulated person)",
              (pref / "weights.json").is_file()):
        _learn(config, gen, pref, hooks)
    if _stage(hooks, "3/4 train SAC on the learned reward", (sac / "final.json").is_file()):
        _train(config, pref, sac, hooks)
    if _stage(hooks, "4/4 evaluate", (ev / "evaluation.json").is_file()):
        _evaluate(config, sac, ev, hooks)

    return DemoResult(write_demo_report(out, wall_s=time.perf_counter() - t0), time.perf_counter() - t0)


def _stage(hooks: DemoHooks, title: str, done: bool) -> bool:
    hooks.stage(title, done)
    return not done


def _generation_config(config: DemoConfig):
    """The GenerationConfig of stage 1: the preset's pool size and step limit, in the chosen simulator."""

    n, max_steps = config.sizes.n_trajectories, config.sizes.drive_steps
    if config.sim != "carla":
        return GenerationConfig(n=n, sim=config.sim, protocol=config.protocol, town={"max_steps": max_steps})

    try:
        carla = CarlaConfig.from_env(None, **{"max_steps": max_steps, "camera": False, **config.carla})
    except (TypeError, ValueError) as exc:
        raise UsageError(f"bad CARLA settings: {exc}") from exc
    return GenerationConfig(n=n, sim="carla", protocol=config.protocol, carla=carla.to_dict())


def _generate(config: DemoConfig, gen: Path, hooks: DemoHooks) -> None:
    """Stage 1: the designed (or paper) query pool in the chosen simulator, as `prefnav generate` writes it."""

    cfg = _generation_config(config)
    hooks.progress("rolling trajectories", 0, cfg.n)
    ts, _ = write_set_folder(gen, cfg, config.seed, {"command": "demo", "max_steps": config.sizes.drive_steps},
                             progress=lambda i, total: hooks.progress("rolling trajectories", i, total))
    hooks.log(f"{ts.n} drives -> {gen}; the modular driver reached its goal in {modular_success_rate(ts):.0%} of its "
              "drives")


def _learn(config: DemoConfig, gen: Path, pref: Path, hooks: DemoHooks) -> None:
    """Stage 2: a simulated person answers information-rate queries until the stopping rule holds (resumable)."""

    budget = config.study_budget
    session_config = SessionConfig(optimizer="information_rate", stop_at=config.study_stop_at, n_queries=budget,
                                   n_samples=config.sizes.samples, seed=config.seed)
    hooks.progress("answers", 0, budget)
    try:
        session = simulated_study(pref, TrajectorySet.load(gen / "trajectories.npz"), session_config,
                                  config.true_weights, on_answer=lambda row: hooks.progress(
                                      "answers", row["n_answers"], budget,
                                      f"expected cosine {row['expected_cosine']:.3f}"))
    except (RunFolderError, ValueError) as exc:  # a bad true_weights, a folder of another study
        raise UsageError(f"{pref}: {exc}") from exc
    hooks.log(f"{session.n_answered} answers -> {pref / 'weights.json'}")
    hooks.studied(session)


def _train_config(config: DemoConfig, sac: Path, resume: bool):
    """Stage 3's TrainConfig: SAC on the train preset's task, on the chosen simulator, with the demo's backend."""

    backend = run_backend(config.backend, sac, resume, default=DEFAULT_BACKEND)
    train = town_run_config(config.sizes.train_preset, algo="sac", seed=config.seed, steps=config.sac_steps,
                            backend=backend, relabel=config.sizes.relabel)
    try:
        over = simulator_env_fields(config.sim, dict(train.env.town), config.carla)  # the same simulator as the drives
    except (TypeError, ValueError) as exc:
        raise UsageError(f"bad CARLA settings: {exc}") from exc
    return replace(train, env=replace(train.env, **over)) if over else train


def _train(config: DemoConfig, pref: Path, sac: Path, hooks: DemoHooks) -> None:
    """Stage 3: SAC on the study's weights, the train preset's task on the chosen simulator (resumable)."""

    resume = (sac / "checkpoints" / "latest.json").is_file()
    train_config = _train_config(config, sac, resume)
    weights = load_weights(pref / "weights.json", feature_names=FEATURE_NAMES)
    hooks.progress("SAC steps", 0, train_config.agent.steps)
    try:
        result = train(train_config, weights, sac, resume=resume, weights_source=weights.source,
                       progress=lambda n, total: hooks.progress("SAC steps", n, total))
    except (FileExistsError, ValueError) as exc:
        raise UsageError(f"{sac}: {exc}") from exc
    hooks.log(f"{result.num_timesteps} steps ({train_config.agent.backend}) in {result.wall_s:.0f} s, training "
              f"success_rate {result.final['success_rate']:.3f} -> {sac}")


def _evaluate(config: DemoConfig, sac: Path, ev: Path, hooks: DemoHooks) -> None:
    """Stage 4: the best model (else the final one) on the fixed evaluation seeds, with videos."""

    model = sac / "best_model.zip" if (sac / "best_model.zip").is_file() else sac / "final_model.zip"
    episodes = config.sizes.eval_episodes
    r = evaluate_run(model, episodes, EVAL_SEED, ev, config.sizes.videos)
    hooks.log(f"{episodes} episodes: success_rate {r['success_rate']:.3f}, mean_length {r['mean_length']:.1f}, "
              f"collision_rate {r.get('collision_rate', float('nan')):.3f} -> {ev / 'evaluation.json'}")


def loop_config(config: DemoConfig):
    """The demo as a closed loop's LoopConfig: the demo's study, round sizes of LOOP_PRESETS, SAC's budget."""

    sizes, rounds = config.sizes, LOOP_PRESETS[config.preset]
    return LoopConfig(rounds=config.rounds, first_answers=config.study_budget, stop_at=config.study_stop_at,
                      train_preset=sizes.train_preset, final_steps=config.sac_steps or rounds["round_steps"],
                      backend=config.backend or DEFAULT_BACKEND, relabel=sizes.relabel,
                      eval_episodes=sizes.eval_episodes, pool_size=sizes.n_trajectories, n_samples=sizes.samples,
                      seed=config.seed, **rounds)


def _run_loop(out: Path, config: DemoConfig, hooks: DemoHooks, t0: float) -> DemoResult:
    """The demo as a closed loop (closed_loop.run_loop in OUT/loop): the study, the rounds of the policy's drives
    as new queries, then SAC on the last reward and its evaluation; OUT/report.md is the loop's."""
    import shutil

    try:
        loop = loop_config(config)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    hooks.stage(f"closed loop: the study, {config.rounds} rounds of the policy's drives, the final SAC", False)
    try:
        result = run_loop(out / "loop", loop, config.true_weights, None, log=hooks.log, progress=hooks.progress)
    except (LoopFolderError, RunFolderError, ValueError) as exc:
        raise UsageError(str(exc)) from exc
    shutil.copyfile(out / "loop" / "report.md", out / "report.md")
    hooks.log(f"{loop.eval_episodes} episodes: success_rate {result['success_rate']:.3f} "
              f"({time.perf_counter() - t0:.0f} s)")
    return DemoResult(out / "report.md", time.perf_counter() - t0)
