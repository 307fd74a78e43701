"""Shared test settings: single-threaded numerics, a JAX compilation cache per machine."""

import os

import pytest

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def load_fake_carla():
    """The faithful fake `carla` module of tests/sim/fake_carla.py, imported once (as `fake_carla`, the name the
    tests in tests/sim import it by, so that there is one fake server)."""
    import importlib.util
    import sys
    from pathlib import Path

    name = "fake_carla"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).parent / "sim" / "fake_carla.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


@pytest.fixture
def fake_server(monkeypatch):
    """A fresh fake CARLA server installed as the `carla` module, with no CARLA_* variables in the environment."""
    import sys

    fake = load_fake_carla()
    srv = fake.reset_server()
    monkeypatch.setitem(sys.modules, "carla", fake)
    for var in ("CARLA_HOST", "CARLA_PORT", "CARLA_TOWN", "CARLA_TIMEOUT_S"):
        monkeypatch.delenv(var, raising=False)
    yield srv
    fake.SERVER.join_threads()
