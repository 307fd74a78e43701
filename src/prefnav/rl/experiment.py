"""The paper's Tables 3-4 / Fig. 8 experiment: DRLNDT and SAC, each on learned (APRL) and hand weights, same seeds.

Resumable: the VAE, every finished run (final.json) and every final evaluation are kept and skipped on a rerun;
an unfinished run resumes from its last checkpoint. The VAE is trained here; each (policy, seed) run is a `RunJob`
that an executor (`rl/executors.py`: in this process, or a Ray task) runs in its own folder.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from prefnav.features import HAND_DESIGNED_WEIGHTS
from prefnav.fsio import atomic_write_bytes, atomic_write_csv, atomic_write_json
from prefnav.rl.ensemble import load_snapshot_ensemble, snapshot_members
from prefnav.rl.envs import make_env
from prefnav.rl.evaluate import ending_cell, evaluate_model, summarize_endings
from prefnav.rl.executors import Executor, InProcessExecutor
from prefnav.rl.presets import Preset
from prefnav.rl.run_folder import read_run
from prefnav.rl.select import read_selection
from prefnav.rl.train import train
from prefnav.rl.train_config import TrainConfig
from prefnav.rl.vae_run import vae_run
from prefnav.sim.roads import ROAD_KINDS

PAPER_SUCCESS_RADIUS_M = 0.5  # the paper's goal radius; a preset with another one is also judged by this


class StaleRunError(ValueError):
    """A run folder holds a run trained with other weights than the experiment would give it now."""


class RunsFailedError(RuntimeError):
    """Some runs failed (each reported in `failures`); the others finished, and a rerun resumes the failed ones."""

    def __init__(self, failures: Sequence[Any], total: int):
        self.failures = tuple(failures)
        names = "; ".join(f"{o.job.policy.label} seed {o.job.seed}: {o.error}" for o in self.failures)
        super().__init__(f"{len(self.failures)} of {total} runs failed ({names}); rerun the same command to resume "
                         "them")


@dataclass(frozen=True)
class Policy:
    key: str
    label: str
    algo: str
    weights: str  # "learned" (the --weights file) or "hand"


POLICIES: tuple[Policy, ...] = (
    Policy("drlndt_aprl", "DRLNDT + APRL", "drlndt", "learned"),
    Policy("drlndt_hand", "DRLNDT (hand weights)", "drlndt", "hand"),
    Policy("sac_aprl", "SAC + APRL", "sac", "learned"),
    Policy("sac_hand", "SAC (hand weights)", "sac", "hand"),
)


def run_dir(out: Path, policy: Policy, seed: int) -> Path:
    return Path(out) / "runs" / policy.key / f"seed_{seed}"


def get_policies(keys: Sequence[str] | None) -> tuple[Policy, ...]:
    """The policies by key, in POLICIES order (None: all four)."""
    if keys is None:
        return POLICIES
    known = {p.key for p in POLICIES}
    unknown = sorted(set(keys) - known)
    if unknown or not keys:
        raise ValueError(f"unknown policies {unknown}; choose from {[p.key for p in POLICIES]}")
    return tuple(p for p in POLICIES if p.key in set(keys))


@dataclass(frozen=True)
class RunJob:
    """One (policy, seed) run: everything its folder needs, picklable for a Ray task."""

    policy: Policy
    seed: int
    folder: str
    config: TrainConfig
    w_raw: tuple[float, ...]
    weights_source: str
    preset: Preset

    def __post_init__(self) -> None:
        if self.config.agent.seed != self.seed or self.config.agent.algo != self.policy.algo:
            raise ValueError(f"{self.folder}: the train config's seed and algo must be the run's")

    def state(self) -> str:
        """What running it now does: `done` (skipped), `resuming` or `training`."""
        folder = Path(self.folder)
        return "done" if (folder / "final.json").exists() else (
            "resuming" if (folder / "config.json").exists() else "training")

    def check_folder(self) -> None:
        """StaleRunError when the folder holds a run trained with other weights, or with another train config than
        the preset gives it now (a changed preset: only the step budget may differ)."""
        config = Path(self.folder) / "config.json"
        if config.exists():
            record = json.loads(config.read_text())
            trained = record.get("w_raw")
            if trained is None or not np.allclose(trained, self.w_raw, rtol=1e-12, atol=0):
                raise StaleRunError(f"{self.folder} was trained with w_raw {trained}, not {list(self.w_raw)}: use "
                                    "another --out, or remove that run folder to train it again")
            if not _where_vae_aside(TrainConfig.from_dict(record["train"])).same_run(_where_vae_aside(self.config)):
                raise StaleRunError(f"{self.folder} was trained with another train config than the "
                                    f"{self.preset.name} preset gives it now: use another --out, or remove that run "
                                    "folder to train it again")


def _where_vae_aside(config: TrainConfig) -> TrainConfig:
    """The config with only whether it has a VAE, not where: the experiment's VAE lies in its own folder, so a folder
    copied or moved elsewhere still holds the same runs."""
    env = config.env
    return replace(config, env=replace(env, vae_path=None if env.vae_path is None else "vae"))


def run_job(job: RunJob, progress: Callable[[int, int], None] | None = None) -> str:
    """Train (or resume) the run in its folder unless finished, then its final evaluation unless done; returns the
    state it found (`done`, `resuming`, `training`). Decided where it runs, so a resubmitted task resumes."""

    folder, state = Path(job.folder), job.state()
    if state != "done":
        train(job.config, list(job.w_raw), folder, resume=state == "resuming", weights_source=job.weights_source,
              progress=progress)
    if not final_eval_done(folder, job.preset):
        final_eval(folder, job.preset)
    return state


def run_experiment(preset: Preset, learned: Sequence[float] | Mapping[int, Sequence[float]], learned_source: str,
                   seeds: Sequence[int], out: Path, *, log: Callable[[str], None] = lambda s: None,
                   progress: Callable[[int, int], None] | None = None, executor: Executor | None = None,
                   policies: Sequence[Policy] = POLICIES, hand_seeds: Sequence[int] | None = None,
                   finished: Callable[[int, int], None] | None = None,
                   run_seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Train and evaluate the policies on every seed; write tables and figures; returns the table rows.

    `learned` is one w_raw for every seed, or a w_raw per seed (each seed's own preference study). A run folder
    that was trained with other weights than the ones it would get now is an error, never silently reused; every
    folder is checked before anything is written or trained. The runs go to `executor` (default: this process, one
    after another; `progress` sees the training steps there); `finished(n, total)` after each run. Runs that fail
    are written to runs.json and raised together (RunsFailedError) once the others are done; the tables need every
    run.
    `hand_seeds` (a prefix of `seeds`; default all of them): the seeds the hand-weight policies run on.
    `run_seeds` (some of `seeds`; default all): run only these seeds' runs now (part of an experiment, say on
    another machine; `learned` needs only their weights); the tables wait for a call that runs every seed, and
    this one returns {}.
    """
    import torch

    out = Path(out)
    run_seeds = list(seeds) if run_seeds is None else [int(s) for s in run_seeds]
    if not run_seeds or not set(run_seeds) <= {int(s) for s in seeds}:
        raise ValueError(f"run_seeds {run_seeds} must be some of the seeds {list(seeds)}")
    partial_run = set(run_seeds) != {int(s) for s in seeds}
    per_seed = isinstance(learned, Mapping)
    learned_by_seed = {s: [float(x) for x in (learned[s] if per_seed else learned)] for s in run_seeds
                       if not per_seed or s in learned}  # only the hand-weight policies run: none is needed
    by_policy = policy_seeds(policies, seeds, hand_seeds)
    vae_path = None if preset.vae is None else str(out / "vae" / "vae.pt")
    jobs = []
    for seed in run_seeds:
        weights = {"learned": (learned_by_seed.get(seed), learned_source),
                   "hand": (HAND_DESIGNED_WEIGHTS.tolist(), "hand")}
        for policy in policies:
            if int(seed) not in by_policy[policy.key]:
                continue
            w, source = weights[policy.weights]
            if w is None:
                raise ValueError(f"{policy.label} seed {seed} needs that seed's learned weights")
            jobs.append(RunJob(policy, int(seed), str(run_dir(out, policy, seed)),
                               preset.train_config(policy, int(seed), vae_path), tuple(w), source, preset))
    for job in jobs:
        job.check_folder()
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", {"preset": _jsonable(asdict(preset)), "seeds": list(seeds),
                                            "learned_w_raw": learned_by_seed if per_seed else learned_by_seed[
                                                run_seeds[0]], "learned_per_seed": per_seed,
                                            "run_seeds": run_seeds,
                                            "learned_source": learned_source,
                                            "policies": [p.key for p in policies],
                                            "seeds_by_policy": {k: list(v) for k, v in by_policy.items()}})
    if vae_path is not None and not Path(vae_path).exists():
        log("training the VAE")
        vae_run(preset.vae, out / "vae", seed=int(seeds[0]), town=preset.town, factory=preset.train.env.factory)
    executor = executor or InProcessExecutor()
    fn = partial(run_job, progress=progress) if executor.in_process else run_job
    outcomes = []
    for outcome in executor.map(fn, jobs, started=lambda job: log(_started(job, queued=not executor.in_process))):
        outcomes.append(outcome)
        job = outcome.job
        if not outcome.ok:
            log(f"{job.policy.label} seed {job.seed}: FAILED: {outcome.error}")
        elif outcome.value != "done":
            log(f"{job.policy.label} seed {job.seed}: finished in {outcome.wall_s:.0f} s ({outcome.cpu_s:.0f} s CPU"
                + (f", {outcome.host})" if not executor.in_process else ")"))
        if finished is not None:
            finished(len(outcomes), len(jobs))
    write_runs(out, sorted(outcomes, key=lambda o: jobs.index(o.job)))  # in the order of the jobs
    failures = [o for o in outcomes if not o.ok]
    if failures:
        raise RunsFailedError(failures, len(jobs))
    if partial_run:
        return {}
    torch.set_num_threads(1)
    tables = write_tables(out, by_policy, policies)
    reference = modular_reference(out, preset)
    if reference is not None:
        tables["modular"] = [reference]  # one row, as the tables are rows
        _append_reference(out / "table4_evaluation.md", reference)
    plot_fig8(out, by_policy, policies)
    return tables


EMBEDDED_FACTORIES = ("prefnav.rl.envs:make_town", "prefnav.rl.envs:make_town10hd")  # the modular driver drives these


def modular_reference(out: Path, preset: Preset) -> dict[str, Any] | None:
    """The modular driver (the reference) on the final evaluation's episodes: the same seeded start/goal draws of
    the same town (episode k: reset(seed = final_eval_seed + k)), its success and collision rates and outcome
    counts; written to OUT/modular_reference.json (computed once, then read). None outside the embedded towns."""
    from prefnav.callables import resolve
    from prefnav.policies import outcome_counts

    if preset.train.env.factory not in EMBEDDED_FACTORIES:
        return None
    path = Path(out) / "modular_reference.json"
    if path.is_file():
        return json.loads(path.read_text())
    env = resolve(preset.train.env.factory)({**preset.town, "camera": False})
    try:
        counts = outcome_counts(env, "modular", preset.final_eval_episodes, preset.final_eval_seed)
    finally:
        env.close()
    n = preset.final_eval_episodes
    result = {"policy": "modular driver (reference)", "episodes": n, "seed": preset.final_eval_seed,
              "success_rate": counts.get("success", 0) / max(n, 1),
              "collision_rate": counts.get("collision", 0) / max(n, 1), "outcomes": counts}
    atomic_write_json(path, result)
    return result


def _append_reference(table: Path, reference: Mapping[str, Any]) -> None:
    text = table.read_text()
    line = (f"The modular driver (planned route, path follower) on the same {reference['episodes']} evaluation "
            f"episodes: success {reference['success_rate']:.2f}, collision {reference['collision_rate']:.2f}.\n")
    atomic_write_bytes(table, (text + "\n" + line).encode())


def policy_seeds(policies: Sequence[Policy], seeds: Sequence[int], hand_seeds: Sequence[int] | None = None
                 ) -> dict[str, tuple[int, ...]]:
    """The seeds each policy runs on: all of `seeds`, the hand-weight policies only `hand_seeds` when given."""
    seeds = tuple(int(s) for s in seeds)
    hand = seeds if hand_seeds is None else tuple(int(s) for s in hand_seeds)
    if not hand or not set(hand) <= set(seeds):
        raise ValueError(f"hand_seeds {list(hand)} must be a non-empty subset of the seeds {list(seeds)}")
    return {p.key: hand if p.weights == "hand" else seeds for p in policies}


def _seeds_of(seeds: Sequence[int] | Mapping[str, Sequence[int]], policy: Policy) -> Sequence[int]:
    return seeds[policy.key] if isinstance(seeds, Mapping) else seeds


def _started(job: RunJob, queued: bool = False) -> str:
    """The log line as a job starts, or (`queued`: Ray) as it is submitted, to start when a worker is free."""
    state = job.state()
    if state == "done":
        return f"{job.policy.label} seed {job.seed}: done, skipped"
    return f"{job.policy.label} seed {job.seed}: " + (f"submitted ({state} when a worker is free)" if queued else state)


def write_runs(out: Path, outcomes: Sequence[Any]) -> Path:
    """runs.json: per run of this invocation its state, where it ran, wall and CPU seconds, and any error."""
    rows = [{"policy": o.job.policy.key, "seed": o.job.seed, "folder": o.job.folder,
             "state": o.value if o.ok else "failed", "host": o.host, "wall_s": o.wall_s, "cpu_s": o.cpu_s,
             "error": o.error, "traceback": o.traceback or None} for o in outcomes]
    atomic_write_json(Path(out) / "runs.json", rows)
    return Path(out) / "runs.json"


def final_eval_done(folder: Path, preset: Preset) -> bool:
    """Whether the run's eval_final.json evaluated what the preset's final evaluation drives: its chosen model (a
    record without `policy_evaluated` predates the choice), or its snapshot ensemble with today's members. An
    unreadable record is not done: it is derived, and evaluating again replaces it."""
    folder = Path(folder)
    try:
        record = json.loads((folder / "eval_final.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(record, dict) or record.get("policy_evaluated", "chosen") != preset.final_policy:
        return False
    return preset.final_policy != "ensemble" or record.get("ensemble") == [
        str(p.relative_to(folder)) for p in snapshot_members(folder)]


def final_eval(folder: Path, preset: Preset) -> dict[str, Any]:
    """Evaluate the run on the preset's fixed evaluation seeds and write eval_final.json + GIFs: its best model
    (chosen by its periodic evaluation, or on validation episodes: rl.select), or, for a preset whose final_policy
    is "ensemble", its snapshot ensemble (rl.ensemble), with the chosen model alone on the same episodes beside it
    (`chosen_alone`)."""

    trained = read_run(folder)
    spec = trained.spec
    chosen = trained.load_model(folder / "best_model.zip")
    ensemble = load_snapshot_ensemble(trained) if preset.final_policy == "ensemble" else None
    model = chosen if ensemble is None else ensemble

    def run(env_spec, videos: int = 0, policy=None) -> dict[str, Any]:
        env = make_env(env_spec, render_mode="rgb_array" if videos else None)
        try:
            return evaluate_model(model if policy is None else policy, env, preset.final_eval_episodes,
                                  preset.final_eval_seed, spec.reward_scale, videos=videos,
                                  video_dir=folder / "videos")
        finally:
            env.close()

    def headline(r: dict[str, Any]) -> dict[str, Any]:
        return {k: r[k] for k in ("mean_length", "mean_reward", "success_rate")}

    result = run(spec, videos=preset.videos)
    if spec.env.max_route_m is not None:  # the same policy on the town's own (unbounded) start/goal draw
        result["unbounded"] = headline(run(spec.with_env(max_route_m=None)))
    if dict(spec.env.town).get("success_radius_m", PAPER_SUCCESS_RADIUS_M) != PAPER_SUCCESS_RADIUS_M:
        # the same policy and draws, judged by the paper's 0.5 m goal radius
        result["paper_radius"] = {"success_radius_m": PAPER_SUCCESS_RADIUS_M,
                                  **headline(run(spec.with_town(success_radius_m=PAPER_SUCCESS_RADIUS_M)))}
    result["policy_evaluated"] = preset.final_policy
    if ensemble is not None:
        alone = run(spec, policy=chosen)
        result["ensemble"] = list(ensemble.names)
        result["chosen_alone"] = {**headline(alone), **{k: alone[k] for k in ("collision_rate", "response_time")
                                                        if k in alone}}
    selection = read_selection(folder)
    result["model_chosen_on"] = ("periodic evaluation" if selection is None else
                                 f"validation: {selection['episodes']} episodes from seed {selection['seed']}, "
                                 f"{selection['chosen']}, step {selection['step']}")
    atomic_write_json(folder / "eval_final.json", result)
    return result


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    return float(np.mean(v)), float(np.std(v))


def write_tables(out: Path, seeds: Sequence[int] | Mapping[str, Sequence[int]],
                 policies: Sequence[Policy] = POLICIES) -> dict[str, list[dict[str, Any]]]:
    """Table 3 (training: the last-100-episode window at the end), Table 4 (the final evaluation of each run's best
    model or snapshot ensemble: mean ± std over seeds, the collision rate where recorded, the lowest seed's success
    and, for an ensemble, its chosen model alone) and where the evaluation episodes ended
    (table4_endings: per policy, its seeds' episodes together); `seeds` for every policy, or per policy key."""
    t3, t4, endings, evaluated = [], [], [], set()
    for policy in policies:
        seeds_p = _seeds_of(seeds, policy)
        finals = [json.loads((run_dir(out, policy, s) / "final.json").read_text())["final"] for s in seeds_p]
        evals = [json.loads((run_dir(out, policy, s) / "eval_final.json").read_text()) for s in seeds_p]
        evaluated |= {e.get("policy_evaluated", "chosen") for e in evals}
        row3: dict[str, Any] = {"policy": policy.label, "seeds": len(seeds_p)}
        for key in ("mean_length", "mean_reward", "success_rate"):
            row3[key], row3[f"{key}_std"] = _mean_std([f[key] for f in finals])
        row4: dict[str, Any] = {"policy": policy.label, "seeds": len(seeds_p)}
        for key in ("mean_length", "mean_reward", "success_rate", "response_time"):
            row4[key], row4[f"{key}_std"] = _mean_std([e[key] for e in evals])
        if all("collision_rate" in e for e in evals):
            row4["collision_rate"], row4["collision_rate_std"] = _mean_std([e["collision_rate"] for e in evals])
        row4["success_rate_min"] = float(min(e["success_rate"] for e in evals))  # the worst seed
        if all("unbounded" in e for e in evals):
            row4["success_rate_unbounded"], row4["success_rate_unbounded_std"] = _mean_std(
                [e["unbounded"]["success_rate"] for e in evals])
        if all("paper_radius" in e for e in evals):
            row4["success_rate_r0.5m"], row4["success_rate_r0.5m_std"] = _mean_std(
                [e["paper_radius"]["success_rate"] for e in evals])
        if all("chosen_alone" in e for e in evals):  # the ensemble's runs: their chosen model alone beside it
            for key in ("success_rate", "collision_rate"):
                if all(key in e["chosen_alone"] for e in evals):
                    row4[f"{key}_chosen_alone"], row4[f"{key}_chosen_alone_std"] = _mean_std(
                        [e["chosen_alone"][key] for e in evals])
        t3.append(row3)
        t4.append(row4)
        episodes = [ep for e in evals for ep in e.get("episodes", ())]
        if episodes:
            endings.extend({"policy": policy.label, "seeds": len(seeds_p), "ending": ending, **row}
                           for ending, row in summarize_endings(episodes).items())
    table4_title = {frozenset({"chosen"}): "Table 4: evaluation of the best model",
                    frozenset({"ensemble"}): "Table 4: evaluation of each run's snapshot ensemble (its kept snapshots "
                                             "and final model; *_chosen_alone: its chosen model alone, on the same "
                                             "episodes)"}.get(frozenset(evaluated),
                                                              "Table 4: evaluation (per run: its chosen model or its "
                                                              "snapshot ensemble)")
    for stem, rows, title in (("table3_training", t3, "Table 3: training (last 100 episodes; success over all)"),
                              ("table4_evaluation", t4, table4_title)):
        _write_table(out / stem, rows, title)
    if endings:
        _write_endings(out / "table4_endings", endings)
    return {"table3": t3, "table4": t4, "endings": endings}


def _write_endings(stem: Path, rows: list[dict[str, Any]]) -> None:
    """Per policy and ending (its seeds' evaluation episodes together): the count and share, the medians of the
    distance to the goal and of the route driven, where on the road the episodes ended, and how many faced against
    their lane."""
    flat = [{k: v for k, v in r.items() if k != "road_kinds"}
            | {f"ended_{kind}": r.get("road_kinds", {}).get(kind, 0) for kind in ROAD_KINDS} for r in rows]
    columns = list(dict.fromkeys(k for r in flat for k in r))  # an ending with no `ending` records lacks some
    atomic_write_csv(stem.with_suffix(".csv"), flat, columns, lineterminator="\n")
    num = ending_cell
    lines = ["# Where the evaluation episodes ended", "",
             "| policy | ending | n | share | median distance to goal (m) | median route done | "
             + " | ".join(kind.replace("_", " ") for kind in ROAD_KINDS) + " | facing against its lane |",
             "|---" * (6 + len(ROAD_KINDS) + 1) + "|"]
    for r in rows:
        kinds = r.get("road_kinds", {})
        lines.append(f"| {r['policy']} | {r['ending'] or 'none'} | {r['n']} | {r['share']:.2f} | "
                     f"{num(r, 'median_dist_to_goal_m', '.1f')} | {num(r, 'median_route_progress', '.2f')} | "
                     + " | ".join(str(kinds.get(kind, 0)) for kind in ROAD_KINDS) + f" | {num(r, 'wrong_way', 'd')} |")
    lines.append("\nEach policy's seeds' evaluation episodes together; the road kind is where each episode ended.\n")
    atomic_write_bytes(stem.with_suffix(".md"), "\n".join(lines).encode())


def _write_table(stem: Path, rows: list[dict[str, Any]], title: str) -> None:
    atomic_write_csv(stem.with_suffix(".csv"), rows, lineterminator="\n")
    metrics = [k for k in rows[0] if k not in ("policy", "seeds") and not k.endswith("_std")]
    lines = [f"# {title}", "", "| policy | " + " | ".join(metrics) + " |", "|---" * (len(metrics) + 1) + "|"]
    for r in rows:
        cells = [f"{r[m]:.4g} ± {r[m + '_std']:.2g}" if m + "_std" in r else f"{r[m]:.4g}" for m in metrics]
        lines.append(f"| {r['policy']} | " + " | ".join(cells) + " |")
    counts = sorted({r["seeds"] for r in rows})
    over = f"{counts[0]} seeds" if len(counts) == 1 else "each policy's seeds (" + ", ".join(
        f"{r['policy']}: {r['seeds']}" for r in rows) + ")"
    lowest = " success_rate_min is the lowest seed's success." if any("success_rate_min" in r for r in rows) else ""
    lines.append(f"\nMean ± std over {over}. mean_reward is in each policy's own reward units.{lowest}\n")
    atomic_write_bytes(stem.with_suffix(".md"), "\n".join(lines).encode())


def _curves(out: Path, policy: Policy, seeds: Sequence[int], stem: str, key: str):
    """Per-seed curves on a common timestep grid (step-wise hold of the last value), averaged over seeds."""
    import csv

    series = []
    for s in seeds:
        path = run_dir(out, policy, s) / f"{stem}.csv"
        if not path.exists():
            continue
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        if rows:
            series.append((np.array([float(r["timestep"]) for r in rows]), np.array([float(r[key]) for r in rows])))
    if not series:
        return None, None
    grid = np.linspace(0, max(t[-1] for t, _ in series), 200)
    ys = [np.interp(grid, t, y, left=np.nan) for t, y in series]
    if len(ys) == 1:
        return grid, ys[0]
    import warnings

    with warnings.catch_warnings():  # grid points before any seed's first record are NaN for all seeds
        warnings.simplefilter("ignore", RuntimeWarning)
        return grid, np.nanmean(np.stack(ys), axis=0)


def plot_fig8(out: Path, seeds: Sequence[int] | Mapping[str, Sequence[int]],
              policies: Sequence[Policy] = POLICIES) -> Path:
    """Fig. 8: training (top) and evaluation (bottom) mean_reward, mean_length, success_rate over timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ("mean_reward", "mean_length", "success_rate")
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for row, (stem, name) in enumerate((("metrics", "training"), ("eval", "evaluation"))):
        for col, key in enumerate(keys):
            ax = axes[row, col]
            for policy in policies:
                x, y = _curves(out, policy, _seeds_of(seeds, policy), stem, key)
                if x is not None:
                    ax.plot(x, y, label=policy.label)
            ax.set_xlabel("timestep")
            ax.set_ylabel(key)
            ax.set_title(f"{name}: {key}")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    path = Path(out) / "fig8.png"
    atomic_write_bytes(path, buf.getvalue())
    return path


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj
