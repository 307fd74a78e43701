"""`prefnav bench loop`: the one-shot study against the closed loop, same person, pool and total answers per seed.

Per seed s: a designed pool in the training world (pool seed s), a simulated person (the personas in turn by s, raw
units, softmax β = 1), then three arms in their own folders: `one_shot` (one study of all the answers, then the
final policy), `loop` (round 0 with the first answers, R rounds of the policies' drives and more answers, then the
final policy with the same budget, continuing the rounds' policy) and `one_shot_long` (the one-shot study's reward,
its policy trained as many steps as the loop's final policy saw in all). The loop runs first: its rounds ask on
while a sign is unsettled, so the one-shot studies then get exactly as many answers as the loop asked. Printed and
written: the final policy's evaluation success per seed and arm, mean and minimum over seeds, the fraction of final
rewards that pay for a crash, and the wall time of one round.
Every arm resumes where it stopped (closed_loop.run_loop); `--jobs` runs seeds in worker processes.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
from dataclasses import replace
from pathlib import Path
from typing import Any

from prefnav.bench.preference import _single_thread_env
from prefnav.closed_loop import (
    EVAL_SEED,
    LoopConfig,
    LoopFolderError,
    check_loop_folder,
    outcome_record,
    run_loop,
    train_policy,
    world_pool,
)
from prefnav.errors import UsageError
from prefnav.features import FEATURE_NAMES, PERSONAS_RAW
from prefnav.fsio import atomic_write_bytes, atomic_write_csv, atomic_write_json, read_jsonl
from prefnav.rl.evaluate import evaluate_run
from prefnav.verdict import wrong_signed
from prefnav.weights_file import RewardWeights
from prefnav.xla_threads import use_one_thread

HELP = "the one-shot study vs the closed loop (the policy's drives as queries): final success at equal answers"
PERSONAS = ("navigator", "cautious", "hurried")
ARMS = ("one_shot", "loop", "one_shot_long", "loop_fresh", "one_shot_signs", "oracle")  # the last three: --arms
DEFAULT_ARMS = ("one_shot", "loop", "one_shot_long")
PRESETS = {
    "cpu": {"rounds": 3, "first_answers": 25, "answers_per_round": 5, "drives": 8, "sample_policies": 1,
            "sample_drives": 4, "train_preset": "cpu", "round_steps": 8_000, "final_steps": 20_000,
            "eval_episodes": 30},
    "smoke": {"rounds": 1, "first_answers": 3, "answers_per_round": 2, "max_answers_per_round": 3, "drives": 2,
              "sample_policies": 0,
              "sample_drives": 2, "train_preset": "smoke", "round_steps": 200, "final_steps": 200,
              "eval_episodes": 2, "pool_size": 8, "n_samples": 200, "backend": "sb3"},
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="benchmark folder (rerun to resume)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="cpu", help="sizes of both arms")
    p.add_argument("--seeds", type=int, default=5, help="seeds S .. S+N-1 (S: --first-seed)")
    p.add_argument("--first-seed", type=int, default=0, help="the first seed (default 0)")
    p.add_argument("--only-seeds", default=None, metavar="S,S,...",
                   help="run only these seeds (e.g. to split the seeds over machines); the table covers the rest "
                        "when their arms are done")
    p.add_argument("--arms", default=",".join(DEFAULT_ARMS),
                   help=f"comma-separated arms from {', '.join(ARMS)} (the loop always runs: it sets the answer "
                        "count)")
    p.add_argument("--jobs", type=int, default=1, help="seeds run at once, each in its own process")
    p.add_argument("--max-answers-per-round", type=int, default=None, metavar="N",
                   help="the loop's rounds ask on up to N answers while a sign is unsettled (default: the preset's); "
                        "the one-shot arms still get the loop's answer count")


def arm_config(preset: str, seed: int, arm: str, answers: int | None = None, cap: int | None = None):
    """The LoopConfig of one arm: the loop's rounds, or one study of `answers` answers (the loop's): with the
    study's optimizer (`one_shot`); with its final policy trained as many steps as the loop's carried policy was in
    all (`one_shot_long`: the loop's final policy continues its rounds' policy, so this arm tells the reward's
    gain from the extra training's); or with the loop's ask-on optimizer for every query (`one_shot_signs`: the
    loop's sign-directed questions without its policies' drives). `loop_fresh` is the loop with a fresh policy per
    round and a final policy from scratch (carry_policy off): its rounds ask on by their own verdict, so its answer
    count is its own, not the loop's. `cap`: the loop's max_answers_per_round in place of the preset's."""

    loop = LoopConfig(**PRESETS[preset], seed=seed)
    if cap is not None:
        loop = replace(loop, max_answers_per_round=cap)
    if arm == "loop":
        return loop
    if arm == "loop_fresh":
        return replace(loop, carry_policy=False)
    one = replace(loop, rounds=0, first_answers=answers or loop.total_answers)
    if arm == "one_shot_long":
        carried = loop.rounds * loop.round_steps if loop.carry_policy else 0
        return replace(one, final_steps=loop.final_steps + carried)
    return replace(one, optimizer=loop.ask_on_optimizer) if arm == "one_shot_signs" else one


def _run_seed(job: tuple[str, str, int, tuple[str, ...], int | None]) -> list[dict[str, Any]]:
    """One seed's arms (out, preset, seed, arms, cap) in a fresh worker (or this process): its pool, the loop, then
    the other arms with the loop's answer count."""
    _single_thread_env()
    out, preset, seed, arms, cap = job

    use_one_thread()
    base = Path(out) / f"seed_{seed}"
    person = PERSONAS[seed % len(PERSONAS)]
    config = arm_config(preset, seed, "loop", cap=cap)
    pool = world_pool(config, base / "pool")  # one pool per seed, both arms
    results = {"loop": run_loop(base / "loop", config, person, pool)}  # always: it sets the answer count
    for arm in (a for a in ARMS if a in arms and a not in ("loop", "oracle")):  # loop_fresh: its own answers
        results[arm] = run_loop(base / arm, arm_config(preset, seed, arm, results["loop"]["answers"], cap), person,
                                pool)
    if "oracle" in arms:
        results["oracle"] = oracle_arm(base / "oracle", arm_config(preset, seed, "one_shot", cap=cap), person)
    return [{"seed": seed, "arm": arm, "person": person, **r} for arm, r in results.items() if arm in arms]


def gauge_weights(w_raw) -> list[float]:
    """A person's raw w* with the same preferences and running out of steps worth 0 (the study's reference gauge):
    every drive has one ending, so adding λ to every ending's reward (success +λ, collision −λ/3 per −3, long_time
    and timeout −λ per −1) changes no preference; λ = w_long_time."""

    w = dict(zip(FEATURE_NAMES, (float(v) for v in w_raw), strict=True))
    lam = w["long_time"]
    w.update(success=w["success"] + lam, collision=w["collision"] - lam / 3, long_time=0.0,
             timeout=w["timeout"] - lam)
    return [w[n] for n in FEATURE_NAMES]


def oracle_arm(out: Path, config, person: str) -> dict[str, Any]:
    """The ceiling: the final policy of `config` trained on the person's own w* (in the study's gauge, what a
    perfect study would hand RL up to scale) and evaluated the same way; result.json in `out` (resumed)."""
    import json

    path = out / "result.json"
    if path.is_file():
        return json.loads(path.read_text())
    w = RewardWeights(tuple(gauge_weights(PERSONAS_RAW[person])), f"w* of {person}, running out of steps = 0",
                      FEATURE_NAMES)
    _, model = train_policy(config, config.final_steps, w, out / "policy", w.source, "oracle", lambda *a: None)
    ev = evaluate_run(model, config.eval_episodes, EVAL_SEED, out / "evaluate", videos=0)
    result = {"rounds": 0, "answers": 0, "pool": 0, **outcome_record(ev, FEATURE_NAMES, w.w_raw, {}),
              "round_wall_s": []}
    atomic_write_json(path, result)
    return result


def summarize(rows: list[dict[str, Any]], seeds: list[int]) -> dict[str, Any]:
    """Per arm: success per seed, mean, minimum, the share paying for a crash; the loop's median round wall and CPU
    time."""
    import numpy as np

    out: dict[str, Any] = {}
    for arm in ARMS:
        got = {r["seed"]: r for r in rows if r["arm"] == arm}
        if not all(s in got for s in seeds):
            continue
        sr = [got[s]["success_rate"] for s in seeds]
        out[arm] = {"success": sr, "mean": float(np.mean(sr)), "min": float(np.min(sr)),
                    "pays_for_crash": float(np.mean([got[s]["pays_for_crash"] for s in seeds])),
                    "wrong_signed": [wrong_signed(got[s]["feature_names"], got[s]["w_raw"], {}) for s in seeds],
                    "answers": [got[s]["answers"] for s in seeds]}
    walls = [w for r in rows if r["arm"] == "loop" for w in r["round_wall_s"]]
    if walls:
        out["round_wall_s_median"] = float(np.median(walls))
    cpus = [c for r in rows if r["arm"] == "loop" for c in r.get("round_cpu_s", [])]
    if cpus:
        out["round_cpu_s_median"] = float(np.median(cpus))
    return out


def run(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console

    if args.seeds < 1 or args.jobs < 1 or args.first_seed < 0:
        raise UsageError("--seeds and --jobs must be >= 1, --first-seed >= 0")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    todo = seeds
    if args.only_seeds is not None:
        try:
            todo = sorted({int(s) for s in args.only_seeds.split(",")})
        except ValueError as exc:
            raise UsageError(f"--only-seeds must be comma-separated integers, got {args.only_seeds!r}") from exc
        if not set(todo) <= set(seeds):
            raise UsageError(f"--only-seeds {todo} must be among the seeds {seeds[0]} .. {seeds[-1]}")
    console = Console(stderr=True)
    arms = tuple(a for a in ARMS if a in args.arms.split(","))
    if not arms or set(args.arms.split(",")) - set(ARMS):
        raise UsageError(f"--arms must name arms from {', '.join(ARMS)}, got {args.arms!r}")

    for s in todo:  # a bad cap, or a folder of another benchmark (preset or cap), is refused before any seed runs
        try:
            config = arm_config(args.preset, s, "loop", cap=args.max_answers_per_round)
        except ValueError as exc:
            raise UsageError(f"--max-answers-per-round: {exc}") from exc
        try:
            check_loop_folder(Path(args.out) / f"seed_{s}" / "loop", config, PERSONAS[s % len(PERSONAS)])
        except LoopFolderError as exc:
            raise UsageError(f"{exc} (this benchmark's preset and --max-answers-per-round must match)") from exc
    jobs = [(str(args.out), args.preset, s, arms, args.max_answers_per_round) for s in todo]
    if args.jobs == 1:
        new = [r for j in jobs for r in _run_seed(j)]
    else:
        with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
            new = [r for rows in pool.map(_run_seed, jobs, chunksize=1) for r in rows]
    for r in new:
        console.print(f"seed {r['seed']} {r['arm']}: success {r['success_rate']:.2f}, {r['answers']} answers"
                      + (", pays for a crash" if r["pays_for_crash"] else ""), highlight=False)
    rows = []  # every arm done so far, this run's and earlier ones'
    for s in seeds:
        for arm in ARMS:
            path = Path(args.out) / f"seed_{s}" / arm / "result.json"
            if path.is_file():
                rows.append({"seed": s, "arm": arm, "person": PERSONAS[s % len(PERSONAS)],
                             **json.loads(path.read_text())})
                rounds = path.parent / "rounds.jsonl"  # the loop's own record of its rounds: their CPU times
                if arm == "loop" and rounds.is_file():
                    rows[-1]["round_cpu_s"] = [r["cpu_s"] for r in read_jsonl(rounds)[0]]
    table = [{k: r[k] for k in ("seed", "arm", "person", "answers", "pool", "success_rate", "collision_rate",
                                "pays_for_crash")} for r in rows]
    atomic_write_csv(Path(args.out) / "loop_bench.csv", table)
    summary = summarize(rows, seeds)
    atomic_write_json(Path(args.out) / "summary.json", summary)
    lines = ["| arm | success per seed | mean | min | final reward pays for a crash | wrong-signed weights per seed |",
             "|---|---|---|---|---|---|"]
    for arm in ARMS:
        if arm in summary:
            a = summary[arm]
            wrong = "; ".join(",".join(w) or "none" for w in a["wrong_signed"])
            lines.append(f"| {arm} | {', '.join(f'{v:.2f}' for v in a['success'])} | {a['mean']:.2f} | "
                         f"{a['min']:.2f} | {a['pays_for_crash']:.2f} | {wrong} |")
    if "round_wall_s_median" in summary:
        cpu = (f", {summary['round_cpu_s_median']:.0f} s CPU (its own process)"
               if "round_cpu_s_median" in summary else "")
        lines.append(f"\nOne round of the loop: median {summary['round_wall_s_median']:.0f} s wall{cpu}.")
    atomic_write_bytes(Path(args.out) / "loop_bench.md", ("\n".join(lines) + "\n").encode())
    for line in lines:
        console.print(line, highlight=False, markup=False)
    for base in ("one_shot", "one_shot_long", "loop_fresh"):
        if "loop" in summary and base in summary:
            d = summary["loop"]["mean"] - summary[base]["mean"]
            console.print(f"loop - {base} mean success: {d:+.2f}; loop minimum {summary['loop']['min']:.2f}",
                          highlight=False)
    return 0
