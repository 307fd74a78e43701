"""`prefnav serve`: arguments, user errors, and a real server process killed and restarted mid-study."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from prefnav import cli
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.trajectory import synthetic_set


def make_run(run_dir: Path, n_queries: int = 3) -> Path:
    cfg = SessionConfig(n_queries=n_queries, n_samples=200, seed=0)
    PreferenceSession.create(run_dir, synthetic_set(12, 6, np.random.default_rng(1)), cfg)
    return run_dir


def test_parser_knows_serve():
    args = cli.build_parser().parse_args(["serve", "--session", "x"])
    assert args.session == "x" and args.host == "127.0.0.1" and args.port is None and not args.new_token
    assert args.allowed_host == []
    for argv in (["serve", "--session", "x"], ["learn", "--user", "web"], ["loop", "--person", "web", "--out", "x"]):
        args = cli.build_parser().parse_args([*argv, "--allowed-host", "a.example", "--allowed-host", "b.example"])
        assert args.allowed_host == ["a.example", "b.example"], argv
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["serve"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--session", "{tmp}/missing"], "no run folder"),
        (["--session", "{tmp}"], "not a prefnav run folder"),
        (["--session", "{tmp}", "--port", "70000"], "--port"),
        (["--session", "{tmp}", "--allowed-host", "study.example.org:8080"], "--allowed-host"),
        (["--session", "{tmp}", "--allowed-host", "http://study.example.org"], "--allowed-host"),
    ],
)
def test_user_errors(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert cli.main(["serve", *argv]) == 2
    assert message in capsys.readouterr().err


def _exit_code(proc: subprocess.Popen, timeout_s: float, err: list[str]) -> int:
    """The process's exit code, or an AssertionError with what it printed when it does not exit in time."""
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f"the process did not exit in {timeout_s} s; stderr: {''.join(err)}") from None


def _ctrl_c_works() -> None:
    """In the child: SIGINT as on a terminal, even when this test process was started with it ignored (a
    background job of a non-interactive shell inherits SIGINT ignored, and so would `prefnav serve`)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Server:
    """`prefnav serve` in a subprocess; reads the printed address."""

    def __init__(self, run_dir: Path, *extra: str):
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "prefnav.cli", "serve", "--session", str(run_dir), *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            preexec_fn=_ctrl_c_works,
        )
        self.out: list[str] = []
        self.err: list[str] = []
        threading.Thread(target=self._pump, args=(self.proc.stderr, self.err), daemon=True).start()
        deadline = time.monotonic() + 60
        self.url = None
        while self.url is None:
            line = self.proc.stdout.readline()
            if not line:
                raise AssertionError(f"serve exited: {self.proc.wait()} {''.join(self.err)}")
            self.out.append(line)
            m = re.search(r"(http://\S+)", line)
            if m:
                self.url = m.group(1)
            assert time.monotonic() < deadline
        threading.Thread(target=self._pump, args=(self.proc.stdout, self.out), daemon=True).start()
        self.base = self.url.split("?")[0].rstrip("/")
        self.token = self.url.split("token=")[1]
        self.client = httpx.Client(base_url=self.base, timeout=60, params={"token": self.token})  # as the link

    @staticmethod
    def _pump(stream, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)

    def state(self) -> dict:
        return self.client.get("/api/state").json()

    def answer(self, qid: int, a: int) -> httpx.Response:
        return self.client.post(
            "/api/answer", json={"query_id": qid, "answer": a}, headers={"X-Prefnav-Token": self.token}
        )


def test_killed_server_resumes_with_nothing_lost(tmp_path):
    run_dir = make_run(tmp_path / "run", n_queries=3)
    s1 = Server(run_dir)
    try:
        assert s1.url.startswith("http://127.0.0.1:") and "0 of 3 answered" in "".join(s1.out)
        q0 = s1.state()["query"]
        r = s1.answer(q0["id"], 1)
        assert r.status_code == 200
        q1 = r.json()["query"]
        assert s1.answer(q0["id"], 1).status_code == 409  # replayed
    finally:
        s1.proc.send_signal(signal.SIGKILL)
        s1.proc.wait(10)

    s2 = Server(run_dir, "--host", "0.0.0.0", "--new-token", "--allowed-host", "study.example.org")
    try:
        assert any("warning" in line for line in s2.err)
        # bound to every address: the Host is still checked, and reads need the token too
        evil = httpx.get(f"{s2.base}/api/state", params={"token": s2.token}, headers={"Host": "evil.example.com"})
        assert evil.status_code == 403 and "Host" in evil.json()["detail"]
        assert httpx.get(f"{s2.base}/api/state").status_code == 403
        assert s2.client.get("/api/state", headers={"Host": "study.example.org"}).status_code == 200
        assert "1 of 3 answered" in "".join(s2.out)
        st = s2.state()
        assert st["n_answered"] == 1 and {k: st["query"][k] for k in "id a b".split()} == {
            k: q1[k] for k in "id a b".split()
        }
        old = httpx.post(
            f"{s2.base}/api/answer",
            json={"query_id": q1["id"], "answer": 1},
            headers={"X-Prefnav-Token": s1.token},
        )
        assert old.status_code == 403
        q2 = s2.answer(q1["id"], -1).json()["query"]
        assert s2.answer(q2["id"], 1).json()["done"] is True
        assert json.loads((run_dir / "weights.json").read_text())["n_answers"] == 3  # written at once
        time.sleep(1.5)
        assert s2.proc.poll() is None  # the done page may still undo or go on: serving until Finish
        r = s2.client.post("/api/finish", json={"query_id": None}, headers={"X-Prefnav-Token": s2.token})
        assert r.status_code == 200 and r.json()["closed"] is True
        assert s2.proc.wait(30) == 0  # Finish stops it
    finally:
        if s2.proc.poll() is None:
            s2.proc.kill()
    assert "study complete" in "".join(s2.out) and "next: prefnav train --weights" in "".join(s2.out)
    recs = [json.loads(line) for line in (run_dir / "answers.jsonl").read_text().splitlines()]
    assert [(r["query_id"], r["answer"]) for r in recs] == [(q0["id"], 1), (q1["id"], -1), (q2["id"], 1)]
    assert json.loads((run_dir / "weights.json").read_text())["n_answers"] == 3


def test_port_in_use_is_a_user_error(tmp_path, capsys):
    import socket

    run_dir = make_run(tmp_path / "run")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(1)
        port = sock.getsockname()[1]
        assert cli.main(["serve", "--session", str(run_dir), "--port", str(port)]) == 2
    assert "cannot listen" in capsys.readouterr().err


@pytest.mark.slow
def test_a_restart_keeps_the_address_and_new_token_rotates_it(tmp_path):
    run_dir = make_run(tmp_path / "run", n_queries=3)
    s1 = Server(run_dir)
    try:
        assert s1.state()["n_answered"] == 0
    finally:
        s1.proc.send_signal(signal.SIGINT)
        assert _exit_code(s1.proc, 90, s1.err) == 130  # exit joins a warm-up still compiling (at most 60 s)
    assert f"prefnav serve --session {run_dir}" in "".join(s1.err)  # how to resume
    token_file = run_dir / ".token"
    assert token_file.stat().st_mode & 0o777 == 0o600
    s2 = Server(run_dir)
    try:
        assert s2.url == s1.url  # same port, same token: an open tab keeps working
        q = s2.state()["query"]
        assert s2.answer(q["id"], 1).status_code == 200
    finally:
        s2.proc.kill()
        s2.proc.wait(10)
    s3 = Server(run_dir, "--new-token")
    try:
        assert s3.token != s1.token and s3.base == s1.base
        stale = httpx.post(f"{s3.base}/api/answer", json={"query_id": 1, "answer": 1},
                           headers={"X-Prefnav-Token": s1.token})
        assert stale.status_code == 403
    finally:
        s3.proc.kill()
        s3.proc.wait(10)


def test_learn_with_a_person_serves_at_a_kept_address_and_says_how_to_resume(tmp_path):
    from prefnav.trajectory import TrajectorySet

    rng = np.random.default_rng(0)
    steps, n = 20, 6
    states = np.concatenate([np.stack([np.arange(steps) * 0.5, np.full(steps, 3.0 * k), np.zeros(steps),
                                       np.full(steps, 5.0)], 1) for k in range(n)]).astype(np.float32)
    ts = TrajectorySet(phi=rng.standard_normal((n, 6)), offsets=np.arange(n + 1) * steps, states=states,
                       meta={"state_names": ["x_m", "y_m", "yaw_rad", "speed_kmh"]})
    ts.save(tmp_path / "set.npz")
    run_dir = tmp_path / "study"
    argv = [sys.executable, "-m", "prefnav.cli", "learn", "--user", "web", "--trajectories", str(tmp_path / "set.npz"),
            "--out", str(run_dir), "--queries", "3", "--samples", "200"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=_ctrl_c_works)
    try:
        url = None
        deadline = time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            m = re.search(r"(http://\S+)", line)
            url = m.group(1) if m else None
        state = httpx.get(url.split("?")[0] + "api/state", params={"token": url.split("token=")[1]}, timeout=30)
        assert state.json()["n_answered"] == 0
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=90)  # exit joins a belief warm-up still compiling (up to 60 s)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError(f"learn --user web did not exit on SIGINT; stderr: {proc.communicate()[1]}") from None
    assert proc.returncode == 130
    assert f"prefnav serve --session {run_dir}" in err
    assert json.loads((run_dir / "serve.json").read_text())["port"] == int(url.split(":")[2].split("/")[0])
    assert (run_dir / ".token").read_text().strip() == url.split("token=")[1]
    # the study exists: a second learn into it says how to answer the rest
    again = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and f"prefnav serve --session {run_dir}" in again.stderr
