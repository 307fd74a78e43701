"""Attention checks: every K-th query a pair the set's declared signs decide (query_planner.check_pairs), marked in
queries.jsonl, replayed, reported by the session, weights.json and the verdict."""

import json

import numpy as np
import pytest

from prefnav import query_planner as qp
from prefnav import set_meta
from prefnav.cli import main
from prefnav.commands.learn import check_every
from prefnav.generation import GenerationConfig, generate_set
from prefnav.querying import acquisition
from prefnav.session import PreferenceSession, RunFolderError, SessionConfig
from prefnav.study_log import Query
from prefnav.weights_file import WeightsFileError, parse_weights_json, read_weights_json

FAST = dict(n_samples=150, belief="reference", ref_proposals=20_000)
W_SIGNED = np.ones(6)  # a reward with every declared sign (+1 on each feature): it agrees with every check pair


@pytest.fixture(scope="module")
def pool():
    return generate_set(GenerationConfig(n=14, protocol="designed", town={"max_steps": 150}), seed=3)


def _signs(ts):
    return list(set_meta.implied_signs(ts.meta, ts.feature_names).values())


def _answer_all(s, ts, w, flip=False):
    while (q := s.ask()) is not None:
        a = 1 if ts.phi[q.a] @ w >= ts.phi[q.b] @ w else -1
        s.tell(q.id, -a if flip else a)


def _records(run_dir):
    return [json.loads(line) for line in (run_dir / "queries.jsonl").read_text().splitlines()]


def test_check_pairs_of_a_designed_pool_are_dominance_pairs_within_a_group(pool):
    signs = np.array(_signs(pool), float)
    checks = qp.check_pairs(pool.phi, signs, pool.meta)
    assert checks  # the route variants give some
    groups = pool.meta["group"]
    for (i, j), better in checks.items():
        assert i < j and groups[i] == groups[j] >= 0 and better in (i, j)
        worse = j if better == i else i
        d = (pool.phi[better] - pool.phi[worse]) * signs
        assert np.all(d >= -1e-6) and np.any(d > 1e-6)
    # every dominance pair of a group is one
    for i in range(pool.n):
        for j in range(i + 1, pool.n):
            d = (pool.phi[i] - pool.phi[j]) * signs
            dominated = groups[i] == groups[j] >= 0 and (np.all(d >= 0) or np.all(d <= 0)) and np.any(d != 0)
            assert ((i, j) in checks) == bool(dominated)


def test_check_pairs_need_one_group_one_place_and_equal_unsigned_features():
    phi = np.array([[1.0, 0.0, 5.0], [0.0, 0.0, 5.0], [0.0, 0.0, 4.0], [0.0, -3.0, 5.0]])
    meta = {"group": [0, 0, 0, -1]}
    # feature 2 has no declared sign: drives 0 and 2 differ there, so no w-free answer
    assert qp.check_pairs(phi, [1, 1, 0], meta) == {(0, 1): 0}
    assert qp.check_pairs(phi, [1, 1, 1], meta) == {(0, 1): 0, (0, 2): 0, (1, 2): 1}
    # a group number repeated by a later pool with another start is not one group
    moved = {"group": [0, 0, 0, -1], "start_xy": [[0, 0], [0, 0], [9, 9], [0, 0]]}
    assert qp.check_pairs(phi, [1, 1, 1], moved) == {(0, 1): 0}
    assert qp.check_pairs(phi, [1, 1, 1], {}) == {}  # no groups, no checks


def test_plan_round_puts_a_check_pair_in_every_kth_slot(pool):
    ts = pool
    checks = qp.check_pairs(ts.phi, _signs(ts), ts.meta)
    pairs = acquisition.all_pairs(ts.n)
    rng = np.random.default_rng(0)
    w = rng.normal(size=(50, 6))
    cands = acquisition.Candidates(w, ts.phi, pairs, acquisition.pair_differences(ts.phi, pairs), 1.0, 0.0,
                                   np.ones(len(pairs)), None)
    settings = qp.PlannerSettings(seed=1, batch_size=4, check_every=2)
    r = qp.plan_round(cands, "random", settings, {}, [], [], 4, checks)
    assert [q.id for q in r.queries] == [0, 1, 2, 3] and r.checks == {1, 3}
    for q in r.queries:
        assert ((min(q.a, q.b), max(q.a, q.b)) in checks) or q.id not in r.checks
    assert len({(min(q.a, q.b), max(q.a, q.b)) for q in r.queries}) == 4  # no pair twice
    assert qp.plan_round(cands, "random", settings, {}, [], [], 4, checks) == r  # seeded
    off = qp.PlannerSettings(seed=1, batch_size=4)
    assert qp.plan_round(cands, "random", off, {}, [], [], 4, checks).checks == frozenset()
    assert qp.new_round(cands, "random", off, {}, [], [], 4) == qp.plan_round(cands, "random", off, {}, [], [], 4,
                                                                              checks).queries
    with pytest.raises(ValueError, match="check_every"):
        qp.PlannerSettings(seed=0, check_every=-1)


def test_every_kth_query_is_a_check_while_one_remains_and_replay_keeps_the_marks(tmp_path, pool):
    n_checks = len(qp.check_pairs(pool.phi, _signs(pool), pool.meta))
    s = PreferenceSession.create(tmp_path / "r", pool, SessionConfig(n_queries=2 * n_checks + 4, check_every=2,
                                                                     **FAST))
    _answer_all(s, pool, W_SIGNED)
    recs = _records(tmp_path / "r")
    marked = [r["id"] for r in recs if r.get("check")]
    assert marked == [2 * k + 1 for k in range(n_checks)]  # every 2nd query until the check pairs ran out
    assert all(r["check"] is True for r in recs if "check" in r)
    checked = {(min(r["a"], r["b"]), max(r["a"], r["b"])) for r in recs if r.get("check")}
    assert len(checked) == n_checks  # each check pair once
    c = s.attention_checks()
    assert list(c.asked) == marked == list(c.answered) == list(c.passed) and c.failed == ()
    s.close()
    again = PreferenceSession.open(tmp_path / "r")
    assert again.attention_checks() == c
    again.close()


def test_an_oracle_passes_every_check_and_a_contrary_person_fails_them_and_is_warned_about(tmp_path, pool):
    good = PreferenceSession.in_memory(pool, SessionConfig(n_queries=12, check_every=3, **FAST))
    _answer_all(good, pool, W_SIGNED)
    w = good.weights_json()
    assert w["attention_checks"]["passed"] == [2, 5, 8, 11] and w["attention_checks"]["failed"] == []
    assert any(line.startswith("Attention checks") and "4 passed, 0 failed" in line for line in w["verdict"]["lines"])
    assert not any("attention checks" in x for x in w["verdict"]["warnings"])

    bad = PreferenceSession.in_memory(pool, SessionConfig(n_queries=12, check_every=3, **FAST))
    _answer_all(bad, pool, W_SIGNED, flip=True)
    c = bad.attention_checks()
    assert c.failed == (2, 5, 8, 11) and c.passed == ()
    w = bad.weights_json()
    warning = [x for x in w["verdict"]["warnings"] if "attention checks" in x]
    assert len(warning) == 1 and "worse drive in 4 of 4 attention checks" in warning[0]
    assert "over arriving in query 2" in warning[0] and "careless" in warning[0]
    assert not w["verdict"]["trustworthy"]
    path = bad.write_weights(tmp_path / "weights.json")
    assert read_weights_json(path).attention_checks["failed"] == [2, 5, 8, 11]


def test_checks_off_write_nothing_new(tmp_path, pool):
    s = PreferenceSession.create(tmp_path / "r", pool, SessionConfig(n_queries=6, **FAST))
    _answer_all(s, pool, W_SIGNED)
    assert not any("check" in r for r in _records(tmp_path / "r"))
    assert set(_records(tmp_path / "r")[0]) == {"id", "a", "b", "round", "time"}
    w = s.weights_json()
    assert w["attention_checks"] is None
    assert not any(line.startswith("Attention checks") for line in w["verdict"]["lines"])
    assert s.attention_checks() == qp.AttentionChecks((), (), (), ())
    with pytest.raises(ValueError, match="check_every"):
        SessionConfig(check_every=-1)


@pytest.mark.parametrize("tamper", ["non_check_pair", "false"])
def test_a_forged_check_mark_is_refused(tmp_path, pool, tamper):
    s = PreferenceSession.create(tmp_path / "r", pool, SessionConfig(n_queries=4, check_every=3, **FAST))
    _answer_all(s, pool, W_SIGNED)
    s.close()
    path = tmp_path / "r" / "queries.jsonl"
    recs = _records(tmp_path / "r")
    checks = qp.check_pairs(pool.phi, _signs(pool), pool.meta)
    k = next(r["id"] for r in recs if (min(r["a"], r["b"]), max(r["a"], r["b"])) not in checks)
    if tamper == "false":
        recs[0]["check"] = False
        match = "check is written only as true"
    else:
        recs[k]["check"] = True
        match = "marked as an attention check"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    with pytest.raises(RunFolderError, match=match):
        PreferenceSession.open(tmp_path / "r")


def test_weights_file_reads_attention_checks_absent_null_or_whole():
    base = {"feature_names": ["a"], "w_scaled": [1.0], "w_scaled_std": [0.0], "w_raw": [1.0], "scale": [1.0],
            "n_answers": 1, "complete": True, "belief": "nuts", "optimizer": "random", "beta": 1.0,
            "diagnostics": {"method": "nuts", "ess": 1.0, "rhat": 1.0, "acceptance": 1.0, "divergences": 0,
                            "grad_evals": 0, "fallback": False}, "note": ""}
    assert parse_weights_json(base).attention_checks is None  # version 0, absent
    assert parse_weights_json({**base, "attention_checks": None}).attention_checks is None
    ok = {"every": 10, "asked": [9, 19], "answered": [9, 19], "passed": [9], "failed": [19],
          "failures": ["crashing over arriving in query 19"]}
    assert parse_weights_json({**base, "attention_checks": ok}).attention_checks == ok
    for bad in ({**ok, "failed": [29]}, {**ok, "failures": []}, {**ok, "every": 0}, [1]):
        with pytest.raises(WeightsFileError, match="attention_checks"):
            parse_weights_json({**base, "attention_checks": bad})


def test_learn_check_every_and_its_default(tmp_path, capsys, pool):
    assert check_every(None, "web") == 10 and check_every(None, "sim") == 0 and check_every(0, "web") == 0
    pool.save(tmp_path / "set.npz")
    out = tmp_path / "run"
    assert main(["learn", "--trajectories", str(tmp_path / "set.npz"), "--out", str(out), "--queries", "6",
                 "--samples", "150", "--belief", "reference", "--check-every", "3", "--true-weights", "navigator"]) == 0
    assert json.loads((out / "config.json").read_text())["session"]["check_every"] == 3
    assert [r["id"] for r in _records(out) if r.get("check")] == [2, 5]
    assert "Attention checks (one query in 3" in capsys.readouterr().err
    assert main(["learn", "--resume", "--out", str(out), "--check-every", "4"]) == 2
    assert "--check-every 4 (the study has 3)" in capsys.readouterr().err


def test_a_query_tuple_is_unchanged():
    assert Query(0, 1, 2) == (0, 1, 2)  # marks live in the log, not in the query
