"""report.md for a `prefnav demo` run folder: trajectory set, learned weights, Fig. 6-style curve, training curves,
evaluation and episode videos, from the files the stages wrote."""

from __future__ import annotations

import csv
import json
import os
from collections import Counter
from pathlib import Path

import numpy as np

from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PAPER_LEARNED_WEIGHTS, unit
from prefnav.fsio import atomic_write_bytes
from prefnav.metrics import cosine
from prefnav.weights_file import read_weights_json


def _csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {}


def training_curves(rows: list[dict[str, str]], path: Path) -> Path | None:
    """Fig. 8-style panels: timestep vs mean_reward, mean_length, success_rate."""
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([float(r["timestep"]) for r in rows])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), dpi=110)
    for ax, key in zip(axes, ("mean_reward", "mean_length", "success_rate"), strict=True):
        ax.plot(t, [float(r[key]) for r in rows])
        ax.set_xlabel("timestep")
        ax.set_title(key)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _rel(path: str | Path, base: Path) -> str:
    return os.path.relpath(Path(path), base)


def write_demo_report(out: Path, wall_s: float | None = None) -> Path:
    out = Path(out)
    lines = ["# prefnav demo report", ""]
    if wall_s is not None:
        lines += [f"Wall time of this invocation: {wall_s / 60:.1f} min (stages already done were skipped).", ""]
    for section in (_trajectories_section, _weights_section, _sac_section, _evaluation_section):
        lines += section(out)
    path = out / "report.md"
    atomic_write_bytes(path, "\n".join(lines).encode())
    return path


def _trajectories_section(out: Path) -> list[str]:
    """1. the trajectory set: outcomes per policy kind and the plot of the drives."""
    lines: list[str] = []
    gen = out / "trajectories"
    summary = _csv(gen / "summary.csv")
    lines += ["## 1. Query trajectories (embedded town)", ""]
    if summary:
        lines += ["| policy kind | n | success | collision | long_time | timeout | mean length (steps) |",
                  "|---|---|---|---|---|---|---|"]
        for r in summary:
            lines.append(f"| {r['kind']} | {r['n']} | {r['success']} | {r['collision']} | {r['long_time']} | "
                         f"{r['timeout']} | {float(r['mean_length']):.0f} |")
        if (gen / "trajectories.png").is_file():
            lines += ["", f"![trajectories]({_rel(gen / 'trajectories.png', out)})"]
    lines.append("")
    return lines


def _weights_section(out: Path) -> list[str]:
    """2. the learned weights against the simulated person's, the paper's and the hand-designed ones."""
    lines: list[str] = []
    pref = out / "preference"
    weights = read_weights_json(pref / "weights.json") if (pref / "weights.json").is_file() else None
    study = _json(pref / "study.json")
    cfg = _json(pref / "config.json").get("session", {})
    lines += [f"## 2. Learned reward weights ({cfg.get('optimizer', '?')} queries, {cfg.get('belief', '?')} belief, "
              "simulated person)", ""]
    if weights is not None:
        names = weights.feature_names
        w_true = np.asarray(study.get("w_true_scaled", [np.nan] * len(names)))
        if weights.verdict is not None:
            lines += ["**Verdict.** " + " ".join(weights.verdict.lines), ""]
            if weights.human_seconds is not None:
                lines += [f"A person's time for these answers (time model): {weights.human_seconds / 60:.1f} "
                          "min.", ""]
        if weights.beta_90 is not None and weights.lapse is not None:  # the inferred person model
            lo, hi = weights.beta_90
            lines += [f"**The person, as the study saw them:** rationality β ≈ {weights.beta:.2g} (90% "
                      f"{lo:.2g}–{hi:.2g}; the simulated user answers with β = {cfg.get('beta', 1.0):g}), lapses ≈ "
                      f"{weights.lapse:.0%}.", ""]
        lines += [f"{weights.n_answers} answers from a simulated user whose w* is "
                  f"`{study.get('true_weights_spec', '?')}` (given in {study.get('true_units', '?')} units). "
                  "Weights on the unit sphere in scaled-feature units "
                  "(each feature divided by its spread over the set); the RL reward uses `w_raw`.", "",
                  "| feature | learned w ± std | P(sign) | simulated user's w* | w_raw (RL) | paper learned | hand |",
                  "|---|---|---|---|---|---|---|"]
        paper = dict(zip(FEATURE_NAMES, unit(PAPER_LEARNED_WEIGHTS), strict=True))
        hand = dict(zip(FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, strict=True))
        sign_ps = weights.sign_probability if weights.sign_probability is not None else [None] * len(names)
        reference = weights.reference_features or ()
        for j, name in enumerate(names):
            sign_p = sign_ps[j]
            sign = "reference" if name in reference else ("-" if sign_p is None else f"{sign_p:.2f}")
            lines.append(f"| {name} | {weights.w_scaled[j]:+.4f} ± {weights.w_scaled_std[j]:.4f} | "
                         f"{sign} | {w_true[j]:+.4f} | {weights.w_raw[j]:+.4g} | "
                         f"{paper.get(name, float('nan')):+.4f} | "
                         f"{hand.get(name, float('nan')):.2f} |")
        cos = cosine(weights.w_scaled, w_true)
        d = weights.diagnostics
        lines += ["", f"Cosine similarity of the learned weights with w*: **{cos:.4f}**. Last NUTS update: ESS "
                  f"{d['ess']:.0f}, R-hat {d['rhat']:.3f}, {d['divergences']} divergences."]
        metrics = _csv(pref / "metrics.csv")
        if metrics:
            sel = np.median([float(r["select_cpu_ms"]) for r in metrics[1:]] or [np.nan])
            upd = np.median([float(r["update_cpu_ms"]) for r in metrics[1:]] or [np.nan])
            lines += [f"Median CPU time per query: selection {sel:.1f} ms, belief update {upd:.1f} ms."]
        if (pref / "cosine.png").is_file():
            lines += ["", f"![cosine similarity per query]({_rel(pref / 'cosine.png', out)})"]
    lines.append("")
    return lines


def _sac_section(out: Path) -> list[str]:
    """3. SAC's training: its final window and the training curves (training.png)."""
    lines: list[str] = []
    sac = out / "sac"
    rows = _csv(sac / "metrics.csv")
    final = _json(sac / "final.json")
    backend = _json(sac / "config.json").get("train", {}).get("agent", {}).get("backend", "sb3")  # flat: sb3
    lines += ["## 3. SAC trained on the learned reward", ""]
    if final:
        f = final.get("final", {})
        lines += [f"{final.get('num_timesteps')} environment steps in {final.get('wall_s', 0) / 60:.1f} min "
                  f"({final.get('steps_per_s', 0):.0f} steps/s with updates, {backend} backend), "
                  f"{final.get('episodes')} episodes.",
                  f"Last window: mean_length {f.get('mean_length', float('nan')):.1f}, mean_reward "
                  f"{f.get('mean_reward', float('nan')):.3f}, success_rate {f.get('success_rate', float('nan')):.3f}."]
    png = training_curves(rows, out / "training.png")
    if png:
        lines += ["", f"![training curves]({_rel(png, out)})"]
    lines.append("")
    return lines


def _evaluation_section(out: Path) -> list[str]:
    """4. the evaluation episodes: means, endings and videos."""
    lines: list[str] = []
    ev = _json(out / "evaluate" / "evaluation.json")
    lines += ["## 4. Evaluation on fixed seeded start/goal pairs", ""]
    if ev:
        lines += ["| episodes | mean_length | mean_reward | success_rate | response_time (ms) |",
                  "|---|---|---|---|---|",
                  f"| {ev['n_episodes']} | {ev['mean_length']:.1f} | {ev['mean_reward']:.3f} | "
                  f"{ev['success_rate']:.3f} | {1e3 * ev['response_time']:.3f} |", ""]
        outcomes = Counter(e.get("outcome") or "none" for e in ev.get("episodes", []))
        if outcomes:
            lines += ["Episode endings: " + ", ".join(f"{k} × {v}" for k, v in outcomes.most_common()) + ".", ""]
        for v in ev.get("videos", []):  # stored relative to the cwd of the run: find them beside evaluation.json
            lines.append(f"![episode]({_rel(out / 'evaluate' / Path(v).name, out)})")
    lines.append("")
    return lines
