"""simulate: the simulated person's w*, and a metrics log made whole (one row per answer on disk)."""

import numpy as np
import pytest

from prefnav.features import FeatureScaling, unit
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.simulated_person import complete_rows, metrics_row, person_w
from prefnav.trajectory import synthetic_set


@pytest.fixture
def session():
    return PreferenceSession.in_memory(synthetic_set(10, 6, np.random.default_rng(0)),
                                       SessionConfig(n_queries=4, n_samples=200))


def test_person_w_in_scaled_and_raw_units(session):
    w = np.array([1.0, 2.0, 0.5, 0.1, 3.0, 0.2])
    np.testing.assert_allclose(person_w(session, w, "scaled"), session.person_weights(unit(w)))
    raw = person_w(session, w, "raw")
    np.testing.assert_allclose(raw, session.person_weights(FeatureScaling(session.scaling.scale).to_scaled(w)))
    with pytest.raises(ValueError, match="units"):
        person_w(session, w, "metres")


def test_complete_rows_keeps_the_newest_row_per_count_and_recomputes_a_missing_one(session):
    w = unit(np.ones(6))
    for _ in range(3):
        q = session.ask()
        session.tell(q.id, 1)
    r1, r3 = metrics_row(session, w, 1), metrics_row(session, w, 3)
    stale = {**r1, "cos_mean": -9.0}
    rows, added = complete_rows(session, [stale, r1, r3, {**r3, "n_answers": 4}], w)  # 2 missing, 4 undone
    assert [r["n_answers"] for r in rows] == [1, 2, 3] and rows[0]["cos_mean"] == r1["cos_mean"]
    assert [r["n_answers"] for r in added] == [2] and added[0] is rows[1]
