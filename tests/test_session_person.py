"""A person's controls over a study: "can't tell" (skip), going on past the stopping target, finishing."""

import json

import numpy as np
import pytest

from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import AnswerError, PreferenceSession, RunFolderError, SessionConfig
from prefnav.trajectory import synthetic_set

# settle_signs=(): the target is the expected cosine alone (these studies' targets are reached in a few answers)
FAST = dict(n_samples=200, scale_features=False, settle_signs=())


@pytest.fixture
def trajset():
    return synthetic_set(12, 6, np.random.default_rng(0))


def _records(run_dir):
    return [json.loads(line) for line in (run_dir / "answers.jsonl").read_text().splitlines()]


def _pair(q):
    return (min(q.a, q.b), max(q.a, q.b))


def test_skip_asks_another_pair_and_tells_the_belief_nothing(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=3, **FAST))
    q = s.ask()
    s.tell(q.id, 1)
    before = s.belief.samples.copy()
    q2 = s.ask()
    s.skip(q2.id, seconds=3.5)
    assert s.n_answered == 1 and s.n_skipped == 1 and not s.done
    np.testing.assert_array_equal(s.belief.samples, before)
    q3 = s.ask()
    assert q3.id != q2.id and _pair(q3) != _pair(q2)
    rec = _records(tmp_path / "r")[-1]
    assert rec["type"] == "skip" and rec["query_id"] == q2.id and rec["seconds"] == 3.5
    assert s.human_seconds()["n_skipped"] == 1 and s.human_seconds()["measured_s"] == 3.5
    with pytest.raises(AnswerError, match="skipped"):
        s.tell(q2.id, 1)
    with pytest.raises(AnswerError, match="skipped"):
        s.skip(q2.id)
    # resuming replays the skip: the same pending query, the same counts
    s.close()
    again = PreferenceSession.open(tmp_path / "r")
    assert again.ask() == q3 and again.n_skipped == 1 and again.n_answered == 1
    np.testing.assert_array_equal(again.belief.samples, before)


def test_a_skipped_pair_is_never_asked_again_even_when_every_other_pair_was(tmp_path):
    ts = synthetic_set(4, 6, np.random.default_rng(1))  # 6 pairs
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=20, **FAST))
    skipped = s.ask()
    s.skip(skipped.id)
    seen = []
    for _ in range(12):  # every other pair twice over: repeats are allowed once all were asked, skipped ones never
        q = s.ask()
        seen.append(_pair(q))
        s.tell(q.id, 1)
    assert _pair(skipped) not in seen and len(set(seen)) == 5


def test_skipping_every_pair_ends_the_study_exhausted(tmp_path):
    ts = synthetic_set(3, 6, np.random.default_rng(2))  # 3 pairs
    s = PreferenceSession.create(tmp_path / "r", ts, SessionConfig(n_queries=5, **FAST))
    for _ in range(3):
        s.skip(s.ask().id)
    assert s.done and s.stopped_because == "exhausted" and s.ask() is None
    assert s.weights_json()["n_skipped"] == 3


def test_undo_takes_back_a_skip_then_the_answer_before_it(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=3, **FAST))
    q1 = s.ask()
    s.tell(q1.id, -1)
    q2 = s.ask()
    s.skip(q2.id)
    assert s.undo() == q2 and s.n_skipped == 0 and s.ask() == q2 and s.n_answered == 1
    assert s.undo() == q1 and s.n_answered == 0
    s.close()
    again = PreferenceSession.open(tmp_path / "r")
    assert again.n_answered == 0 and again.n_skipped == 0 and again.ask() == q1


def _to_target(s, user, phi):
    while not s.done:
        q = s.ask()
        s.tell(q.id, user.answer(phi[q.a] - phi[q.b], np.random.default_rng([5, q.id])))


def test_go_on_past_the_target_then_finish(tmp_path, trajset):
    cfg = SessionConfig(n_queries=30, stop_at=0.6, **FAST)
    s = PreferenceSession.create(tmp_path / "r", trajset, cfg)
    user = SoftmaxUser(unit(np.arange(1.0, 7.0)), beta=20.0)
    phi = s.scaling.apply(trajset.phi)
    with pytest.raises(AnswerError, match="target"):
        s.go_on()  # not at the target yet
    _to_target(s, user, phi)
    assert s.stopped_because == "target" and s.target_met and s.ask() is None
    n = s.n_answered
    with pytest.raises(AnswerError):
        s.finish()  # nothing to finish: the rule already ended it
    s.go_on()
    assert not s.done and s.continued and s.ask() is not None
    q = s.ask()
    s.tell(q.id, 1)
    assert not s.done  # the target no longer ends it
    s.finish()
    assert s.done and s.stopped_because == "person" and s.n_answered == n + 1
    assert s.weights_json()["continued_past_target"] is True
    s.close()
    again = PreferenceSession.open(tmp_path / "r")
    assert again.stopped_because == "person" and again.n_answered == n + 1
    # an undo reopens a finished study; the target still does not end it
    again.undo()
    assert not again.done and again.continued and again.ask() == q


def test_forged_continue_and_finish_records_are_refused(tmp_path, trajset):
    s = PreferenceSession.create(tmp_path / "r", trajset, SessionConfig(n_queries=3, **FAST))
    q = s.ask()
    s.tell(q.id, 1)
    s.close()
    log = tmp_path / "r" / "answers.jsonl"
    good = log.read_bytes()
    log.write_bytes(good + b'{"type": "finish", "seq": 1, "n_answered": 1}\n')
    with pytest.raises(RunFolderError, match="finishes"):
        PreferenceSession.open(tmp_path / "r")
    log.write_bytes(good + b'{"type": "continue", "seq": 1, "n_answered": 1}\n')  # this study has no target
    with pytest.raises(RunFolderError, match="does not fit"):
        PreferenceSession.open(tmp_path / "r")
