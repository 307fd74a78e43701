"""Refused at the edges, in one line and before anything is written: a study made by two processes at once, a full
disk, a trajectory set whose header is broken, flags out of range, a resume that contradicts its study, a loop start
or a web study that cannot start."""

import errno
import json
import os
import shutil

import numpy as np
import pytest

from prefnav.cli import main
from prefnav.session import PreferenceSession, RunFolderError, SessionConfig
from prefnav.trajectory import TrajectoryFileError, TrajectorySet, synthetic_set

FAST = ["--synthetic", "12", "--samples", "200"]


def _rival(path, create=PreferenceSession.create):
    """Another process's study that appears at `path` while this one is being staged."""
    create(path, synthetic_set(6, 6, np.random.default_rng(1)), SessionConfig(n_samples=200)).close()


# ------------------------------------------------------------------------------- 11. two studies made at one instant
def test_a_study_made_by_another_process_meanwhile_is_the_one_line_refusal(tmp_path, monkeypatch, capsys):
    ts = synthetic_set(6, 6, np.random.default_rng(0))
    run = tmp_path / "X"
    with pytest.raises(RunFolderError, match="already holds a study"):
        PreferenceSession.create(run, ts, SessionConfig(n_samples=200), extra_files=lambda s: _rival(run) or {})
    assert [p.name for p in tmp_path.iterdir()] == ["X"]  # the rival's study; no staging folder left
    import prefnav.simulated_person as sp

    real = sp.PreferenceSession.create

    def racing(path, *a, extra_files=None, **k):
        def extra(session):
            _rival(path)  # the other `learn --out` renames its study into place first
            return extra_files(session)

        return real(path, *a, extra_files=extra, **k)

    monkeypatch.setattr(sp.PreferenceSession, "create", racing)
    capsys.readouterr()
    assert main(["learn", "--out", str(tmp_path / "Y"), *FAST, "--queries", "2"]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'Y'} already holds a study" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X", "Y"]


# --------------------------------------------------------------------------------------------------- 12. a full disk
@pytest.fixture
def full_disk(monkeypatch):
    """Every fsync fails as on a full disk (what a write-back reports once the device is out of space)."""
    def no_space(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    return lambda: monkeypatch.setattr(os, "fsync", no_space)


def _one_disk_full_line(err):
    lines = [line for line in err.splitlines() if "error" in line]
    return len(lines) == 1 and "disk full" in lines[0] and "Traceback" not in err


def test_a_full_disk_is_one_line_and_exit_2_in_every_command(tmp_path, full_disk, capsys):
    study = tmp_path / "S"
    assert main(["learn", "--out", str(study), *FAST, "--queries", "3"]) == 0
    answers = study / "answers.jsonl"
    answers.write_bytes(answers.read_bytes()[:-10])  # a torn tail: check --repair has something to do
    before = answers.read_bytes()
    capsys.readouterr()
    full_disk()
    assert main(["learn", "--out", str(tmp_path / "new"), *FAST, "--queries", "3"]) == 2
    assert _one_disk_full_line(capsys.readouterr().err) and list(tmp_path.iterdir()) == [study]
    assert main(["learn", "--resume", "--out", str(study)]) == 2  # the lost answer's append fails: rolled back
    assert _one_disk_full_line(capsys.readouterr().err)
    assert answers.read_bytes() == before[:before.rfind(b"\n") + 1]  # only the torn tail is gone
    assert main(["check", "--repair", str(study)]) == 2
    assert _one_disk_full_line(capsys.readouterr().err)
    assert main(["generate", "--out", str(tmp_path / "T"), "--preset", "smoke", "--n", "2"]) == 2
    assert _one_disk_full_line(capsys.readouterr().err)


def test_a_full_disk_under_the_page_is_a_message_the_page_shows(tmp_path, full_disk):
    from fastapi.testclient import TestClient

    from prefnav.ui.app import create_app

    s = PreferenceSession.create(tmp_path / "run", synthetic_set(8, 6, np.random.default_rng(0)),
                                 SessionConfig(n_queries=3, n_samples=200))
    app = create_app(s, "tok")
    try:
        with TestClient(app) as client:
            q = s.ask()
            full_disk()
            r = client.post("/api/answer", json={"query_id": q.id, "answer": 1}, headers={"X-Prefnav-Token": "tok"})
            assert r.status_code == 507 and "disk" in r.json()["detail"] and "not recorded" in r.json()["detail"]
            assert s.n_answered == 0 and s.ask() == q
    finally:
        app.state.study.media.stop()
    assert not (tmp_path / "run" / "answers.jsonl").exists() or (tmp_path / "run" / "answers.jsonl").read_bytes() == b""


# ------------------------------------------------------------------------------- 13. a broken set, flags out of range
def _with_header(path, header):
    ts = synthetic_set(6, 6, np.random.default_rng(0))
    ts.save(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["header_json"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("header, key", [
    ({"format_version": 1, "kinds": [], "outcomes": [], "meta": {}}, "feature_names"),
    ([1, 2], "JSON object"),
    ({"format_version": 1, "feature_names": 6}, "feature_names"),
    ({"format_version": 1, "feature_names": ["a"] * 6, "kinds": 3}, "kinds"),
    ({"format_version": 1, "feature_names": ["a"] * 5}, "5 feature names for 6"),
])
def test_a_broken_header_is_a_trajectory_file_error_naming_the_file_and_key(tmp_path, header, key, capsys):
    path = _with_header(tmp_path / "t.npz", header)
    with pytest.raises(TrajectoryFileError, match=key) as got:
        TrajectorySet.load(path)
    assert str(path) in str(got.value)
    assert main(["learn", "--trajectories", str(path), "--out", str(tmp_path / "X")]) == 2
    assert key in capsys.readouterr().err and not (tmp_path / "X").exists()
    assert main(["loop", "--trajectories", str(path), "--out", str(tmp_path / "L")]) == 2
    assert key in capsys.readouterr().err and not (tmp_path / "L").exists()


def test_flags_out_of_range_are_refused_before_anything_is_made(tmp_path, capsys, monkeypatch):
    (tmp_path / "FILE").write_text("")
    assert main(["generate", "--out", str(tmp_path / "FILE" / "x"), "--preset", "smoke"]) == 2
    assert "is not a folder" in capsys.readouterr().err
    x = tmp_path / "X"
    for flags, said in ((["--samples", "1"], "n_samples must be >= 17"),
                        (["--samples", "16"], "n_samples must be >= 17"),
                        (["--queries", str(10**30)], "must be <= 100,000"),
                        (["--stop-at", "0.9", "--max-queries", "100001"], "must be <= 100,000")):
        assert main(["learn", "--out", str(x), "--synthetic", "12", *flags]) == 2
        assert said in capsys.readouterr().err and not x.exists()
    import prefnav.simulated_person as sp
    from prefnav.errors import CliError

    def stop(*a, **k):
        raise CliError("the study would start here")

    monkeypatch.setattr(sp, "create_study", stop)  # the warning comes before the study
    assert main(["learn", "--out", str(x), "--synthetic", "5", "--queries", "12"]) == 2
    assert "--queries 12 is more than the 10 different pairs of 5 trajectories" in capsys.readouterr().err
    assert main(["learn", "--out", str(x), "--synthetic", "5", "--stop-at", "0.9", "--max-queries", "11"]) == 2
    assert "--max-queries 11 is more than the 10 different pairs" in capsys.readouterr().err
    assert main(["learn", "--out", str(x), "--synthetic", "5", "--queries", "10"]) == 2
    assert "different pairs" not in capsys.readouterr().err


# ------------------------------------------------------------------------------------ 14. a resume keeps its study
@pytest.fixture(scope="module")
def resumable(tmp_path_factory):
    out = tmp_path_factory.mktemp("resume") / "S"
    assert main(["learn", "--out", str(out), *FAST, "--queries", "2", "--true-weights", "navigator"]) == 0
    return out


@pytest.mark.parametrize("flags, said", [
    (["--true-weights", "cautious"], "--true-weights cautious (the study has navigator)"),
    (["--true-weights", "paper"], "--true-weights paper (the study has navigator)"),
    (["--no-scaling"], "--no-scaling"),
    (["--no-identify"], "--no-identify"),
    (["--true-units", "scaled"], "--true-units scaled (the study has raw)"),
    (["--user", "web"], "--user web (the study's person is sim)"),
    (["--synthetic", "30"], "--synthetic 30"),
    (["--trajectories", "OTHER"], "--trajectories"),
])
def test_a_resume_refuses_a_flag_that_contradicts_its_study(resumable, tmp_path, flags, said, capsys):
    out = tmp_path / "S"
    shutil.copytree(resumable, out, ignore=shutil.ignore_patterns(".lock"))
    if "OTHER" in flags:
        flags = ["--trajectories", str(synthetic_set(12, 6, np.random.default_rng(9)).save(tmp_path / "o.npz"))]
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"}
    capsys.readouterr()
    assert main(["learn", "--resume", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert said in err and "keeps" in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"} == before
    # what agrees with the study is no contradiction
    same = ["--synthetic", "12", "--true-weights", "navigator", "--user", "sim"]
    assert main(["learn", "--resume", "--out", str(out), *same]) == 0


# ------------------------------------------------------------------------------------ 15. a start that cannot start
def test_a_loop_or_web_study_that_cannot_start_writes_nothing(tmp_path, capsys):
    tiny = ["--rounds", "0", "--preset", "smoke"]
    assert main(["loop", "--out", str(tmp_path / "L2"), *tiny, "--true-weights", "bogus"]) == 2
    assert "bogus" in capsys.readouterr().err and not (tmp_path / "L2").exists()
    assert main(["loop", "--out", str(tmp_path / "L3"), *tiny, "--person", "web", "--host", "256.1.1.1"]) == 2
    assert "cannot listen on 256.1.1.1" in capsys.readouterr().err and not (tmp_path / "L3").exists()
    ts = synthetic_set(6, 6, np.random.default_rng(0))
    ts.save(tmp_path / "t.npz")
    assert main(["learn", "--user", "web", "--host", "256.1.1.1", "--trajectories", str(tmp_path / "t.npz"),
                 "--out", str(tmp_path / "W")]) == 2
    assert "cannot listen on 256.1.1.1" in capsys.readouterr().err and not (tmp_path / "W").exists()
