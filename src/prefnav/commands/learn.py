"""`prefnav learn`: a preference study on a trajectory set with a simulated user (or a person in a web page)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from prefnav.cli import RegistryChoices
from prefnav.commands.common import (
    add_participants_argument,
    add_web_arguments,
    invited,
    load_trajectories,
    log_to,
    parse_weights,
    print_links,
    print_next,
    print_verdict,
    say_dropped,
)
from prefnav.errors import CliError, RunFolderError
from prefnav.ui.serving import check_allowed_hosts, check_host, check_port, serve_study

OPTIMIZERS = RegistryChoices("prefnav.querying.acquisition", "OPTIMIZERS")
BELIEFS = RegistryChoices("prefnav.learning.belief", "BELIEFS")
BATCH_METHODS = RegistryChoices("prefnav.querying.batch", "BATCH_METHODS")

SYNTHETIC_N, SYNTHETIC_D = 50, 6  # --synthetic, --dim defaults

HELP = "run a preference study (simulated user or web page) and write weights.json and per-query metrics"


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("trajectories")
    src.add_argument("--trajectories", type=Path, help="a trajectory set (.npz) or a `prefnav generate` folder")
    src.add_argument("--synthetic", type=int, default=SYNTHETIC_N, metavar="N",
                     help="without --trajectories: N trajectories of standard-normal features (default 50)")
    src.add_argument("--dim", type=int, default=SYNTHETIC_D, help="feature dimension of a synthetic set (default 6)")
    p.add_argument("--out", type=Path, help="run folder (default runs/learn-TIMESTAMP)")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    # metavar: argparse would list lazy choices while building the parser; %(choices)s lists them in --help only
    p.add_argument("--optimizer", default="mutual_information", choices=OPTIMIZERS, metavar="NAME",
                   help="query optimizer, one of %(choices)s: mutual_information (Eq. 3, the paper's), "
                        "information_rate (bits per modelled second of the person's time), ...")
    p.add_argument("--belief", default="nuts", choices=BELIEFS, metavar="NAME",
                   help="belief update, one of %(choices)s: nuts (the paper's), metropolis (a baseline), reference "
                        "(importance sampling from the prior)")
    add_study_arguments(p)
    p.add_argument("--batch-size", type=int, default=1, help="queries chosen per round")
    p.add_argument("--batch-method", default="greedy", choices=BATCH_METHODS, metavar="NAME",
                   help="how a round of several queries is chosen: %(choices)s")
    p.add_argument("--beta", type=float, default=1.0,
                   help="rationality of the answer model (Eq. 7) with --person-model fixed")
    p.add_argument("--person-model", default=None, choices=["inferred", "fixed"],
                   help="the person's answer model: inferred (the person's rationality β and lapse rate sampled "
                        "with w; --beta is then unused) or fixed (the paper's: --beta, no slips). Default: inferred, "
                        "or fixed with --belief metropolis (which has only the fixed model)")
    p.add_argument("--check-every", type=int, default=None, metavar="K",
                   help="every K-th query is an attention check: a pair of one route's variants whose better drive "
                        "the features' signs fix (e.g. arriving against stopping short); their answers feed the "
                        "belief, and the verdict warns when the person fails any. 0: none. Default: 10 for a person "
                        "in the page (--user web), 0 for a simulated user (the paper's protocol)")
    p.add_argument("--settle-signs", type=settle_names, default=None, metavar="NAMES",
                   help="comma-separated features whose weight's sign the --stop-at target also needs settled "
                        "(posterior probability >= 0.95 one way), or none: the expected cosine alone. Default: "
                        "the set's (for the driving features success,collision: a reward that does not reward "
                        "arriving or pays for a crash never ends a study at its target)")
    p.add_argument("--weak", action="store_true", help="allow 'about the same' answers")
    p.add_argument("--delta", type=float, default=0.5, help="weak-comparison threshold")
    p.add_argument("--samples", type=int, default=1000, help="belief samples M")
    p.add_argument("--seed", type=int, default=0, help="seed of the query choice, the belief and a simulated user")
    p.add_argument("--no-scaling", action="store_true", help="learn on raw features (no per-feature scaling)")
    p.add_argument("--scaling", default="terminal_max_std", choices=["terminal_max_std", "std"],
                   help="feature scale for learning: terminal_max_std (default; a terminal event is divided by "
                        "the largest spread it can have, |c|/2, which does not shrink when it is rare) or std (each "
                        "feature's spread over the set, the paper's)")
    p.add_argument("--sign-prior", type=float, default=0.0, metavar="KAPPA",
                   help="prior: uniform on the sphere (0, the default and the paper's) or times Π σ(KAPPA·w_i) for "
                        "the weights whose sign the feature definitions imply (e.g. 4: a crash should cost)")
    p.add_argument("--no-identify", action="store_true",
                   help="learn all d weights, including a direction no preference can see (the paper's learner)")
    # --user and --true-weights default to None (sim, paper): a resumed study refuses either when given
    p.add_argument("--user", default=None, choices=["sim", "web"],
                   help="who answers: sim (a simulated softmax user with --true-weights) or web (a person in a web "
                        "page) (default: sim)")
    p.add_argument("--true-weights", default=None,
                   help="simulated user's w*: a person (navigator: wants to arrive; cautious: fears a crash; "
                        "hurried: wants progress), paper (Table 2 learned), hand, random, or comma-separated numbers "
                        "(default: paper)")
    p.add_argument("--true-units", default=None, choices=["scaled", "raw"],
                   help="whether --true-weights are in scaled-feature or raw-feature units (default: raw for a "
                        "person, scaled otherwise)")
    add_web_arguments(p, prefix="web user: ")
    add_participants_argument(p)


def person_model(args: argparse.Namespace) -> str:
    """--person-model, or its default: inferred, but fixed for the metropolis belief."""
    if args.person_model is not None:
        return args.person_model
    return "fixed" if args.belief == "metropolis" else "inferred"


def settle_names(text: str) -> tuple[str, ...]:
    """--settle-signs: feature names (comma-separated), or none."""
    if text.strip().lower() == "none":
        return ()
    names = tuple(n.strip() for n in text.split(","))
    if not all(names):
        raise argparse.ArgumentTypeError(f"a comma-separated list of feature names, or none; got {text!r}")
    return names


def add_study_arguments(p: argparse.ArgumentParser) -> None:
    """How long a study runs and what a person's time costs (study_limits reads them)."""
    g = p.add_argument_group("stopping and the person's time")
    g.add_argument("--queries", type=int, default=None,
                   help="a fixed count of answers (the paper's 40; the default without --stop-at)")
    g.add_argument("--stop-at", type=float, default=None, metavar="COS",
                   help="stop once the posterior's expected cosine ||E[w]|| reaches COS (e.g. 0.95), or after "
                        "--max-queries answers")
    g.add_argument("--max-queries", type=int, default=None, help="with --stop-at: the budget (default 150)")
    g.add_argument("--stop-floor", type=float, default=None, metavar="COS",
                   help="with --stop-at: the target also needs the posterior probability that the cosine of the "
                        "estimate with the person's weights is at least COS to reach 0.95 (e.g. 0.90)")
    g.add_argument("--max-appearances", type=int, default=0,
                   help="show one drive in at most this many queries while other pairs remain (0: no bound)")
    g.add_argument("--decision-s", type=float, default=4.0, help="time model: seconds to decide after watching")
    g.add_argument("--playback-speed", type=float, default=2.0, help="time model: the page's playback speed")


MAX_QUERIES = 100_000  # --queries / --max-queries: far past any study a person or a simulation finishes


def study_limits(args: argparse.Namespace) -> dict:
    """SessionConfig fields from add_study_arguments' flags (CliError on a contradiction)."""
    if args.stop_at is not None and args.queries is not None:
        raise CliError("--queries is a fixed count; with --stop-at give the budget as --max-queries")
    if args.stop_at is None and args.max_queries is not None:
        raise CliError("--max-queries is the budget of --stop-at; for a fixed count use --queries")
    if args.stop_at is not None and not 0 < args.stop_at < 1:
        raise CliError(f"--stop-at must be in (0, 1), got {args.stop_at}")
    if args.stop_floor is not None and (args.stop_at is None or not 0 < args.stop_floor < 1):
        raise CliError(f"--stop-floor is a cosine in (0, 1) beside --stop-at, got {args.stop_floor}")
    n = args.queries if args.stop_at is None else args.max_queries
    n = (40 if args.stop_at is None else 150) if n is None else n
    if n < 1:
        raise CliError(f"the number of queries must be >= 1, got {n}")
    if n > MAX_QUERIES:
        raise CliError(f"the number of queries must be <= {MAX_QUERIES:,}, got {n:,}")
    return {"n_queries": n, "stop_at": args.stop_at, "stop_floor": args.stop_floor,
            "max_appearances": args.max_appearances,
            "decision_s": args.decision_s, "playback_speed": args.playback_speed}


# flag (argparse dest) → the SessionConfig field it sets: a resumed study keeps what it was made with
RESUME_FIXED = {"optimizer": "optimizer", "belief": "belief", "batch_size": "batch_size",
                "batch_method": "batch_method", "beta": "beta", "weak": "weak", "delta": "delta",
                "samples": "n_samples", "seed": "seed", "scaling": "scaling", "stop_at": "stop_at",
                "max_appearances": "max_appearances", "decision_s": "decision_s",
                "playback_speed": "playback_speed", "sign_prior": "prior_kappa",
                "person_model": "person_model", "check_every": "check_every", "settle_signs": "settle_signs",
                "stop_floor": "stop_floor"}


def _refuse_changed_settings(args: argparse.Namespace, config) -> None:
    """--resume with a flag that contradicts the study's own setting is an error, not silently ignored."""
    defaults = argparse.ArgumentParser()
    add_arguments(defaults)
    given = {dest: v for dest, v in vars(args).items() if dest in vars(defaults.parse_args([]))
             and v != defaults.get_default(dest)}
    changed = [f"--{dest.replace('_', '-')} {given[dest]} (the study has {getattr(config, field)})"
               for dest, field in RESUME_FIXED.items() if dest in given and given[dest] != getattr(config, field)]
    n = given.get("queries", given.get("max_queries"))
    if n is not None and n != config.n_queries:
        changed.append(f"--queries/--max-queries {n} (the study has {config.n_queries})")
    if changed:
        raise CliError("a resumed study keeps the settings it was made with; drop " + "; ".join(changed))


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    console = Console(stderr=True)
    out = args.out or Path("runs") / time.strftime("learn-%Y%m%d-%H%M%S")
    session, study = _open_or_create(args, out)
    say_dropped(session, out, log_to(console))
    user_kind = study.get("user", args.user or "sim")
    console.print(f"[bold]prefnav learn[/] run folder {out}  ({session.n_answered}/{session.n_queries} answered)")
    if user_kind == "web":
        _serve(args, session, out, console)
    else:
        _answer_simulated(session, out, study, console)
    est = _print_weights(console, session)
    print_verdict(console, session)
    if user_kind != "web":
        import numpy as np

        console.print(f"cosine similarity to w*: {float(np.dot(est.mean, study['w_true_scaled'])):.4f}")
    print_next(console, out, session)
    return 0


def _open_or_create(args: argparse.Namespace, out: Path):
    """(session, study.json) of the study in --out: resumed (--resume), else created from the flags."""
    from prefnav.simulated_person import open_study  # JAX: off prefnav --help

    try:
        if not args.resume:
            return _create(args, out)
        session, study = open_study(out)
        try:
            _refuse_changed_settings(args, session.config)
            _refuse_changed_study(args, session, study)
        except BaseException:
            session.close()  # refused: the study's lock is given back at once
            raise
        return session, study
    except (RunFolderError, ValueError) as exc:
        raise CliError(str(exc)) from exc


def _refuse_changed_study(args: argparse.Namespace, session, study: dict) -> None:
    """--resume with a flag about who answers, the simulated person (study.json), the learning (config.json) or the
    set (its fingerprint in config.json) that contradicts the stored study is an error, not silently ignored."""
    user = study.get("user", "sim")
    changed = []
    if args.user is not None and args.user != user:
        changed.append(f"--user {args.user} (the study's person is {user})")
    for flag, given, key in (("--true-weights", args.true_weights, "true_weights_spec"),
                             ("--true-units", args.true_units, "true_units")):
        if given is not None and given != study.get(key):
            changed.append(f"{flag} {given} (the study has {study.get(key)})")
    if args.no_scaling and session.config.scale_features:
        changed.append("--no-scaling (the study scales its features)")
    if args.no_identify and session.config.identify:
        changed.append("--no-identify (the study learns the identifiable weights only)")
    if args.trajectories is not None or args.synthetic != SYNTHETIC_N or args.dim != SYNTHETIC_D:
        trajset = load_trajectories(argparse.Namespace(trajectories=args.trajectories, synthetic=args.synthetic,
                                                       dim=args.dim, seed=session.config.seed))
        if trajset.fingerprint() != session.folder.read_config().get("trajectories_fingerprint"):
            what = (f"--trajectories {args.trajectories}" if args.trajectories is not None
                    else f"--synthetic {args.synthetic} --dim {args.dim}")
            changed.append(f"{what} (another set than the study's {session.folder.path / 'trajectories.npz'})")
    if changed:
        raise CliError("a resumed study keeps the person and the set it was made with; drop " + "; ".join(changed))


def _warn_repeats(config, n_drives: int) -> None:
    """A warning before a study whose answer count exceeds the pool's distinct pairs: past them, pairs are asked
    again (query_planner: rather than stall)."""
    n_pairs = n_drives * (n_drives - 1) // 2
    if config.n_queries > n_pairs and not config.allow_repeats:
        flag = "--queries" if config.stop_at is None else "--max-queries"
        print(f"warning: {flag} {config.n_queries} is more than the {n_pairs} different pairs of {n_drives} "
              f"trajectories: after {n_pairs} answers, pairs are asked again (give more trajectories for new pairs)",
              file=sys.stderr)


WEB_CHECK_EVERY = 10  # --check-every for a person in the page when not given


def check_every(given: int | None, user: str) -> int:
    """--check-every K as given, else WEB_CHECK_EVERY for a person in the page and 0 for a simulated user."""
    if given is not None:
        return given
    return WEB_CHECK_EVERY if user == "web" else 0


def _create(args: argparse.Namespace, out: Path):
    """A new study in --out from the flags; every bad flag fails before the folder is made."""
    from prefnav import participants
    from prefnav.session import RunFolderError, SessionConfig  # JAX: off prefnav --help
    from prefnav.simulated_person import create_study  # JAX: off prefnav --help

    trajset = load_trajectories(args)
    user, true_weights = args.user or "sim", args.true_weights or "paper"
    if user == "web":
        check_port(args.port)
        check_allowed_hosts(args.allowed_host)
        check_host(args.host, args.port)  # a host no socket can bind fails before the study folder is made
        try:
            participants.names_of(args.participants)  # a bad name, too
        except ValueError as exc:
            raise CliError(f"--participants: {exc}") from exc
        if args.trajectories is None:
            raise CliError("a person needs real drives to compare: give --trajectories (a `prefnav generate` "
                           "folder); synthetic features have no drives to show")
    try:
        config = SessionConfig(optimizer=args.optimizer, belief=args.belief, batch_size=args.batch_size,
                               batch_method=args.batch_method, beta=args.beta, weak=args.weak, delta=args.delta,
                               n_samples=args.samples, seed=args.seed, scale_features=not args.no_scaling,
                               scaling=args.scaling, prior_kappa=args.sign_prior, identify=not args.no_identify,
                               person_model=person_model(args), check_every=check_every(args.check_every, user),
                               settle_signs=args.settle_signs, **study_limits(args))
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    parse_weights(true_weights, trajset.feature_names, args.seed)  # a bad w* before the folder
    _warn_repeats(config, trajset.n)
    try:
        return create_study(out, trajset, config, true_weights, args.true_units, user)
    except RunFolderError as exc:
        if "already holds a study" not in str(exc):
            raise
        raise CliError(f"{out} already holds a study: answer the rest in the page with `prefnav serve "
                       f"--session {out}`, resume a simulated person with `prefnav learn --resume --out "
                       f"{out}`, or choose a new --out") from exc


def _serve(args: argparse.Namespace, session, out: Path, console) -> None:
    """A person answers in the page until they press Finish (Ctrl-C: how to resume)."""

    registry = invited(out, args.participants)  # before the page: its first query is then a participant's
    try:
        server = serve_study(session, args.host, args.port, out, new_token=args.new_token,
                             allowed_hosts=args.allowed_host,
                             say=lambda line: console.print(line, highlight=False, markup=False))
    except CliError as exc:
        raise CliError(f"{exc}; the study is saved in {out}, serve it with `prefnav serve --session {out}`") from exc
    several = bool(registry.participants)
    if several:
        print_links(server, out, registry)
    else:
        print(f"answer the queries at {server.url}", flush=True)
        console.print("the page says when the answers suffice; press Finish there (or Ctrl-C here) to stop serving")
    try:
        server.wait(until_closed=not several)
    except KeyboardInterrupt:  # plain print: the command must not be wrapped, so it can be copied
        print(f"interrupted: {session.n_answered} answers are saved in {out}; resume with\n"
              f"  prefnav serve --session {out}", file=sys.stderr)
        raise


def _answer_simulated(session, out: Path, study: dict, console) -> None:
    """The simulated person answers the rest, under a progress bar."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from prefnav.simulated_person import answer_study  # JAX: off prefnav --help

    with Progress(TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("cos {task.fields[cos]:.3f}"), TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task("queries", total=session.n_queries, completed=session.n_answered, cos=float("nan"))
        answer_study(session, out, study, lambda row: bar.update(task, completed=row["n_answers"], cos=row["cos_mean"]))


def _print_weights(console, session):
    """Write weights.json and list the weights: mean ± std, raw units, the implied sign's probability; returns the
    estimate."""
    import numpy as np

    path = session.write_weights()
    est = session.estimate()
    console.print(f"weights.json written: {path}")
    for name, m, s, r, p in zip(est.names, est.mean, est.std, est.w_raw, est.sign_probability, strict=True):
        sign = "reference" if np.isnan(p) else f"P(sign) {p:.2f}"
        console.print(f"  {name:>10s}  w = {m:+.4f} ± {s:.4f}   (raw units {r:+.4g})   {sign}")
    return est
