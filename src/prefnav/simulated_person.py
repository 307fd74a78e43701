"""Drive a PreferenceSession with a simulated SoftmaxUser, recording Fig. 6 metrics after every answer.

`run_simulated` is the loop alone (progress display stays with its caller via `on_answer`); `create_study`,
`open_study` and `answer_study` are a simulated study in a run folder: study.json (who answers, w* in the study's
units), metrics.jsonl / metrics.csv / cosine.png and weights.json, as `prefnav learn`, the demo and the experiment
use it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prefnav import metrics
from prefnav.features import FEATURE_NAMES, FeatureScaling, unit
from prefnav.fsio import append_jsonl, atomic_write_csv, read_jsonl
from prefnav.learning.users import SoftmaxUser
from prefnav.named_weights import person_weights
from prefnav.plotting import cosine_curves
from prefnav.session import PreferenceSession, RunFolderError, SessionConfig
from prefnav.store import METRICS, STUDY
from prefnav.trajectory import TrajectorySet
from prefnav.weights_file import load_weights, read_weights_json

UNITS = ("scaled", "raw")


def person_w(session: PreferenceSession, w: np.ndarray, units: str) -> np.ndarray:
    """A simulated person's w* (given in scaled or raw feature units) as the unit vector, in the study's scaled units
    and the gauge it learns in, that `SoftmaxUser` answers with."""
    if units not in UNITS:
        raise ValueError(f"units must be one of {UNITS}, got {units!r}")
    w = np.asarray(w, np.float64)
    w_scaled = unit(w) if units == "scaled" else FeatureScaling(session.scaling.scale).to_scaled(w)
    return session.person_weights(w_scaled)


def complete_rows(session: PreferenceSession, rows: list[dict[str, Any]], w_true: np.ndarray
                  ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """One metrics row per answer on disk from a metrics log: the newest row per answer count wins (after an undo or
    a resume), a count with no row (a kill between an answer and its row) is recomputed. Returns (rows, recomputed)."""
    last = {r["n_answers"]: r for r in rows}
    added = []
    for k in range(1, session.n_answered + 1):
        if k not in last:
            last[k] = metrics_row(session, w_true, k)
            added.append(last[k])
    return [last[k] for k in sorted(last) if k <= session.n_answered], added


def write_metrics(out: Path, rows: list[dict[str, Any]], label: str) -> None:
    """metrics.csv and cosine.png of a study's rows (nothing for no rows)."""

    if rows:
        atomic_write_csv(Path(out) / METRICS, rows)
        cosine_curves({label: np.array([[r["cos_mean"] for r in rows]])}, Path(out) / "cosine.png")


def metrics_row(session: PreferenceSession, w_true: np.ndarray, n: int | None = None) -> dict[str, Any]:
    """The Fig. 6 metrics after the first n answers (default: all, with this process's CPU timings; an earlier n
    is recomputed from its checkpoint and has no timings)."""
    now = n is None or n == session.n_answered
    st = session.belief if now else session.belief_after(n)
    est = session.estimate(None if now else n)
    diag = st.diagnostics
    samples, w_ref = session.reference_samples(st), session.reference_weights(w_true)  # what preferences identify
    return {
        "n_answers": est.n_answers,
        "cos_mean": metrics.cosine_of_mean(samples, w_ref),
        "mean_cos": metrics.mean_cosine(samples, w_ref),
        "expected_cosine": est.expected_cosine,
        "regret": metrics.regret(est.mean, w_ref, session.scaling.apply(session.trajset.phi)),
        "select_cpu_ms": 1e3 * session.last_select_cpu_s if now else float("nan"),
        "update_cpu_ms": 1e3 * session.last_update_cpu_s if now else float("nan"),
        "ess": diag.ess,
        "rhat": diag.rhat,
        "divergences": diag.divergences,
        "acceptance": diag.acceptance,
        "fallback": int(diag.fallback),
    }


def run_simulated(session: PreferenceSession, user: SoftmaxUser, seed: int,
                  on_answer: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Answer every remaining query with `user`; each answer's randomness is seeded by (seed, query id), so a
    resumed run gives the same answers as an uninterrupted one. Returns one metrics row per answer given here."""
    phi_scaled = session.scaling.apply(session.trajset.phi)
    rows = []
    while (q := session.ask()) is not None:
        answer = user.answer(phi_scaled[q.a] - phi_scaled[q.b], np.random.default_rng([seed, 11, q.id]))
        session.tell(q.id, answer)
        row = metrics_row(session, user.w_true)
        rows.append(row)
        if on_answer is not None:
            on_answer(row)
    return rows


METRICS_LOG = "metrics.jsonl"


def create_study(out: Path, trajset: TrajectorySet, config: SessionConfig, true_weights: str,
                 true_units: str | None = None, user: str = "sim") -> tuple[PreferenceSession, dict[str, Any]]:
    """A new study in `out` with its study.json, written with the study's first files (a kill never leaves one
    without the other). true_weights: the simulated person's w* (named_weights.person_weights; a web study records
    it only as the spec); true_units overrides the spec's own units. ValueError / RunFolderError on bad input."""
    w, units = person_weights(true_weights, trajset.feature_names, config.seed)
    units = true_units or units
    study: dict[str, Any] = {"user": user, "true_weights_spec": true_weights, "true_units": units,
                             "seed": config.seed}

    def study_json(session: PreferenceSession) -> dict[str, Any]:
        study["w_true_scaled"] = person_w(session, w, units).tolist()
        return {STUDY: study}

    return PreferenceSession.create(Path(out), trajset, config, extra_files=study_json), study


def open_study(out: Path) -> tuple[PreferenceSession, dict[str, Any]]:
    """The study in `out` and its study.json (RunFolderError when the file is missing, unreadable or does not fit)."""
    session = PreferenceSession.open(Path(out))
    try:
        study = json.loads((Path(out) / STUDY).read_text())
        w = np.asarray(study["w_true_scaled"], np.float64) if study.get("user") != "web" else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise RunFolderError(f"{out}/{STUDY} is missing or unreadable ({exc}): this folder's simulated person is "
                             "unknown; start a new study") from exc
    if w is not None and w.shape != (session.trajset.d,):
        raise RunFolderError(f"{out}/{STUDY}: w_true_scaled does not fit {session.trajset.d} features")
    return session, study


def answer_study(session: PreferenceSession, out: Path, study: dict[str, Any],
                 on_answer: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Answer the rest of a simulated study with its person, log a metrics row per answer (metrics.jsonl), then write
    metrics.csv, cosine.png and weights.json. Returns the study's metrics rows, one per answer on disk."""
    out = Path(out)
    w_true = np.asarray(study["w_true_scaled"], np.float64)
    config = session.config
    user = SoftmaxUser(w_true, beta=config.beta, delta=config.delta if config.weak else 0.0)

    def logged(row: dict[str, Any]) -> None:
        append_jsonl(out / METRICS_LOG, row)
        if on_answer is not None:
            on_answer(row)

    run_simulated(session, user, int(study.get("seed", config.seed)), logged)
    rows, added = complete_rows(session, read_jsonl(out / METRICS_LOG)[0], w_true)
    for row in added:
        append_jsonl(out / METRICS_LOG, row)
    write_metrics(out, rows, f"{config.optimizer} + {config.belief}")
    session.write_weights()
    return rows


def simulated_study(out: Path, trajset: TrajectorySet | None, config: SessionConfig | None, true_weights: str,
                    on_answer: Callable[[dict[str, Any]], None] | None = None) -> PreferenceSession:
    """A whole simulated study in `out`: resumed where it stopped when `out` holds one (trajset and config may then
    be None), else created; a complete one is left as it is."""
    if (Path(out) / "config.json").is_file():
        session, study = open_study(out)
        if study.get("true_weights_spec", true_weights) != true_weights:
            raise RunFolderError(f"{out} holds a study of w* {study.get('true_weights_spec')!r}, not {true_weights!r}")
    else:
        if trajset is None or config is None:
            raise ValueError(f"{out} holds no study: give the trajectory set and the session config")
        session, study = create_study(out, trajset, config, true_weights)
    if not (session.done and (Path(out) / "weights.json").is_file()):
        answer_study(session, out, study, on_answer)
    return session


# the studies a pipeline (the experiment) can run per seed: "default" is the study `prefnav learn --stop-at 0.95`
# runs for a person (information_rate, the person model inferred, the signs of arriving and a crash settled, at most
# `n` answers); "paper" is the paper's: mutual information, β = 1 assumed, a fixed count of `n` answers
SEED_STUDIES: dict[str, int] = {"default": 150, "paper": 40}  # kind → its default n


def seed_study_config(kind: str, seed: int, n: int | None = None) -> SessionConfig:
    """The SessionConfig of a per-seed study of this kind (SEED_STUDIES) with at most (default) or exactly
    (paper) n answers (None: the kind's default)."""
    if kind not in SEED_STUDIES:
        raise ValueError(f"unknown study {kind!r}; choose from {sorted(SEED_STUDIES)}")
    n = SEED_STUDIES[kind] if n is None else n
    if kind == "paper":
        return SessionConfig(n_queries=n, seed=seed, person_model="fixed", settle_signs=())
    return SessionConfig(n_queries=n, seed=seed, optimizer="information_rate", stop_at=0.95)


def seed_studies(out: Path, trajset: TrajectorySet, kind: str, true_weights: str, seeds: Sequence[int],
                 n: int | None = None, on_answer: Callable[[int, dict[str, Any]], None] | None = None
                 ) -> dict[int, list[float]]:
    """One simulated study per seed in out/seed_K (each resumed when cut off, left alone when done) on the same
    pool, each its own seed's answers; writes out/../learned_weights.csv (per seed: the learned w_raw, its cosine
    with w*, how the study stopped) and returns each seed's reward weights as training reads them (weights.json's
    w_raw aligned to the driving features)."""
    out = Path(out)
    weights, rows = {}, []
    for seed in seeds:
        folder = out / f"seed_{seed}"
        simulated_study(folder, trajset, seed_study_config(kind, seed, n), true_weights,
                        on_answer=None if on_answer is None else lambda row, seed=seed: on_answer(seed, row))
        w = read_weights_json(folder / "weights.json")
        weights[seed] = load_weights(folder / "weights.json", feature_names=FEATURE_NAMES).array.tolist()
        w_true = json.loads((folder / STUDY).read_text())["w_true_scaled"]
        rows.append({"seed": seed, "cosine_with_w_true": metrics.cosine(w.w_scaled, w_true),
                     "n_answers": w.n_answers, "stopped_because": w.stopped_because,
                     "expected_cosine": w.expected_cosine,
                     **{f"w_raw_{name}": v for name, v in zip(w.feature_names, w.w_raw, strict=True)}})
    atomic_write_csv(out.parent / "learned_weights.csv", rows)
    return weights
