"""`prefnav check RUN [--repair]`: a clean study, the safe repairs, and what it refuses to repair."""

import json

import numpy as np

from prefnav.cli import main
from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.simulated_person import run_simulated
from prefnav.trajectory import synthetic_set


def _study(tmp_path, n=4):
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    s = PreferenceSession.create(tmp_path / "run", ts, SessionConfig(n_queries=n, n_samples=200,
                                                                    scale_features=False))
    run_simulated(s, SoftmaxUser(unit(np.arange(1.0, 7.0))), seed=0)
    s.write_weights()
    s.close()
    return tmp_path / "run"


def _answers(run):
    return [json.loads(line) for line in (run / "answers.jsonl").read_text().splitlines() if line.strip()]


def test_a_clean_study_checks_clean(tmp_path, capsys):
    run = _study(tmp_path)
    assert main(["check", str(run)]) == 0
    out = capsys.readouterr().out
    assert "clean" in out and "4 answers" in out


def test_repair_fixes_what_is_safe_and_keeps_every_answer(tmp_path, capsys):
    run = _study(tmp_path)
    answers = _answers(run)
    with open(run / "answers.jsonl", "ab") as f:
        f.write(b'{"type": "answer", "seq": 9')  # a torn final line
    (run / ".weights.json.tmp-123").write_bytes(b"")
    ck = run / "checkpoints" / "belief-00004.npz"
    ck.write_bytes(ck.read_bytes()[:50])
    w = json.loads((run / "weights.json").read_text())
    (run / "weights.json").write_text(json.dumps({**w, "n_answers": 9}))
    assert main(["check", str(run)]) == 1
    out = capsys.readouterr().out
    for what in ("torn final line", "stale temporary", "unreadable", "describes 9 answers"):
        assert what in out
    assert main(["check", str(run), "--repair"]) == 0
    assert "repaired" in capsys.readouterr().out
    assert _answers(run) == answers and json.loads((run / "weights.json").read_text())["n_answers"] == 4
    assert main(["check", str(run)]) == 0


def test_an_unreplayable_log_is_reported_not_repaired(tmp_path, capsys):
    run = _study(tmp_path)
    recs = _answers(run)
    recs[1]["answer"] = 7
    (run / "answers.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    before = (run / "answers.jsonl").read_bytes()
    assert main(["check", str(run), "--repair"]) == 2
    assert "the answer must be one of" in capsys.readouterr().out
    assert (run / "answers.jsonl").read_bytes() == before
    assert main(["check", str(tmp_path / "nothing")]) == 2


def test_a_loop_folder_checks_its_study_and_the_rewards_derived_from_it(tmp_path, capsys):
    """check LOOP: the study in LOOP/study, and each round's and the final weights.json against the study's estimate
    after as many answers as they count (as closed_loop writes them)."""
    loop = tmp_path / "loop"
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    s = PreferenceSession.create(loop / "study", ts, SessionConfig(n_queries=3, n_samples=200, scale_features=False))
    run_simulated(s, SoftmaxUser(unit(np.arange(1.0, 7.0))), seed=0)
    (loop / "rounds" / "round-1").mkdir(parents=True)
    s.write_weights(loop / "rounds" / "round-1" / "weights.json")  # the round's snapshot after 3 answers
    s.grow(None, budget=5)
    run_simulated(s, SoftmaxUser(unit(np.arange(1.0, 7.0))), seed=0)
    s.write_weights()
    (loop / "final").mkdir()
    s.write_weights(loop / "final" / "weights.json")
    s.close()
    (loop / "loop.json").write_text("{}")
    assert main(["check", str(loop)]) == 0
    assert "a closed loop" in capsys.readouterr().out
    final = loop / "final" / "weights.json"
    rec = json.loads(final.read_text())
    rec["w_raw"] = [-x for x in rec["w_raw"]]  # a final reward the answers do not give
    final.write_text(json.dumps(rec))
    round_1 = loop / "rounds" / "round-1" / "weights.json"
    rec = json.loads(round_1.read_text())
    rec["n_answers"] = 9  # more answers than the study holds
    round_1.write_text(json.dumps(rec))
    assert main(["check", str(loop)]) == 1
    out = capsys.readouterr().out
    assert "final/weights.json is not the study's reward after its 5 answers" in out
    assert "rounds/round-1/weights.json counts 9 answers, the study holds 5" in out
