"""`prefnav check RUN`: verify a study folder (logs, ids, checkpoints, weights.json) or a training folder (config,
reward weights, the checkpoint latest.json points to, metrics and final.json) and, with --repair, fix only what is
safe (a torn tail, stale temporaries, unreadable study checkpoints, a stale weights.json); an answer is never
deleted.

Exit codes: 0 clean, 1 problems found (after --repair: problems left), 2 unreadable (not a study, or a log that
cannot be replayed: that needs a person's decision, not a repair).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from prefnav.fsio import drop_torn_tail, read_jsonl
from prefnav.store import ANSWERS, CHECKPOINTS, QUERIES, WEIGHTS, RunFolderError, StudyFolder
from prefnav.weights_file import WeightsFileError, read_weights_json, weights_from_record

HELP = "verify a study or training folder; --repair fixes only what is safe"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="RUN", help="a study's or a training run's folder")
    p.add_argument("--repair", action="store_true",
                   help="drop a torn final line, remove stale temporary files and unreadable checkpoints, rewrite a "
                        "weights.json that does not match the answers; never deletes an answer")


def problems(run: Path) -> tuple[list[str], list[str], object]:
    """(problems, facts, session) of a study folder, read-only; RunFolderError when it cannot be read at all."""
    from prefnav.session import PreferenceSession  # JAX: off prefnav --help

    session, torn = PreferenceSession.inspect(run)
    found, facts = [], []
    facts.append(f"{session.trajset.n} trajectories, {len(session.queries)} queries asked, "
                 f"{session.n_answered} answers (of {session.n_queries}), stopped: {session.stopped_because}")
    for name in (QUERIES, ANSWERS):
        if torn[name]:
            found.append(f"{name}: a torn final line ({torn[name]} bytes, never acknowledged)")
    found += [f"stale temporary file {tmp.name}" for tmp in _temporaries(run)]
    for tmp in sorted(p.name for p in run.parent.glob(f".{run.name}.new-*")):
        found.append(f"stale staging folder {tmp} beside the study (a creation that was killed)")
    ck = run / CHECKPOINTS
    if ck.exists() and not ck.is_dir():
        found.append(f"{CHECKPOINTS} is not a folder")
    elif ck.is_dir():
        n_ok = 0
        for p in sorted(ck.glob("belief-*.npz")):
            if _readable(p):
                n_ok += 1
            else:
                found.append(f"{CHECKPOINTS}/{p.name} is unreadable (it is recomputed from the logs)")
        facts.append(f"{n_ok} readable checkpoints")
    wpath = run / WEIGHTS
    if wpath.is_file():
        try:
            w = read_weights_json(wpath)
        except WeightsFileError as exc:
            found.append(f"{WEIGHTS} is unreadable: {exc}")
        else:
            if w.n_answers != session.n_answered:
                found.append(f"{WEIGHTS} describes {w.n_answers} answers, the logs hold {session.n_answered}")
            elif w.complete != session.done:
                found.append(f"{WEIGHTS} says complete={w.complete}, the study is "
                             f"{'complete' if session.done else 'not complete'}")
    return found, facts, session


def training_problems(run: Path, cfg: dict) -> tuple[list[str], list[str]]:
    """(problems, facts) of a `prefnav train` folder, read-only."""
    import json
    import zipfile

    found, facts = [], []
    try:
        weights_from_record(cfg)  # None: the env's own reward
    except (KeyError, TypeError, ValueError) as exc:
        found.append(f"config.json: its reward weights are unusable: {exc}")
    pointer = run / "checkpoints" / "latest.json"
    if pointer.is_file():
        try:
            step_dir = run / "checkpoints" / json.loads(pointer.read_text())["dir"]
            with zipfile.ZipFile(step_dir / "model.zip") as z:
                bad = z.testzip()
            json.loads((step_dir / "callbacks.json").read_text())
            if bad is not None:
                found.append(f"{step_dir.name}/model.zip: {bad} is corrupt")
            facts.append(f"checkpoint {step_dir.name}")
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as exc:
            found.append(f"checkpoints/latest.json names a checkpoint that cannot be read: {exc}")
    for name in ("metrics.jsonl", "eval.jsonl"):
        try:
            rows, good = read_jsonl(run / name)
        except ValueError as exc:
            found.append(str(exc))
            continue
        if (run / name).is_file() and (run / name).stat().st_size > good:
            found.append(f"{name}: a torn final line")
        facts.append(f"{len(rows)} rows in {name}")
    if (run / "final.json").is_file():
        try:
            facts.append(f"finished at {json.loads((run / 'final.json').read_text()).get('num_timesteps')} steps")
        except ValueError as exc:
            found.append(f"final.json is unreadable: {exc}")
    found += [f"stale temporary file {tmp.name}" for tmp in _temporaries(run)]
    return found, facts


def _readable(path: Path) -> bool:
    import zipfile

    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            z["samples"], z["tag"]  # noqa: B018  (read: a torn zip fails here)
        return True
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return False


def _temporaries(run: Path) -> list[Path]:
    """Temporary files a write left behind (atomic_write_bytes names them .NAME.tmp-PID)."""
    return sorted(run.rglob(".*.tmp-*"))


def _remove_temporaries(run: Path) -> list[str]:
    done = []
    for tmp in _temporaries(run):
        tmp.unlink()
        done.append(f"removed {tmp.name}")
    return done


def repair(run: Path) -> list[str]:
    """Fix what is safe; returns what was done. The writer lock is taken first (a running `serve` is refused
    before anything is touched); opening the study drops a torn tail and recomputes its belief."""
    import shutil

    from prefnav.session import PreferenceSession  # JAX: off prefnav --help

    session = PreferenceSession.open(run)
    done = _remove_temporaries(run)
    for tmp in sorted(run.parent.glob(f".{run.name}.new-*")):
        shutil.rmtree(tmp, ignore_errors=True)
        done.append(f"removed the staging folder {tmp.name}")
    ck = run / CHECKPOINTS
    if ck.exists() and not ck.is_dir():
        ck.rename(run / f"{CHECKPOINTS}.not-a-folder")
        done.append(f"moved the file {CHECKPOINTS} aside to {CHECKPOINTS}.not-a-folder")
    if ck.is_dir():
        for p in sorted(ck.glob("belief-*.npz")):
            if not _readable(p):
                p.unlink()
                done.append(f"removed the unreadable {CHECKPOINTS}/{p.name}")
    if (run / WEIGHTS).is_file() or session.done:
        session.write_weights()
        done.append(f"rewrote {WEIGHTS} from the {session.n_answered} answers")
    session.close()
    return done


def repair_training(run: Path) -> list[str]:
    """The safe repairs of a training folder: stale temporaries, a torn final line of its logs."""

    done = _remove_temporaries(run)
    for name in ("metrics.jsonl", "eval.jsonl"):
        try:
            if drop_torn_tail(run / name, read_jsonl(run / name)[1]):
                done.append(f"dropped the torn final line of {name}")
        except ValueError:
            pass  # a corrupt line before the end is for a person to look at
    return done


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    console = Console(highlight=False, soft_wrap=True)
    if not args.run.is_dir():
        console.print(f"prefnav check: {args.run} is not a folder")
        return 2
    try:
        cfg = StudyFolder(args.run).read_config()
    except RunFolderError as exc:
        console.print(f"[bold red]unreadable[/]: {exc}")
        return 2
    if cfg.get("kind") != "preference_session" and "train" in cfg:
        found, facts = training_problems(args.run, cfg)
        if args.repair and found:
            for line in repair_training(args.run):
                console.print(f"  repaired: {line}")
            found, facts = training_problems(args.run, cfg)
        return _report(console, args.run, found, facts, "a training folder")
    try:
        found, facts, _ = problems(args.run)
    except RunFolderError as exc:
        console.print(f"[bold red]unreadable[/]: {exc}")
        return 2
    if args.repair and found:
        try:
            for line in repair(args.run):
                console.print(f"  repaired: {line}")
            found, facts, _ = problems(args.run)
        except RunFolderError as exc:
            console.print(f"[bold red]cannot repair[/]: {exc}")
            return 2
    return _report(console, args.run, found, facts, "a study")


def _report(console, run: Path, found: list[str], facts: list[str], what: str) -> int:
    console.print(f"[bold]{run}[/] ({what}): " + "; ".join(facts))
    for line in found:
        console.print(f"  [yellow]problem[/]: {line}")
    if not found:
        console.print("  [green]clean[/]: every log parses, ids and sequence numbers fit, checkpoints are readable, "
                      "the results match the logs")
        return 0
    return 1
