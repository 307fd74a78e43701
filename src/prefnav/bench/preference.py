"""`prefnav bench preference`: Fig. 6 — {random, mutual_information} × {metropolis, nuts} on paired seeds, plus
per-iteration CPU timings (query selection and belief update separately; the first iteration, with compilation,
separately) and the iteration time at a large number of answers.

Problem per seed (the same for every configuration): N trajectories with standard-normal features (d = 6),
w* uniform on the sphere, a SoftmaxUser with β = 1, 40 queries.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from prefnav.errors import UsageError
from prefnav.features import unit
from prefnav.fsio import atomic_write_csv, atomic_write_json
from prefnav.learning import belief as belief_mod
from prefnav.learning.belief import METHODS
from prefnav.learning.users import SoftmaxUser
from prefnav.plotting import cosine_curves
from prefnav.querying import acquisition
from prefnav.querying.acquisition import OPTIMIZERS
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.simulated_person import run_simulated
from prefnav.trajectory import synthetic_set

HELP = "Fig. 6 (cosine similarity vs queries, 4 configurations, paired seeds) and per-iteration CPU timings"

CONFIGS = (("random", "metropolis"), ("random", "nuts"), ("mutual_information", "metropolis"),
           ("mutual_information", "nuts"))
REFERENCE = ("mutual_information", "reference")  # exact (importance-sampled) posterior: the sampler's known answer
BEYOND = ("expected_cosine", "nuts")  # beyond the paper: one-step Bayes-optimal queries for the cosine measure
REPORT_AT = (5, 10, 20, 40)


@dataclass(frozen=True)
class PreferenceBenchConfig:
    seeds: int = 20
    queries: int = 40
    n_trajectories: int = 50
    dim: int = 6
    beta: float = 1.0
    n_samples: int = 1000
    workers: int = 2
    timing_answers: tuple[int, ...] = (40, 200)
    timing_pools: tuple[int, ...] = (50, 200)  # pool sizes (trajectories) the per-iteration cost is timed at
    timing_repeats: int = 15
    reference: bool = True  # also run MI on the exact importance-sampling posterior
    beyond: bool = True  # also run the expected-cosine optimizer with NUTS
    only: tuple[str, ...] = ()  # run just these "optimizer+belief" configurations (default: all of the above)
    first_seed: int = 0  # seeds first_seed .. first_seed + seeds - 1 (disjoint runs can be pooled)
    allow_repeats: bool = False  # let the optimizer ask an answered pair again
    # the studies' and timings' person model: "fixed" (β = beta, no lapses: the paper's, Fig. 6) or "inferred"
    person_model: str = "fixed"
    timing_user_beta: float | None = None  # the timed answers' person's β (None: beta)

    @property
    def configs(self) -> tuple[tuple[str, str], ...]:
        if self.only:
            return tuple(tuple(c.split("+")) for c in self.only)  # type: ignore[misc]
        return CONFIGS + ((REFERENCE,) if self.reference else ()) + ((BEYOND,) if self.beyond else ())

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.queries < 1 or self.n_trajectories < 2 or self.dim < 1 or self.workers < 1:
            raise ValueError("seeds, queries, workers >= 1; n_trajectories >= 2; dim >= 1")
        if self.first_seed < 0 or self.n_samples < 10:
            raise ValueError("first_seed >= 0; n_samples >= 10")
        if self.person_model not in ("fixed", "inferred"):
            raise ValueError(f"person_model must be fixed or inferred, got {self.person_model!r}")
        if self.timing_user_beta is not None and not self.timing_user_beta > 0:
            raise ValueError("timing_user_beta must be > 0")
        if self.only:  # (these modules import JAX: only when there is something to check)
            self._check_only()

    def _check_only(self) -> None:
        for c in self.only:
            parts = c.split("+")
            if len(parts) != 2 or parts[0] not in OPTIMIZERS or parts[1] not in METHODS:
                raise ValueError(f"configuration {c!r} is not optimizer+belief with an optimizer from "
                                 f"{OPTIMIZERS} and a belief from {METHODS}")


PRESETS = {
    "paper": PreferenceBenchConfig(),
    "smoke": PreferenceBenchConfig(seeds=2, queries=4, n_trajectories=12, n_samples=200, workers=1,
                                   timing_answers=(10,), timing_pools=(12,), timing_repeats=2, reference=False,
                                   beyond=False),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    p.add_argument("--seeds", type=int, help="number of paired seeds (default 20)")
    p.add_argument("--queries", type=int, help="queries per study (default 40)")
    p.add_argument("--workers", type=int, help="parallel processes (default 2)")
    p.add_argument("--no-reference", action="store_true", help="skip MI on the exact (importance-sampled) posterior")
    p.add_argument("--paper-only", action="store_true", help="only the four configurations of Fig. 6")
    p.add_argument("--configs", help="comma-separated optimizer+belief list, e.g. "
                   "mutual_information+nuts,mutual_information+metropolis (default: all)")
    p.add_argument("--first-seed", type=int, help="first seed (default 0); disjoint seed ranges can be pooled")
    p.add_argument("--n-samples", type=int, help="belief samples M used by the optimizers (default 1000)")
    p.add_argument("--allow-repeats", action="store_true", help="let the optimizer ask an answered pair again")
    p.add_argument("--person-model", choices=("fixed", "inferred"),
                   help="the studies' and timings' person model (default fixed: β = 1, the paper's and Fig. 6's; "
                        "inferred: β and lapses sampled with w)")
    p.add_argument("--timing-user-beta", type=float, metavar="B",
                   help="the timed answers come from a softmax person with this β (default: --beta's 1)")
    p.add_argument("--pool", type=Path, nargs="+", metavar="RUN",
                   help="run nothing: pool the results.csv of earlier runs (disjoint --first-seed ranges; a seed "
                        "measured twice for a configuration counts once) into one table and Fig. 6")
    p.add_argument("--out", type=Path, help="run folder (default runs/bench-preference-TIMESTAMP)")


def _single_thread_env() -> None:
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _one_seed(args: tuple[int, dict]) -> list[dict]:
    """All configurations on one seed's problem (run in a fresh worker process)."""
    _single_thread_env()
    seed, cfgd = args
    cfg = PreferenceBenchConfig(**cfgd)
    import numpy as np

    rng = np.random.default_rng([seed, 2024])
    trajset = synthetic_set(cfg.n_trajectories, cfg.dim, rng)
    w_true = unit(rng.standard_normal(cfg.dim))
    user = SoftmaxUser(w_true, beta=cfg.beta)
    rows = []
    with tempfile.TemporaryDirectory(prefix="prefnav-bench-") as tmp:
        for k, (optimizer, belief) in enumerate(cfg.configs):
            sc = SessionConfig(n_queries=cfg.queries, optimizer=optimizer, belief=belief, beta=cfg.beta,
                               n_samples=cfg.n_samples, seed=seed, scale_features=False,
                               allow_repeats=cfg.allow_repeats, person_model=cfg.person_model)
            session = PreferenceSession.create(Path(tmp) / f"{k}", trajset, sc)
            for i, r in enumerate(run_simulated(session, user, seed)):
                rows.append({"seed": seed, "optimizer": optimizer, "belief": belief, "first": int(i == 0), **r})
    return rows


def _timing(cfgd: dict) -> list[dict]:
    """CPU ms of one selection over all pairs (the session's sample subset) + NUTS update, at fixed numbers of
    answers and pool sizes, in a fresh process."""
    _single_thread_env()
    cfg = PreferenceBenchConfig(**cfgd)
    import jax
    import numpy as np

    rng = np.random.default_rng(99)
    w_true = unit(rng.standard_normal(cfg.dim))
    bcfg = belief_mod.BeliefConfig(n_samples=cfg.n_samples, beta=cfg.beta, person_model=cfg.person_model)
    user_beta = cfg.beta if cfg.timing_user_beta is None else cfg.timing_user_beta
    out = []
    first = True
    for n_traj in cfg.timing_pools:
        phi = rng.standard_normal((n_traj, cfg.dim))
        pairs = acquisition.all_pairs(n_traj)
        x_pairs = acquisition.pair_differences(phi, pairs)
        for n in cfg.timing_answers:
            idx = rng.integers(len(pairs), size=n)
            x = x_pairs[idx].astype(np.float64)
            y = np.where(rng.random(n) < 1 / (1 + np.exp(-user_beta * x @ w_true)), 1.0, -1.0)
            data = belief_mod.make_data(x, y)
            state = belief_mod.init(cfg.dim, jax.random.key(0), bcfg)
            for rep in range(cfg.timing_repeats + 1):
                t0 = time.process_time()
                c = acquisition.Candidates(state.samples, phi, pairs, x_pairs, cfg.beta if state.betas is None
                                           else state.betas, 0.0, lapse=state.lapses)
                w_sel, beta_sel, lapse_sel = c.selected()
                s = acquisition.scores("mutual_information", w_sel, x_pairs, beta_sel, 0.0, rng, lapse=lapse_sel)
                t1 = time.process_time()
                state = belief_mod.update(state, data, jax.random.key(rep + 1), bcfg)
                t2 = time.process_time()
                assert np.isfinite(s).all()
                out.append({"n_trajectories": n_traj, "n_answers": n, "rep": rep, "first_in_process": int(first),
                            "select_cpu_ms": 1e3 * (t1 - t0), "update_cpu_ms": 1e3 * (t2 - t1),
                            "total_cpu_ms": 1e3 * (t2 - t0), "ess": state.diagnostics.ess,
                            "fallback": int(state.diagnostics.fallback)})
                first = False
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    if args.pool:
        return _pool(args)
    base = PRESETS[args.preset]
    over = {k: v for k, v in (("seeds", args.seeds), ("queries", args.queries), ("workers", args.workers),
                              ("first_seed", args.first_seed), ("n_samples", args.n_samples),
                              ("person_model", args.person_model), ("timing_user_beta", args.timing_user_beta))
            if v is not None}
    if args.configs:
        over["only"] = tuple(c.strip() for c in args.configs.split(",") if c.strip())
    if args.allow_repeats:
        over["allow_repeats"] = True
    if args.no_reference:
        over["reference"] = False
    if args.paper_only:
        over["reference"] = over["beyond"] = False
    try:
        cfg = PreferenceBenchConfig(**{**asdict(base), **over})
    except ValueError as exc:

        raise UsageError(str(exc)) from exc
    out = args.out or Path("runs") / time.strftime("bench-preference-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", {"bench": "preference", "preset": args.preset, **asdict(cfg)})
    console = Console(width=max(150, Console().width))
    cfgd = asdict(cfg)
    rows: list[dict] = []
    ctx = mp.get_context("spawn")  # JAX is not fork-safe
    wall0 = time.perf_counter()
    with ctx.Pool(cfg.workers, maxtasksperchild=1) as pool, Progress(console=console) as bar:
        task = bar.add_task("seeds", total=cfg.seeds)
        for res in pool.imap_unordered(_one_seed, [(s, cfgd) for s in range(cfg.first_seed,
                                                                              cfg.first_seed + cfg.seeds)]):
            rows.extend(res)
            bar.advance(task)
        timing = pool.apply(_timing, (cfgd,))
    wall = time.perf_counter() - wall0
    rows.sort(key=lambda r: (r["optimizer"], r["belief"], r["seed"], r["n_answers"]))
    atomic_write_csv(out / "results.csv", rows)
    atomic_write_csv(out / "timing.csv", timing)
    summary = _report(rows, cfg.configs, cfg.queries, f"N={cfg.n_trajectories}, d={cfg.dim}", out, console)

    tt = Table(title="one whole iteration (MI over all pairs + NUTS update), CPU ms, fresh process")
    for col in ("pool", "pairs", "answers", "select median", "update median", "total median", "first (compile)",
                "ESS median"):
        tt.add_column(col, justify="right")
    timing_summary = []
    for n_traj in cfg.timing_pools:
        for n in cfg.timing_answers:
            at = [r for r in timing if r["n_answers"] == n and r["n_trajectories"] == n_traj]
            sel = [r for r in at if not r["first_in_process"]]
            first = [r for r in at if r["first_in_process"]]
            rowd = {"n_trajectories": n_traj, "n_answers": n,
                    **{k: float(np.median([r[k] for r in sel]))
                       for k in ("select_cpu_ms", "update_cpu_ms", "total_cpu_ms", "ess")}}
            rowd["first_total_cpu_ms"] = float(first[0]["total_cpu_ms"]) if first else float("nan")
            timing_summary.append(rowd)
            tt.add_row(str(n_traj), str(n_traj * (n_traj - 1) // 2), str(n), f"{rowd['select_cpu_ms']:.1f}",
                       f"{rowd['update_cpu_ms']:.1f}", f"{rowd['total_cpu_ms']:.1f}",
                       f"{rowd['first_total_cpu_ms']:.0f}" if first else "-", f"{rowd['ess']:.0f}")
    console.print(tt)
    atomic_write_json(out / "summary.json", {**summary, "timing": timing_summary, "wall_s": wall})
    console.print(f"wrote {out}/results.csv, timing.csv, fig6.png, summary.json  (wall {wall:.0f} s)")
    return 0


def _report(rows: list[dict], configs: tuple[tuple[str, str], ...], queries: int, problem: str, out: Path,
            console) -> dict:
    """Fig. 6 PNGs and the cosine table of per-query rows (any set of seeds); returns summary.json's content."""
    import numpy as np
    from rich.table import Table

    seeds = sorted({r["seed"] for r in rows})
    index = {s: k for k, s in enumerate(seeds)}
    curves, mean_cos, table_rows = {}, {}, []
    for optimizer, belief in configs:
        sel = [r for r in rows if r["optimizer"] == optimizer and r["belief"] == belief]
        arr = np.full((len(seeds), queries), np.nan)
        arr_mc = np.full((len(seeds), queries), np.nan)
        for r in sel:
            arr[index[r["seed"]], r["n_answers"] - 1] = r["cos_mean"]
            arr_mc[index[r["seed"]], r["n_answers"] - 1] = r["mean_cos"]
        curves[f"{optimizer} + {belief}"] = arr
        mean_cos[f"{optimizer} + {belief}"] = arr_mc
        later = [r for r in sel if not r["first"]]
        firsts = [r for r in sel if r["first"]]
        table_rows.append((optimizer, belief, arr, np.median([r["select_cpu_ms"] for r in later or sel]),
                           np.median([r["update_cpu_ms"] for r in later or sel]),
                           np.median([r["select_cpu_ms"] + r["update_cpu_ms"] for r in firsts]),
                           np.median([r["ess"] for r in later or sel])))
    cosine_curves(curves, out / "fig6.png", title=f"Fig. 6: {len(seeds)} seeds, {problem}")
    cosine_curves(mean_cos, out / "fig6_mean_of_cosines.png", ylabel="mean_m cos(w_m, w*)",
                  title="mean of per-sample cosines")

    at = sorted({q for q in REPORT_AT if q <= queries} | {queries})
    t = Table(title=f"cos(normalised posterior mean, w*), mean ± s.e. over {len(seeds)} seeds; CPU ms medians")
    t.add_column("optimizer")
    t.add_column("belief")
    t.add_column("seeds", justify="right")
    for q in at:
        t.add_column(f"@{q}", justify="right")
    for col in ("select ms", "update ms", "1st answer ms", "ESS"):
        t.add_column(col, justify="right")
    summary = []
    for optimizer, belief, arr, sel_ms, upd_ms, first_ms, ess in table_rows:
        cells = []
        for q in at:
            col = arr[:, q - 1]
            se = np.nanstd(col, ddof=1) / np.sqrt(np.sum(np.isfinite(col))) if len(seeds) > 1 else 0.0
            cells.append(f"{np.nanmean(col):.3f}±{se:.3f}")
        n_seeds = str(int(np.isfinite(arr[:, -1]).sum()))
        t.add_row(optimizer, belief, n_seeds, *cells, f"{sel_ms:.1f}", f"{upd_ms:.1f}", f"{first_ms:.0f}",
                  f"{ess:.0f}")
        summary.append({"optimizer": optimizer, "belief": belief,
                        **{f"cos_at_{q}": float(np.nanmean(arr[:, q - 1])) for q in at},
                        "select_cpu_ms_median": float(sel_ms), "update_cpu_ms_median": float(upd_ms),
                        "first_iteration_cpu_ms_median": float(first_ms), "ess_median": float(ess)})
    console.print(t)
    nuts = next((s for s in summary if s["optimizer"] == "mutual_information" and s["belief"] == "nuts"), None)
    mh = next((s for s in summary if s["optimizer"] == "mutual_information" and s["belief"] == "metropolis"), None)
    ahead = None
    if nuts and mh:
        mi_nuts, mi_mh = curves["mutual_information + nuts"], curves["mutual_information + metropolis"]
        ahead = np.nanmean(mi_nuts, axis=0) >= np.nanmean(mi_mh, axis=0)
        console.print(f"MI+NUTS ≥ MI+Metropolis at {int(ahead.sum())}/{len(ahead)} query counts"
                      + ("" if ahead.all() else f" (behind at {[int(k) + 1 for k in np.flatnonzero(~ahead)]})"),
                      markup=False)

    return {"configs": summary, "n_seeds": len(seeds), "mi_nuts_ahead_of_mi_metropolis_all":
            None if ahead is None else bool(ahead.all()), "mi_nuts": nuts, "mi_metropolis": mh}


def _pool(args: argparse.Namespace) -> int:
    """--pool: one table and Fig. 6 over the results.csv of several runs."""
    import csv

    from rich.console import Console

    ints, texts = {"seed", "first", "n_answers", "divergences", "fallback"}, {"optimizer", "belief"}
    by_key: dict[tuple, dict] = {}
    for run_dir in args.pool:
        path = run_dir / "results.csv"
        try:
            with open(path, newline="") as f:
                for rec in csv.DictReader(f):
                    row = {k: v if k in texts else int(v) if k in ints else float(v) for k, v in rec.items()}
                    by_key.setdefault((row["optimizer"], row["belief"], row["seed"], row["n_answers"]), row)
        except OSError as exc:
            raise UsageError(f"--pool {run_dir}: cannot read {path}: {exc.strerror}") from exc
        except (KeyError, ValueError) as exc:
            raise UsageError(f"--pool {run_dir}: {path} is not a bench preference results.csv ({exc})") from exc
    if not by_key:
        raise UsageError("--pool: no results")
    rows = sorted(by_key.values(), key=lambda r: (r["optimizer"], r["belief"], r["seed"], r["n_answers"]))
    configs = tuple(dict.fromkeys((r["optimizer"], r["belief"]) for r in rows))
    out = args.out or Path("runs") / time.strftime("bench-preference-pooled-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(out / "results.csv", rows)
    console = Console(width=max(150, Console().width))
    summary = _report(rows, configs, max(r["n_answers"] for r in rows), "pooled", out, console)
    atomic_write_json(out / "summary.json", {**summary, "pooled_from": [str(d) for d in args.pool]})
    console.print(f"wrote {out}/results.csv, fig6.png, summary.json  ({summary['n_seeds']} seeds)")
    return 0
