"""Choose a run's model on validation episodes: its kept periodic-evaluation snapshots and its final model, each
scored on fresh seeded episodes that the periodic evaluation never drove, the best one installed as best_model.zip.

The periodic evaluation drives the same few episodes at every checkpoint and keeps the best-scoring snapshot, so
its best score is the largest of many noisy estimates on one set: an optimistic one, and a noisy choice. Scoring
the leading snapshots again on other episodes removes both. The criterion is the periodic evaluation's own: the
mean reward under the run's reward (its learned weights), not a task figure such as the success rate.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefnav.fsio import atomic_write_bytes, atomic_write_csv, atomic_write_json, read_jsonl
from prefnav.rl.callbacks import candidate_path
from prefnav.rl.envs import make_env
from prefnav.rl.evaluate import run_episodes, summarize
from prefnav.rl.run_folder import read_run
from prefnav.rl.train_config import seed_ranges_overlap

SELECTION_FIELDS = ("model", "step", "mean_reward", "success_rate", "collision_rate", "mean_length", "chosen")
FINAL = "final_model.zip"
SNAPSHOT = re.compile(r"step_\d{10}\.zip")  # callbacks.candidate_path's names


@dataclass(frozen=True)
class Candidate:
    """One model a run can recommend: its file inside the run folder and the training step it was saved at."""

    name: str
    step: int


def kept_snapshots(folder: Path) -> list[Path]:
    """The candidate snapshots a run kept (candidates/step_*.zip, step order)."""
    return sorted(p for p in (Path(folder) / "candidates").glob("step_*.zip") if SNAPSHOT.fullmatch(p.name))


def final_step(folder: Path) -> int:
    """The step a finished run ended at (its final.json's num_timesteps); ValueError when unreadable."""
    path = Path(folder) / "final.json"
    try:
        step = json.loads(path.read_text())["num_timesteps"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a readable final record ({exc})") from exc
    if not isinstance(step, int) or isinstance(step, bool) or step < 0:
        raise ValueError(f"{path}: num_timesteps must be a non-negative integer, got {step!r}")
    return step


def run_candidates(folder: Path, final_step: int) -> list[Candidate]:
    """The snapshots in candidates/ (step order), then final_model.zip unless a snapshot is of its step. A run that
    kept none (EvalConfig.keep_candidates 0) and has not chosen before: its periodic best, best_model.zip, is
    copied into candidates/ first (at the step of eval.jsonl's last best row), so choosing never loses it."""
    folder = Path(folder)
    kept = kept_snapshots(folder)
    if not kept and not (folder / "selection.json").exists() and (folder / "best_model.zip").is_file():
        step = periodic_best_step(folder)
        if step is not None:
            target = candidate_path(folder, step)
            target.parent.mkdir(parents=True, exist_ok=True)
            install(folder / "best_model.zip", target)
            kept = [target]
    steps = [int(p.stem.removeprefix("step_")) for p in kept]
    found = [Candidate(f"candidates/{p.name}", s) for p, s in zip(kept, steps, strict=True)]
    if int(final_step) not in steps:
        found.append(Candidate(FINAL, int(final_step)))
    return found


def periodic_best_step(folder: Path) -> int | None:
    """The step of the last periodic evaluation that saved best_model.zip (eval.jsonl); None when none did.
    ValueError for a row that is not one of the run's evaluation rows."""
    rows, _ = read_jsonl(Path(folder) / "eval.jsonl") if (Path(folder) / "eval.jsonl").exists() else ([], 0)
    best = None
    for i, row in enumerate(rows):
        if not isinstance(row.get("timestep"), int) or not isinstance(row.get("best"), bool):
            raise ValueError(f"{folder}/eval.jsonl row {i + 1}: needs an integer timestep and a boolean best")
        if row["best"]:
            best = row["timestep"]
    return best


def select_model(folder: Path, episodes: int, seed: int, final_step: int, *, env=None) -> dict[str, Any]:
    """Score every candidate of the run in `folder` on episodes seed + 0..episodes-1 (deterministic, the run's own
    env; `env`: one already made of it), install the highest mean reward (ties: the later step) as best_model.zip,
    and write selection.csv and selection.json; returns selection.json's content.

    ValueError when those episodes overlap the periodic evaluation's, which chose the candidates."""
    folder = Path(folder)
    trained = read_run(folder)
    ev = trained.config.eval
    if episodes < 1:
        raise ValueError(f"need at least one validation episode, got {episodes}")
    if seed_ranges_overlap((seed, episodes), (ev.eval_seed, ev.eval_episodes)):
        raise ValueError(f"validation seeds {seed} + 0..{episodes - 1} overlap the periodic evaluation's "
                         f"({ev.eval_seed} + 0..{ev.eval_episodes - 1}), which chose the candidates")
    candidates = run_candidates(folder, final_step)
    spec = trained.spec
    own_env = env is None
    env = make_env(spec) if own_env else env
    rows = []
    try:
        for c in candidates:
            model = trained.load_model(folder / c.name)
            score = summarize(run_episodes(model, env, episodes, seed, spec.reward_scale))
            rows.append({"model": c.name, "step": c.step, **{k: score.get(k) for k in SELECTION_FIELDS[2:-1]},
                         "chosen": False})
    finally:
        if own_env:
            env.close()
    chosen = max(range(len(rows)), key=lambda i: (rows[i]["mean_reward"], rows[i]["step"]))
    rows[chosen]["chosen"] = True
    install(folder / rows[chosen]["model"], folder / "best_model.zip")
    record = {"episodes": int(episodes), "seed": int(seed), "chosen": rows[chosen]["model"],
              "step": rows[chosen]["step"], "candidates": rows}
    atomic_write_csv(folder / "selection.csv", rows, SELECTION_FIELDS)
    atomic_write_json(folder / "selection.json", record)
    return record


def install(source: Path, target: Path) -> None:
    """A copy of `source` at `target`, switched in atomically."""
    atomic_write_bytes(target, Path(source).read_bytes())


def read_selection(folder: Path) -> dict[str, Any] | None:
    """selection.json of a run (None: the run never chose on validation episodes); ValueError when malformed."""
    path = Path(folder) / "selection.json"
    if not path.exists():
        return None
    record = json.loads(path.read_text())
    if not (isinstance(record, dict) and isinstance(record.get("chosen"), str) and isinstance(record.get("step"), int)
            and isinstance(record.get("candidates"), list)):
        raise ValueError(f"{path}: not a selection record (needs chosen, step and candidates)")
    return record


def selection_lines(record: dict[str, Any]) -> Sequence[str]:
    """selection.json as a markdown table, one row per candidate, the chosen one marked."""
    lines = ["| model | step | mean reward | success | collision | mean length | |", "|---|---|---|---|---|---|---|"]
    for r in record["candidates"]:
        collision = "–" if r.get("collision_rate") is None else f"{r['collision_rate']:.2f}"
        lines.append(f"| {r['model']} | {r['step']:,} | {r['mean_reward']:.3f} | {r['success_rate']:.2f} | "
                     f"{collision} | {r['mean_length']:.1f} | {'chosen' if r['chosen'] else ''} |")
    return lines
