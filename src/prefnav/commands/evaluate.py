"""`prefnav evaluate`: a trained policy on fixed seeded episodes (start/goal draws in the town), with response time,
collision rate, the env's own return where it differs from the trained reward, and episode GIFs."""

from __future__ import annotations

import argparse

from prefnav.commands.simargs import add_sim_arguments, rl_env_overrides
from prefnav.errors import CliError

HELP = "evaluate a trained policy: mean_length, mean_reward, success_rate, response_time, episode GIFs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", required=True, help="a model .zip inside a `prefnav train` run folder")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=50_000, help="episode k starts from reset(seed=seed + k)")
    parser.add_argument("--videos", type=int, default=2, help="episodes to write as GIFs")
    parser.add_argument("--out", help="output folder (default: <run>/evaluate)")
    add_sim_arguments(parser)
    parser.add_argument("--unbounded", action="store_true",
                        help="draw start/goal pairs from the whole town, ignoring the run's max_route_m bound")
    parser.add_argument("--success-radius-m", type=float,
                        help="goal radius for success (default: the run's; the paper's is 0.5 m)")
    parser.add_argument("--ensemble", action="store_true",
                        help="drive the run's kept candidate snapshots and its final model together, each decision "
                             "the mean of their actions (--model names the run: any model in its folder)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    model_path = Path(args.model)
    record_path = model_path.parent / "config.json"
    if not model_path.is_file():
        raise CliError(f"--model {model_path}: no such file")
    if not record_path.is_file():
        raise CliError(f"{record_path} not found: --model must lie in a `prefnav train` run folder")
    if args.episodes < 1 or not 0 <= args.videos <= args.episodes:
        raise CliError("need --episodes >= 1 and 0 <= --videos <= --episodes")
    if args.success_radius_m is not None and not args.success_radius_m > 0:
        raise CliError("--success-radius-m must be > 0")

    from prefnav.rl.evaluate import endings_table, evaluate_run  # torch, SB3, cv2: off prefnav --help
    from prefnav.rl.run_folder import read_run  # torch, SB3: off prefnav --help

    try:
        run = read_run(model_path.parent)
        spec = run.spec
    except (ValueError, KeyError, TypeError) as exc:
        raise CliError(f"{record_path}: not a readable training config ({exc})") from exc
    out = Path(args.out) if args.out else model_path.parent / "evaluate"
    if spec.env.kind == "gym" and (args.unbounded or args.success_radius_m is not None or args.sim != "town"):
        raise CliError("--unbounded, --success-radius-m and --sim are the town's; this model was trained in "
                       f"{spec.env.factory}")
    if args.unbounded:
        spec = spec.with_env(max_route_m=None)
    if args.success_radius_m is not None:
        spec = spec.with_town(success_radius_m=args.success_radius_m)
    over = rl_env_overrides(args, dict(run.config.env.town))
    if over:  # evaluate on a CARLA server, whatever the model was trained on
        spec = spec.with_env(**over)
    ensemble = {}
    if args.ensemble:
        from prefnav.rl.ensemble import load_snapshot_ensemble

        try:
            model = load_snapshot_ensemble(run)
        except ValueError as exc:  # no kept snapshots, or the run has not finished
            raise CliError(f"--ensemble: {exc}") from exc
        ensemble = {"model": model, "members": model.names}
    result = evaluate_run(model_path, args.episodes, args.seed, out, args.videos, spec, **ensemble)
    if args.ensemble:
        print(f"the ensemble: {', '.join(result['ensemble'])}")
    print(f"{args.episodes} episodes: mean_length {result['mean_length']:.1f}, mean_reward "
          f"{result['mean_reward']:.2f}, success_rate {result['success_rate']:.3f}, collision_rate "
          f"{result.get('collision_rate', float('nan')):.3f}, response_time "
          f"{result['response_time'] * 1e3:.3f} ms (median per decision, 1 thread)")
    if spec.w_raw is not None and "mean_env_return" in result:
        print(f"the env's own reward: mean return {result['mean_env_return']:.3f} per episode")
    if result.get("endings"):
        print("where episodes ended (medians at the end: distance to the goal, share of the straight-line way and of "
              "the modular route covered, distance off that route; counts: road kinds, facing against the lane):")
        print("\n".join(endings_table(result["endings"])))
    print(f"wrote {out / 'evaluation.json'}" + "".join(f", {p}" for p in result["videos"]))
    return 0
