"""`prefnav loop`: the closed loop — the policy's own drives become queries, round after round, before the final
policy is trained on the reward learned from them (a simulated person answers; resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path

from prefnav.commands.common import Bars, add_allowed_host_argument, log_to, parse_weights, refuse_file_in_the_way
from prefnav.errors import CliError, RunFolderError
from prefnav.features import FEATURE_NAMES
from prefnav.trajectory import TrajectoryFileError, TrajectorySet
from prefnav.ui.loop_person import PagePerson
from prefnav.ui.serving import check_allowed_hosts, check_host, check_port, serve_study
from prefnav.xla_threads import use_one_thread

HELP = ("the closed loop: train on the reward learned so far, add the policy's drives to the study's pool, ask "
        "again; then train and evaluate the final policy (resumable)")


# flag -> LoopConfig field; an unset flag (None) keeps the LoopConfig default (named in the help)
FIELDS = {"rounds": "rounds", "first_answers": "first_answers", "answers_per_round": "answers_per_round",
          "max_answers_per_round": "max_answers_per_round", "ask_on_optimizer": "ask_on_optimizer",
          "stop_at": "stop_at", "drives": "drives", "sample_policies": "sample_policies",
          "sample_drives": "sample_drives", "preset": "train_preset", "round_steps": "round_steps",
          "final_steps": "final_steps", "backend": "backend", "eval_episodes": "eval_episodes",
          "pool_size": "pool_size", "carry_policy": "carry_policy", "seed": "seed"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="run folder (rerun the same command to resume)")
    p.add_argument("--trajectories", type=Path, default=None,
                   help="the first pool (a `prefnav generate` folder in the training world); default: a designed "
                        "pool generated in the train preset's town into OUT/trajectories")
    p.add_argument("--rounds", type=int, help="rounds after the first study (0: one-shot; default 3)")
    p.add_argument("--first-answers", type=int, help="answers of round 0 (default 25)")
    p.add_argument("--answers-per-round", type=int,
                   help="answers of each later round, after its drives joined the pool (default 5)")
    p.add_argument("--max-answers-per-round", type=int, metavar="N",
                   help="a round asks on, one query at a time up to N answers, while a weight's sign is wrong in the "
                        "reward or less sure than at the round's start (default 15; N = --answers-per-round: never)")
    p.add_argument("--ask-on-optimizer", metavar="NAME",
                   help="the query optimizer of the asked-on queries (default sign_information_rate: bits about the "
                        "weights' signs per modelled second)")
    p.add_argument("--stop-at", type=float, metavar="COS",
                   help="a round may stop early once the expected cosine reaches COS (after its answers)")
    p.add_argument("--drives", type=int, help="the round policy's drives added to the pool (default 8)")
    p.add_argument("--sample-policies", type=int,
                   help="policies trained on posterior samples per round, showing what other plausible rewards do "
                        "(default 1)")
    p.add_argument("--sample-drives", type=int, help="drives of each sample's policy (default 4)")
    p.add_argument("--preset", choices=("smoke", "cpu", "cpu-town"),
                   help="the training task; its town is the pool's world (default cpu)")
    p.add_argument("--round-steps", type=int, help="training steps of a round's policies (default 10,000)")
    p.add_argument("--final-steps", type=int, help="training steps of the final policy (default 30,000)")
    p.add_argument("--fresh-policies", dest="carry_policy", action="store_false", default=None,
                   help="train every round's policies and the final one from scratch (default: each continues the "
                        "last round's policy and its replay, the rewards recomputed for the new reward)")
    p.add_argument("--backend", choices=("sb3", "sbx"), help="SAC's backend (default sbx)")
    p.add_argument("--eval-episodes", type=int, help="evaluation episodes of the final policy (default 30)")
    p.add_argument("--pool-size", type=int, help="drives of the generated first pool (default 50)")
    p.add_argument("--true-weights", default="navigator", help="the simulated person's w* (see `prefnav learn --help`)")
    p.add_argument("--person", choices=("sim", "web"), default="sim",
                   help="who answers: the simulated person, or a person in the page (the loop serves the study; the "
                        "page says what the loop is doing, and asks on while a round's policy trains)")
    p.add_argument("--host", default="127.0.0.1", help="with --person web: the address to serve the page on")
    p.add_argument("--port", type=int, default=None, help="with --person web: its port (default: the study's last)")
    add_allowed_host_argument(p, prefix="with --person web: ")
    p.add_argument("--seed", type=int, help="seed of every stage (default 0)")


def config_from_args(args: argparse.Namespace):
    """The LoopConfig of the flags given (CliError for a bad one)."""
    from prefnav.closed_loop import LoopConfig  # JAX, torch, cv2: off prefnav --help

    try:
        return LoopConfig(**{field: getattr(args, flag) for flag, field in FIELDS.items()
                             if getattr(args, flag) is not None})
    except ValueError as exc:
        raise CliError(str(exc)) from exc


def run_with_bars(out: Path, config, true_weights: str, trajset, console) -> dict:
    """closed_loop.run_loop with a simulated person under a progress bar per stage; its errors as CliError."""
    from prefnav.closed_loop import LoopFolderError, run_loop  # JAX, torch, cv2: off prefnav --help

    with Bars(console) as bars:
        try:
            return run_loop(out, config, true_weights, trajset, log=log_to(console), progress=bars)
        except (LoopFolderError, RunFolderError, ValueError) as exc:
            raise CliError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    config = config_from_args(args)
    refuse_file_in_the_way(args.out)
    if args.person == "web":
        check_port(args.port)
        check_allowed_hosts(args.allowed_host)
        check_host(args.host, args.port)  # a host no socket can bind fails before the loop folder is made
    trajset = None
    if args.trajectories is not None:
        path = args.trajectories / "trajectories.npz" if args.trajectories.is_dir() else args.trajectories
        try:
            trajset = TrajectorySet.load(path)
        except TrajectoryFileError as exc:
            raise CliError(str(exc)) from exc
    parse_weights(args.true_weights, trajset.feature_names if trajset is not None else FEATURE_NAMES,
                  config.seed)  # a bad w* before the loop folder
    use_one_thread()
    console = Console(stderr=True)
    if args.person == "web":
        return _web(args, config, trajset, console)
    result = run_with_bars(args.out, config, args.true_weights, trajset, console)
    console.print(f"{result['answers']} answers on {result['pool']} drives; final policy success "
                  f"{result['success_rate']:.2f} ({config.eval_episodes} episodes)"
                  + ("; the final reward pays for a crash" if result["pays_for_crash"] else ""), highlight=False)
    for wall in result["round_wall_s"]:
        console.print(f"round wall time {wall:.0f} s", highlight=False)
    console.print(f"wrote {args.out}/report.md, result.json", highlight=False)
    return 0


def _web(args: argparse.Namespace, config, trajset, console) -> int:
    """The loop with a person in the page: serve the loop's study, run the rounds as the answers come."""
    from prefnav.closed_loop import LoopFolderError, open_loop_study, run_loop  # JAX, torch, cv2: off prefnav --help

    try:
        session, _ = open_loop_study(args.out, config, args.true_weights, trajset, user="web")
    except (LoopFolderError, RunFolderError, ValueError) as exc:
        raise CliError(str(exc)) from exc
    try:
        server = serve_study(session, args.host, args.port, args.out / "study", allowed_hosts=args.allowed_host,
                             say=log_to(console))
        print(f"Open this address to answer the queries:\n  {server.url}", flush=True)
        try:
            result = run_loop(args.out, config, args.true_weights, person=PagePerson(server), session=session,
                              log=log_to(console))
        finally:
            server.stop()
    finally:
        session.close()
    console.print(f"{result['answers']} answers on {result['pool']} drives; final policy success "
                  f"{result['success_rate']:.2f}; wrote {args.out}/report.md", highlight=False)
    return 0
