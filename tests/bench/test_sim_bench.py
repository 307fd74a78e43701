"""`prefnav bench sim --preset smoke` runs and reports both configurations."""

from prefnav.bench.sim import measure_steps_per_cpu_s
from prefnav.cli import main
from prefnav.sim.env import TownConfig


def test_bench_sim_smoke(capsys):
    assert main(["bench", "sim", "--preset", "smoke", "--steps", "300", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "camera 64x64" in out and "no camera" in out and "MetaDrive" in out and "success rate" in out


def test_measure_returns_positive_rate():
    assert measure_steps_per_cpu_s(TownConfig(camera=False), 200) > 0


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
