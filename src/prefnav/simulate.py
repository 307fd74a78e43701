"""Drive a PreferenceSession with a simulated SoftmaxUser, recording Fig. 6 metrics after every answer.

This is a driver (it owns the loop); progress display and files stay with its caller via `on_answer`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from prefnav import metrics
from prefnav.features import FeatureScaling, unit
from prefnav.fsio import atomic_write_csv
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession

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
    from prefnav.plotting import cosine_curves
    from prefnav.store import METRICS

    if rows:
        atomic_write_csv(Path(out) / METRICS, rows)
        cosine_curves({label: np.array([[r["cos_mean"] for r in rows]])}, Path(out) / "cosine.png")


def metrics_row(session: PreferenceSession, w_true: np.ndarray, n: int | None = None) -> dict[str, Any]:
    """The Fig. 6 metrics after the first n answers (default: all, with this process's CPU timings; an earlier n
    is recomputed from its checkpoint and has no timings)."""
    now = n is None or n == session.n_answered
    st = session.belief if now else session._belief_for(n)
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
