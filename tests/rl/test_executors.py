"""The executors' contract without a cluster: outcomes per job, failures as results, Ray's one-line errors."""

import socket
import subprocess
import sys

import pytest

from prefnav.errors import UsageError
from prefnav.rl.executors import InProcessExecutor, Outcome, RayExecutor, RaySettings, check_reachable, import_ray


def _half(x: int) -> float:
    if x == 3:
        raise ValueError("three is odd\nsecond line")
    return x / 2


def test_in_process_runs_every_job_in_order_and_a_failure_is_a_result():
    started = []
    outcomes = list(InProcessExecutor().map(_half, [2, 3, 4], started=started.append))
    assert started == [2, 3, 4] and [o.job for o in outcomes] == [2, 3, 4]
    assert [o.value for o in outcomes] == [1.0, None, 2.0] and [o.ok for o in outcomes] == [True, False, True]
    assert outcomes[1].error == "ValueError: three is odd" and "raise ValueError" in outcomes[1].traceback
    assert all(o.wall_s >= 0 and o.cpu_s >= 0 and o.host for o in outcomes)


def test_in_process_starts_each_job_just_before_it_runs():
    events = []
    ex = InProcessExecutor()
    for o in ex.map(lambda j: events.append(f"run {j}"), [1, 2], started=lambda j: events.append(f"start {j}")):
        events.append(f"done {o.job}")
    assert events == ["start 1", "run 1", "done 1", "start 2", "run 2", "done 2"]


def test_interrupts_are_not_results():
    def stop(_):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        list(InProcessExecutor().map(stop, [1]))


def test_settings_and_outcomes_are_validated():
    with pytest.raises(ValueError, match="num_cpus"):
        RaySettings(num_cpus=0)
    with pytest.raises(ValueError, match="local cluster"):
        RaySettings(address="10.0.0.1:6379", num_cpus=2)
    with pytest.raises(ValueError, match="empty"):
        RaySettings(address=" ")
    with pytest.raises(ValueError, match="gpus"):
        RaySettings(gpus=-1)
    with pytest.raises(ValueError, match="wall_s"):
        Outcome(job=1, wall_s=-1.0)


def test_a_missing_ray_is_one_line_with_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(UsageError, match=r"pip install 'prefnav\[ray\]'"):
        import_ray()
    with pytest.raises(UsageError, match="not installed"):
        RayExecutor().start()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_or_malformed_address_is_refused_at_once():
    with pytest.raises(UsageError, match="no Ray cluster answers at 127.0.0.1"):
        check_reachable(f"127.0.0.1:{_closed_port()}", timeout_s=2.0)
    for bad in ("10.0.0.1", "http://10.0.0.1:8265", "host:port"):
        with pytest.raises(UsageError, match="not HOST:PORT"):
            check_reachable(bad, timeout_s=2.0)


def test_nothing_imports_ray_unless_it_is_used():
    code = ("import sys; from prefnav import cli; cli.build_parser(); import prefnav.rl.executors, "
            "prefnav.rl.experiment, prefnav.commands.experiment; assert 'ray' not in sys.modules, 'ray'")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
