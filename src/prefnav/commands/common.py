"""What several commands share: flags and their reading, progress bars by name, a study's verdict and next step."""

from __future__ import annotations

import argparse
from pathlib import Path

from prefnav.errors import CliError
from prefnav.named_weights import person_weights
from prefnav.trajectory import TrajectoryFileError, TrajectorySet, synthetic_set


def add_web_arguments(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """Where a study's page is served: shared by learn --user web and serve."""
    p.add_argument("--host", default="127.0.0.1",
                   help=f"{prefix}address to bind (default 127.0.0.1: this machine only; 0.0.0.0 for a participant "
                        "on another machine, who then needs the printed link with its token)")
    p.add_argument("--port", type=int, default=None,
                   help=f"{prefix}port (default: the port this study was served on before, else any free one)")
    p.add_argument("--new-token", action="store_true",
                   help=f"{prefix}make a new token for the page's address (the old link stops working; default: "
                        "keep the study's token, so an open tab keeps working after a restart)")
    add_allowed_host_argument(p, prefix)


def int_tuple(names: str, least: int):
    """An argparse type: the comma-separated integers NAMES (e.g. "HEADS,HEAD_DIM,MLP_DIM"), each >= `least`."""
    n = len(names.split(","))
    count = ("one", "two", "three", "four", "five")[n - 1] if n <= 5 else str(n)

    def parse(text: str) -> tuple[int, ...]:
        try:
            values = tuple(int(x) for x in text.split(","))
        except ValueError:
            values = ()
        if len(values) != n or min(values) < least:
            raise argparse.ArgumentTypeError(f"{count} integers >= {least}, {names}, got {text!r}")
        return values

    return parse


def add_participants_argument(p: argparse.ArgumentParser) -> None:
    """--participants NAME[,NAME...]: a study of several people (serve, learn --user web)."""
    p.add_argument("--participants", metavar="NAME[,NAME...]", default="",
                   help="a study of several people: invite these participants (each gets a link of their own, "
                        "printed here; more with `prefnav invite RUN NAME` while it runs); the study's own link "
                        "becomes the researcher's page")


def invited(run_dir: Path, names_text: str):
    """Invite --participants' names (CliError for a bad one) and return the study's participants.Registry."""
    from prefnav import participants
    from prefnav.store import RunFolderError

    try:
        names = participants.names_of(names_text)
        if names:
            participants.invite(run_dir, names)
        return participants.read(run_dir)
    except (ValueError, RunFolderError) as exc:
        raise CliError(f"--participants: {exc}") from exc


def print_links(server, run_dir: Path, registry) -> None:
    """The researcher's page and each active participant's own link (a study of several people)."""
    from prefnav import participants

    base = server.url.split("?", 1)[0]
    print(f"The researcher's page (yours; do not share it):\n  {base}researcher?token={server.token}")
    print("Each participant's own link (send each person theirs):")
    for p in registry.active:
        print(f"  {p.name}: {participants.link(server.url, p)}")
    print(f"Invite more while it runs: prefnav invite {run_dir} NAME; follow it: prefnav status {run_dir}. "
          "Ctrl-C stops serving (the answers are saved).", flush=True)


def add_allowed_host_argument(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """--allowed-host NAME (repeatable): a Host name the page may be reached by besides this machine's own."""
    p.add_argument("--allowed-host", action="append", default=[], metavar="NAME",
                   help=f"{prefix}a host name the page may be opened by besides this machine's own names and "
                        "addresses (e.g. a reverse proxy's); repeatable. Any other Host header is refused")


def refuse_file_in_the_way(out: Path, flag: str = "--out") -> None:
    """CliError when `out`, or the nearest folder above it that exists, is not a folder (a file in the way), before
    anything is written."""
    for p in (Path(out), *Path(out).parents):
        if p.exists():
            if not p.is_dir():
                raise CliError(f"{flag} {out}: {p} exists and is not a folder")
            return


def parse_weights(spec: str, features, seed: int):
    """named_weights.person_weights for --true-weights (CliError naming the flag)."""

    try:
        return person_weights(spec, features, seed)
    except ValueError as exc:
        raise CliError(f"--true-weights {spec!r}: {exc}") from exc


def load_trajectories(args: argparse.Namespace):
    """The set of --trajectories (a .npz or a `prefnav generate` folder), else --synthetic N of --dim features."""
    import numpy as np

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


class Bars:
    """Transient rich progress bars by name, for a library's `progress(name, n, total[, note])` callback (a bar is
    added the first time its name is seen): `with Bars(console) as bars: run_loop(..., progress=bars)`."""

    def __init__(self, console):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        self._progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                  TextColumn("{task.fields[note]}"), console=console, transient=True)
        self._tasks: dict[str, int] = {}

    def __enter__(self) -> Bars:
        self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._progress.__exit__(*exc)

    def clear(self) -> None:
        """Take every bar away (a new stage begins)."""
        for task in self._tasks.values():
            self._progress.remove_task(task)
        self._tasks.clear()

    def __call__(self, name: str, n: int, total: int, note: str = "") -> None:
        if name not in self._tasks:
            self._tasks[name] = self._progress.add_task(name, total=total, note=note)
        self._progress.update(self._tasks[name], completed=n, total=total, note=note)


def log_to(console):
    """A library's `log(line)` callback: the line on the console as it is (no markup, no highlighting)."""
    return lambda line: console.print(line, highlight=False, markup=False)


def say_dropped(session, out: Path, say) -> None:
    """Say what opening the study cut (`PreferenceSession.dropped_warnings`: a torn last line, never acknowledged);
    after an answers line was cut, a weights.json written before may count an answer the log no longer holds: it is
    rewritten from the answers that stand."""
    for line in session.dropped_warnings():
        say(line)
    if "answers.jsonl" in session.dropped_tails and (Path(out) / "weights.json").is_file():
        session.write_weights()
        say(f"rewrote {Path(out) / 'weights.json'} from the {session.n_answered} answers that stand")


def print_next(console, out: Path, session) -> None:
    """The command to run next: train on a complete study's weights, or resume an incomplete one."""
    if session.done:
        console.print(f"next: prefnav train --weights {out / 'weights.json'} --out runs/train-{out.name}",
                      highlight=False)
    else:
        console.print(f"next: answer the rest with `prefnav serve --session {out}`", highlight=False)


def print_verdict(console, session) -> None:
    """The study's verdict in plain words, warnings highlighted, and the person's time."""
    w = session.weights_json()
    for line in w["verdict"]["lines"]:
        style = "bold red" if line.startswith("Warning") else ""
        console.print(f"[{style}]{line}[/]" if style else line, highlight=False)
    hs = w["human_seconds_detail"]
    how = "measured" if hs["n_modelled"] == 0 else ("modelled" if hs["n_measured"] == 0 else "measured and modelled")
    console.print(f"A person's time: {hs['total_s'] / 60:.1f} min ({how}).", highlight=False)
