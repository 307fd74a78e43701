"""simulate: the simulated person's w*, and a metrics log made whole (one row per answer on disk)."""

import csv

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


def test_teachers_answer_as_defined():
    """The B-Pref teachers (prefnav.teachers): the oracle always picks the better drive, noisy_B follows σ(B u),
    mistake flips a tenth, skip and equal act below their threshold, and each is given in the model's terms."""
    from prefnav.teachers import SUITE, Teacher, teacher

    rng = np.random.default_rng(0)
    assert all(SUITE["oracle"].answer(u, rng) == (1 if u > 0 else -1) for u in (-2.0, -0.01, 0.01, 3.0))
    ys = np.array([teacher("noisy_0.3").answer(1.0, np.random.default_rng([0, 11, k])) for k in range(4000)])
    assert np.mean(ys == 1) == pytest.approx(1 / (1 + np.exp(-0.3)), abs=0.03)
    flips = np.array([SUITE["mistake"].answer(1.0, np.random.default_rng([1, 11, k])) for k in range(4000)])
    assert np.mean(flips == -1) == pytest.approx(0.1, abs=0.02)
    assert SUITE["skip"].answer(0.1, rng) is None and SUITE["skip"].answer(1.0, rng) == 1
    assert SUITE["equal"].answer(0.1, rng, weak=True) == 0 and SUITE["equal"].answer(-1.0, rng, weak=True) == -1
    assert {SUITE["equal"].answer(0.1, np.random.default_rng(k)) for k in range(20)} == {1, -1}  # strict: a coin
    assert (SUITE["mistake"].model_beta, SUITE["mistake"].model_lapse) == (np.inf, pytest.approx(0.2))
    assert SUITE["noisy_4"].model_beta == 4 and SUITE["myopic"].model_beta is None
    with pytest.raises(ValueError, match="unknown teacher"):
        teacher("sleepy")
    with pytest.raises(ValueError):
        Teacher("bad", gamma=0.0)


def test_myopic_teacher_discounts_from_the_end_and_skips_reach_the_session():
    from prefnav.teachers import SUITE, Teacher, run_teacher
    from prefnav.trajectory import TrajectorySet

    step = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 2.0]])  # drive 0: steps 0-1, drive 1: steps 2-3
    ts = TrajectorySet(phi=np.array([[1.0, 0.0], [0.0, 3.0]]), step_phi=step, offsets=np.array([0, 2, 4]),
                       feature_names=("a", "b"))
    w, scale = np.array([1.0, 1.0]), np.ones(2)
    np.testing.assert_allclose(Teacher("m", gamma=0.5).returns(ts, scale, w), [0.5, 2.5])
    np.testing.assert_allclose(SUITE["oracle"].returns(ts, scale, w), [1.0, 3.0])
    s = PreferenceSession.in_memory(synthetic_set(8, 3, np.random.default_rng(2)),
                                    SessionConfig(n_queries=3, n_samples=200))
    skipped = run_teacher(s, Teacher("always-skips", skip_below=1e9), unit(np.ones(3)), 0)
    assert s.n_answered == 0 and skipped == s.n_skipped > 0


def test_seed_studies_run_one_study_per_seed_and_resume(tmp_path):
    from prefnav.simulated_person import seed_studies, seed_study_config

    paper, default = seed_study_config("paper", 3), seed_study_config("default", 3, 20)
    assert (paper.n_queries, paper.stop_at, paper.person_model, paper.settle_signs) == (40, None, "fixed", ())
    assert (default.n_queries, default.stop_at, default.optimizer, default.person_model,
            default.settle_signs) == (20, 0.95, "information_rate", "inferred", None)
    with pytest.raises(ValueError, match="unknown study"):
        seed_study_config("mine", 0)
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    seen = []
    w = seed_studies(tmp_path / "preference", ts, "paper", "navigator", [0, 1], 3,
                     on_answer=lambda seed, row: seen.append((seed, row["n_answers"])))
    assert seen == [(0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3)] and sorted(w) == [0, 1] and w[0] != w[1]
    rows = list(csv.DictReader(open(tmp_path / "learned_weights.csv")))
    assert [(r["seed"], r["n_answers"], r["stopped_because"]) for r in rows] == [("0", "3", "fixed_count"),
                                                                                ("1", "3", "fixed_count")]
    again = seed_studies(tmp_path / "preference", ts, "paper", "navigator", [0, 1], 3,
                         on_answer=lambda seed, row: seen.append(seed))
    assert again == w and len(seen) == 6  # done studies are left as they are
