"""`prefnav bench scale`: query selection on pools of 50 … 100,000 drives — CPU time, memory, cosine vs the pool."""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from prefnav.errors import UsageError
from prefnav.fsio import append_jsonl, atomic_write_csv, atomic_write_json

HELP = ("query selection on pools of 50 to 100,000 drives: CPU ms per selection, peak memory, first query, cosine "
        "after 10/20/40 answers, against exact all-pairs scoring where feasible")

ARMS = ("choose_pairs", "all_pairs")  # the selection under test; the exact all-pairs selection (where feasible)


@dataclass(frozen=True)
class ScaleBenchConfig:
    sizes: tuple[int, ...] = (50, 200, 1000, 2000, 10_000, 100_000)
    seeds: int = 2
    answers: tuple[int, ...] = (10, 20, 40)  # cosine reported after these many answers (the study asks the most)
    dim: int = 6
    beta: float = 1.0
    n_samples: int = 1000
    optimizer: str = "mutual_information"
    exact_max: int = 2000  # the all-pairs arm runs on pools up to this many drives
    first_seed: int = 0
    seeds_per_process: int = 10
    mi_check_every: int = 10  # compare the chosen pair's MI with the best over all pairs every this many queries

    def __post_init__(self) -> None:
        if not self.sizes or any(n < 2 for n in self.sizes):
            raise ValueError(f"sizes must be pool sizes >= 2, got {self.sizes}")
        if not self.answers or any(a < 1 for a in self.answers):
            raise ValueError(f"answers must be counts >= 1, got {self.answers}")
        if self.seeds < 1 or self.first_seed < 0 or self.seeds_per_process < 1 or self.dim < 1:
            raise ValueError("seeds, seeds_per_process, dim >= 1; first_seed >= 0")
        if self.n_samples < 17 or self.exact_max < 0 or self.mi_check_every < 0 or not self.beta > 0:
            raise ValueError("n_samples >= 17 (NUTS has 16 chains); exact_max, mi_check_every >= 0; beta > 0")
        from prefnav.querying.acquisition import OPTIMIZERS, SCORED

        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"unknown optimizer {self.optimizer!r}; choose from {OPTIMIZERS}")
        if self.mi_check_every and self.optimizer not in SCORED and self.optimizer != "thompson":
            raise ValueError(f"optimizer {self.optimizer!r} cannot be compared")

    @property
    def queries(self) -> int:
        return max(self.answers)


PRESETS = {
    "full": ScaleBenchConfig(),
    "tiny": ScaleBenchConfig(sizes=(12, 300), seeds=1, answers=(2, 3), n_samples=100, exact_max=300,
                             mi_check_every=2),
}


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v.replace("_", "")) for v in text.split(",") if v.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"comma-separated integers expected, got {text!r}") from exc


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tiny", action="store_true", help="a few seconds: pools of 12 and 300 drives, 3 answers")
    p.add_argument("--sizes", type=_ints, help="pool sizes, comma-separated (default 50,200,1000,2000,10000,100000)")
    p.add_argument("--seeds", type=int, help="seeds per size (default 2)")
    p.add_argument("--first-seed", type=int, help="first seed (default 0)")
    p.add_argument("--answers", type=_ints, help="answer counts the cosine is reported at (default 10,20,40)")
    p.add_argument("--exact-max", type=int, help="largest pool the exact all-pairs arm runs on (default 2000)")
    p.add_argument("--optimizer", help="query optimizer (default mutual_information)")
    p.add_argument("--n-samples", type=int, help="belief samples M (default 1000)")
    p.add_argument("--seeds-per-process", type=int, help="seeds one fresh process runs (default 10)")
    p.add_argument("--mi-check-every", type=int, help="compare the chosen pair's MI with all pairs' best every this "
                   "many queries (0: never; default 10)")
    p.add_argument("--out", type=Path, help="run folder (default runs/bench-scale-TIMESTAMP)")


def _config(args: argparse.Namespace) -> ScaleBenchConfig:
    base = PRESETS["tiny" if args.tiny else "full"]
    over = {k: v for k, v in (("sizes", args.sizes), ("seeds", args.seeds), ("first_seed", args.first_seed),
                              ("answers", args.answers), ("exact_max", args.exact_max),
                              ("optimizer", args.optimizer), ("n_samples", args.n_samples),
                              ("seeds_per_process", args.seeds_per_process),
                              ("mi_check_every", args.mi_check_every)) if v is not None}
    try:
        return ScaleBenchConfig(**{**asdict(base), **over})
    except (TypeError, ValueError) as exc:
        raise UsageError(str(exc)) from exc


def _peak_rss_bytes() -> int:
    import resource
    import sys

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(rss if sys.platform == "darwin" else rss * 1024)  # Linux reports KiB


def _study(cfg: ScaleBenchConfig, n: int, seed: int, arm: str, exact_below: int) -> tuple[list[dict], float]:
    """One simulated study on seed's pool of n drives; (per-query rows, wall s to the first pair chosen)."""
    import jax
    import numpy as np

    from prefnav import metrics
    from prefnav.features import unit
    from prefnav.learning import belief as belief_mod
    from prefnav.learning.users import SoftmaxUser
    from prefnav.querying import acquisition, candidates
    from prefnav.trajectory import synthetic_set

    pool_rng = np.random.default_rng([seed, n, 30])
    phi = synthetic_set(n, cfg.dim, pool_rng).phi
    user = SoftmaxUser(unit(pool_rng.standard_normal(cfg.dim)), beta=cfg.beta)
    select_rng, answer_rng = np.random.default_rng([seed, 1]), np.random.default_rng([seed, 2])
    sel_cfg = candidates.CandidateConfig(exact_below=exact_below)
    bcfg = belief_mod.BeliefConfig(n_samples=cfg.n_samples, beta=cfg.beta)
    if arm == "all_pairs":  # a study's own exact path: every pair and its difference built once
        every_pair = acquisition.all_pairs(n)
        every_x = acquisition.pair_differences(phi, every_pair)
        available = np.ones(len(every_pair), bool)

        def select(samples):
            c = acquisition.Candidates(samples, phi, every_pair, every_x, cfg.beta, 0.0)
            return every_pair[acquisition.OPTIMIZERS[cfg.optimizer].choose(c, 1, available, "greedy", select_rng)]
    else:
        def select(samples):
            return candidates.choose_pairs(cfg.optimizer, samples, phi, cfg.beta, 0.0, 1, select_rng,
                                           excluded=asked, config=sel_cfg)
    t_start = time.perf_counter()
    state = belief_mod.init(cfg.dim, jax.random.key(seed), bcfg)
    xs, ys, asked = [], [], set()
    rows, first_s = [], float("nan")
    for q in range(cfg.queries):
        t0 = time.process_time()
        pair = select(state.samples)
        t1 = time.process_time()
        if q == 0:
            first_s = time.perf_counter() - t_start
        i, j = (int(v) for v in pair[0])
        mi_ratio = float("nan")
        if arm == "choose_pairs" and n <= cfg.exact_max and cfg.mi_check_every and q % cfg.mi_check_every == 0 \
                and candidates.n_pairs(n) > exact_below:
            w = acquisition.selection_samples(state.samples, candidates.n_pairs(n))
            every = acquisition.scores("mutual_information", w, acquisition.pair_differences(
                phi, acquisition.all_pairs(n)), cfg.beta, 0.0, np.random.default_rng(0))
            mine = acquisition.scores("mutual_information", w, acquisition.pair_differences(phi, pair), cfg.beta,
                                      0.0, np.random.default_rng(0))
            mi_ratio = float(mine[0] / every.max()) if every.max() > 0 else 1.0
        asked.add((i, j))
        if arm == "all_pairs":
            available[i * n - i * (i + 1) // 2 + j - i - 1] = False  # its index in all_pairs(n) (i < j)
        x = phi[i] - phi[j]
        xs.append(x)
        ys.append(user.answer(x, answer_rng))
        t2 = time.process_time()
        state = belief_mod.update(state, belief_mod.make_data(np.array(xs), np.array(ys)),
                                  jax.random.key(seed * 1000 + q + 1), bcfg)
        t3 = time.process_time()
        rows.append({"n_drives": n, "seed": seed, "arm": arm, "path": "exact" if candidates.n_pairs(n) <=
                     exact_below else "candidates", "n_answers": q + 1, "first": int(q == 0),
                     "select_cpu_ms": 1e3 * (t1 - t0), "update_cpu_ms": 1e3 * (t3 - t2),
                     "cos_mean": metrics.cosine_of_mean(state.samples, user.w_true), "mi_ratio": mi_ratio})
    return rows, first_s


def _size_task(task: tuple[int, tuple[int, ...], dict]) -> dict:
    """Every arm on a group of seeds' pools of one size, in a fresh process: rows, first-query s, peak memory."""
    from prefnav.xla_threads import use_one_thread

    use_one_thread()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from prefnav.querying.candidates import DEFAULT, n_pairs

    n, seeds, cfgd = task
    cfg = ScaleBenchConfig(**cfgd)
    rows, firsts = [], []
    for seed in seeds:
        r, first = _study(cfg, n, seed, "choose_pairs", DEFAULT.exact_below)
        rows += r
        firsts.append(first)
    peak_selection = _peak_rss_bytes()
    exact = n <= cfg.exact_max and n_pairs(n) > DEFAULT.exact_below
    for seed in seeds if exact else ():
        rows += _study(cfg, n, seed, "all_pairs", n_pairs(n))[0]
    return {"n_drives": n, "seeds": list(seeds), "rows": rows, "first_query_s": firsts[0],
            "first_query_warm_s": firsts[1:], "peak_rss_bytes": peak_selection, "peak_rss_with_exact_bytes":
            _peak_rss_bytes()}


def _tasks(cfg: ScaleBenchConfig) -> list[tuple[int, tuple[int, ...], dict]]:
    seeds = list(range(cfg.first_seed, cfg.first_seed + cfg.seeds))
    groups = [tuple(seeds[k:k + cfg.seeds_per_process]) for k in range(0, len(seeds), cfg.seeds_per_process)]
    return [(n, g, asdict(cfg)) for n in cfg.sizes for g in groups]


def summarise(cfg: ScaleBenchConfig, results: list[dict]) -> list[dict]:
    """One row per pool size: medians of the per-query CPU times (the first query of each study apart), the first
    query, peak memory, the mean cosine after each of cfg.answers for both arms, the exact arm's time as a multiple
    of the tested one's, the chosen pair's MI as a share of the best, and the selection time's growth."""
    import numpy as np

    out = []
    for n in cfg.sizes:
        parts = [r for r in results if r["n_drives"] == n]
        rows = [r for p in parts for r in p["rows"]]
        mine = [r for r in rows if r["arm"] == "choose_pairs"]
        exact = [r for r in rows if r["arm"] == "all_pairs"]
        rec = {"n_drives": n, "pairs": n * (n - 1) // 2, "path": mine[0]["path"] if mine else "",
               "seeds": len({r["seed"] for r in mine})}
        for name, sel in (("", mine), ("exact_", exact)):
            later = [r for r in sel if not r["first"]]
            rec[f"{name}select_ms_median"] = float(np.median([r["select_cpu_ms"] for r in later])) if later else \
                float("nan")
            if not name:
                rec["update_ms_median"] = float(np.median([r["update_cpu_ms"] for r in later])) if later else \
                    float("nan")
            for a in cfg.answers:
                at = [r["cos_mean"] for r in sel if r["n_answers"] == a]
                rec[f"{name}cos_at_{a}"] = float(np.mean(at)) if at else float("nan")
        for a in cfg.answers:  # paired over seeds: the tested arm minus the exact one
            by_seed = {r["seed"]: r["cos_mean"] for r in exact if r["n_answers"] == a}
            diff = [r["cos_mean"] - by_seed[r["seed"]] for r in mine if r["n_answers"] == a and r["seed"] in by_seed]
            rec[f"cos_diff_at_{a}"] = float(np.mean(diff)) if diff else float("nan")
            rec[f"cos_diff_se_at_{a}"] = float(np.std(diff, ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else \
                float("nan")
        rec["exact_over_selection"] = rec["exact_select_ms_median"] / rec["select_ms_median"]
        ratios = [r["mi_ratio"] for r in mine if np.isfinite(r["mi_ratio"])]
        rec["mi_ratio_mean"] = float(np.mean(ratios)) if ratios else float("nan")
        rec["mi_ratio_min"] = float(np.min(ratios)) if ratios else float("nan")
        rec["first_query_s"] = float(max(p["first_query_s"] for p in parts)) if parts else float("nan")
        rec["peak_rss_gb"] = float(max(p["peak_rss_bytes"] for p in parts)) / 1e9 if parts else float("nan")
        rec["peak_rss_with_exact_gb"] = float(max(p["peak_rss_with_exact_bytes"] for p in parts)) / 1e9 if parts \
            else float("nan")
        out.append(rec)
    for prev, rec in zip(out, out[1:], strict=False):
        rec["growth_from_previous"] = rec["select_ms_median"] / prev["select_ms_median"]
    if out:
        out[0]["growth_from_previous"] = float("nan")
    return out


def plot(summary: list[dict], path: Path) -> Path:
    """Log-log selection (both arms) and update CPU ms medians against the pool size."""
    from prefnav.plotting import loglog_lines

    labels = {"select_ms_median": "selection (choose_pairs)", "exact_select_ms_median": "selection, all pairs (exact)",
              "update_ms_median": "belief update (NUTS)"}
    return loglog_lines([r["n_drives"] for r in summary],
                        {label: [r[key] for r in summary] for key, label in labels.items()}, path,
                        "Query selection and update vs pool size (one thread)", "drives in the pool N",
                        "CPU ms per query (median)")


def _table(cfg: ScaleBenchConfig, summary: list[dict]):
    from rich.table import Table

    t = Table(title=f"{cfg.optimizer} + NUTS, one thread: CPU ms medians; cosine mean over seeds, Δ = choose_pairs "
                    f"− exact all pairs, paired over seeds (± s.e.)")
    for col in ("N", "pairs", "path", "seeds", "select ms", "exact ms", "exact ×", "growth", "update ms",
                "1st query s", "peak GB", "MI share", *(f"cos@{a}" for a in cfg.answers),
                *(f"Δ@{a}" for a in cfg.answers)):
        t.add_column(col, justify="right")

    def f(v, fmt):
        return "-" if v != v else format(v, fmt)  # nan

    for r in summary:
        diffs = [f"{f(r[f'cos_diff_at_{a}'], '+.3f')}±{f(r[f'cos_diff_se_at_{a}'], '.3f')}"
                 if r[f"cos_diff_at_{a}"] == r[f"cos_diff_at_{a}"] else "-" for a in cfg.answers]
        t.add_row(str(r["n_drives"]), f"{r['pairs']:,}", r["path"], str(r["seeds"]),
                  f(r["select_ms_median"], ".1f"), f(r["exact_select_ms_median"], ".1f"),
                  f(r["exact_over_selection"], ".1f"), f(r["growth_from_previous"], ".2f"),
                  f(r["update_ms_median"], ".1f"), f(r["first_query_s"], ".2f"), f(r["peak_rss_gb"], ".2f"),
                  f(r["mi_ratio_mean"], ".4f"), *(f(r[f"cos_at_{a}"], ".3f") for a in cfg.answers), *diffs)
    return t


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    cfg = _config(args)
    out = args.out or Path("runs") / time.strftime("bench-scale-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", {"bench": "scale", "preset": "tiny" if args.tiny else "full",
                                            "memory": "peak resident set of the size's process (getrusage "
                                                      "ru_maxrss), the exact arm apart", **asdict(cfg)})
    console = Console(width=max(150, Console().width))
    tasks = _tasks(cfg)
    results = []
    wall0 = time.perf_counter()
    (out / "results.jsonl").unlink(missing_ok=True)
    ctx = mp.get_context("spawn")  # JAX is not fork-safe; one process at a time, a fresh one per task
    with ctx.Pool(1, maxtasksperchild=1) as pool:
        for k, res in enumerate(pool.imap(_size_task, tasks), start=1):
            results.append(res)
            for r in res["rows"]:
                append_jsonl(out / "results.jsonl", r)
            sel = [r["select_cpu_ms"] for r in res["rows"] if r["arm"] == "choose_pairs" and not r["first"]]
            console.print(f"[{k}/{len(tasks)}] N={res['n_drives']:,} seeds {res['seeds'][0]}..{res['seeds'][-1]}: "
                          f"select {sorted(sel)[len(sel) // 2] if sel else float('nan'):.1f} ms, first query "
                          f"{res['first_query_s']:.2f} s, peak {res['peak_rss_bytes'] / 1e9:.2f} GB "
                          f"({time.perf_counter() - wall0:.0f} s)", markup=False)
    rows = [r for res in results for r in res["rows"]]
    atomic_write_csv(out / "results.csv", rows)
    summary = summarise(cfg, results)
    atomic_write_csv(out / "summary.csv", summary)
    (out / "summary.jsonl").unlink(missing_ok=True)
    for r in summary:
        append_jsonl(out / "summary.jsonl", r)
    plot(summary, out / "scale.png")
    console.print(_table(cfg, summary))
    atomic_write_json(out / "processes.json", [{k: v for k, v in res.items() if k != "rows"} for res in results])
    console.print(f"wrote {out}/results.csv, results.jsonl, summary.csv, summary.jsonl, scale.png "
                  f"(wall {time.perf_counter() - wall0:.0f} s)", markup=False)
    return 0
