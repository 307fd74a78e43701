"""Torn last lines (a crash mid-append, never acknowledged): an append never fuses with one, `check` reports and cuts
them in every log of a study, and what opening a study cut is said, with the files derived from the log following it
(a study's weights.json; a loop's final reward)."""

import json
import shutil

import numpy as np
import pytest

from prefnav.cli import main
from prefnav.fsio import append_jsonl, read_jsonl


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A finished simulated study of 8 answers (`prefnav learn`), copied by each test that changes it."""
    out = tmp_path_factory.mktemp("learned") / "S"
    assert main(["learn", "--out", str(out), "--synthetic", "12", "--queries", "8", "--samples", "200",
                 "--seed", "3"]) == 0
    return out


def _copy(folder, tmp_path):
    """A copy of a finished run folder for one test to change (its writer lock left behind)."""
    out = tmp_path / folder.name
    shutil.copytree(folder, out, ignore=shutil.ignore_patterns(".lock"))
    return out


@pytest.fixture
def study(learned, tmp_path):
    return _copy(learned, tmp_path)


def test_an_append_cuts_a_torn_last_line_first(tmp_path):
    log = tmp_path / "log.jsonl"
    append_jsonl(log, {"k": 1})
    append_jsonl(log, {"k": 2})
    log.write_bytes(log.read_bytes()[:-4])  # the second line torn
    append_jsonl(log, {"k": 3})
    assert read_jsonl(log) == ([{"k": 1}, {"k": 3}], log.stat().st_size)
    log.write_bytes(b'{"k": ')  # a torn first line, nothing complete before it
    append_jsonl(log, {"k": 4})
    assert log.read_bytes() == b'{"k": 4}\n'


def test_a_torn_metrics_line_is_reported_cut_and_never_fused(study, capsys):
    metrics = study / "metrics.jsonl"
    metrics.write_bytes(metrics.read_bytes()[:-25])
    assert main(["check", str(study)]) == 1
    assert "metrics.jsonl: a torn final line" in capsys.readouterr().out
    for _ in range(2):  # the resume appends the missing row; the next one reads it back
        assert main(["learn", "--resume", "--out", str(study)]) == 0
    rows, good = read_jsonl(metrics)
    assert good == metrics.stat().st_size and [r["n_answers"] for r in rows][-1] == 8
    capsys.readouterr()
    assert main(["check", str(study)]) == 0
    metrics.write_bytes(metrics.read_bytes()[:-25])
    assert main(["check", "--repair", str(study)]) == 0
    assert "dropped the torn final line of metrics.jsonl" in capsys.readouterr().out
    assert metrics.read_bytes().endswith(b"\n")


def test_a_dropped_answer_is_said_and_weights_json_follows_the_log(study, capsys, monkeypatch):
    from prefnav.errors import CliError
    from prefnav.session import PreferenceSession
    from prefnav.weights_file import read_weights_json

    answers = study / "answers.jsonl"
    answers.write_bytes(answers.read_bytes()[:-20])
    import prefnav.commands.serve as serve_cmd

    def no_server(*a, **k):
        raise CliError("no server in this test")

    monkeypatch.setattr(serve_cmd, "serve_study", no_server)
    assert main(["serve", "--session", str(study)]) == 2
    err = capsys.readouterr().err
    assert "warning: answers.jsonl ended in a torn line" in err and "the study holds 7 answers" in err
    assert read_weights_json(study / "weights.json").n_answers == 7  # rewritten from the answers that stand
    s = PreferenceSession.open(study)
    assert s.dropped_tails == {} and s.dropped_warnings() == []  # nothing torn left
    s.close()
    answers.write_bytes(answers.read_bytes()[:-20])
    assert main(["learn", "--resume", "--out", str(study)]) == 0
    err = capsys.readouterr().err
    assert "warning: answers.jsonl ended in a torn line" in err and "the study holds 6 answers" in err
    assert read_weights_json(study / "weights.json").n_answers == 8  # the simulated person answered again


# --------------------------------------------------------------------------------------------------------- the loop
TINY = ["--rounds", "1", "--first-answers", "3", "--answers-per-round", "2", "--max-answers-per-round", "3",
        "--drives", "2", "--sample-policies", "0", "--preset", "smoke", "--round-steps", "150", "--final-steps", "150",
        "--eval-episodes", "2", "--backend", "sb3", "--pool-size", "6"]


@pytest.fixture(scope="module")
def finished_loop(tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "L"
    assert main(["loop", "--out", str(out), *TINY]) == 0
    return out


@pytest.fixture
def loop(finished_loop, tmp_path):
    return _copy(finished_loop, tmp_path)


def test_a_torn_rounds_line_is_cut_before_the_round_is_recorded_again(loop):
    rounds = loop / "rounds.jsonl"
    rounds.write_bytes(rounds.read_bytes()[:-25])
    assert main(["loop", "--out", str(loop), *TINY]) == 0
    assert main(["loop", "--out", str(loop), *TINY]) == 0  # every later rerun reads it back
    recs, good = read_jsonl(rounds)
    assert [r["round"] for r in recs] == [1] and good == rounds.stat().st_size


def test_a_loop_says_what_its_study_dropped_and_its_final_reward_follows_the_study(loop, capsys):
    from prefnav.session import PreferenceSession

    before = (loop / "final" / "weights.json").read_bytes()
    answers = loop / "study" / "answers.jsonl"
    n = len(answers.read_bytes().splitlines())
    answers.write_bytes(answers.read_bytes()[:-20])
    capsys.readouterr()
    assert main(["loop", "--out", str(loop), *TINY]) == 0
    assert "warning: answers.jsonl ended in a torn line" in capsys.readouterr().err
    s = PreferenceSession.open(loop / "study")  # the simulated person gave the lost answer again: the same reward
    assert s.n_answered == n and (loop / "final" / "weights.json").read_bytes() == before
    s.close()
    # a final reward that is not the study's (another log, an edit) is refused, not reported as the loop's outcome
    w = json.loads(before)
    w["w_raw"] = list(np.asarray(w["w_raw"]) * 1.5)
    (loop / "final" / "weights.json").write_text(json.dumps(w))
    assert main(["loop", "--out", str(loop), *TINY]) == 2
    assert "final policy was trained" in capsys.readouterr().err
