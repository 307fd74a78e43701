"""`prefnav learn`: a preference study on a trajectory set with a simulated user (or a person in a web page)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

HELP = "run a preference study (simulated user or web page) and write weights.json and per-query metrics"


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("trajectories")
    src.add_argument("--trajectories", type=Path, help="a trajectory set (.npz) or a `prefnav generate` folder")
    src.add_argument("--synthetic", type=int, default=50, metavar="N",
                     help="without --trajectories: N trajectories of standard-normal features (default 50)")
    src.add_argument("--dim", type=int, default=6, help="feature dimension of a synthetic set (default 6)")
    p.add_argument("--out", type=Path, help="run folder (default runs/learn-TIMESTAMP)")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument("--optimizer", default="mutual_information",
                   choices=["mutual_information", "random", "volume_removal", "thompson", "expected_cosine"])
    p.add_argument("--belief", default="nuts", choices=["nuts", "metropolis", "reference"])
    p.add_argument("--queries", type=int, default=40)
    p.add_argument("--batch-size", type=int, default=1)
    p.add_argument("--batch-method", default="greedy", choices=["greedy", "medoids"])
    p.add_argument("--beta", type=float, default=1.0, help="rationality of the answer model (Eq. 7)")
    p.add_argument("--weak", action="store_true", help="allow 'about the same' answers")
    p.add_argument("--delta", type=float, default=0.5, help="weak-comparison threshold")
    p.add_argument("--samples", type=int, default=1000, help="belief samples M")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-scaling", action="store_true", help="learn on raw features (no per-feature scaling)")
    p.add_argument("--user", default="sim", choices=["sim", "web"])
    p.add_argument("--true-weights", default="paper",
                   help="simulated user's w*: paper (Table 2 learned), hand, navigator (a person who wants to "
                        "arrive), random, or comma-separated numbers")
    p.add_argument("--true-units", default="scaled", choices=["scaled", "raw"],
                   help="whether --true-weights are in scaled-feature or raw-feature units")
    p.add_argument("--host", default="127.0.0.1", help="web user: address to bind")
    p.add_argument("--port", type=int, default=0, help="web user: port (0 = any free port)")


def parse_weights(spec: str, d: int, seed: int):
    import numpy as np

    from prefnav.cli import CliError
    from prefnav.features import HAND_DESIGNED_WEIGHTS, NAVIGATOR_WEIGHTS, PAPER_LEARNED_WEIGHTS

    if spec == "paper":
        w = PAPER_LEARNED_WEIGHTS
    elif spec == "hand":
        w = HAND_DESIGNED_WEIGHTS
    elif spec == "navigator":
        w = NAVIGATOR_WEIGHTS
    elif spec == "random":
        w = np.random.default_rng([seed, 3]).standard_normal(d)
    else:
        try:
            w = np.array([float(v) for v in spec.split(",")])
        except ValueError as exc:
            raise CliError(f"--true-weights: not a list of numbers: {spec!r}") from exc
    w = np.asarray(w, np.float64)
    if w.shape != (d,):
        raise CliError(f"--true-weights has {w.size} numbers but the trajectory set has {d} features")
    if not np.all(np.isfinite(w)) or np.linalg.norm(w) == 0:
        raise CliError("--true-weights must be finite and not all zero")
    return w


def load_trajectories(args):
    import numpy as np

    from prefnav.cli import CliError
    from prefnav.trajectory import TrajectoryFileError, TrajectorySet, synthetic_set

    if args.trajectories is None:
        if args.synthetic < 2 or args.dim < 1:
            raise CliError("--synthetic needs N >= 2 and --dim >= 1")
        return synthetic_set(args.synthetic, args.dim, np.random.default_rng([args.seed, 5]))
    path = args.trajectories
    if path.is_dir():
        path = path / "trajectories.npz"
    try:
        return TrajectorySet.load(path)
    except TrajectoryFileError as exc:
        raise CliError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    import json

    import numpy as np
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from prefnav.cli import CliError
    from prefnav.features import FeatureScaling, unit
    from prefnav.fsio import append_jsonl, atomic_write_csv, atomic_write_json, read_jsonl
    from prefnav.learning.users import SoftmaxUser
    from prefnav.plotting import cosine_curves
    from prefnav.session import PreferenceSession, RunFolderError, SessionConfig
    from prefnav.simulate import run_simulated
    from prefnav.store import METRICS

    console = Console(stderr=True)
    out = args.out or Path("runs") / time.strftime("learn-%Y%m%d-%H%M%S")
    try:
        if args.resume:
            session = PreferenceSession.open(out)
            study = json.loads((out / "study.json").read_text()) if (out / "study.json").is_file() else {}
        else:
            trajset = load_trajectories(args)
            try:
                config = SessionConfig(n_queries=args.queries, optimizer=args.optimizer, belief=args.belief,
                                       batch_size=args.batch_size, batch_method=args.batch_method, beta=args.beta,
                                       weak=args.weak, delta=args.delta, n_samples=args.samples, seed=args.seed,
                                       scale_features=not args.no_scaling)
            except ValueError as exc:
                raise CliError(str(exc)) from exc
            w = parse_weights(args.true_weights, trajset.d, args.seed)  # validate before creating the folder
            session = PreferenceSession.create(out, trajset, config)
            w_scaled = unit(w) if args.true_units == "scaled" else FeatureScaling(session.scaling.scale).to_scaled(w)
            study = {"user": args.user, "true_weights_spec": args.true_weights, "true_units": args.true_units,
                     "w_true_scaled": w_scaled.tolist(), "seed": args.seed}
            atomic_write_json(out / "study.json", study)
    except (RunFolderError, ValueError) as exc:
        raise CliError(str(exc)) from exc

    user_kind = study.get("user", args.user)
    console.print(f"[bold]prefnav learn[/] run folder {out}  ({session.n_answered}/{session.n_queries} answered)")
    if user_kind == "web":
        from prefnav.ui import LOOPBACK_NAMES
        from prefnav.ui.app import serve

        if args.host not in LOOPBACK_NAMES:
            console.print(f"[yellow]warning:[/] binding to {args.host}: anyone who can reach it and has the link can "
                          "answer")
        serve(session, host=args.host, port=args.port,
              on_ready=lambda url: print(f"answer the queries at {url}", flush=True))
    else:
        w_true = np.asarray(study["w_true_scaled"], np.float64)
        user = SoftmaxUser(w_true, beta=session.config.beta, delta=session.config.delta if session.config.weak else 0.0)
        with Progress(TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("cos {task.fields[cos]:.3f}"), TimeElapsedColumn(), console=console) as bar:
            task = bar.add_task("queries", total=session.n_queries, completed=session.n_answered, cos=float("nan"))

            def on_answer(row):
                append_jsonl(out / "metrics.jsonl", row)
                bar.update(task, completed=row["n_answers"], cos=row["cos_mean"])

            run_simulated(session, user, int(study.get("seed", args.seed)), on_answer)
        rows, _ = read_jsonl(out / "metrics.jsonl")
        last = {r["n_answers"]: r for r in rows}  # after an undo or a resume the newest row per count wins
        rows = [last[k] for k in sorted(last)]
        if rows:
            atomic_write_csv(out / METRICS, rows)
            cosine_curves({f"{session.config.optimizer} + {session.config.belief}":
                           np.array([[r["cos_mean"] for r in rows]])}, out / "cosine.png")
    path = session.write_weights()
    est = session.estimate()
    console.print(f"weights.json written: {path}")
    for name, m, s, r in zip(est.names, est.mean, est.std, est.w_raw, strict=True):
        console.print(f"  {name:>10s}  w = {m:+.4f} ± {s:.4f}   (raw units {r:+.4g})")
    if user_kind != "web":
        console.print(f"cosine similarity to w*: {float(np.dot(est.mean, study['w_true_scaled'])):.4f}")
    return 0
