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
