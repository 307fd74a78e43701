"""`prefnav bench sim --preset smoke` runs and reports both configurations."""

import importlib.util
import re

from prefnav.bench.sim import measure_steps_per_cpu_s, modular_success
from prefnav.cli import main
from prefnav.sim.env import TownConfig


def _row(out: str, label: str) -> list[float]:
    """The numbers of a table row: median, min, max."""
    line = next(ln for ln in out.splitlines() if label in ln)
    return [float(v.replace(",", "")) for v in re.findall(r"[\d,]+(?:\.\d+)?", line.split(label, 1)[1])]


def test_bench_sim_smoke(capsys):
    assert main(["bench", "sim", "--preset", "smoke", "--steps", "300", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    for label in ("camera 64x64", "no camera"):
        median, lo, hi = _row(out, label)
        assert 0 < lo <= median <= hi
    assert _row(out, "camera 64x64")[0] < _row(out, "no camera")[0]  # rendering the camera costs CPU
    rate, counts = modular_success(TownConfig(), 1)  # the same seeded episode the bench drove
    assert f"modular driver: success rate {rate:.0%} over 1 episodes {counts}" in out
    for name, module in (("MetaDrive", "metadrive"), ("highway-env", "highway_env")):
        status = "installed (not benchmarked here)" if importlib.util.find_spec(module) else "not installed"
        assert f"{name}: {status}" in out


def test_measure_counts_steps_per_cpu_second(monkeypatch):
    """The rate is the steps taken over the process CPU seconds between the first and the last step, resets
    included (an episode that ends is reset and driving goes on)."""
    import time

    from prefnav.sim.env import TownEnv

    clock = iter([10.0, 12.5])
    monkeypatch.setattr(time, "process_time", lambda: next(clock))
    calls = {"step": 0, "reset": 0}
    step, reset = TownEnv.step, TownEnv.reset

    def counting_step(self, action):
        calls["step"] += 1
        return step(self, action)

    def counting_reset(self, **kw):
        calls["reset"] += 1
        return reset(self, **kw)

    monkeypatch.setattr(TownEnv, "step", counting_step)
    monkeypatch.setattr(TownEnv, "reset", counting_reset)
    rate = measure_steps_per_cpu_s(TownConfig(camera=False, max_steps=30), 200)
    assert calls["step"] == 200 and calls["reset"] >= 200 // 30  # episodes of at most 30 steps, reset each time
    assert rate == 200 / 2.5


def test_bad_bench_args(capsys):
    assert main(["bench", "sim", "--steps", "0"]) == 2


def _fake(monkeypatch):
    import importlib.util
    import sys
    from pathlib import Path

    name = "prefnav_tests_fake_carla"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).parents[1] / "sim" / "fake_carla.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    fake = sys.modules[name]
    monkeypatch.setitem(sys.modules, "carla", fake)
    return fake.reset_server()


def test_bench_sim_on_carla_reports_wall_and_cpu_rates(monkeypatch, capsys):
    srv = _fake(monkeypatch)
    argv = ["bench", "sim", "--sim", "carla", "--preset", "smoke", "--steps", "80", "--episodes", "1",
            "--camera-hw", "16", "16", "--carla-timeout-s", "0.5"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "CarlaEnv on localhost:2000" in out and "camera 16x16" in out and "no camera" in out
    assert "steps/s (wall)" in out and "client CPU" in out and "success rate" in out
    assert srv.alive_actors() == [] and srv.settings.synchronous_mode is False


def test_bench_sim_on_an_unreachable_carla_exits_2(monkeypatch, capsys):
    _fake(monkeypatch)
    assert main(["bench", "sim", "--sim", "carla", "--steps", "5", "--carla-port", "2999",
                 "--carla-timeout-s", "0.5"]) == 2
    err = capsys.readouterr().err
    assert "localhost:2999" in err and "Traceback" not in err


def test_bench_sim_on_town10hd(capsys):
    assert main(["bench", "sim", "--sim", "town10hd", "--preset", "smoke", "--steps", "200", "--episodes", "0"]) == 0
    out = capsys.readouterr().out
    assert "Town10HDEnv steps per CPU-second" in out
    assert 0 < _row(out, "camera 64x64")[0] < _row(out, "no camera")[0]
    assert main(["bench", "sim", "--sim", "town10hd", "--town-seed", "3"]) == 2
