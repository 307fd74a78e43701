import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import AnswerError, PreferenceSession, RunFolderError, SessionConfig
from prefnav.simulated_person import run_simulated
from prefnav.trajectory import TrajectorySet, synthetic_set

FAST = dict(n_samples=200, scale_features=False)


@pytest.fixture
def trajset():
    return synthetic_set(12, 6, np.random.default_rng(0))


def _files(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_ask_is_stable_until_answered(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=3, **FAST))
    q = s.ask()
    assert s.ask() == q and q.a != q.b
    s.tell(q.id, 1)
    q2 = s.ask()
    assert q2.id != q.id and {q2.a, q2.b} != {q.a, q.b}
    assert s.n_answered == 1 and not s.done


def test_resume_gives_identical_study(tmp_path, trajset):
    user = SoftmaxUser(unit(np.arange(1.0, 7.0)))
    full = PreferenceSession.create(tmp_path / "full", trajset, SessionConfig(n_queries=8, **FAST))
    run_simulated(full, user, seed=3)
    part = PreferenceSession.create(tmp_path / "part", trajset, SessionConfig(n_queries=8, **FAST))
    phi = part.scaling.apply(trajset.phi)
    for _ in range(5):
        q = part.ask()
        part.tell(q.id, user.answer(phi[q.a] - phi[q.b], np.random.default_rng([3, 11, q.id])))
    pending = part.ask()
    again = PreferenceSession.open(tmp_path / "part")
    assert again.ask() == pending and again.n_answered == 5
    np.testing.assert_array_equal(again.belief.samples, part.belief.samples)
    run_simulated(again, user, seed=3)
    assert again.answers == full.answers
    np.testing.assert_allclose(again.estimate().mean, full.estimate().mean)


def test_resume_without_checkpoints_recomputes_same_belief(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=4, **FAST))
    run_simulated(s, SoftmaxUser(np.ones(6)), seed=0)
    for p in (tmp_path / "r" / "checkpoints").iterdir():
        p.unlink()
    again = PreferenceSession.open(tmp_path / "r")
    np.testing.assert_array_equal(again.belief.samples, s.belief.samples)


def test_undo_appends_and_restores(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=4, **FAST))
    q0 = s.ask()
    s.tell(q0.id, 1)
    before = s.belief.samples.copy()
    q1 = s.ask()
    s.tell(q1.id, -1)
    assert s.undo() == q1 and s.n_answered == 1 and s.ask() == q1
    np.testing.assert_array_equal(s.belief.samples, before)
    lines = (tmp_path / "r" / "answers.jsonl").read_text().splitlines()
    assert [json.loads(x)["type"] for x in lines] == ["answer", "answer", "undo"]
    s.tell(q1.id, 1)
    again = PreferenceSession.open(tmp_path / "r")
    assert [a for _, a in again.answers] == [1, 1]
    with pytest.raises(AnswerError, match="no answer"):
        PreferenceSession.create(tmp_path / "r2", s.trajset, SessionConfig(n_queries=2, **FAST)).undo()


def test_bad_answers_change_nothing(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=3, **FAST))
    q = s.ask()
    snapshot = _files(tmp_path / "r")
    for qid, ans, msg in ((q.id + 5, 1, "not asked"), (q.id, 0, "must be one of"), (q.id, 2, "must be one of"),
                          (q.id, True, "must be one of"), ("0", 1, "integer"), (q.id, 1.5, "must be one of")):
        with pytest.raises(AnswerError, match=msg):
            s.tell(qid, ans)
    assert _files(tmp_path / "r") == snapshot
    s.tell(q.id, -1)
    snapshot = _files(tmp_path / "r")
    with pytest.raises(AnswerError, match="already answered"):
        s.tell(q.id, 1)
    assert _files(tmp_path / "r") == snapshot


def test_weak_answers(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=2, weak=True, **FAST))
    q = s.ask()
    s.tell(q.id, 0)
    assert s.answers[0][1] == 0 and s.belief.n_data == 1


def test_create_refuses_existing_and_open_refuses_bad_folders(tmp_path, trajset):
    PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=2, **FAST))
    with pytest.raises(RunFolderError, match="already holds"):
        PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=2, **FAST))
    with pytest.raises(RunFolderError, match="not a prefnav run folder"):
        PreferenceSession.open(tmp_path / "nothing")
    # a trajectory set swapped on disk
    other = synthetic_set(12, 6, np.random.default_rng(9))
    other.save(tmp_path / "r" / "trajectories.npz")
    with pytest.raises(RunFolderError, match="does not match"):
        PreferenceSession.open(tmp_path / "r")


def test_corrupt_logs_are_refused_untouched(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=3, **FAST))
    q = s.ask()
    s.tell(q.id, 1)
    ans = tmp_path / "r" / "answers.jsonl"
    ans.write_text("garbage\n" + ans.read_text())
    snapshot = _files(tmp_path / "r")
    with pytest.raises(RunFolderError, match="corrupt line 1"):
        PreferenceSession.open(tmp_path / "r")
    assert _files(tmp_path / "r") == snapshot
    ans.write_text(json.dumps({"type": "answer", "seq": 0, "query_id": 99, "answer": 1}) + "\n")
    with pytest.raises(RunFolderError, match="never asked"):
        PreferenceSession.open(tmp_path / "r")
    (tmp_path / "r" / "config.json").write_text("{not json")
    with pytest.raises(RunFolderError, match="corrupt"):
        PreferenceSession.open(tmp_path / "r")


def test_torn_final_answer_line_is_dropped(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=3, **FAST))
    q = s.ask()
    s.tell(q.id, 1)
    with open(tmp_path / "r" / "answers.jsonl", "ab") as f:
        f.write(b'{"type": "answer", "se')
    again = PreferenceSession.open(tmp_path / "r")
    assert again.n_answered == 1
    q2 = again.ask()
    again.tell(q2.id, -1)
    assert PreferenceSession.open(tmp_path / "r").n_answered == 2


def test_nan_features_refused_before_any_write(tmp_path):
    phi = np.random.default_rng(0).standard_normal((5, 6))
    phi[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        PreferenceSession.create(tmp_path / "r", TrajectorySet(phi=phi), SessionConfig())
    assert not (tmp_path / "r").exists()


def test_config_rejects_unknown_keys_and_values():
    with pytest.raises(ValueError, match="unknown session config keys"):
        SessionConfig.from_dict({"n_queries": 3, "colour": "red"})
    with pytest.raises(ValueError, match="unknown optimizer"):
        SessionConfig(optimizer="bald")
    with pytest.raises(ValueError, match="batch"):
        SessionConfig(batch_size=0)
    with pytest.raises(ValueError, match="ref_proposals must be >= 1"):
        SessionConfig(belief="reference", ref_proposals=0)


def test_the_reference_beliefs_proposals_are_the_configs_and_an_older_config_has_the_default():
    assert SessionConfig(belief="reference", ref_proposals=5_000).belief_config().ref_proposals == 5_000
    older = SessionConfig.from_dict({k: v for k, v in SessionConfig().to_dict().items() if k != "ref_proposals"})
    assert older.ref_proposals == 200_000 == older.belief_config().ref_proposals


@pytest.mark.parametrize("optimizer,batch_method", [("volume_removal", "greedy"), ("thompson", "greedy"),
                                                    ("mutual_information", "medoids"), ("random", "greedy")])
def test_every_optimizer_runs_batches(tmp_path, trajset, optimizer, batch_method):
    cfg = SessionConfig(n_queries=5, optimizer=optimizer, batch_size=3, batch_method=batch_method, **FAST)
    s = PreferenceSession.create(tmp_path / "r", trajset, cfg)
    first = s.ask()
    assert len(s.pending()) == 3
    run_simulated(s, SoftmaxUser(np.ones(6)), seed=1)
    assert s.done and s.n_answered == 5 and first in [q for q, _ in s.answers]
    pairs = [frozenset((q.a, q.b)) for q, _ in s.answers]
    assert len(set(pairs)) == len(pairs)  # no repeated question
    w = s.weights_json()
    assert len(w["w_raw"]) == 6 and w["complete"]


def test_thompson_keeps_the_appearance_bound(tmp_path):
    """Thompson chooses from the same available pairs as every optimizer: with max_appearances 1 on six drives,
    three queries show each drive once."""
    ts = synthetic_set(6, 6, np.random.default_rng(3))
    cfg = SessionConfig(n_queries=3, optimizer="thompson", max_appearances=1, **FAST)
    s = PreferenceSession.create(tmp_path / "r", ts, cfg)
    run_simulated(s, SoftmaxUser(np.ones(6)), seed=2)
    shown = sorted(i for q, _ in s.answers for i in (q.a, q.b))
    assert shown == list(range(6))


def test_thompson_asks_again_once_every_pair_was_asked(tmp_path):
    ts = synthetic_set(4, 6, np.random.default_rng(3))  # 6 pairs, 8 queries
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=8, optimizer="thompson", **FAST))
    run_simulated(s, SoftmaxUser(np.ones(6)), seed=2)
    pairs = [frozenset((q.a, q.b)) for q, _ in s.answers]
    assert s.done and len(pairs) == 8 and len(set(pairs[:6])) == 6


def test_no_pair_is_asked_twice_in_either_order(tmp_path):
    ts = synthetic_set(6, 6, np.random.default_rng(3))  # 15 pairs, all of them asked
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=15, optimizer="random", **FAST))
    run_simulated(s, SoftmaxUser(np.ones(6)), seed=2)
    pairs = [frozenset((q.a, q.b)) for q, _ in s.answers]
    assert len(set(pairs)) == 15
    assert any(q.a > q.b for q, _ in s.answers)  # some are shown in reverse order


@pytest.mark.slow  # ≈ 14 s (three processes); the default run SIGKILLs a serving study in test_serve, and the slow
# faults suite kills `learn` at 50 moments
def test_kill_and_resume(tmp_path):
    """SIGKILL a `prefnav learn` mid-study; --resume keeps every answer and ends as an uninterrupted run."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    base = [sys.executable, "-m", "prefnav.cli", "learn", "--synthetic", "20", "--queries", "16", "--samples", "200",
            "--seed", "4", "--true-weights", "random"]
    subprocess.run(base + ["--out", str(tmp_path / "full")], check=True, env=env, capture_output=True, timeout=300)
    out = tmp_path / "killed"
    proc = subprocess.Popen(base + ["--out", str(out)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ans = out / "answers.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline:
        if ans.exists() and len(ans.read_bytes().splitlines()) >= 6:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept = ans.read_bytes()
    n_kept = len(kept.splitlines())
    assert 6 <= n_kept < 16, "the study should have been killed midway"
    subprocess.run(base + ["--out", str(out), "--resume"], check=True, env=env, capture_output=True, timeout=300)
    final = ans.read_bytes()
    acknowledged = kept[: kept.rfind(b"\n") + 1]  # every complete line (a torn last one was never acknowledged)
    assert acknowledged.count(b"\n") >= 6 and final.startswith(acknowledged)  # nothing rewritten, only appended
    full = [json.loads(x) for x in (tmp_path / "full" / "answers.jsonl").read_text().splitlines()]
    got = [json.loads(x) for x in final.decode().splitlines()]
    assert [(r["a"], r["b"], r["answer"]) for r in got] == [(r["a"], r["b"], r["answer"]) for r in full]
    w_full = json.loads((tmp_path / "full" / "weights.json").read_text())["w_scaled"]
    w_res = json.loads((out / "weights.json").read_text())["w_scaled"]
    np.testing.assert_allclose(w_res, w_full, atol=1e-6)


# ------------------------------------------------------------------- the person model: fixed (the paper's) or inferred


def test_the_fixed_person_model_is_unchanged(tmp_path):
    """A fixed-model study gives the answers and estimate it gave before the inferred model existed (the expectation
    was computed with that code on this kind of machine), and its checkpoints hold no β or lapse arrays."""
    ts = synthetic_set(30, 4, np.random.default_rng(0))
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=8, n_samples=300, seed=0,
                                                                   person_model="fixed"))
    w = np.random.default_rng(100).standard_normal(ts.d)
    run_simulated(s, SoftmaxUser(s.person_weights(unit(w))), seed=0)
    assert [(q.a, q.b, a) for q, a in s.answers] == [(12, 3, -1), (22, 17, 1), (11, 24, 1), (12, 17, 1), (29, 3, 1),
                                                     (13, 15, -1), (22, 18, 1), (18, 13, -1)]
    est = s.estimate()
    np.testing.assert_allclose(est.mean, [-0.368106179106, 0.644033563797, 0.290277053427, 0.604531092551], atol=1e-9)
    assert est.expected_cosine == pytest.approx(0.761041821394, abs=1e-9) and est.person is None
    assert s.belief.betas is None and s.belief.lapses is None
    with np.load(tmp_path / "r" / "checkpoints" / "belief-00008.npz") as z:
        assert "betas" not in z.files and "lapses" not in z.files
    rec = s.weights_json()
    assert rec["person_model"] == "fixed" and rec["beta"] == 1.0
    assert rec["beta_90"] is None and rec["lapse"] is None and rec["lapse_90"] is None
    assert not any(ln.startswith(("Answers were", "How consistent the answers are")) for ln in rec["verdict"]["lines"])
    s.close()


def test_an_inferred_person_model_study_checkpoints_and_reports_beta_and_lapses(tmp_path):
    from prefnav.weights_file import read_weights_json

    ts = synthetic_set(20, 4, np.random.default_rng(1))
    cfg = SessionConfig(n_queries=6, n_samples=400, seed=3, person_model="inferred")
    s = PreferenceSession.create(tmp_path / "r", ts, cfg)
    assert s.belief.betas.shape == (400,) and s.belief.z.shape[1] == s.d_learned + 2  # the prior
    run_simulated(s, SoftmaxUser(s.person_weights(unit(np.array([1.0, -0.5, 0.3, 0.2]))), beta=3.0), seed=1)
    st = s.belief
    assert st.betas.shape == st.lapses.shape == (400,) and np.all(st.betas > 0)
    assert np.all((st.lapses > 0) & (st.lapses < 1))
    est = s.estimate()
    assert est.person.beta == pytest.approx(st.betas.mean())
    assert est.person.beta_90[0] < est.person.beta < est.person.beta_90[1]
    with np.load(tmp_path / "r" / "checkpoints" / "belief-00006.npz") as z:
        np.testing.assert_array_equal(z["betas"], st.betas)
        np.testing.assert_array_equal(z["lapses"], st.lapses)
    path = s.write_weights()
    rec = read_weights_json(path)
    assert rec.person_model == "inferred" and rec.beta == pytest.approx(est.person.beta)
    assert rec.beta_90 == pytest.approx(est.person.beta_90) and rec.lapse == pytest.approx(est.person.lapse)
    assert any(ln.startswith(("Answers were", "How consistent the answers are")) and "β ≈" in ln
               for ln in rec.verdict.lines)
    s.close()
    again = PreferenceSession.open(tmp_path / "r")  # restored from the checkpoint
    np.testing.assert_array_equal(again.belief.betas, st.betas)
    np.testing.assert_array_equal(again.belief.samples, st.samples)
    again.close()
    for p in (tmp_path / "r" / "checkpoints").iterdir():
        p.unlink()
    recomputed = PreferenceSession.open(tmp_path / "r")  # recomputed from the logs: the same belief
    np.testing.assert_array_equal(recomputed.belief.lapses, st.lapses)
    np.testing.assert_array_equal(recomputed.belief.samples, st.samples)
    recomputed.close()


def test_person_model_config(tmp_path):
    with pytest.raises(ValueError, match="unknown person model"):
        SessionConfig(person_model="guess")
    with pytest.raises(ValueError, match="metropolis"):
        SessionConfig(belief="metropolis", person_model="inferred")
    assert SessionConfig().person_model == "inferred"  # the default: the study models the person
    ts = synthetic_set(8, 6, np.random.default_rng(0))
    PreferenceSession.create(tmp_path / "old", ts, SessionConfig(n_queries=4, n_samples=100, person_model="fixed",
                                                                 settle_signs=())).close()
    cfg = json.loads((tmp_path / "old" / "config.json").read_text())
    for key in ("person_model", "check_every", "settle_signs"):  # a config.json from before these keys
        del cfg["session"][key]
    (tmp_path / "old" / "config.json").write_text(json.dumps(cfg))
    old = PreferenceSession.open(tmp_path / "old")
    assert (old.config.person_model, old.config.check_every, old.config.settle_signs) == ("fixed", 0, ())
    old.close()
    assert SessionConfig(person_model="inferred").belief_config().inferred
