"""`prefnav bench study --teachers ...`: the B-Pref teacher suite (prefnav.teachers) against the fixed and the
inferred person model.

Per seed s and teacher: the bench study's fresh town (town seed s) and designed pool (pool seed s), the person of
seed s (`--true-weights`, s mod k) as w*, answered by the teacher, once per arm (`fixed`: the `ours` study with
β = 1 and no lapses, the paper's model; `inferred`: the same with person_model "inferred"). Each study is written
to OUT/studies/TEACHER/ARM/seed-S.json when it ends; a rerun into the same folder skips the studies found there
(resumable per study; a rerun with other settings than the folder's is refused).

Written: studies.csv (one row per study, at its stop), answers.csv (one row per answer), summary.json and
summary.csv (one row per teacher × arm) and the printed table: target stops, of those with realised cosine < 0.90,
median realised cosine, calibration error (mean expected − mean realised cosine) at the target stops and over all
stops, rewards with a wrong success or collision sign (verdict.wrong_signed on w_raw) at target stops and over all,
median answers and modelled minutes, and the fitted β and ε (posterior means: at the stop and after 60 answers)
against the teacher's own in the model's terms.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from prefnav.bench.preference import _single_thread_env
from prefnav.bench.study_arms import ARMS, StudyBenchConfig, seed_pool, session_fields, true_weights
from prefnav.errors import UsageError
from prefnav.fsio import atomic_write_csv, atomic_write_json
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.teachers import run_teacher, teacher
from prefnav.verdict import wrong_signed

FIT_AT = 60  # fitted β and ε are also reported after this many answers
LOW_COSINE = 0.90
# settings a resumed teacher bench must share with its folder (the rest say which studies to run)
RESUMABLE = ("seeds", "first_seed", "workers", "teachers", "arms")


def study_path(out: Path, teacher: str, arm: str, seed: int) -> Path:
    return Path(out) / "studies" / teacher / arm / f"seed-{seed}.json"


def _one_teacher_seed(args: tuple[int, str, str, dict]) -> int:
    """Every arm of one (seed, teacher) not yet in the run folder; returns the number of studies run."""
    seed, name, out, cfgd = args

    cfg = StudyBenchConfig(**cfgd)
    t = teacher(name)
    persona = cfg.personas[seed % len(cfg.personas)]
    pools: dict = {}
    done = 0
    for arm in cfg.arms:
        path = study_path(Path(out), name, arm, seed)
        if path.is_file():
            continue
        ts = seed_pool(cfg, ARMS[arm][0], seed, pools)
        sc = SessionConfig(beta=cfg.beta, n_samples=cfg.n_samples, seed=seed, **session_fields(cfg, arm))
        session = PreferenceSession.in_memory(ts, sc)
        w_true = true_weights(session, ts, persona, seed)
        tags = {"teacher": name, "arm": arm, "seed": seed, "persona": persona}
        atomic_write_json(path, _study(session, t, w_true, seed, tags))
        done += 1
    return done


def _study(session, t, w_true, seed: int, tags: dict) -> dict:
    """One study answered by teacher t: a row per answer and the study's row at its stop."""

    w_ref = session.reference_weights(w_true)
    answers: list[dict] = []

    def on_answer(n: int) -> None:
        est = session.estimate()
        p = est.person
        more = session.more_answers  # what the page tells the person: "about N more answers"
        answers.append({**tags, "n_answers": n, "expected_cosine": est.expected_cosine,
                        "cosine": float(est.mean @ w_ref), "human_s": session.human_seconds()["total_s"],
                        "beta": p.beta if p else float("nan"), "lapse": p.lapse if p else float("nan"),
                        "more_answers": float("nan") if more is None else float(more)})

    skipped = run_teacher(session, t, w_true, seed, on_answer)
    est = session.estimate()
    wrong = wrong_signed(est.names, est.w_raw, session.trajset.meta)
    at = next((r for r in answers if r["n_answers"] == FIT_AT), None)
    p = est.person
    stop = {**tags, "stopped_because": session.stopped_because or "", "n_answers": session.n_answered,
            "n_skipped": skipped, "human_s": session.human_seconds()["total_s"],
            "expected_cosine": est.expected_cosine, "cosine": float(est.mean @ w_ref),
            "wrong_signs": ",".join(wrong), "wrong_success": int("success" in wrong),
            "wrong_collision": int("collision" in wrong),
            "beta": p.beta if p else float("nan"), "beta_90_lo": p.beta_90[0] if p else float("nan"),
            "beta_90_hi": p.beta_90[1] if p else float("nan"), "lapse": p.lapse if p else float("nan"),
            "lapse_90_lo": p.lapse_90[0] if p else float("nan"), "lapse_90_hi": p.lapse_90[1] if p else float("nan"),
            f"beta_at_{FIT_AT}": at["beta"] if at else float("nan"),
            f"lapse_at_{FIT_AT}": at["lapse"] if at else float("nan"),
            "true_beta": _num(t.model_beta), "true_lapse": _num(t.model_lapse),
            **{f"w_raw_{n}": float(v) for n, v in zip(est.names, est.w_raw, strict=True)},
            **{f"w_true_{n}": float(v) for n, v in zip(est.names, w_ref, strict=True)}}
    return {"stop": stop, "answers": answers}


def _num(x: float | None) -> float:
    return float("nan") if x is None else float(x)


def _calibration(rows: list[dict]) -> float:
    """Mean expected − mean realised cosine (nan for no rows)."""

    if not rows:
        return float("nan")
    return float(np.mean([r["expected_cosine"] for r in rows]) - np.mean([r["cosine"] for r in rows]))


def _median(rows: list[dict], key: str) -> float:

    v = np.array([r[key] for r in rows], np.float64)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else float("nan")


def _fit_shares(rows: list[dict], true_beta: float | None, true_lapse: float | None) -> tuple[float, float]:
    """The shares of studies whose fitted β after FIT_AT answers is within a factor 1.5 of the truth, and whose
    fitted ε is within ±0.05 (nan where there is no finite truth or no study got that far)."""

    b = np.array([r[f"beta_at_{FIT_AT}"] for r in rows], np.float64)
    e = np.array([r[f"lapse_at_{FIT_AT}"] for r in rows], np.float64)
    b, e = b[np.isfinite(b)], e[np.isfinite(e)]
    beta_ok = (float(np.mean((b >= true_beta / 1.5) & (b <= true_beta * 1.5)))
               if len(b) and true_beta is not None and math.isfinite(true_beta) else float("nan"))
    lapse_ok = float(np.mean(np.abs(e - true_lapse) <= 0.05)) if len(e) and true_lapse is not None else float("nan")
    return beta_ok, lapse_ok


def more_answers_check(stops: list[dict], answers: list[dict]) -> tuple[float, float, int]:
    """How the page's "about N more answers" (N > 0) held in the studies that stopped at their target: the median
    of (answers actually given after it) / N, the share within a factor 2, and how many such claims there were
    (nan, nan, 0 without any; a study ended by its budget has no actual count to compare)."""
    n_stop = {(r["teacher"], r["arm"], r["seed"]): r["n_answers"] for r in stops if r["stopped_because"] == "target"}
    ratios = [(n_stop[k] - a["n_answers"]) / a["more_answers"] for a in answers
              if (k := (a["teacher"], a["arm"], a["seed"])) in n_stop
              and math.isfinite(a.get("more_answers", float("nan"))) and a["more_answers"] > 0]
    if not ratios:
        return float("nan"), float("nan"), 0
    r = np.array(ratios)
    return float(np.median(r)), float(np.mean((r >= 0.5) & (r <= 2.0))), len(r)


def summarize(stops: list[dict], teachers: tuple[str, ...], arms: tuple[str, ...],
              answers: list[dict] | None = None) -> list[dict]:
    """One row per teacher × arm from the studies' stop rows (and with their answer rows, how the "about N more
    answers" claims held: more_answers_check)."""

    out = []
    for name in teachers:
        t = teacher(name)
        for arm in arms:
            sel = [r for r in stops if r["teacher"] == name and r["arm"] == arm]
            if not sel:
                continue
            tgt = [r for r in sel if r["stopped_because"] == "target"]
            beta_ok, lapse_ok = _fit_shares(sel, t.model_beta, t.model_lapse)
            out.append({
                "teacher": name, "arm": arm, "studies": len(sel), "target_stops": len(tgt),
                "target_stops_low_cosine": sum(r["cosine"] < LOW_COSINE for r in tgt),
                "median_cosine": _median(sel, "cosine"), "min_cosine": float(min(r["cosine"] for r in sel)),
                "calibration_target": _calibration(tgt), "calibration_all": _calibration(sel),
                "wrong_success_collision_target": sum(bool(r["wrong_success"] or r["wrong_collision"]) for r in tgt),
                "wrong_success_collision_all": sum(bool(r["wrong_success"] or r["wrong_collision"]) for r in sel),
                "median_answers": _median(sel, "n_answers"), "median_minutes": _median(sel, "human_s") / 60,
                "median_skipped": _median(sel, "n_skipped"),
                "beta_fitted": _median(sel, "beta"), f"beta_at_{FIT_AT}": _median(sel, f"beta_at_{FIT_AT}"),
                "beta_true": _num(t.model_beta),
                "lapse_fitted": _median(sel, "lapse"), f"lapse_at_{FIT_AT}": _median(sel, f"lapse_at_{FIT_AT}"),
                "lapse_true": _num(t.model_lapse),
                f"beta_within_1.5x_at_{FIT_AT}": beta_ok, f"lapse_within_0.05_at_{FIT_AT}": lapse_ok,
                **dict(zip(("more_answers_ratio", "more_answers_within_2x", "more_answers_claims"),
                           more_answers_check(sel, [a for a in answers or () if a["teacher"] == name
                                                    and a["arm"] == arm]), strict=True)),
            })
    return out


def check_folder(out: Path, record: dict, resumable: tuple[str, ...] = RESUMABLE, what: str = "teacher bench"
                 ) -> None:
    """A rerun into a folder whose config.json differs from `record` in a setting other than the `resumable` ones
    (those that only say which studies to run) is refused (UsageError); `what` names the bench in the message."""
    path = out / "config.json"
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path} is unreadable ({exc}): choose a new --out") from exc
    diff = sorted(k for k in set(old) | set(record) if k not in resumable and old.get(k) != record.get(k))
    if diff:
        raise UsageError(f"{out} holds a {what} with other settings ({', '.join(diff)}): choose a new --out or the "
                         "same settings")


def run(cfg, out: Path, preset: str, console) -> int:
    """Run the studies not yet in `out`, then write and print the tables over every requested study found there."""

    from rich.progress import Progress


    out.mkdir(parents=True, exist_ok=True)
    record = {"bench": "study-teachers", "preset": preset, **asdict(cfg),
              "arm_definitions": {a: ARMS[a] for a in cfg.arms}}
    record = json.loads(json.dumps(record))  # tuples as lists, as read back
    check_folder(out, record)
    atomic_write_json(out / "config.json", record)
    seeds = range(cfg.first_seed, cfg.first_seed + cfg.seeds)
    units = [(s, name, str(out), asdict(cfg)) for s in seeds for name in cfg.teachers
             if not all(study_path(out, name, a, s).is_file() for a in cfg.arms)]
    wall0 = time.perf_counter()
    n_run = 0
    with Progress(console=console) as bar:
        task = bar.add_task(f"teacher × seed ({len(units)} to run)", total=len(units))
        if cfg.workers == 1:
            for u in units:
                n_run += _one_teacher_seed(u)
                bar.advance(task)
        elif units:
            ctx = mp.get_context("spawn")
            with ctx.Pool(cfg.workers, maxtasksperchild=8, initializer=_single_thread_env) as pool:
                for n in pool.imap_unordered(_one_teacher_seed, units):
                    n_run += n
                    bar.advance(task)
    wall = time.perf_counter() - wall0
    stops, answers = [], []
    for name in cfg.teachers:
        for arm in cfg.arms:
            for s in seeds:
                path = study_path(out, name, arm, s)
                if path.is_file():
                    rec = json.loads(path.read_text())
                    stops.append(rec["stop"])
                    answers.extend(rec["answers"])
    if stops:
        atomic_write_csv(out / "studies.csv", stops)
    if answers:
        atomic_write_csv(out / "answers.csv", answers)
    summary = summarize(stops, cfg.teachers, cfg.arms, answers)
    if summary:
        atomic_write_csv(out / "summary.csv", summary)
    atomic_write_json(out / "summary.json", {"rows": summary, "studies_run": n_run, "wall_s": wall,
                                             "studies_found": len(stops)})
    print_table(console, cfg, summary)
    console.print(f"wrote {out}/studies.csv, answers.csv, summary.csv, summary.json  ({n_run} studies run, "
                  f"{len(stops)} in the tables; wall {wall:.0f} s)")
    return 0


COLUMNS = ("teacher", "arm", "studies", "target stops", "of those cos < 0.90", "cosine (median)",
           "exp − real (target)", "exp − real (all)", "wrong succ/coll (target / all)", "answers (median)",
           "minutes (median)", "β fitted (stop / 60) vs true", "ε fitted (stop / 60) vs true")


def print_table(console, cfg, summary: list[dict]) -> None:
    from rich.table import Table

    def f(x, fmt):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)

    t = Table(title=f"teachers × person model, seeds {cfg.first_seed}–{cfg.first_seed + cfg.seeds - 1} (fresh town "
                    f"per seed; people: {', '.join(cfg.personas)}; strict answers: `equal` flips a coin on close "
                    "pairs)")
    for c in COLUMNS:
        t.add_column(c, justify="left" if c in ("teacher", "arm") else "right")
    for s in summary:
        t.add_row(s["teacher"], s["arm"], str(s["studies"]), str(s["target_stops"]),
                  str(s["target_stops_low_cosine"]), f(s["median_cosine"], ".3f"),
                  f(s["calibration_target"], "+.3f"), f(s["calibration_all"], "+.3f"),
                  f"{s['wrong_success_collision_target']} / {s['wrong_success_collision_all']}",
                  f(s["median_answers"], ".0f"), f(s["median_minutes"], ".1f"),
                  f"{f(s['beta_fitted'], '.2f')} / {f(s[f'beta_at_{FIT_AT}'], '.2f')} vs {f(s['beta_true'], 'g')}",
                  f"{f(s['lapse_fitted'], '.3f')} / {f(s[f'lapse_at_{FIT_AT}'], '.3f')} vs "
                  f"{f(s['lapse_true'], 'g')}")
    console.print(t)
