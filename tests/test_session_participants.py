"""A study of several people: each participant's own pending queries, answers and undo, the records that name them,
the replay that checks them, the pooled belief without someone, weights.json's participants and the export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from prefnav import participants
from prefnav.export_file import read_export, rebuild_study, study_rows, write_export
from prefnav.features import unit
from prefnav.generation import GenerationConfig, generate_set
from prefnav.learning.users import SoftmaxUser
from prefnav.session import AnswerError, PreferenceSession, RunFolderError, SessionConfig
from prefnav.trajectory import synthetic_set
from prefnav.weights_file import parse_weights_json

NAMES = ("ana", "ben", "cy")


def _config(**kw):
    # the reference belief (importance sampling): the P-person NUTS path is learning/test_people's; this is the
    # session's plumbing, which every belief shares
    return SessionConfig(**{"n_queries": 12, "n_samples": 200, "seed": 5, "person_model": "inferred",
                            "settle_signs": (), "belief": "reference", "ref_proposals": 20_000, **kw})


def _answer_round(s, user, phi, rng, names=NAMES):
    for name in names:
        q = s.ask(name)
        s.tell(q.id, user.answer(phi[q.a] - phi[q.b], rng), seconds=1.5, participant=name)


@pytest.fixture
def study(tmp_path):
    run = tmp_path / "run"
    ts = synthetic_set(14, 6, np.random.default_rng(2))
    s = PreferenceSession.create(run, ts, _config())
    participants.invite(run, NAMES)
    user = SoftmaxUser(unit(np.arange(1.0, 7.0)))
    yield s, run, user, s.scaling.apply(ts.phi), np.random.default_rng(4)
    s.close()


def _records(run, name="answers.jsonl"):
    return [json.loads(line) for line in (run / name).read_text().splitlines()]


def test_each_participant_has_their_own_pending_query_and_no_pair_is_pending_twice(study):
    s, run, *_ = study
    qs = {n: s.ask(n) for n in NAMES}
    assert len({q.id for q in qs.values()}) == 3
    assert len({(min(q.a, q.b), max(q.a, q.b)) for q in qs.values()}) == 3
    assert all(s.ask(n) == qs[n] for n in NAMES)  # the same until answered
    assert {r["id"]: r["participant"] for r in _records(run, "queries.jsonl")} == {q.id: n for n, q in qs.items()}


def test_an_answer_to_someone_elses_query_is_refused_and_nothing_is_written(study):
    s, run, *_ = study
    q = s.ask("ana")
    s.ask("ben")
    with pytest.raises(AnswerError, match="asked to ana"):
        s.tell(q.id, 1, participant="ben")
    with pytest.raises(AnswerError, match="asked to ana"):
        s.skip(q.id, participant="ben")
    assert not (run / "answers.jsonl").exists() or _records(run) == []


def test_records_name_the_participant_and_the_belief_has_each_persons_beta(study):
    s, run, user, phi, rng = study
    for _ in range(2):
        _answer_round(s, user, phi, rng)
    recs = _records(run)
    assert [r["participant"] for r in recs] == list(NAMES) * 2
    assert s.people == NAMES and s.belief.betas.shape == (200, 3) and s.belief.lapses.shape == (200, 3)
    assert s.estimate().person is None  # each person has their own β: no single one


def test_undo_takes_back_the_participants_own_last_answer(study):
    s, run, user, phi, rng = study
    _answer_round(s, user, phi, rng)
    ana_q = [r for r in _records(run) if r["participant"] == "ana"][-1]["query_id"]
    back = s.undo("ana")  # ben and cy answered after ana
    assert back.id == ana_q and s.ask("ana").id == ana_q and s.n_answered == 2
    assert _records(run)[-1] == {**_records(run)[-1], "type": "undo", "participant": "ana", "query_id": ana_q}
    with pytest.raises(AnswerError, match="no answer to undo"):
        s.undo("dee")
    s.close()
    s2 = PreferenceSession.open(run)  # the replay agrees, and the belief is the one after ben's and cy's answers
    assert s2.n_answered == 2 and s2.people == ("ben", "cy") and s2.ask("ana").id == ana_q
    np.testing.assert_allclose(s2.estimate().mean, s.estimate().mean, atol=1e-6)
    s2.close()


def test_a_reopened_study_gives_everyone_the_same_pending_query_and_estimate(study):
    s, run, user, phi, rng = study
    _answer_round(s, user, phi, rng)
    pending = {n: s.ask(n) for n in NAMES}
    mean = s.estimate().mean
    s.close()
    s2 = PreferenceSession.open(run)
    assert {n: s2.ask(n) for n in NAMES} == pending
    np.testing.assert_allclose(s2.estimate().mean, mean, atol=1e-6)
    s2.close()


@pytest.mark.parametrize("tamper", ["answer", "undo"])
def test_a_record_naming_the_wrong_participant_is_refused_on_replay(study, tamper):
    s, run, user, phi, rng = study
    _answer_round(s, user, phi, rng)
    if tamper == "undo":
        s.undo("ben")
    s.close()
    recs = _records(run)
    recs[-1]["participant"] = "cy" if tamper == "undo" else "ana"  # cy's undo of ben's answer; cy's answer as ana's
    (run / "answers.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    with pytest.raises(RunFolderError):
        PreferenceSession.open(run)


def test_the_pooled_reward_without_someone_leaves_their_answers_on_disk(study):
    s, run, user, phi, rng = study
    for _ in range(2):
        _answer_round(s, user, phi, rng)
    ckpts = {p.name: p.read_bytes() for p in (run / "checkpoints").iterdir()}
    est = s.estimate(exclude=["ben"])
    assert est.n_answers == 4 and s.n_answered == 6
    assert {p.name: p.read_bytes() for p in (run / "checkpoints").iterdir()} == ckpts  # nothing saved over
    assert not np.allclose(est.mean, s.estimate().mean)
    # the same as a study of ana's and cy's answers alone
    belief, answers = s.belief_without(["ben"])
    assert [s.answered_by()[i] for i, a in enumerate(s._log.answers) if a in answers] == ["ana", "cy"] * 2


def test_weights_json_has_the_participants_and_reads_back(study):
    s, run, user, phi, rng = study
    _answer_round(s, user, phi, rng)
    rec = s.weights_json()
    assert [p["name"] for p in rec["participants"]] == list(NAMES)
    assert rec["beta_90"] is None and rec["lapse"] is None  # each person's are under participants
    assert any("participants" in line for line in rec["verdict"]["lines"])
    own = rec["participants"][0]
    assert len(own["w_own_scaled"]) == len(own["w_own_raw"]) == 6  # each person's own reward beside the pooled one
    assert abs(np.linalg.norm(own["w_own_scaled"]) - 1) < 1e-5
    back = parse_weights_json(json.loads(json.dumps(rec)))
    assert back.participants[0]["name"] == "ana" and back.participants[0]["n_answered"] == 1
    s.write_weights()
    without = s.weights_json(exclude=["cy"])
    assert without["n_answers"] == 2 and [p["excluded"] for p in without["participants"]] == [False, False, True]


def test_a_one_person_study_writes_what_it_always_wrote(tmp_path):
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    s = PreferenceSession.create(tmp_path / "one", ts, _config(n_queries=3))
    q = s.ask()
    s.tell(q.id, 1)
    s.undo()
    s.tell(s.ask().id, -1)
    assert all("participant" not in r for r in _records(tmp_path / "one"))
    assert all("participant" not in r for r in _records(tmp_path / "one", "queries.jsonl"))
    assert s.people == (None,) and "participants" not in s.weights_json()
    s.close()


def test_the_export_rebuilds_the_same_pooled_estimate(study, tmp_path):
    s, run, user, phi, rng = study
    for _ in range(2):
        _answer_round(s, user, phi, rng)
    s.undo("ben")
    mean = s.estimate().mean
    s.close()
    rows, names = study_rows(run)
    assert {r["participant"] for r in rows} == set(NAMES)
    write_export(rows, names, tmp_path / "answers.csv")
    back, _ = read_export(tmp_path / "answers.csv")
    rebuilt = PreferenceSession.open(rebuild_study(back, run, tmp_path / "rebuilt"))
    assert rebuilt.people == s.people and rebuilt.n_answered == 5
    np.testing.assert_allclose(rebuilt.estimate().mean, mean, atol=1e-6)
    rebuilt.close()


def test_each_participants_own_every_kth_query_is_an_attention_check(tmp_path):
    ts = generate_set(GenerationConfig(n=14, protocol="designed", town={"max_steps": 150}), seed=3)
    s = PreferenceSession.in_memory(ts, _config(n_queries=12, check_every=2, n_samples=150))
    for _ in range(2):
        for name in NAMES:
            q = s.ask(name)
            s.tell(q.id, 1, participant=name)
    checks = set(s.attention_checks().asked)
    per_person = {n: [qid in checks for qid in s.asked_to_ids(n)] for n in NAMES}
    assert per_person == {n: [False, True] for n in NAMES}  # round robin: each person's second, not every 2nd id


def test_weights_json_names_the_participants_from_the_logs_when_their_file_cannot_be_trusted(study):
    import os

    s, run, user, phi, rng = study
    _answer_round(s, user, phi, rng)
    os.chmod(run / participants.PARTICIPANTS, 0o644)  # readable by others: its tokens are no secret
    rows = s.weights_json()["participants"]
    assert [p["name"] for p in rows] == list(NAMES) and all(p["n_answered"] == 1 for p in rows)
