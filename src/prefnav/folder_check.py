"""`prefnav check`'s library: verify a study, a closed loop's or a training run's folder against its own logs, and
repair only what is safe (derived files, torn tails, temporaries); an answer is never touched."""

from __future__ import annotations

import csv
import json
import math
import shutil
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from prefnav.fsio import atomic_write_bytes, drop_torn_tail, read_jsonl
from prefnav.session import PreferenceSession, study_scaling
from prefnav.simulated_person import METRICS_LOG, complete_rows, write_metrics
from prefnav.store import ANSWERS, CHECKPOINTS, METRICS, POOL, QUERIES, STUDY, WEIGHTS, RunFolderError, StudyFolder
from prefnav.weights_file import WeightsFileError, read_weights_json, weights_from_record


def problems(run: Path) -> tuple[list[str], list[str], object]:
    """(problems, facts, session) of a study folder, read-only; RunFolderError when it cannot be read at all."""

    session, torn = PreferenceSession.inspect(run)
    found, facts = [], []
    facts.append(f"{session.trajset.n} trajectories, {len(session.queries)} queries asked, "
                 f"{session.n_answered} answers (of {session.n_queries}), stopped: {session.stopped_because}")
    for name in (QUERIES, ANSWERS):
        if torn[name]:
            found.append(f"{name}: a torn final line ({torn[name]} bytes, never acknowledged)")
    found += side_log_problems(run)
    found += [f"stale temporary file {tmp.name}" for tmp in _temporaries(run)]
    for tmp in sorted(p.name for p in run.parent.glob(f".{run.name}.new-*")):
        found.append(f"stale staging folder {tmp} beside the study (a creation that was killed)")
    ck = run / CHECKPOINTS
    if ck.exists() and not ck.is_dir():
        found.append(f"{CHECKPOINTS} is not a folder")
    elif ck.is_dir():
        n_ok = 0
        for p in sorted(ck.glob("belief-*.npz")):
            why = session.checkpoint_problem(p)
            if why is None:
                n_ok += 1
            else:
                found.append(f"{CHECKPOINTS}/{p.name} cannot be trusted: {why} (it is recomputed from the logs)")
        facts.append(f"{n_ok} readable checkpoints")
    found += _scale_problems(session)
    found += _weights_problems(run, session)
    found += _metrics_problems(run, session)
    return found, facts, session


def _scale_problems(session) -> list[str]:
    """config.json's scale against the one the study's settings fit on its first pool (session.create)."""
    cfg = session.config
    fitted = study_scaling(session.trajset.phi[:session.first_pool_n], cfg).scale
    if np.allclose(session.scaling.scale, fitted, rtol=1e-9, atol=0):
        return []
    return [f"config.json: scale {np.round(session.scaling.scale, 6).tolist()} is not the one the trajectories give "
            f"({np.round(fitted, 6).tolist()}, {cfg.scaling if cfg.scale_features else 'no'} scaling): the study "
            "would learn in other units than it was made in (left for a person to decide)"]


def _differences(want, got, path: str = "") -> list[str]:
    """The fields (dotted paths) where a record read back differs from the one recomputed: numbers within a relative
    1e-6 (seconds within the page's millisecond rounding of each measured answer), everything else equal."""

    if isinstance(want, dict) and isinstance(got, dict):
        return [d for k in want.keys() | got.keys()
                for d in (_differences(want[k], got[k], f"{path}{k}.") if k in want and k in got else [f"{path}{k}"])]
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [path.rstrip(".")]
        return [d for i, (a, b) in enumerate(zip(want, got, strict=True)) for d in _differences(a, b, f"{path}{i}.")]
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (want, got))
    if numbers and not (isinstance(want, int) and isinstance(got, int)):
        seconds = path.startswith("human_seconds")
        if (math.isnan(want) and math.isnan(got)) or math.isclose(want, got, rel_tol=1e-6,
                                                                  abs_tol=0.05 if seconds else 1e-9):
            return []
        return [path.rstrip(".")]
    return [] if want == got and type(want) is type(got) else [path.rstrip(".")]


def _weights_problems(run: Path, session) -> list[str]:
    """weights.json against the record the session builds from the logs (a complete study must have one)."""

    wpath = run / WEIGHTS
    if not wpath.is_file():
        return [f"the study is complete but has no {WEIGHTS}"] if session.done else []
    try:
        w = read_weights_json(wpath)
    except WeightsFileError as exc:
        return [f"{WEIGHTS} is unreadable: {exc}"]
    if w.n_answers != session.n_answered:
        return [f"{WEIGHTS} describes {w.n_answers} answers, the logs hold {session.n_answered}"]
    if w.complete != session.done:
        return [f"{WEIGHTS} says complete={w.complete}, the study is {'complete' if session.done else 'not complete'}"]
    want = json.loads(json.dumps(session.weights_json()))
    got = json.loads(wpath.read_text())
    if got.get("schema_version", 0) != want["schema_version"]:  # an older record: the fields it has
        want = {k: v for k, v in want.items() if k in got}
    diff = sorted(_differences(want, got))
    if diff:
        return [f"{WEIGHTS} does not match the estimate recomputed from the logs ({', '.join(diff[:6])}"
                f"{', ...' if len(diff) > 6 else ''})"]
    return []


def _simulated_person(run: Path):
    """The simulated person's w* of a study made by `learn --user sim` (study.json), or None."""


    try:
        study = json.loads((run / STUDY).read_text())
        return None if study.get("user") == "web" else np.asarray(study["w_true_scaled"], np.float64)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _metrics_problems(run: Path, session) -> list[str]:
    """A simulated study's metrics.jsonl (a row per answer, none past them) and, once it is complete, metrics.csv
    (exactly one row per answer). A torn or corrupt line is side_log_problems' to report."""


    if _simulated_person(run) is None or not (run / METRICS_LOG).is_file():
        return []
    try:
        rows, _ = read_jsonl(run / METRICS_LOG)
    except ValueError:
        return []
    found = []
    counts = {r.get("n_answers") for r in rows}
    missing = [k for k in range(1, session.n_answered + 1) if k not in counts]
    beyond = sorted(str(c) for c in counts
                    if not (isinstance(c, int) and not isinstance(c, bool) and 1 <= c <= session.n_answered))
    if missing:
        found.append(f"{METRICS_LOG} has no row for answers {missing} (--repair recomputes them)")
    if beyond:
        found.append(f"{METRICS_LOG} has rows for answer counts {beyond}, the logs hold {session.n_answered}")
    if session.done and (run / METRICS).is_file():
        try:
            with open(run / METRICS, newline="") as f:
                csv_counts = [r.get("n_answers") for r in csv.DictReader(f)]
        except (OSError, ValueError, csv.Error):
            csv_counts = None
        if csv_counts != [str(k) for k in range(1, session.n_answered + 1)]:
            found.append(f"{METRICS} does not hold one row per answer 1..{session.n_answered}")
    return found


# a study's logs beside queries.jsonl and answers.jsonl (PreferenceSession.inspect reports those two)
SIDE_LOGS = (POOL, "metrics.jsonl", "ui_timings.jsonl")


def side_log_problems(run: Path) -> list[str]:
    """A torn final line (never acknowledged: the next append cuts it) or a corrupt line in a study's other logs."""
    found = []
    for name in SIDE_LOGS:
        path = run / name
        try:
            _, good = read_jsonl(path)
        except ValueError as exc:
            found.append(f"{name}: {str(exc).removeprefix(f'{path}: ')} (left for a person to decide)")
            continue
        if path.is_file() and path.stat().st_size > good:
            found.append(f"{name}: a torn final line ({path.stat().st_size - good} bytes, never acknowledged)")
    return found


def repair_side_logs(run: Path) -> list[str]:
    """Cut the torn final line of a study's other logs (a corrupt line before the end is left for a person)."""
    done = []
    for name in SIDE_LOGS:
        try:
            if drop_torn_tail(run / name, read_jsonl(run / name)[1]):
                done.append(f"dropped the torn final line of {name}")
        except ValueError:
            pass
    return done


def training_problems(run: Path, cfg: dict) -> tuple[list[str], list[str]]:
    """(problems, facts) of a `prefnav train` folder, read-only."""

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


    session = PreferenceSession.open(run)
    done = _remove_temporaries(run) + repair_side_logs(run)
    for tmp in sorted(run.parent.glob(f".{run.name}.new-*")):
        shutil.rmtree(tmp, ignore_errors=True)
        done.append(f"removed the staging folder {tmp.name}")
    ck = run / CHECKPOINTS
    if ck.exists() and not ck.is_dir():
        ck.rename(run / f"{CHECKPOINTS}.not-a-folder")
        done.append(f"moved the file {CHECKPOINTS} aside to {CHECKPOINTS}.not-a-folder")
    if ck.is_dir():
        for p in sorted(ck.glob("belief-*.npz")):
            if session.checkpoint_problem(p) is not None:
                p.unlink()
                done.append(f"removed the unreadable or unfitting {CHECKPOINTS}/{p.name}")
    if (run / WEIGHTS).is_file() or session.done:
        session.write_weights()
        done.append(f"rewrote {WEIGHTS} from the {session.n_answered} answers")
    done += _repair_metrics(run, session)
    session.close()
    return done


def _repair_metrics(run: Path, session) -> list[str]:
    """A simulated study's metrics rebuilt from its answers: metrics.jsonl keeps its rows up to the answers (the
    missing ones recomputed), metrics.csv and cosine.png are rewritten from them once the study is complete."""


    w_true = _simulated_person(run)
    if w_true is None or not _metrics_problems(run, session):
        return []
    try:
        rows, _ = read_jsonl(run / METRICS_LOG)
    except ValueError:
        return []  # a corrupt line before the end is for a person to look at
    kept = [r for r in rows if isinstance(r.get("n_answers"), int) and not isinstance(r["n_answers"], bool)
            and 1 <= r["n_answers"] <= session.n_answered]
    rows, _ = complete_rows(session, kept, w_true)
    atomic_write_bytes(run / METRICS_LOG, "".join(json.dumps(r) + "\n" for r in rows).encode())
    if session.done:
        write_metrics(run, rows, f"{session.optimizer} + {session.config.belief}")
    return [f"rebuilt {METRICS_LOG}{' and ' + METRICS if session.done else ''} from the {session.n_answered} answers"]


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


LOOP_FILE = "loop.json"  # closed_loop's: a loop folder holds study/, rounds/round-K/ and final/


def loop_problems(loop: Path, session) -> tuple[list[str], list[str]]:
    """A loop folder's derived rewards against its study (`session`, inspected): each round's weights.json and
    final/weights.json must be the study's estimate after as many answers as they count (w_raw within 1e-6)."""

    found, files = [], sorted(loop.glob("rounds/round-*/weights.json"))
    if (loop / "final" / WEIGHTS).is_file():
        files.append(loop / "final" / WEIGHTS)
    for path in files:
        where = path.relative_to(loop)
        try:
            w = read_weights_json(path)
        except WeightsFileError as exc:
            found.append(f"{where} is unreadable: {exc}")
            continue
        if w.n_answers > session.n_answered:
            found.append(f"{where} counts {w.n_answers} answers, the study holds {session.n_answered}")
            continue
        est = session.estimate(w.n_answers)
        if not np.allclose(w.w_raw, est.w_raw, rtol=1e-6, atol=1e-12):
            found.append(f"{where} is not the study's reward after its {w.n_answers} answers (rerun `prefnav loop` "
                         "with the same flags to redo what follows from it)")
    return found, [f"{len(files)} round and final rewards"]




class CheckResult(NamedTuple):
    """What check_folder found: the folder's kind in words, its facts, the problems left, what --repair did, and
    the exit code (0 clean, 1 problems, 2 unreadable: `unreadable` says why)."""

    what: str
    facts: list[str]
    found: list[str]
    repaired: list[str]
    code: int
    unreadable: str | None = None


def _result(what: str, facts: list[str], found: list[str], repaired: list[str]) -> CheckResult:
    return CheckResult(what, facts, found, repaired, 1 if found else 0)


def check_folder(run: Path, repair_it: bool = False) -> CheckResult:
    """Check (and with repair_it, repair what is safe in) a study, a closed loop's or a training run's folder."""
    run = Path(run)
    if not run.is_dir():
        return CheckResult("", [], [], [], 2, f"{run} is not a folder")
    if (run / LOOP_FILE).is_file() and not (run / "config.json").is_file():
        return _check_loop(run, repair_it)
    try:
        cfg = StudyFolder(run).read_config()
    except RunFolderError as exc:
        return CheckResult("", [], [], [], 2, str(exc))
    if cfg.get("kind") != "preference_session" and "train" in cfg:
        found, facts = training_problems(run, cfg)
        repaired = repair_training(run) if repair_it and found else []
        if repaired:
            found, facts = training_problems(run, cfg)
        return _result("a training folder", facts, found, repaired)
    try:
        found, facts, _ = problems(run)
        repaired = repair(run) if repair_it and found else []
        if repair_it and found:
            found, facts, _ = problems(run)
    except RunFolderError as exc:
        return CheckResult("", [], [], [], 2, str(exc))
    return _result("a study", facts, found, repaired)


def _check_loop(loop: Path, repair_it: bool) -> CheckResult:
    """A loop folder: its study (as a study folder, repaired with repair_it) and the rewards derived from it."""
    study = loop / "study"
    try:
        found, facts, session = problems(study)
        repaired = repair(study) if repair_it and found else []
        if repaired:
            found, facts, session = problems(study)
    except RunFolderError as exc:
        return CheckResult("", [], [], [], 2, str(exc))
    derived, more = loop_problems(loop, session)
    return _result("a closed loop", facts + more, found + derived, repaired)
