"""`prefnav experiment`: Tables 3-4 and Fig. 8 — DRLNDT and SAC on learned and hand weights, same seeds."""

from __future__ import annotations

import argparse
from pathlib import Path

from prefnav.commands.common import load_trajectories, parse_weights
from prefnav.commands.simargs import add_sim_arguments, rl_env_overrides, uses_carla
from prefnav.errors import CliError
from prefnav.features import FEATURE_NAMES
from prefnav.rl import TOWN_PRESET_NAMES
from prefnav.rl.executors import InProcessExecutor, RayExecutor, RaySettings
from prefnav.weights_file import load_weights

HELP = "the Tables 3-4 experiment: four policies on the same seeds and budget (resumable)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="cpu", choices=TOWN_PRESET_NAMES,
                        help="sizes, steps and town: cpu (routes <= 70 m, 2 m radius), cpu-town (the town's whole "
                             "draw at 0.5 m: curriculum and goal relabelling), cpu-town10hd (the same task on "
                             "Town10HD, 1,000 steps), smoke, paper")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--weights", help="one learned weights.json (or a preset: paper, navigator, ...) for every seed")
    src.add_argument("--learn-from", type=Path, metavar="TRAJECTORIES",
                     help="a trajectory set (`prefnav generate` folder): each seed learns its own weights from a "
                          "simulated user (MI + NUTS) into OUT/preference/seed_K, so the seeds cover both stages")
    parser.add_argument("--true-weights", default="navigator",
                        help="with --learn-from: the simulated user's w* (see `prefnav learn --help`)")
    parser.add_argument("--study", default="default", choices=("default", "paper"),
                        help="with --learn-from: each seed's study: default (the study `prefnav learn --stop-at "
                             "0.95` runs: information_rate, the person's β and slips inferred, stopped once the "
                             "expected cosine reaches 0.95 with the signs of arriving and a crash settled, at most "
                             "--queries answers, default 150) or paper (mutual information, β = 1, exactly "
                             "--queries answers, default 40)")
    parser.add_argument("--queries", type=int, default=None,
                        help="with --learn-from: the study's budget (default) or fixed count (paper)")
    parser.add_argument("--success-radius-m", type=float,
                        help="goal radius for success in training and evaluation (default: the preset's)")
    parser.add_argument("--seeds", type=int, default=3, help="number of seeds (0 .. N-1)")
    parser.add_argument("--run-seeds", metavar="K,...",
                        help="run only these of the seeds now (their studies and runs; say, one seed per machine on "
                             "the same folder); the tables are written by a call that runs every seed")
    parser.add_argument("--hand-seeds", type=int, default=None, metavar="K",
                        help="run the hand-weight policies on seeds 0 .. K-1 only (default: every seed)")
    parser.add_argument("--backend", choices=("sb3", "sbx"), default=None,
                        help="training backend of the four policies (see `prefnav train --help`; default: the "
                             "preset's: sbx for cpu-town, else sb3)")
    parser.add_argument("--out", required=True, help="experiment folder (rerun the same command to resume)")
    parser.add_argument("--policies", help="comma-separated policy keys to run (default: all four: "
                                           "drlndt_aprl, drlndt_hand, sac_aprl, sac_hand)")
    parser.add_argument("--executor", choices=EXECUTORS, default="in-process",
                        help="where the runs execute: one after another in this process, or each (policy, seed) "
                             "run as a Ray task, several at once (needs prefnav[ray]) (default: %(default)s)")
    parser.add_argument("--ray-address", metavar="HOST:PORT",
                        help="with --executor ray: an existing cluster (`ray start --head` prints its address); "
                             "without it a local cluster on this machine's cores is started and shut down")
    parser.add_argument("--gpus", type=float, nargs="?", const=1.0, metavar="N",
                        help="with --executor ray: GPUs each run asks Ray for (N, or 1 when given alone)")
    add_sim_arguments(parser)


EXECUTORS = ("in-process", "ray")


def make_executor(args: argparse.Namespace):
    """The executor the flags name (Ray is not started, nor imported, until it is entered)."""

    if args.executor != "ray":
        for flag, value in (("--ray-address", args.ray_address), ("--gpus", args.gpus)):
            if value is not None:
                raise CliError(f"{flag} needs --executor ray")
        return InProcessExecutor()
    if args.gpus is not None and not args.gpus > 0:
        raise CliError("--gpus must be > 0")
    if uses_carla(args):
        raise CliError("a CARLA server has one world: run the experiment on CARLA with --executor in-process")
    try:
        return RayExecutor(RaySettings(address=args.ray_address, gpus=args.gpus or 0.0))
    except ValueError as exc:
        raise CliError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from prefnav.rl.experiment import get_policies  # torch, SB3, ray: off prefnav --help
    from prefnav.rl.presets import get_preset  # torch, SB3: off prefnav --help

    if args.seeds < 1:
        raise CliError("--seeds must be >= 1")
    seeds = list(range(args.seeds))
    if args.hand_seeds is not None and not 1 <= args.hand_seeds <= args.seeds:
        raise CliError(f"--hand-seeds must be in 1 .. --seeds ({args.seeds})")
    hand_seeds = None if args.hand_seeds is None else seeds[:args.hand_seeds]
    run_seeds = seeds if args.run_seeds is None else _parse_run_seeds(args.run_seeds, args.seeds)
    if args.success_radius_m is not None and not args.success_radius_m > 0:
        raise CliError("--success-radius-m must be > 0")
    executor = make_executor(args)
    try:
        policies = get_policies(None if args.policies is None else [k.strip() for k in args.policies.split(",")])
        preset = get_preset(args.preset)
        if args.success_radius_m is not None:
            preset = replace(preset, town={**preset.town, "success_radius_m": args.success_radius_m})
        weights = None if args.weights is None else load_weights(args.weights, feature_names=FEATURE_NAMES)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    if args.backend is not None:
        preset = replace(preset, train=replace(preset.train, agent=replace(preset.train.agent, backend=args.backend)))
    over = rl_env_overrides(args, dict(preset.town))
    if over:
        if preset.vae is not None and args.sim == "carla":
            raise CliError(f"the {args.preset} preset trains a VAE on frames from the town; on CARLA use --preset cpu "
                           "(camera as a pixel grid) or smoke")
        town = over.pop("town")
        preset = replace(preset, town=town, train=replace(preset.train, env=replace(preset.train.env, **over)))
    with executor:  # Ray is joined (or started) before the stages: a bad address fails before any work
        if weights is not None:
            learned, source = weights.array, weights.source
        else:  # the preference studies run here, on the driver, before the runs (none for hand weights alone)
            learned = (_learn_per_seed(args, run_seeds) if any(p.weights == "learned" for p in policies) else {})
            source = f"{args.learn_from} (w* {args.true_weights}, {args.study} study)"
        return _experiment(args, preset, learned, source, seeds, policies, executor, hand_seeds, run_seeds)


def _parse_run_seeds(text: str, n_seeds: int) -> list[int]:
    """--run-seeds: distinct seeds of 0 .. n_seeds-1, in the order given."""
    try:
        run_seeds = [int(k) for k in text.split(",")]
    except ValueError:
        raise CliError(f"--run-seeds must be comma-separated seed numbers, not {text!r}") from None
    if len(set(run_seeds)) != len(run_seeds) or not all(0 <= k < n_seeds for k in run_seeds):
        raise CliError(f"--run-seeds must be distinct seeds of 0 .. {n_seeds - 1} (--seeds {n_seeds}), "
                       f"not {text!r}")
    return run_seeds


def _experiment(args: argparse.Namespace, preset, learned, source: str, seeds: list[int], policies,
                executor, hand_seeds: list[int] | None, run_seeds: list[int]) -> int:
    """run_experiment under a progress bar (training steps in process, finished runs on Ray); prints the tables,
    or the failed runs (exit 1)."""
    from rich.console import Console
    from rich.progress import Progress

    from prefnav.rl.experiment import RunsFailedError, StaleRunError, policy_seeds, run_experiment  # torch: off --help

    console, failed = Console(), None
    n_runs = sum(len(set(v) & set(run_seeds)) for v in policy_seeds(policies, seeds, hand_seeds).values())
    with Progress(console=console) as bar:
        if executor.in_process:
            task = bar.add_task("steps", total=preset.train.agent.steps)
            kwargs = {"log": lambda s: (console.log(s), bar.reset(task)),
                      "progress": lambda n, total: bar.update(task, completed=n)}
        else:
            task = bar.add_task("runs", total=n_runs)
            kwargs = {"log": console.log, "finished": lambda n, total: bar.update(task, completed=n)}
        try:
            tables = run_experiment(preset, learned, source, seeds, Path(args.out), executor=executor,
                                    policies=policies, hand_seeds=hand_seeds, run_seeds=run_seeds, **kwargs)
        except StaleRunError as exc:
            raise CliError(str(exc)) from exc
        except RunsFailedError as exc:
            failed = exc
    if failed is not None:
        console.print(f"{len(failed.failures)} of {n_runs} runs failed (tracebacks in {args.out}/runs.json; rerun "
                      "the same command to resume them):", markup=False)
        for o in failed.failures:
            console.print(f"  {o.job.policy.label} seed {o.job.seed} ({o.job.folder}): {o.error}", markup=False)
        return 1
    if not tables:
        console.print(f"{n_runs} runs of seeds {run_seeds} done; the tables are written by the same command without "
                      "--run-seeds, once every seed's runs are done", markup=False)
        return 0
    for name in ("table3", "table4"):
        console.print(name)
        for row in tables[name]:
            console.print("  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                           for k, v in row.items() if not k.endswith("_std")))
    for ref in tables.get("modular", ()):
        console.print(f"modular driver (reference), the same {ref['episodes']} episodes: success "
                      f"{ref['success_rate']:.2f}, collision {ref['collision_rate']:.2f}")
    endings = ", table4_endings.md" if tables.get("endings") else ""
    console.print(f"wrote {args.out}/table3_training.md, table4_evaluation.md{endings}, fig8.png")
    return 0


def _learn_per_seed(args: argparse.Namespace, seeds: list[int]) -> dict[int, list[float]]:
    """Each seed's simulated study (simulated_person.seed_studies) under a progress bar; each seed's w_raw."""
    from rich.progress import Progress

    from prefnav.session import RunFolderError  # JAX: off prefnav --help
    from prefnav.simulated_person import SEED_STUDIES, seed_studies  # JAX: off prefnav --help

    if args.queries is not None and args.queries < 1:
        raise CliError("--queries must be >= 1")
    trajset = load_trajectories(argparse.Namespace(trajectories=args.learn_from, synthetic=0, dim=0, seed=0))
    parse_weights(args.true_weights, trajset.feature_names, 0)  # a bad w* before any folder
    total = args.queries or SEED_STUDIES[args.study]
    with Progress(transient=True) as bar:
        tasks = {seed: bar.add_task(f"preference study, seed {seed}", total=total) for seed in seeds}
        try:
            return seed_studies(Path(args.out) / "preference", trajset, args.study, args.true_weights, seeds,
                                args.queries, lambda seed, row: bar.update(tasks[seed], completed=row["n_answers"]))
        except (RunFolderError, ValueError) as exc:
            raise CliError(f"a per-seed preference study: {exc}") from exc
