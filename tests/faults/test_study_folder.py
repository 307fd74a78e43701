"""A study folder under hostile and clumsy use: one writer at a time, atomic creation, corrupt checkpoints
recomputed, edited logs refused cleanly, fresh commands never mixing two studies."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from prefnav.cli import main
from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, RunFolderError, SessionConfig
from prefnav.trajectory import synthetic_set

FAST = dict(n_samples=200, scale_features=False)


@pytest.fixture
def study(tmp_path):
    """A study of 5 answers on disk (the session object released)."""
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    s = PreferenceSession.create(tmp_path / "run", ts, SessionConfig(n_queries=8, **FAST))
    phi = s.scaling.apply(ts.phi)
    user = SoftmaxUser(unit(np.arange(1.0, 7.0)))
    for _ in range(5):
        q = s.ask()
        s.tell(q.id, user.answer(phi[q.a] - phi[q.b], np.random.default_rng([0, 11, q.id])))
    mean = s.estimate().mean
    s.close()
    return tmp_path / "run", mean


def _files(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".lock"}


def test_a_second_process_cannot_write_the_study_and_a_killed_one_never_blocks(study):
    run, _ = study
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from prefnav.session import PreferenceSession; "
         "s = PreferenceSession.open(sys.argv[1]); print('held', flush=True); time.sleep(60)", str(run)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunFolderError, match=f"another process \\(PID {holder.pid}\\)"):
            PreferenceSession.open(run)
        assert main(["learn", "--resume", "--out", str(run)]) == 2
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
    s = PreferenceSession.open(run)  # the OS dropped the dead holder's lock
    assert s.n_answered == 5
    again = PreferenceSession.open(run)  # the same process may hold it twice (one writer: this process)
    assert again.n_answered == 5


HOLD = ("import sys, time; import numpy as np; from prefnav.session import PreferenceSession, SessionConfig; "
        "from prefnav.trajectory import synthetic_set; run = sys.argv[1]; "
        "s = (PreferenceSession.open(run) if sys.argv[2] == 'open' else PreferenceSession.create("
        "run, synthetic_set(10, 6, np.random.default_rng(0)), SessionConfig(n_samples=200))); "
        "print('held', flush=True); time.sleep(60)")


@pytest.mark.parametrize("how", ["open", "create"])
def test_deleting_the_lock_file_lets_no_second_writer_in(study, tmp_path, how):
    """The writer lock is the folder's, not .lock's: with .lock deleted (or replaced) under a running writer, a
    second one is still refused, and the study is never written by two processes."""
    run = study[0] if how == "open" else tmp_path / "fresh"  # create: the lock moves with the staging folder
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run), how], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert (run / ".lock").read_text().strip() == str(holder.pid)  # the PID note is kept
        (run / ".lock").unlink()
        with pytest.raises(RunFolderError, match="being written by another process"):
            PreferenceSession.open(run)
        (run / ".lock").write_text("1\n")  # a replaced note changes nothing either
        with pytest.raises(RunFolderError, match="being written by another process"):
            PreferenceSession.open(run)
        assert main(["learn", "--resume", "--out", str(run)]) == 2
        assert main(["serve", "--session", str(run)]) == 2
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
    s = PreferenceSession.open(run)  # the dead holder's lock is gone with it
    assert (run / ".lock").read_text().strip() == str(os.getpid())
    s.close()


def test_creation_is_atomic_a_failure_leaves_no_folder(tmp_path):
    ts = synthetic_set(6, 6, np.random.default_rng(0))

    def boom(session):
        raise KeyboardInterrupt  # a kill while the study is being written

    with pytest.raises(KeyboardInterrupt):
        PreferenceSession.create(tmp_path / "run", ts, SessionConfig(**FAST), extra_files=boom)
    assert not (tmp_path / "run").exists() and list(tmp_path.iterdir()) == []
    s = PreferenceSession.create(tmp_path / "run", ts, SessionConfig(**FAST),
                                 extra_files=lambda s: {"study.json": {"user": "sim"}})
    assert s.run_dir == tmp_path / "run" and json.loads((tmp_path / "run" / "study.json").read_text())
    s.tell(s.ask().id, 1)  # the renamed study is written where it now lives
    assert (tmp_path / "run" / "answers.jsonl").is_file()


@pytest.mark.parametrize("damage", ["truncate", "bitflip", "not_a_folder"])
def test_a_corrupt_checkpoint_is_recomputed_from_the_logs(study, damage, caplog):
    run, mean = study
    ck = run / "checkpoints"
    if damage == "truncate":
        p = ck / "belief-00005.npz"
        p.write_bytes(p.read_bytes()[:100])
    elif damage == "bitflip":
        p = ck / "belief-00005.npz"
        b = bytearray(p.read_bytes())
        b[len(b) // 2] ^= 0xFF
        b[40] ^= 0xFF
        p.write_bytes(bytes(b))
    else:
        for f in ck.iterdir():
            f.unlink()
        ck.rmdir()
        ck.write_text("not a folder")
    s = PreferenceSession.open(run)
    assert s.n_answered == 5
    np.testing.assert_allclose(s.estimate().mean, mean, atol=0.15)  # recomputed: the same posterior
    s.tell(s.ask().id, -1)  # and answering goes on (a checkpoint that cannot be written is only logged)
    assert s.n_answered == 6 and PreferenceSession.open(run).n_answered == 6


def test_a_fresh_study_never_writes_into_a_folder_holding_study_files(study, capsys):
    run, _ = study
    (run / "config.json").unlink()
    before = _files(run)
    with pytest.raises(RunFolderError, match="part of a study"):
        PreferenceSession.create(run, synthetic_set(6, 6, np.random.default_rng(1)), SessionConfig(**FAST))
    assert main(["learn", "--out", str(run), "--queries", "2", "--samples", "200"]) == 2
    assert "already holds part of a study" in capsys.readouterr().err
    assert _files(run) == before


@pytest.mark.parametrize("edit,msg", [
    (lambda r: r[:] + [dict(r[-1], seq=r[-1]["seq"] + 1)], "a second time"),
    (lambda r: [dict(r[0], answer=7)] + r[1:], "the answer must be one of"),
    (lambda r: [dict(r[0], answer="x")] + r[1:], "the answer must be one of"),
    (lambda r: [{k: v for k, v in r[0].items() if k != "seq"}] + r[1:], "no sequence number"),
    (lambda r: [dict(r[0], query_id="0")] + r[1:], "never asked"),
])
def test_edited_answers_are_refused_with_one_line_and_nothing_changes(study, edit, msg, capsys):
    run, _ = study
    path = run / "answers.jsonl"
    recs = [json.loads(line) for line in path.read_text().splitlines()]
    path.write_text("".join(json.dumps(r) + "\n" for r in edit(recs)))
    before = _files(run)
    with pytest.raises(RunFolderError, match=msg):
        PreferenceSession.open(run)
    assert main(["learn", "--resume", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert _files(run) == before


def test_resume_without_its_study_json_and_unusable_out_paths_are_one_line_errors(study, tmp_path, capsys):
    run, _ = study
    assert main(["learn", "--resume", "--out", str(run)]) == 2  # made by the Python API: no study.json
    assert "study.json is missing or unreadable" in capsys.readouterr().err
    (tmp_path / "afile").write_text("x")
    for out in (tmp_path / "afile", tmp_path / "afile" / "below"):
        assert main(["learn", "--out", str(out), "--queries", "2", "--samples", "200"]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / "afile").read_text() == "x"


@pytest.mark.slow
def test_kill_9_at_50_seeded_points_loses_no_acknowledged_answer(tmp_path):
    """kill -9 at 50 seeded moments of `learn` (creating the study, answering, checkpointing, writing weights):
    afterwards the folder is absent or a complete study; resuming (or starting again) finishes it, and every
    answer that was on disk before the kill is still there, in order."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    argv = [sys.executable, "-m", "prefnav.cli", "learn", "--synthetic", "12", "--queries", "6", "--samples", "200"]
    rng = np.random.default_rng(7)
    for k in range(50):
        out = tmp_path / f"run{k}"
        proc = subprocess.Popen(argv + ["--out", str(out)], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        time.sleep(float(rng.uniform(0.5, 8.0)))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        acked = []
        if (out / "answers.jsonl").is_file():
            acked = [ln for ln in (out / "answers.jsonl").read_text().split("\n")[:-1] if ln.strip()]
        if out.exists():
            assert (out / "config.json").is_file() and (out / "study.json").is_file()
            res = subprocess.run(argv + ["--out", str(out), "--resume"], env=env, capture_output=True, text=True,
                                 timeout=300)
        else:  # killed before the rename: only a hidden staging folder may remain, never a half study
            res = subprocess.run(argv + ["--out", str(out)], env=env, capture_output=True, text=True, timeout=300)
        assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
        after = [ln for ln in (out / "answers.jsonl").read_text().splitlines() if ln.strip()]
        assert after[: len(acked)] == acked
        assert json.loads((out / "weights.json").read_text())["n_answers"] == 6
        assert all(p.name.startswith(".") for p in tmp_path.iterdir() if p.name.startswith(f".run{k}.new-"))


@pytest.mark.parametrize("where", ["busy_port", pytest.param("bad_host", marks=pytest.mark.slow)])
def test_serve_that_cannot_listen_exits_2_with_one_line(study, where):
    import socket

    run, _ = study
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    args = ["--port", str(blocker.getsockname()[1])] if where == "busy_port" else ["--host", "256.1.1.1"]
    try:
        res = subprocess.run([sys.executable, "-m", "prefnav.cli", "serve", "--session", str(run), *args],
                             capture_output=True, text=True, timeout=120)
    finally:
        blocker.close()
    assert res.returncode == 2, res.stderr
    assert "cannot listen" in res.stderr and "terminate called" not in res.stderr and "Traceback" not in res.stderr


def test_learn_web_with_a_bad_port_writes_nothing(tmp_path, capsys):
    from prefnav.generation import GenerationConfig, generate_set

    generate_set(GenerationConfig(n=6, town={"max_steps": 60}), seed=0).save(tmp_path / "set.npz")
    out = tmp_path / "run"
    assert main(["learn", "--user", "web", "--trajectories", str(tmp_path / "set.npz"), "--out", str(out),
                 "--port", "70000"]) == 2
    assert "--port must be in 0..65535" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("w_raw,extra,msg", [
    ("123456", {}, "w_raw must be a list of 6 numbers"),
    ([True, 1, 1, 1, 1, 1], {}, "w_raw must be a list of 6 numbers"),
    ([0, 0, 0, 0, 0, 0], {}, "all zero"),
    ([1, 1, 0, 1, 0.01, 1e-4], {"complete": False, "n_answers": 0}, "not complete"),
])
def test_train_refuses_weights_it_cannot_trust(tmp_path, capsys, w_raw, extra, msg):
    from prefnav.features import FEATURE_NAMES

    path = tmp_path / "weights.json"
    path.write_text(json.dumps({"feature_names": list(FEATURE_NAMES), "w_raw": w_raw, **extra}))
    assert main(["train", "--weights", str(path), "--preset", "smoke", "--out", str(tmp_path / "t")]) == 2
    assert msg in capsys.readouterr().err and not (tmp_path / "t").exists()


def test_degenerate_sets_are_refused(tmp_path):
    from prefnav.trajectory import TrajectorySet

    same = TrajectorySet(phi=np.ones((5, 6)))
    with pytest.raises(ValueError, match="do not differ"):
        PreferenceSession.create(tmp_path / "a", same, SessionConfig(**FAST))
    huge = synthetic_set(8, 6, np.random.default_rng(0)).phi
    huge[0, 4] = 1e300
    with pytest.raises(ValueError, match="too large"):
        PreferenceSession.create(tmp_path / "b", TrajectorySet(phi=huge), SessionConfig(n_samples=200))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_resume_refuses_changed_settings_and_generate_refuses_to_replace(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["learn", "--out", str(out), "--synthetic", "8", "--queries", "2", "--samples", "200"]) == 0
    before = _files(out)
    assert main(["learn", "--resume", "--out", str(out), "--queries", "60", "--beta", "5"]) == 2
    err = capsys.readouterr().err
    assert "--beta 5.0 (the study has 1.0)" in err and "--queries/--max-queries 60" in err
    assert _files(out) == before
    assert main(["learn", "--resume", "--out", str(out), "--samples", "200"]) == 0  # the same value is fine
    gen = tmp_path / "gen"
    assert main(["generate", "--out", str(gen), "--preset", "smoke"]) == 0
    assert main(["generate", "--out", str(gen), "--preset", "smoke", "--n", "3"]) == 2
    assert "already holds a trajectory set" in capsys.readouterr().err
    assert main(["generate", "--out", str(gen), "--preset", "smoke", "--n", "3", "--force"]) == 0


def test_metrics_csv_after_lost_rows_equals_an_uninterrupted_run(tmp_path):
    import csv

    base = ["learn", "--synthetic", "12", "--queries", "5", "--samples", "200"]
    assert main(base + ["--out", str(tmp_path / "full")]) == 0
    out = tmp_path / "part"
    assert main(base + ["--out", str(out)]) == 0
    lines = (out / "metrics.jsonl").read_text().splitlines()
    (out / "metrics.jsonl").write_text("\n".join(ln for i, ln in enumerate(lines) if i not in (0, 3)) + "\n")
    assert main(["learn", "--resume", "--out", str(out)]) == 0  # the rows of answers 1 and 4 were lost

    def table(run):
        rows = list(csv.DictReader(open(run / "metrics.csv")))
        return np.array([[float(r[k]) for k in ("n_answers", "cos_mean", "mean_cos", "expected_cosine", "regret",
                                                "ess")] for r in rows])

    full, part = table(tmp_path / "full"), table(out)
    assert part.shape == full.shape == (5, 6)
    np.testing.assert_allclose(part, full, rtol=1e-12)  # the same beliefs (up to summation order)


@pytest.fixture
def tiny_disk(tmp_path):
    """A 600 KB tmpfs (needs the right to mount; skipped otherwise)."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mnt)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {res.stderr.decode().strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_full_disk_refuses_answers_it_cannot_record_and_keeps_every_one_it_did(tiny_disk):
    ts = synthetic_set(30, 6, np.random.default_rng(0))
    s = PreferenceSession.create(tiny_disk / "run", ts, SessionConfig(n_queries=500, n_samples=200,
                                                                      scale_features=False))
    user = SoftmaxUser(unit(np.arange(1.0, 7.0)))
    phi = s.scaling.apply(ts.phi)
    acked = refused = 0
    with open(tiny_disk / "filler", "wb", buffering=0) as filler:
        while refused < 3:
            q = s.ask()
            try:
                s.tell(q.id, user.answer(phi[q.a] - phi[q.b], np.random.default_rng([0, 11, q.id])))
                acked += 1
            except OSError:
                refused += 1
            try:
                filler.write(b"x" * 20000)
            except OSError:
                pass
    assert acked > 5 and s.n_answered == acked
    assert not [p for p in (tiny_disk / "run").rglob("*") if ".tmp-" in p.name]  # no temporary left
    s.close()
    (tiny_disk / "filler").unlink()
    again = PreferenceSession.open(tiny_disk / "run")
    assert again.n_answered == acked  # every acknowledged answer, and nothing else
