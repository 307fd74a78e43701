"""`prefnav train`: SAC or DRLNDT on the w_raw·φ reward of a weights.json (or the hand / paper weights)."""

from __future__ import annotations

import argparse

from prefnav.commands.simargs import add_sim_arguments

HELP = "train SAC or DRLNDT on a weights.json reward (resumable; metrics CSV, TensorBoard, best model)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=("sac", "drlndt"), default="sac",
                        help="SAC, or DRLNDT (SAC with a transformer over the last states)")
    parser.add_argument("--weights", required=True, help="weights.json path, 'hand' (Table 2) or 'paper'")
    parser.add_argument("--allow-incomplete", action="store_true",
                        help="train on the weights of a study that is not complete (its current estimate)")
    parser.add_argument("--steps", type=int, help="total env steps (default: the preset's)")
    parser.add_argument("--out", required=True, help="run folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of the agent and the episodes")
    parser.add_argument("--preset", default="cpu", choices=("smoke", "cpu", "paper"), help="sizes and town")
    parser.add_argument("--n-envs", type=int, default=1, help="parallel envs (SubprocVecEnv when > 1)")
    parser.add_argument("--vae", help="vae.pt from `prefnav vae`; without it the state is the ego vector alone")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--eval-freq", type=int, help="evaluate every N steps (default: the preset's)")
    parser.add_argument("--checkpoint-freq", type=int, help="checkpoint every N steps (default: the preset's)")
    add_sim_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    from pathlib import Path

    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from prefnav.cli import CliError
    from prefnav.commands.simargs import rl_env_overrides
    from prefnav.rl.experiment import get_preset
    from prefnav.rl.train import train, with_overrides
    from prefnav.rl.weights_io import load_weights

    try:
        weights = load_weights(args.weights, allow_incomplete=args.allow_incomplete)
        preset = get_preset(args.preset)
        config = with_overrides(preset.train, algo=args.algo, steps=args.steps, seed=args.seed,
                                n_envs=args.n_envs, vae_path=args.vae, town=dict(preset.town),
                                pixels=0 if args.vae else None,
                                eval_freq=args.eval_freq, checkpoint_freq=args.checkpoint_freq)
        config = replace(config, **rl_env_overrides(args, dict(preset.town)))
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    if args.vae is not None and not Path(args.vae).is_file():
        raise CliError(f"--vae {args.vae}: no such file")
    out = Path(args.out)
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
               TimeRemainingColumn())
    try:
        with Progress(*columns) as bar:
            task = bar.add_task(f"{args.algo} steps", total=config.steps)
            result = train(config, weights.array, out, resume=args.resume, weights_source=weights.source,
                           progress=lambda n, total: bar.update(task, completed=n))
    except FileExistsError as exc:
        raise CliError(str(exc)) from exc
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    f = result.final
    print(f"{result.num_timesteps} steps in {result.wall_s:.1f} s: {result.steps_per_s:.1f} env steps/s with updates"
          + (f" (resumed from {result.resumed_from})" if result.resumed_from else ""))
    print(f"training: {result.episodes} episodes, mean_length {f['mean_length']:.1f}, mean_reward "
          f"{f['mean_reward']:.2f}, success_rate {f['success_rate']:.3f}; best eval reward "
          f"{result.best_eval_reward:.2f}; run folder {out}")
    return 0
