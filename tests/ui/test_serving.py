"""ui.serving.serve_study: the port's range, the warning for a host others can reach, "cannot listen on …"."""

import pytest

from prefnav.errors import UsageError
from prefnav.ui import address, serving


class FakeServer:
    url = "http://0.0.0.0:8123/?token=t"


def _serving_with(monkeypatch, outcome):
    """start_study_server replaced: it returns `outcome` (server, note) or raises it."""

    def start(session, host, port, run_dir, new_token=False, allowed_hosts=()):
        if isinstance(outcome, Exception):
            raise outcome
        return outcome

    monkeypatch.setattr(address, "start_study_server", start)


def test_a_host_others_can_reach_is_warned_about(monkeypatch, tmp_path):
    _serving_with(monkeypatch, (FakeServer(), "port 8000, where this study was served before, is taken"))
    said: list[str] = []
    server = serving.serve_study(None, "0.0.0.0", None, tmp_path, say=said.append)
    assert isinstance(server, FakeServer)
    assert said[0].startswith("warning: binding 0.0.0.0: anyone who can reach this address")
    assert said[1].startswith("port 8000")
    said.clear()
    serving.serve_study(None, "127.0.0.1", 8123, tmp_path, say=said.append)
    assert not any(line.startswith("warning") for line in said)


def test_a_port_it_cannot_listen_on_is_a_usage_error(monkeypatch, tmp_path):
    _serving_with(monkeypatch, OSError(98, "Address already in use"))
    with pytest.raises(UsageError, match=r"cannot listen on 127\.0\.0\.1:8123: Address already in use"):
        serving.serve_study(None, "127.0.0.1", 8123, tmp_path)
    with pytest.raises(UsageError, match=r"--port must be in 0\.\.65535, got 70000"):
        serving.serve_study(None, "127.0.0.1", 70000, tmp_path)


def test_importing_it_leaves_the_web_stack_unloaded():
    import subprocess
    import sys

    code = ("import sys; import prefnav.ui.serving, prefnav.commands.learn, prefnav.commands.loop; "
            "assert not {'fastapi', 'uvicorn', 'prefnav.ui.app'} & set(sys.modules), 'web stack'")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


def test_allowed_hosts_are_names_without_a_port():
    assert serving.check_allowed_hosts(["Study.Example.Org.", "[::1]", "10.0.0.7", "fd00::2"]) == (
        "study.example.org", "::1", "10.0.0.7", "fd00::2")
    assert serving.check_allowed_hosts(None) == ()
    for bad in ("", " ", "study.example.org:8080", "http://x", "a b", "x/y", "[::1]:80", "u@x"):
        with pytest.raises(UsageError, match="--allowed-host"):
            serving.check_allowed_hosts([bad])
