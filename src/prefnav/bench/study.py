"""`prefnav bench study`: simulated people on freshly generated towns, the paper's study protocol against ours.

Per seed s: a town (town seed s), a pool per protocol (pool seed s), a person (one of the personas, in raw units,
by s) answering with the softmax model (β = 1) and the time model; every arm answers the same person on the same
town. Arms (ARMS): `paper` (the paper pool, 40 MI queries, the paper's std scaling) and `ours` (the designed pool,
information_rate, stop at expected cosine 0.95 or 150 answers), plus ablations that change one thing at a time.
Printed and written: median human minutes, median realised cosine, wrong-sign fractions, calibration error at the
stop, answers per study, the posterior std per feature after 40 answers, and the calibration plot.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from prefnav.bench import teachers
from prefnav.bench.preference import _single_thread_env
from prefnav.bench.study_arms import (
    ARMS,
    PRESETS,
    TEACHER_ARMS,
    StudyBenchConfig,
    seed_pool,
    session_fields,
    true_weights,
)
from prefnav.errors import UsageError
from prefnav.features import FEATURE_NAMES
from prefnav.fsio import atomic_write_csv, atomic_write_json
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.simulated_person import run_simulated
from prefnav.teachers import SUITE

HELP = "simulated studies on fresh towns: the paper protocol vs designed pools, information rate and a stopping rule"

STD_AT = 40  # report the posterior std per feature after this many answers
CALIBRATION_BINS = (0.0, 0.5, 0.7, 0.8, 0.85, 0.9, 0.93, 0.95, 0.97, 1.0)

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="default", choices=sorted(PRESETS))
    p.add_argument("--seeds", type=int, help="studies per arm: seeds (town, pool and person) (default 20)")
    p.add_argument("--first-seed", type=int, help="first seed (default 0)")
    p.add_argument("--arms", help=f"comma-separated arms from {sorted(ARMS)} (default paper,ours)")
    p.add_argument("--true-weights", dest="personas",
                   help="comma-separated simulated people (default navigator,cautious,hurried; seed s gets the "
                        "(s mod k)-th); random: a person drawn from the learner's prior")
    p.add_argument("--workers", type=int, help="parallel processes (default 2)")
    p.add_argument("--teachers", nargs="?", const="all", default=None, metavar="NAME,...",
                   help="the teacher bench: B-Pref's simulated teachers (prefnav.teachers: oracle, noisy_0.3, "
                        "noisy_1, noisy_4, mistake, myopic, skip, equal, or noisy_B) answer instead of the softmax "
                        "person, in the arms fixed,inferred (default; the person model); all or no value: the "
                        "whole suite. Resumable: a rerun into the same --out skips the studies it holds")
    p.add_argument("--check-every", type=int, metavar="K",
                   help="attention checks in the `ours` arms (fixed, inferred, ...): every K-th query a pair the "
                        "set's declared signs decide (SessionConfig.check_every; default: none)")
    p.add_argument("--out", type=Path, help="run folder (default runs/bench-study-TIMESTAMP)")


def _one_seed(args: tuple[int, dict]) -> list[dict]:
    """Every arm on one seed's town, pools and person (in a fresh worker process)."""
    seed, cfgd = args
    cfg = StudyBenchConfig(**cfgd)
    persona = cfg.personas[seed % len(cfg.personas)]
    pools = {}
    rows = []
    with tempfile.TemporaryDirectory(prefix="prefnav-bench-study-") as tmp:
        for arm in cfg.arms:
            ts = seed_pool(cfg, ARMS[arm][0], seed, pools)
            sc = SessionConfig(beta=cfg.beta, n_samples=cfg.n_samples, seed=seed, **session_fields(cfg, arm))
            session = PreferenceSession.create(Path(tmp) / arm, ts, sc)
            w_true = true_weights(session, ts, persona, seed)
            rows += _study_rows(session, SoftmaxUser(w_true, beta=cfg.beta), seed,
                                {"seed": seed, "arm": arm, "persona": persona})
    return rows


def _study_rows(session, user, seed: int, tags: dict) -> list[dict]:
    """Answer the study with the simulated person (simulate.run_simulated); one row per answer: the realised and
    expected cosine, the modelled human seconds so far, wrong signs and per-feature std, w_raw, P(sign)."""
    import numpy as np

    names = session.trajset.feature_names
    ref_ok = session.gauge.keep  # a reference feature's weight is 0 by convention in both
    w_ref = session.reference_weights(user.w_true)
    rows: list[dict] = []

    def on_answer(m: dict) -> None:
        est = session.estimate()
        wrong = (np.sign(est.mean) != np.sign(w_ref)) & ref_ok
        rows.append({
            **tags, "n_answers": m["n_answers"], "expected_cosine": est.expected_cosine,
            "cosine": float(est.mean @ w_ref), "human_s": session.human_seconds()["total_s"],
            "select_cpu_ms": m["select_cpu_ms"], "update_cpu_ms": m["update_cpu_ms"],
            "wrong_signs": int(wrong.sum()), "wrong_success_or_collision": int(wrong[0] or wrong[1]),
            "stopped_because": session.stopped_because or "",
            **{f"std_{n}": float(v) for n, v in zip(names, est.std, strict=True)},
            **{f"w_raw_{n}": float(v) for n, v in zip(names, est.w_raw, strict=True)},
            **{f"raw_std_{n}": float(v / c) for n, v, c in zip(names, est.std, session.scaling.scale, strict=True)},
            **{f"p_sign_{n}": float(v) for n, v in zip(names, est.sign_probability, strict=True)},
            "reference": ",".join(n for n, k in zip(names, ref_ok, strict=True) if not k),
        })

    run_simulated(session, user, seed, on_answer)
    return rows


def summarize(rows: list[dict], arms: tuple[str, ...], feature_names: tuple[str, ...]) -> list[dict]:
    """One summary per arm from the per-answer rows (the last row of each study is its stop)."""
    import numpy as np

    out = []
    for arm in arms:
        sel = [r for r in rows if r["arm"] == arm]
        last: dict[int, dict] = {}
        for r in sel:
            if r["seed"] not in last or r["n_answers"] > last[r["seed"]]["n_answers"]:
                last[r["seed"]] = r
        stops = list(last.values())
        if not stops:
            continue
        at = [r for r in sel if r["n_answers"] == STD_AT]
        pred = np.array([r["expected_cosine"] for r in stops])
        real = np.array([r["cosine"] for r in stops])
        out.append({
            "arm": arm, "studies": len(stops),
            "median_human_min": float(np.median([r["human_s"] for r in stops]) / 60),
            "median_cosine": float(np.median(real)), "mean_cosine": float(real.mean()),
            "min_cosine": float(real.min()),
            "frac_any_wrong_sign": float(np.mean([r["wrong_signs"] > 0 for r in stops])),
            "frac_wrong_success_or_collision": float(np.mean([r["wrong_success_or_collision"] for r in stops])),
            "mean_predicted_cosine": float(pred.mean()), "mean_realised_cosine": float(real.mean()),
            "calibration_error": float(abs(pred.mean() - real.mean())),
            "median_answers": float(np.median([r["n_answers"] for r in stops])),
            "frac_reached_target": float(np.mean([r["stopped_because"] == "target" for r in stops])),
            "median_select_cpu_ms": float(np.median([r["select_cpu_ms"] for r in sel])),
            "median_update_cpu_ms": float(np.median([r["update_cpu_ms"] for r in sel])),
            "std_at_40": {n: (float(np.mean([r[f"std_{n}"] for r in at])) if at else None) for n in feature_names},
            "raw_std_at_stop": {n: float(np.median([r[f"raw_std_{n}"] for r in stops])) for n in feature_names},
            "studies_at_40": len(at),
        })
    return out


def calibration_bins(rows: list[dict]) -> list[dict]:
    """Predicted (expected cosine) against realised cosine over every answer of every study, in bins."""
    import numpy as np

    pred = np.array([r["expected_cosine"] for r in rows])
    real = np.array([r["cosine"] for r in rows])
    out = []
    for lo, hi in zip(CALIBRATION_BINS[:-1], CALIBRATION_BINS[1:], strict=True):
        m = (pred >= lo) & (pred < hi) if hi < 1.0 else (pred >= lo)
        if m.any():
            out.append({"lo": lo, "hi": hi, "n": int(m.sum()), "predicted": float(pred[m].mean()),
                        "realised": float(real[m].mean()),
                        "se": float(real[m].std(ddof=1) / np.sqrt(m.sum())) if m.sum() > 1 else 0.0})
    return out


def calibration_plot(bins_by_arm: dict[str, list[dict]], stops: dict[str, list[tuple[float, float]]],
                     path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 4.6), dpi=120)
    ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls="--", label="calibrated")
    for arm, bins in bins_by_arm.items():
        ax.errorbar([b["predicted"] for b in bins], [b["realised"] for b in bins],
                    yerr=[2 * b["se"] for b in bins], marker="o", ms=4, capsize=2, label=f"{arm}: every answer")
    for arm, pts in stops.items():
        if pts:
            ax.scatter([p for p, _ in pts], [r for _, r in pts], s=10, alpha=0.6, label=f"{arm}: at the stop")
    ax.set_xlabel("predicted: expected cosine ||E[w]||")
    ax.set_ylabel("realised cosine with the person's w*")
    ax.set_xlim(0.3, 1.0)
    ax.set_ylim(0.3, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _config(args: argparse.Namespace) -> StudyBenchConfig:
    """The preset's StudyBenchConfig with the flags given (UsageError for bad values)."""
    base = PRESETS[args.preset]
    over: dict = {k: v for k, v in (("seeds", args.seeds), ("first_seed", args.first_seed),
                                    ("workers", args.workers)) if v is not None}
    if args.arms:
        over["arms"] = tuple(a.strip() for a in args.arms.split(",") if a.strip())
    if args.personas:
        over["personas"] = tuple(a.strip() for a in args.personas.split(",") if a.strip())
    if getattr(args, "check_every", None) is not None:
        over["overrides"] = {**base.overrides, "check_every": args.check_every}
    if getattr(args, "teachers", None):
        names = tuple(a.strip() for a in args.teachers.split(",") if a.strip())
        over["teachers"] = tuple(SUITE) if names in ((), ("all",)) else names
        over.setdefault("arms", TEACHER_ARMS)
    try:
        cfg = StudyBenchConfig(**{**asdict(base), **over})
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from exc
    return cfg


def _study_seeds(cfg: StudyBenchConfig, console) -> list[dict]:
    """Every seed's answer rows (_one_seed), in this process (workers 1) or in a pool, with a progress bar."""
    from rich.progress import Progress

    rows: list[dict] = []
    seeds = [(s, asdict(cfg)) for s in range(cfg.first_seed, cfg.first_seed + cfg.seeds)]
    with Progress(console=console) as bar:
        task = bar.add_task("seeds", total=cfg.seeds)
        if cfg.workers == 1:  # in this process: no worker start-up (the smoke preset)
            for args_ in seeds:
                rows.extend(_one_seed(args_))
                bar.advance(task)
        else:
            with mp.get_context("spawn").Pool(cfg.workers, maxtasksperchild=1, initializer=_single_thread_env) as pool:
                for res in pool.imap_unordered(_one_seed, seeds):
                    rows.extend(res)
                    bar.advance(task)
    return rows


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    cfg = _config(args)
    out = args.out or Path("runs") / time.strftime("bench-study-%Y%m%d-%H%M%S")
    if cfg.teachers:
        return teachers.run(cfg, out, args.preset, Console(width=max(200, Console().width)))
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", {"bench": "study", "preset": args.preset, **asdict(cfg),
                                            "arm_definitions": {a: ARMS[a] for a in cfg.arms}})
    console = Console(width=max(150, Console().width))
    wall0 = time.perf_counter()
    rows = _study_seeds(cfg, console)
    wall = time.perf_counter() - wall0
    rows.sort(key=lambda r: (r["arm"], r["seed"], r["n_answers"]))
    atomic_write_csv(out / "answers.csv", rows)
    summary = summarize(rows, cfg.arms, FEATURE_NAMES)
    stops = [r for r in rows if r["stopped_because"]]
    atomic_write_csv(out / "studies.csv", stops)
    bins = {arm: calibration_bins([r for r in rows if r["arm"] == arm]) for arm in cfg.arms}
    calibration_plot(bins, {arm: [(r["expected_cosine"], r["cosine"]) for r in stops if r["arm"] == arm]
                            for arm in cfg.arms}, out / "calibration.png")
    _print_tables(console, cfg, summary)
    atomic_write_json(out / "summary.json", {"arms": summary, "calibration_bins": bins, "wall_s": wall,
                                             "n_seeds": cfg.seeds})
    console.print(f"wrote {out}/answers.csv, studies.csv, summary.json, calibration.png  (wall {wall:.0f} s)")
    return 0


def _print_tables(console, cfg: StudyBenchConfig, summary: list[dict]) -> None:
    """The summary per arm, the posterior std per feature after STD_AT answers and the raw std at the stop."""
    from rich.table import Table

    t = Table(title=f"{cfg.seeds} simulated studies per arm (people: {', '.join(cfg.personas)}; β = {cfg.beta}; "
                    "fresh town per seed)")
    cols = ("arm", "human min (median)", "cosine (median)", "cosine (min)", "any wrong sign",
            "wrong success/collision", "predicted − realised", "answers (median)", "reached target",
            "select ms", "update ms")
    for c in cols:
        t.add_column(c, justify="left" if c == "arm" else "right")
    for s in summary:
        t.add_row(s["arm"], f"{s['median_human_min']:.1f}", f"{s['median_cosine']:.3f}", f"{s['min_cosine']:.3f}",
                  f"{s['frac_any_wrong_sign']:.0%}", f"{s['frac_wrong_success_or_collision']:.0%}",
                  f"{s['mean_predicted_cosine'] - s['mean_realised_cosine']:+.3f}", f"{s['median_answers']:.0f}",
                  f"{s['frac_reached_target']:.0%}", f"{s['median_select_cpu_ms']:.1f}",
                  f"{s['median_update_cpu_ms']:.1f}")
    console.print(t)
    ts = Table(title=f"posterior std per feature after {STD_AT} answers (mean over the studies that got there)")
    ts.add_column("arm")
    ts.add_column("studies", justify="right")
    for n in FEATURE_NAMES:
        ts.add_column(n, justify="right")
    for s in summary:
        ts.add_row(s["arm"], str(s["studies_at_40"]),
                   *("-" if s["std_at_40"][n] is None else f"{s['std_at_40'][n]:.3f}" for n in FEATURE_NAMES))
    console.print(ts)
    tr = Table(title="posterior std per feature in raw units (what the RL reward multiplies), median at the stop")
    tr.add_column("arm")
    for n in FEATURE_NAMES:
        tr.add_column(n, justify="right")
    for s in summary:
        tr.add_row(s["arm"], *(f"{s['raw_std_at_stop'][n]:.3g}" for n in FEATURE_NAMES))
    console.print(tr)
