"""`prefnav bench people`: simulated studies of several participants sharing one reward, and who is flagged.

Per seed s and scenario: the study bench's fresh town (town seed s) and designed pool (pool seed s; the `ours` /
`inferred` arms' pool), the teacher bench's `inferred` SessionConfig (the person model inferred: each participant's
β and lapse rate sampled with the shared w) without its stopping target: N_PEOPLE participants p1..p5 answer in
round robin (each asks their own query and answers it) until each has given `answers_each` answers. Answers are
the simulated teachers' (prefnav.teachers: +1 with probability σ(β u), u = w*·(Φa − Φb)/scale in the study's scaled
units; each answer's randomness from default_rng([seed, 11, query id]), as run_teacher's). w* is seed s's person
(s mod k of the personas, study_arms.true_weights).

Scenarios (SCENARIOS):
- `pooled`: all five consistent, sharing w*, β = POOLED_BETAS. At the end: the pooled estimate's realised cosine to
  w* and its expected cosine, and each participant's flags (study_status.participant_rows): any flag is false.
- `mixed`: p1–p3 consistent with β = (1, 4, 4); p4 answers with β = 1 for their first `honest_answers` (10)
  answers, then by coin flips; p5 answers consistently (β = 4) with another persona's w* (the next persona of the
  list after the seed's whose w* has cosine < SAME_COSINE with it; the cosine is recorded). After each of p4's
  answers from their (honest_answers + 1)-th on, and each of p5's from their `differs_from`-th (5th) on, the
  participant rows are computed until p4 is flagged "random" / p5 "differs": the first answer count of each (nan
  if never). At the end every participant's flags: any flag on p1–p3 is false; p4 flagged "differs" only is a miss.

Each study is written to OUT/studies/SCENARIO/seed-S.json when it ends (its stop row, the flag history and the final
participant rows); a rerun into the same folder skips the studies found there, a folder of other settings is
refused. Written: studies.csv (one row per study), summary.csv / summary.json (one row per scenario) and the printed
table beside its targets (TARGETS).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from prefnav.bench.preference import _single_thread_env
from prefnav.bench.study_arms import ARMS, seed_pool, true_weights
from prefnav.errors import UsageError
from prefnav.features import PERSONAS_RAW
from prefnav.fsio import atomic_write_csv, atomic_write_json

HELP = ("simulated studies of five participants sharing a reward: the pooled estimate, and who is flagged as "
        "answering at random or with a reward of their own")

PEOPLE = ("p1", "p2", "p3", "p4", "p5")
POOLED_BETAS = (0.3, 1.0, 1.0, 4.0, 4.0)
MIXED_BETAS = (1.0, 4.0, 4.0, 1.0, 4.0)  # p4: until their coin flips start; p5: with another persona's w*
CONSISTENT = {"pooled": PEOPLE, "mixed": PEOPLE[:3]}
SCENARIOS = ("pooled", "mixed")
SAME_COSINE = 0.95  # another persona whose w* is at least this close to the seed's is passed over for p5
ARM = "inferred"  # the teacher bench's arm whose pool and SessionConfig the studies use (without stop_at)
# settings a resumed run must share with its folder (the rest say which studies to run)
RESUMABLE = ("seeds", "first_seed", "workers", "scenarios")
TARGETS = {"pooled_median_cosine": 0.95, "abs_calibration": 0.03, "random_within": "<= honest + random_within",
           "differs_flagged": "by the end", "consistent_not_flagged": 0.95}


@dataclass(frozen=True)
class PeopleBenchConfig:
    seeds: int = 20
    first_seed: int = 0
    scenarios: tuple[str, ...] = SCENARIOS
    answers_each: int = 30  # answers per participant: the study's budget is N_PEOPLE × this
    n_trajectories: int = 50
    max_steps: int = 1000
    n_samples: int = 1000
    personas: tuple[str, ...] = ("navigator", "cautious", "hurried")
    honest_answers: int = 10  # p4's consistent answers before the coin flips (mixed)
    random_within: int = 10  # p4 should be flagged within this many coin flips
    differs_from: int = 5  # p5's answer count from which they are checked for "differs"
    check_every: int = 10  # each participant's own every K-th query an attention check (a web study's default)
    belief: str = "nuts"  # the study's belief (the tiny preset's: the importance-sampling reference, quick to compile)
    checkpoints: tuple[int, ...] = (10, 20)  # own answer counts at which everyone's flags are also read
    workers: int = 2

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.first_seed < 0 or self.workers < 1 or self.n_trajectories < 2:
            raise ValueError("seeds >= 1, first_seed >= 0, workers >= 1, n_trajectories >= 2")
        if self.answers_each < 1 or self.max_steps < 1 or self.n_samples < 10:
            raise ValueError("answers_each >= 1, max_steps >= 1, n_samples >= 10")
        if self.honest_answers < 0 or self.random_within < 1 or self.differs_from < 1:
            raise ValueError("honest_answers >= 0, random_within >= 1, differs_from >= 1")
        bad = [s for s in self.scenarios if s not in SCENARIOS]
        if bad or not self.scenarios:
            raise ValueError(f"unknown scenarios {bad}; choose from {list(SCENARIOS)}")
        bad = [p for p in self.personas if p not in PERSONAS_RAW]
        if bad or len(self.personas) < 2:
            raise ValueError(f"unknown personas {bad} (at least two of {sorted(PERSONAS_RAW)})")

    def session_fields(self) -> dict:
        """The `inferred` arm's SessionConfig fields without a stopping target: every participant answers
        answers_each times."""
        fields = {k: v for k, v in ARMS[ARM][1].items() if k not in ("stop_at", "stop_floor")}
        return {**fields, "n_queries": len(PEOPLE) * self.answers_each, "check_every": self.check_every,
                "belief": self.belief}


PRESETS = {
    "default": PeopleBenchConfig(),
    "tiny": PeopleBenchConfig(seeds=1, answers_each=3, n_trajectories=10, max_steps=120, n_samples=64,
                              honest_answers=1, random_within=2, differs_from=2, check_every=2, checkpoints=(2,),
                              belief="reference", workers=1),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="default", choices=sorted(PRESETS),
                   help="sizes (tiny: a smoke run of one seed, 4 answers each, 64 belief samples)")
    p.add_argument("--seeds", type=int, help="studies per scenario: seeds (town, pool and person) (default 20)")
    p.add_argument("--first-seed", type=int, help="first seed (default 0)")
    p.add_argument("--scenarios", help=f"comma-separated scenarios from {list(SCENARIOS)} (default both)")
    p.add_argument("--answers-each", type=int, help="answers per participant (default 30)")
    p.add_argument("--workers", type=int, help="parallel processes (default 2)")
    p.add_argument("--check-every", type=int, help="each participant's own every K-th query an attention check "
                                                   "(default 10, a web study's; 0: none)")
    p.add_argument("--out", type=Path, help="run folder (default runs/bench-people-TIMESTAMP); resumable: a rerun "
                                            "into the same folder skips the studies it holds")


def study_path(out: Path, scenario: str, seed: int) -> Path:
    return Path(out) / "studies" / scenario / f"seed-{seed}.json"


def _config(args: argparse.Namespace) -> PeopleBenchConfig:
    """The preset's config with the flags given (UsageError for bad values)."""
    over: dict = {k: v for k, v in (("seeds", args.seeds), ("first_seed", args.first_seed),
                                    ("workers", args.workers), ("answers_each", args.answers_each),
                                    ("check_every", getattr(args, "check_every", None)))
                  if v is not None}
    if args.scenarios:
        over["scenarios"] = tuple(dict.fromkeys(s.strip() for s in args.scenarios.split(",") if s.strip()))
    try:
        return PeopleBenchConfig(**{**asdict(PRESETS[args.preset]), **over})
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from exc


def other_persona(session, ts, cfg: PeopleBenchConfig, persona: str, w_true: np.ndarray, seed: int
                  ) -> tuple[str, np.ndarray, float]:
    """p5's persona: the next one of the list after the seed's whose w* has cosine < SAME_COSINE with w_true (the
    least similar one if none); (name, w*, cosine)."""
    k = cfg.personas.index(persona)
    best = None
    for j in range(1, len(cfg.personas)):
        name = cfg.personas[(k + j) % len(cfg.personas)]
        if name == persona:
            continue
        w = true_weights(session, ts, name, seed)
        cos = float(np.dot(w, w_true) / (np.linalg.norm(w) * np.linalg.norm(w_true)))
        if cos < SAME_COSINE:
            return name, w, cos
        if best is None or cos < best[2]:
            best = (name, w, cos)
    if best is None:
        raise ValueError(f"personas {cfg.personas}: p5 needs a persona other than {persona}")
    return best


class _Person:
    """One simulated participant: answers with teacher noisy_β on a w*, or (from answer `random_after` on) by coin
    flips."""

    def __init__(self, session, w: np.ndarray, beta: float, random_after: int | None = None):
        from prefnav.teachers import teacher

        self.t = teacher(f"noisy_{beta:g}")
        self.R = self.t.returns(session.trajset, session.scaling.scale, w)
        self.random_after = random_after
        self.weak = bool(session.config.weak)
        self.n = 0

    def answer(self, q, seed: int) -> int:
        rng = np.random.default_rng([seed, 11, q.id])  # as run_teacher's
        self.n += 1
        if self.random_after is not None and self.n > self.random_after:
            return 1 if rng.random() < 0.5 else -1
        y = self.t.answer(float(self.R[q.a] - self.R[q.b]), rng, self.weak)
        return 1 if y is None or y == 0 else int(y)  # noisy_β neither skips nor says "about the same"


def _row_record(r: dict) -> dict:
    """What a study keeps of a participant's row: flags, fit, and the evidences (so other prior odds can be
    applied afterwards)."""
    a, rec = r["agreement"], r["recent"]
    return {"name": r["name"], "n_answered": r["n_answered"], "flags": list(r["flags"]), "beta": r["beta"],
            "lapse": r["lapse"], "p_shared": a["p_shared"], "p_own": a["p_own"], "p_random": a["p_random"],
            "cosine": a["cosine"], "recent_p_random": rec["p_random"],
            **{f"{k}": a[k] for k in ("log_shared", "log_own", "log_random")},
            **{f"recent_{k}": rec[k] for k in ("n", "log_shared", "log_own", "log_random")}}


def _study(cfg: PeopleBenchConfig, scenario: str, seed: int) -> dict:
    """One simulated study of a scenario on seed s's pool: its stop row, flag history and final participant rows."""
    from prefnav.participants import Registry
    from prefnav.session import PreferenceSession, SessionConfig
    from prefnav.study_status import participant_rows

    t0 = time.perf_counter()
    persona = cfg.personas[seed % len(cfg.personas)]
    ts = seed_pool(cfg, ARMS[ARM][0], seed, {})
    t_pool = time.perf_counter() - t0
    session = PreferenceSession.in_memory(ts, SessionConfig(n_samples=cfg.n_samples, seed=seed,
                                                            **cfg.session_fields()))
    w_true = true_weights(session, ts, persona, seed)
    tags = {"scenario": scenario, "seed": seed, "persona": persona}
    if scenario == "pooled":
        people = {p: _Person(session, w_true, b) for p, b in zip(PEOPLE, POOLED_BETAS, strict=True)}
        other, persona_cosine = "", float("nan")
    else:
        other, w_other, persona_cosine = other_persona(session, ts, cfg, persona, w_true, seed)
        people = {p: _Person(session, w_true, b) for p, b in zip(PEOPLE[:3], MIXED_BETAS[:3], strict=True)}
        people["p4"] = _Person(session, w_true, MIXED_BETAS[3], random_after=cfg.honest_answers)
        people["p5"] = _Person(session, w_other, MIXED_BETAS[4])
    registry = Registry()
    watch = {"p4": ("random", cfg.honest_answers + 1), "p5": ("differs", cfg.differs_from)} \
        if scenario == "mixed" else {}
    first: dict[str, float] = {p: float("nan") for p in watch}
    history: list[dict] = []
    rows_s, rows_calls = 0.0, 0
    t_answers = time.perf_counter()
    done = False
    while not done:
        for name in PEOPLE:
            q = session.ask(participant=name)
            if q is None:
                done = True
                break
            session.tell(q.id, people[name].answer(q, seed), participant=name)
            n_own = people[name].n
            if name == PEOPLE[-1] and n_own in cfg.checkpoints:  # everyone has n_own answers: read all flags
                t = time.perf_counter()
                for row in participant_rows(session, registry):
                    history.append({"participant": row["name"], "n_own": n_own, "n_answers": session.n_answered,
                                    "checkpoint": True,
                                    **{k: v for k, v in _row_record(row).items() if k != "name"}})
                rows_s += time.perf_counter() - t
                rows_calls += 1
            if name in watch and math.isnan(first[name]) and n_own >= watch[name][1]:
                t = time.perf_counter()
                rows = participant_rows(session, registry)
                rows_s += time.perf_counter() - t
                rows_calls += 1
                row = next(r for r in rows if r["name"] == name)
                history.append({"participant": name, "n_own": n_own, "n_answers": session.n_answered,
                                **{k: v for k, v in _row_record(row).items() if k != "name"}})
                if watch[name][0] in row["flags"]:
                    first[name] = float(n_own)
    answers_s = time.perf_counter() - t_answers
    t = time.perf_counter()
    final = [_row_record(r) for r in participant_rows(session, registry)]
    rows_s += time.perf_counter() - t
    rows_calls += 1
    est = session.estimate()
    w_ref = session.reference_weights(w_true)
    by_name = {r["name"]: r for r in final}
    consistent = CONSISTENT[scenario]
    stop = {**tags, "other_persona": other, "persona_cosine": persona_cosine,
            "n_answers": session.n_answered, "stopped_because": session.stopped_because or "",
            "expected_cosine": float(est.expected_cosine), "cosine": float(est.mean @ w_ref),
            "consistent": len(consistent),
            "false_flags": sum(bool(by_name[p]["flags"]) for p in consistent if p in by_name),
            "false_flags_ever": sum(bool(by_name[p]["flags"]) or any(h["flags"] for h in history
                                                                     if h.get("checkpoint") and h["participant"] == p)
                                    for p in consistent if p in by_name),
            "p4_random_at": first.get("p4", float("nan")), "p5_differs_at": first.get("p5", float("nan")),
            "p4_random_end": int("random" in by_name.get("p4", {}).get("flags", ())) if scenario == "mixed" else 0,
            "p5_differs_end": int("differs" in by_name.get("p5", {}).get("flags", ())) if scenario == "mixed" else 0,
            **{f"flags_{p}": ",".join(by_name[p]["flags"]) if p in by_name else "" for p in PEOPLE},
            **{f"n_{p}": people[p].n for p in PEOPLE},
            **{f"{k}_{p}": _num(by_name[p][k]) if p in by_name else float("nan")
               for p in PEOPLE for k in ("beta", "lapse", "p_shared", "p_own", "p_random")},
            "wall_s": time.perf_counter() - t0, "pool_s": t_pool, "answers_s": answers_s, "rows_s": rows_s,
            "rows_calls": rows_calls}
    return {"stop": stop, "history": history, "final": final}


def _num(x) -> float:
    return float("nan") if x is None else float(x)


def _one_study(args: tuple[int, str, str, dict]) -> int:
    """One (seed, scenario) study not yet in the run folder, written there; 1 if it ran."""
    seed, scenario, out, cfgd = args
    cfg = PeopleBenchConfig(**{**cfgd, "scenarios": tuple(cfgd["scenarios"]), "personas": tuple(cfgd["personas"])})
    path = study_path(Path(out), scenario, seed)
    if path.is_file():
        return 0
    atomic_write_json(path, _study(cfg, scenario, seed))
    return 1


def _median(v) -> float:
    v = np.asarray([x for x in v if x is not None], np.float64)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else float("nan")


def _flagged_by_beta(sel: list[dict], scenario: str) -> dict:
    """The consistent participants flagged at the end, split by rationality: β < 1 (β = 0.3 answers the typical
    pair with P ≈ 0.57, close to coin flips) and β ≥ 1."""
    betas = dict(zip(PEOPLE, POOLED_BETAS if scenario == "pooled" else MIXED_BETAS, strict=True))
    out = {}
    for label, keep in (("beta_below_1", lambda b: b < 1), ("beta_1_up", lambda b: b >= 1)):
        who = [p for p in CONSISTENT[scenario] if keep(betas[p])]
        out[f"consistent_{label}_flagged"] = sum(bool(r.get(f"flags_{p}")) for r in sel for p in who)
        out[f"consistent_{label}_total"] = len(who) * len(sel)
    return out


def summarize(stops: list[dict], cfg: PeopleBenchConfig) -> list[dict]:
    """One row per scenario from the studies' stop rows."""
    within = cfg.honest_answers + cfg.random_within
    out = []
    for scenario in cfg.scenarios:
        sel = [r for r in stops if r["scenario"] == scenario]
        if not sel:
            continue
        real = np.array([r["cosine"] for r in sel])
        pred = np.array([r["expected_cosine"] for r in sel])
        n_cons = sum(r["consistent"] for r in sel)
        n_false = sum(r["false_flags"] for r in sel)
        row = {"scenario": scenario, "studies": len(sel), "median_cosine": float(np.median(real)),
               "min_cosine": float(real.min()), "mean_expected_cosine": float(pred.mean()),
               "mean_cosine": float(real.mean()), "calibration": float(pred.mean() - real.mean()),
               "consistent_flagged": n_false, "consistent_total": n_cons,
               "consistent_flagged_share": n_false / n_cons if n_cons else float("nan"),
               "consistent_flagged_ever": sum(r.get("false_flags_ever", 0) for r in sel),
               **_flagged_by_beta(sel, scenario),
               "median_study_s": _median(r["wall_s"] for r in sel),
               "median_rows_s": _median(r["rows_s"] for r in sel)}
        if scenario == "mixed":
            p4 = np.array([r["p4_random_at"] for r in sel], np.float64)
            p5 = np.array([r["p5_differs_at"] for r in sel], np.float64)
            row.update({
                "p4_random_within": float(np.mean(np.isfinite(p4) & (p4 <= within))), "p4_within_answers": within,
                "p4_random_ever": float(np.mean(np.isfinite(p4))),
                "p4_random_end": float(np.mean([r["p4_random_end"] for r in sel])),
                "p4_median_answers_to_flag": _median(p4),
                "p5_differs_ever": float(np.mean(np.isfinite(p5))),
                "p5_differs_end": float(np.mean([r["p5_differs_end"] for r in sel])),
                "p5_median_answers_to_flag": _median(p5),
                "median_persona_cosine": _median(r["persona_cosine"] for r in sel)})
        out.append(row)
    return out


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import Progress

    from prefnav.bench.teachers import check_folder  # JAX (the session): off `prefnav bench --help`

    cfg = _config(args)
    out = args.out or Path("runs") / time.strftime("bench-people-%Y%m%d-%H%M%S")
    console = Console(width=max(200, Console().width))
    record = json.loads(json.dumps({"bench": "people", "preset": args.preset, **asdict(cfg),
                                    "session": cfg.session_fields(), "pooled_betas": POOLED_BETAS,
                                    "mixed_betas": MIXED_BETAS}))
    check_folder(out, record, RESUMABLE, "people bench")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", record)
    seeds = range(cfg.first_seed, cfg.first_seed + cfg.seeds)
    units = [(s, sc, str(out), asdict(cfg)) for s in seeds for sc in cfg.scenarios
             if not study_path(out, sc, s).is_file()]
    wall0 = time.perf_counter()
    n_run = 0
    with Progress(console=console) as bar:
        task = bar.add_task(f"studies ({len(units)} to run)", total=len(units))
        if cfg.workers == 1:
            for u in units:
                n_run += _one_study(u)
                bar.advance(task)
        elif units:
            with mp.get_context("spawn").Pool(min(cfg.workers, len(units)), maxtasksperchild=4,
                                              initializer=_single_thread_env) as pool:
                for n in pool.imap_unordered(_one_study, units):
                    n_run += n
                    bar.advance(task)
    wall = time.perf_counter() - wall0
    stops = []
    for sc in cfg.scenarios:
        for s in seeds:
            path = study_path(out, sc, s)
            if path.is_file():
                stops.append(json.loads(path.read_text())["stop"])
    if stops:
        atomic_write_csv(out / "studies.csv", stops)
    summary = summarize(stops, cfg)
    if summary:
        atomic_write_csv(out / "summary.csv", summary, fieldnames=list(dict.fromkeys(k for r in summary for k in r)),
                         extrasaction="ignore")
    atomic_write_json(out / "summary.json", {"rows": summary, "targets": TARGETS, "studies_run": n_run,
                                             "studies_found": len(stops), "wall_s": wall})
    print_table(console, cfg, summary)
    console.print(f"wrote {out}/studies.csv, summary.csv, summary.json  ({n_run} studies run, {len(stops)} in the "
                  f"table; wall {wall:.0f} s)")
    return 0


def print_table(console, cfg: PeopleBenchConfig, summary: list[dict]) -> None:
    from rich.table import Table

    def f(x, fmt):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)

    within = cfg.honest_answers + cfg.random_within
    t = Table(title=f"{len(PEOPLE)} participants × {cfg.answers_each} answers, seeds {cfg.first_seed}–"
                    f"{cfg.first_seed + cfg.seeds - 1} (pooled: all share w*, β = {POOLED_BETAS}; mixed: p1–p3 "
                    f"share w*, p4 random after {cfg.honest_answers} answers, p5 another persona's w*)")
    cols = ("scenario", "studies", "cosine (median) [≥ 0.95]", "exp − real [|·| ≤ 0.03]",
            "consistent flagged [≤ 5%]", "of them β < 1 / β ≥ 1", f"p4 random ≤ {within} answers [all]",
            "p4 answers to flag (median)",
            "p5 differs by the end [all]", "p5 answers to flag (median)", "cos(w*, p5's w*)", "s / study")
    for c in cols:
        t.add_column(c, justify="left" if c == "scenario" else "right")
    for s in summary:
        t.add_row(s["scenario"], str(s["studies"]), f(s["median_cosine"], ".3f"), f(s["calibration"], "+.3f"),
                  f"{f(s['consistent_flagged_share'], '.0%')} ({s['consistent_flagged']}/{s['consistent_total']})",
                  f"{s['consistent_beta_below_1_flagged']}/{s['consistent_beta_below_1_total']} · "
                  f"{s['consistent_beta_1_up_flagged']}/{s['consistent_beta_1_up_total']}",
                  f(s.get("p4_random_within"), ".0%"), f(s.get("p4_median_answers_to_flag"), ".0f"),
                  f(s.get("p5_differs_ever"), ".0%"), f(s.get("p5_median_answers_to_flag"), ".0f"),
                  f(s.get("median_persona_cosine"), ".3f"), f(s["median_study_s"], ".0f"))
    console.print(t)
