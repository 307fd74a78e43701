"""`prefnav demo`: the main job on the embedded town — generate a designed query pool, learn reward weights from a
simulated person (information-rate queries, NUTS belief, stopping once the expected cosine reaches 0.95), train
SAC on them briefly, evaluate, and write report.md with the study's verdict.

Each stage writes its own sub-folder of the run folder and is skipped when it has finished, so running the same
command again after an interruption resumes where it stopped.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from prefnav.commands.simargs import add_sim_arguments

DEFAULT_BACKEND = "sbx"  # SAC on JAX: docs/benchmarks.md, `prefnav bench rl`
EVAL_SEED = 50_000  # evaluation episode k starts from reset(seed=EVAL_SEED + k), as `prefnav evaluate`
HELP = "the main job: generate trajectories, learn weights (MI + NUTS), train SAC, evaluate, write report.md"


@dataclass(frozen=True)
class DemoPreset:
    n_trajectories: int
    max_queries: int  # the budget; the study stops earlier once the expected cosine reaches stop_at
    stop_at: float
    samples: int
    train_preset: str
    train_steps: int | None  # None: the train preset's own budget
    eval_episodes: int
    videos: int
    generate_preset: str | None = None
    relabel: float = 0.5  # share of SAC's replay batches relabelled with reached goals (docs/benchmarks.md)


PRESETS = {
    "default": DemoPreset(n_trajectories=50, max_queries=150, stop_at=0.95, samples=1000, train_preset="cpu",
                          train_steps=30_000, eval_episodes=20, videos=2),
    "smoke": DemoPreset(n_trajectories=14, max_queries=4, stop_at=0.95, samples=200, train_preset="smoke",
                        train_steps=None, eval_episodes=2, videos=1, generate_preset="smoke"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, help="run folder (default runs/demo-TIMESTAMP); an existing one resumes")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS), help="sizes of the four stages")
    p.add_argument("--seed", type=int, default=0, help="seed of every stage")
    p.add_argument("--train-steps", type=int, help="override the SAC training budget (env steps)")
    p.add_argument("--true-weights", default="navigator",
                   help="the simulated person's w* (see `prefnav learn --help`); default navigator: a person who "
                        "wants to arrive (the paper's Table 2 weights reward a timeout: SAC learns to stand still)")
    p.add_argument("--protocol", default="designed", choices=["designed", "paper"],
                   help="query pool (see `prefnav generate --help`)")
    p.add_argument("--stop-at", type=float, default=None, metavar="COS",
                   help="stop the study once the expected cosine reaches COS (default: the preset's 0.95)")
    p.add_argument("--max-queries", type=int, default=None, help="the study's budget (default: the preset's)")
    p.add_argument("--rounds", type=int, default=0,
                   help="closed-loop rounds after the study (see `prefnav loop`): each trains a policy on the reward "
                        "so far and adds its drives to the pool for more answers; the pool is then generated in the "
                        "training task's town, and SAC trains on the last round's reward (default: 0, none)")
    p.add_argument("--backend", choices=("sb3", "sbx"), default=None,
                   help="SAC's training backend (default sbx: JAX, about twice the env steps per CPU-second of sb3, "
                        "see `prefnav bench rl`; a resumed training stage keeps its own)")
    add_sim_arguments(p)


def _generate(args: argparse.Namespace, preset: DemoPreset, gen: Path, console) -> None:
    """Stage 1: the designed (or paper) query pool in the chosen simulator, as `prefnav generate` writes it."""
    from rich.progress import Progress

    from prefnav.commands.generate import PRESETS as GENERATE_PRESETS
    from prefnav.commands.simargs import carla_config, uses_carla
    from prefnav.generation import GenerationConfig, modular_success_rate
    from prefnav.set_folder import write_set_folder

    max_steps = GENERATE_PRESETS.get(preset.generate_preset or "", {}).get("max_steps", 1000)
    n, protocol = preset.n_trajectories, args.protocol
    if uses_carla(args):
        cfg = GenerationConfig(n=n, sim="carla", protocol=protocol,
                               carla=carla_config(args, max_steps=max_steps, camera=False).to_dict())
    else:
        cfg = GenerationConfig(n=n, sim=args.sim, protocol=protocol, town={"max_steps": max_steps})
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("rolling trajectories", total=n)
        ts, _ = write_set_folder(gen, cfg, args.seed, {"command": "demo", "max_steps": max_steps},
                                 progress=lambda i, total: bar.update(task, completed=i))
    console.print(f"{ts.n} drives -> {gen}; the modular driver reached its goal in "
                  f"{modular_success_rate(ts):.0%} of its drives", highlight=False)


def _learn(args: argparse.Namespace, preset: DemoPreset, gen: Path, pref: Path, stop_at: float, max_queries: int,
           console) -> None:
    """Stage 2: a simulated person answers information-rate queries until the stopping rule holds (resumable)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from prefnav.cli import CliError
    from prefnav.commands.learn import print_verdict
    from prefnav.session import RunFolderError, SessionConfig
    from prefnav.simulate import simulated_study
    from prefnav.trajectory import TrajectorySet

    config = SessionConfig(optimizer="information_rate", stop_at=stop_at, n_queries=max_queries,
                           n_samples=preset.samples, seed=args.seed)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("expected cosine {task.fields[ec]:.3f}"), console=console, transient=True) as bar:
        task = bar.add_task("answers", total=max_queries, ec=float("nan"))
        try:
            session = simulated_study(pref, TrajectorySet.load(gen / "trajectories.npz"), config, args.true_weights,
                                      on_answer=lambda row: bar.update(task, completed=row["n_answers"],
                                                                       ec=row["expected_cosine"]))
        except (RunFolderError, ValueError) as exc:  # a bad --true-weights, a folder of another study
            raise CliError(f"{pref}: {exc}") from exc
    console.print(f"{session.n_answered} answers -> {pref / 'weights.json'}", highlight=False)
    print_verdict(console, session)


def _train(args: argparse.Namespace, preset: DemoPreset, steps: int | None, pref: Path, sac: Path, console) -> None:
    """Stage 3: SAC on the study's weights, the train preset's task on the chosen simulator (resumable)."""
    from dataclasses import replace

    from rich.progress import BarColumn, Progress, TextColumn

    from prefnav.cli import CliError
    from prefnav.commands.simargs import rl_env_overrides
    from prefnav.features import FEATURE_NAMES
    from prefnav.rl.experiment import town_run_config
    from prefnav.rl.run_folder import read_run
    from prefnav.rl.train import train
    from prefnav.rl.weights_io import load_weights

    resume = (sac / "checkpoints" / "latest.json").is_file()
    backend = args.backend or (read_run(sac).config.agent.backend if resume else DEFAULT_BACKEND)
    config = town_run_config(preset.train_preset, algo="sac", seed=args.seed, steps=steps, backend=backend,
                             relabel=preset.relabel)
    over = rl_env_overrides(args, dict(config.env.town))  # the same simulator as the drives
    config = replace(config, env=replace(config.env, **over)) if over else config
    weights = load_weights(pref / "weights.json", feature_names=FEATURE_NAMES)
    try:
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      console=console, transient=True) as bar:
            t = bar.add_task("SAC steps", total=config.agent.steps)
            result = train(config, weights, sac, resume=resume, weights_source=weights.source,
                           progress=lambda n, total: bar.update(t, completed=n))
    except (FileExistsError, ValueError) as exc:
        raise CliError(f"{sac}: {exc}") from exc
    console.print(f"{result.num_timesteps} steps ({backend}) in {result.wall_s:.0f} s, training success_rate "
                  f"{result.final['success_rate']:.3f} -> {sac}", highlight=False)


def _stage(console, name: str, done: bool) -> bool:
    console.rule(f"[bold]{name}" + (" (done, skipped)" if done else ""))
    return not done


def run(args: argparse.Namespace) -> int:
    import time

    from rich.console import Console

    from prefnav.cli import CliError

    preset = PRESETS[args.preset]
    out: Path = args.out or Path("runs") / time.strftime("demo-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    console = Console(stderr=True)
    t0 = time.perf_counter()
    gen, pref, sac, ev = out / "trajectories", out / "preference", out / "sac", out / "evaluate"
    stop_at = args.stop_at if args.stop_at is not None else preset.stop_at
    max_queries = args.max_queries if args.max_queries is not None else preset.max_queries
    if not 0 < stop_at < 1 or max_queries < 1:
        raise CliError("--stop-at must be in (0, 1) and --max-queries >= 1")
    if args.rounds < 0:
        raise CliError("--rounds must be >= 0")
    if args.rounds:
        return _loop(args, preset, out, stop_at, max_queries, console, t0)
    if _stage(console, "1/4 generate query trajectories in the town", (gen / "trajectories.npz").is_file()):
        _generate(args, preset, gen, console)
    if _stage(console, "2/4 learn reward weights (information rate + NUTS, simulated person)",
              (pref / "weights.json").is_file()):
        _learn(args, preset, gen, pref, stop_at, max_queries, console)
    steps = args.train_steps if args.train_steps is not None else preset.train_steps
    if _stage(console, "3/4 train SAC on the learned reward", (sac / "final.json").is_file()):
        _train(args, preset, steps, pref, sac, console)
    model = sac / "best_model.zip" if (sac / "best_model.zip").is_file() else sac / "final_model.zip"
    if _stage(console, "4/4 evaluate", (ev / "evaluation.json").is_file()):
        from prefnav.rl.evaluate import evaluate_run

        r = evaluate_run(model, preset.eval_episodes, EVAL_SEED, ev, preset.videos)
        console.print(f"{preset.eval_episodes} episodes: success_rate {r['success_rate']:.3f}, mean_length "
                      f"{r['mean_length']:.1f}, collision_rate {r.get('collision_rate', float('nan')):.3f} -> "
                      f"{ev / 'evaluation.json'}", highlight=False)
    from prefnav.report import write_demo_report

    report = write_demo_report(out, wall_s=time.perf_counter() - t0)
    console.print(f"[bold green]report:[/] {report}")
    return 0


def _loop(args: argparse.Namespace, preset: DemoPreset, out: Path, stop_at: float, max_queries: int, console,
          t0: float) -> int:
    """The demo as a closed loop (closed_loop.run_loop in OUT/loop): the study, --rounds rounds of the policy's
    drives as new queries, then SAC on the last reward and its evaluation; OUT/report.md is the loop's."""
    import shutil
    import time

    from prefnav.cli import CliError
    from prefnav.closed_loop import LoopConfig
    from prefnav.commands.loop import run_with_bars

    if args.sim != "town" or args.protocol != "designed":
        raise CliError("--rounds runs on the embedded town with a designed pool (--sim town, --protocol designed)")
    steps = args.train_steps if args.train_steps is not None else preset.train_steps
    sizes = LOOP_PRESETS[args.preset]
    try:
        config = LoopConfig(rounds=args.rounds, first_answers=max_queries, stop_at=stop_at,
                            train_preset=preset.train_preset, final_steps=steps or sizes["round_steps"],
                            backend=args.backend or DEFAULT_BACKEND, relabel=preset.relabel,
                            eval_episodes=preset.eval_episodes, pool_size=preset.n_trajectories,
                            n_samples=preset.samples, seed=args.seed, **sizes)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    console.rule(f"[bold]closed loop: the study, {args.rounds} rounds of the policy's drives, the final SAC")
    result = run_with_bars(out / "loop", config, args.true_weights, None, console)
    shutil.copyfile(out / "loop" / "report.md", out / "report.md")
    console.print(f"{preset.eval_episodes} episodes: success_rate {result['success_rate']:.3f} "
                  f"({time.perf_counter() - t0:.0f} s)", highlight=False)
    console.print(f"[bold green]report:[/] {out / 'report.md'}")
    return 0


# the loop's round sizes per demo preset (the study's budget, stopping rule and SAC budget are the demo's own)
LOOP_PRESETS = {
    "default": {"answers_per_round": 5, "drives": 8, "sample_policies": 1, "sample_drives": 4, "round_steps": 8_000},
    "smoke": {"answers_per_round": 2, "max_answers_per_round": 3, "drives": 2, "sample_policies": 0, "sample_drives": 2,
              "round_steps": 150},
}
