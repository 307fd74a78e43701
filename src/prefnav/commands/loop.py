"""`prefnav loop`: the closed loop — the policy's own drives become queries, round after round, before the final
policy is trained on the reward learned from them (a simulated person answers; resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = ("the closed loop: train on the reward learned so far, add the policy's drives to the study's pool, ask "
        "again; then train and evaluate the final policy (resumable)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from prefnav.closed_loop import LoopConfig

    d = LoopConfig()
    p.add_argument("--out", type=Path, required=True, help="run folder (rerun the same command to resume)")
    p.add_argument("--trajectories", type=Path, default=None,
                   help="the first pool (a `prefnav generate` folder in the training world); default: a designed "
                        "pool generated in the train preset's town into OUT/trajectories")
    p.add_argument("--rounds", type=int, default=d.rounds, help="rounds after the first study (0: one-shot)")
    p.add_argument("--first-answers", type=int, default=d.first_answers, help="answers of round 0")
    p.add_argument("--answers-per-round", type=int, default=d.answers_per_round,
                   help="answers of each later round, after its drives joined the pool")
    p.add_argument("--stop-at", type=float, default=None, metavar="COS",
                   help="a round may stop early once the expected cosine reaches COS (after its answers)")
    p.add_argument("--drives", type=int, default=d.drives, help="the round policy's drives added to the pool")
    p.add_argument("--sample-policies", type=int, default=d.sample_policies,
                   help="policies trained on posterior samples per round, showing what other plausible rewards do")
    p.add_argument("--sample-drives", type=int, default=d.sample_drives, help="drives of each sample's policy")
    p.add_argument("--preset", default=d.train_preset, choices=("smoke", "cpu", "cpu-town"),
                   help="the training task (its town is the pool's world)")
    p.add_argument("--round-steps", type=int, default=d.round_steps, help="training steps of a round's policies")
    p.add_argument("--final-steps", type=int, default=d.final_steps, help="training steps of the final policy")
    p.add_argument("--backend", choices=("sb3", "sbx"), default=d.backend, help="SAC's backend")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="evaluation episodes of the final policy")
    p.add_argument("--true-weights", default="navigator", help="the simulated person's w* (see `prefnav learn --help`)")
    p.add_argument("--seed", type=int, default=0, help="seed of every stage")


def config_from_args(args: argparse.Namespace):
    from prefnav.cli import CliError
    from prefnav.closed_loop import LoopConfig

    try:
        return LoopConfig(rounds=args.rounds, first_answers=args.first_answers,
                          answers_per_round=args.answers_per_round, stop_at=args.stop_at, drives=args.drives,
                          sample_policies=args.sample_policies, sample_drives=args.sample_drives,
                          train_preset=args.preset, round_steps=args.round_steps, final_steps=args.final_steps,
                          backend=args.backend, eval_episodes=args.eval_episodes, seed=args.seed)
    except ValueError as exc:
        raise CliError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from prefnav.cli import CliError
    from prefnav.closed_loop import LoopFolderError, run_loop
    from prefnav.session import RunFolderError
    from prefnav.trajectory import TrajectoryFileError, TrajectorySet
    from prefnav.xla_threads import use_one_thread

    config = config_from_args(args)
    trajset = None
    if args.trajectories is not None:
        path = args.trajectories / "trajectories.npz" if args.trajectories.is_dir() else args.trajectories
        try:
            trajset = TrajectorySet.load(path)
        except TrajectoryFileError as exc:
            raise CliError(str(exc)) from exc
    use_one_thread()
    console = Console(stderr=True)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), console=console,
                  transient=True) as bar:
        tasks: dict[str, int] = {}

        def tick(stage: str, n: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=n, total=total)

        try:
            result = run_loop(args.out, config, args.true_weights, trajset,
                              log=lambda s: console.print(s, highlight=False, markup=False), progress=tick)
        except (LoopFolderError, RunFolderError, ValueError) as exc:
            raise CliError(str(exc)) from exc
    console.print(f"{result['answers']} answers on {result['pool']} drives; final policy success "
                  f"{result['success_rate']:.2f} ({config.eval_episodes} episodes)"
                  + ("; the final reward pays for a crash" if result["pays_for_crash"] else ""), highlight=False)
    for wall in result["round_wall_s"]:
        console.print(f"round wall time {wall:.0f} s", highlight=False)
    console.print(f"wrote {args.out}/report.md, result.json", highlight=False)
    return 0
