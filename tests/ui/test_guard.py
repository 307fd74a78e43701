"""The Guard in front of every route, on a real server: a body is refused before it is read (no token, or too
large), every route needs the token (reads too), and the Host header is checked on any bound address."""

from __future__ import annotations

import json
import socket

import httpx
import pytest
from ui_sets import make_session

from prefnav.ui.app import start_server

MB = 1 << 20
MAX_BODY = 64 * 1024  # ui.app.MAX_BODY, the cap on any request body


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("guard") / "run"
    server = start_server(make_session(run_dir), "127.0.0.1", 0, run_dir=run_dir)
    yield server, run_dir
    server.stop()


def _head(port: int, path: str, extra: str) -> bytes:
    return (f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n{extra}"
            "\r\n").encode()


def _status_within(sock: socket.socket, seconds: float) -> int:
    """The status of the response that arrives within `seconds` (AssertionError when none does)."""
    sock.settimeout(seconds)
    try:
        line = sock.recv(4096).split(b"\r\n", 1)[0]
    except TimeoutError:
        raise AssertionError(f"no response in {seconds} s: the server waits for the rest of the body") from None
    return int(line.split()[1])


@pytest.mark.parametrize("path", ["/api/answer", "/api/timing"])
def test_a_huge_body_without_the_token_is_refused_before_it_is_read(served, path):
    server, run_dir = served
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:
        sock.sendall(_head(server.port, path, f"Content-Length: {256 * MB}\r\n") + b" " * (64 * 1024))
        assert _status_within(sock, 5) == 403  # the other 255.9 MB were never sent
    assert not (run_dir / "answers.jsonl").exists() and not (run_dir / "ui_timings.jsonl").exists()


def test_a_body_over_the_cap_is_refused_unread_even_with_the_token(served):
    server, run_dir = served
    token = f"X-Prefnav-Token: {server.token}\r\n"
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:  # announced
        sock.sendall(_head(server.port, "/api/answer", f"{token}Content-Length: {256 * MB}\r\n") + b" " * 1024)
        assert _status_within(sock, 5) == 413
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:  # chunked: no length told
        sock.sendall(_head(server.port, "/api/timing", f"{token}Transfer-Encoding: chunked\r\n"))
        for _ in range(2 * MAX_BODY // 4096):
            sock.sendall(b"1000\r\n" + b" " * 4096 + b"\r\n")  # and never the last chunk
        assert _status_within(sock, 5) == 413
    assert not (run_dir / "answers.jsonl").exists() and not (run_dir / "ui_timings.jsonl").exists()
    st = httpx.get(f"http://127.0.0.1:{server.port}/api/state", headers={"X-Prefnav-Token": server.token}).json()
    r = httpx.post(f"http://127.0.0.1:{server.port}/api/timing", headers={"X-Prefnav-Token": server.token},
                   json={"query_id": st["query"]["id"], "roundtrip_ms": 5.0})
    assert r.status_code == 200  # a body of the page's size still goes through


def test_streaming_256_mb_without_the_token_leaves_the_memory_flat(served):
    server, _ = served
    chunk = b" " * MB
    before = rss_mb()
    r = httpx.post(f"http://127.0.0.1:{server.port}/api/answer", content=(chunk for _ in range(256)),
                   headers={"Content-Length": str(256 * MB), "Content-Type": "application/json"}, timeout=60)
    grown = rss_mb() - before
    assert grown < 64, f"the server kept the body it refused: {grown:.0f} MB more"
    assert r.status_code == 403 and "token" in r.json()["detail"]


ROUTES = ["/", "/static/app.js", "/api/state", "/api/media/0", "/api/weights.json", "/media/0/camera.jpg",
          "/media/town.png"]


def _get(port: int, path: str, host: str, headers: dict | None = None) -> httpx.Response:
    return httpx.get(f"http://127.0.0.1:{port}{path}", headers={"Host": host, **(headers or {})}, timeout=30)


def test_served_on_any_address_every_route_needs_the_token_and_a_host_of_this_machine(tmp_path):
    run_dir = tmp_path / "run"
    server = start_server(make_session(run_dir), "0.0.0.0", 0, run_dir=run_dir)
    port, token = server.port, {"X-Prefnav-Token": server.token}
    try:
        for path in ROUTES:  # DNS rebinding: another site's name, even with the token
            r = _get(port, path, "evil.example.com", token)
            assert r.status_code == 403 and "Host" in r.json()["detail"], path
        for path in ROUTES:  # this machine's address, no token: reads are refused too
            r = _get(port, path, f"127.0.0.1:{port}")
            assert r.status_code == 403 and "token" in r.json()["detail"], path
            assert "run_dir" not in r.text and str(run_dir) not in r.text
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"{socket.gethostname()}:{port}", f"0.0.0.0:{port}"):
            r = _get(port, "/api/state", host, token)
            assert r.status_code == 200 and r.json()["run_dir"] == str(run_dir), host
        # the printed link: the token in the URL opens the page and sets the cookie its own reads carry
        page = _get(port, f"/?token={server.token}", f"127.0.0.1:{port}")
        assert page.status_code == 200 and "Which drive do you prefer?" in page.text
        cookie = page.headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and server.token not in cookie
        jar = {"Cookie": cookie.split(";")[0]}
        assert _get(port, "/static/app.js", f"127.0.0.1:{port}", jar).status_code == 200
        assert _get(port, "/api/state", f"127.0.0.1:{port}", jar).status_code == 200
        assert _get(port, "/api/state", f"127.0.0.1:{port}", {"Cookie": "prefnav-x=y"}).status_code == 403
        qid = _get(port, "/api/state", f"127.0.0.1:{port}", token).json()["query"]["id"]
        write = httpx.post(f"http://127.0.0.1:{port}/api/answer?token={server.token}", headers=jar,
                           json={"query_id": qid, "answer": 1})
        assert write.status_code == 403  # writes need the token in the header: neither the URL nor the cookie
        assert not (run_dir / "answers.jsonl").exists()
    finally:
        server.stop()


def test_allowed_hosts_are_accepted_besides_this_machines(tmp_path):
    run_dir = tmp_path / "run"
    server = start_server(make_session(run_dir), "0.0.0.0", 0, run_dir=run_dir, allowed_hosts=("study.example.org",))
    port, token = server.port, {"X-Prefnav-Token": server.token}
    try:
        assert _get(port, "/api/state", f"study.example.org:{port}", token).status_code == 200
        assert _get(port, "/api/state", "Study.Example.Org.", token).status_code == 200
        assert _get(port, "/api/state", "other.example.org", token).status_code == 403
        assert _get(port, "/api/state", f"127.0.0.1:{port}", token).status_code == 200
    finally:
        server.stop()
    loopback = start_server(make_session(tmp_path / "lo"), "127.0.0.1", 0, run_dir=tmp_path / "lo")
    try:  # on loopback only loopback names, as before: not even this machine's other names
        assert _get(loopback.port, "/api/state", "evil.example.com", {"X-Prefnav-Token": loopback.token}
                    ).status_code == 403
        assert json.loads(_get(loopback.port, "/api/state", "localhost", {"X-Prefnav-Token": loopback.token}
                               ).text)["n_answered"] == 0
    finally:
        loopback.stop()
