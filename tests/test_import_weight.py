"""What the light paths load: `import prefnav`, building the CLI (`prefnav --help`) and `prefnav check RUN`.

Each runs in a fresh interpreter, which then lists the heavy modules it holds; a heavy import added at the top of a
module on one of these paths (or an import of such a module) shows up here.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import prefnav

# none of these loads on any light path: the RL stack, the simulators' image and CARLA libraries, plots, the web
HEAVY = ("torch", "stable_baselines3", "sbx", "flax", "cv2", "imageio", "matplotlib", "fastapi", "uvicorn",
         "starlette", "pydantic", "ray", "carla")
JAX = ("jax", "jaxlib", "blackjax", "scipy", "rich")  # prefnav check's own: kept off `import prefnav` and --help

HELP = """
import contextlib, io
from prefnav import cli
with contextlib.redirect_stdout(io.StringIO()):
    try:
        cli.main(["--help"])
    except SystemExit:
        pass
"""

CHECK = """
import contextlib, io, sys
from prefnav import cli
out = io.StringIO()
with contextlib.redirect_stdout(out):
    rc = cli.main(["check", sys.argv[1]])
assert rc == 0 and "clean" in out.getvalue(), (rc, out.getvalue())
"""


def loaded(code: str, *argv: str) -> set[str]:
    """The top-level names of the modules a fresh interpreter holds after running `code`."""
    code += "\nimport json, sys\nprint('\\n' + json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    run = tmp_path_factory.mktemp("weight") / "run"
    trajset = prefnav.synthetic_set(12, 4, np.random.default_rng(0))
    session = prefnav.PreferenceSession.create(run, trajset, prefnav.SessionConfig(n_queries=3, n_samples=200,
                                                                                   belief="reference"))
    prefnav.run_simulated(session, prefnav.SoftmaxUser(np.ones(trajset.phi.shape[1])), seed=0)
    assert session.n_answered == 3
    session.write_weights()  # a complete study has its weights.json (check compares it with the answers)
    session.close()
    return run


def test_import_prefnav_loads_numpy_and_gymnasium_only():
    mods = loaded("import prefnav")
    assert {"prefnav", "numpy", "gymnasium"} <= mods
    assert not mods & {*HEAVY, *JAX}, sorted(mods & {*HEAVY, *JAX})


def test_the_cli_help_loads_no_heavy_module():
    mods = loaded(HELP)
    assert "prefnav" in mods and "argparse" in mods
    assert not mods & {*HEAVY, *JAX}, sorted(mods & {*HEAVY, *JAX})


def test_prefnav_check_loads_the_core_and_no_adapter_stack(study):
    mods = loaded(CHECK, str(study))
    assert "jax" in mods  # it reads the study's belief: the core is loaded, and the check ran
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))


def test_the_probe_sees_a_heavy_import():
    """The subprocess probe itself: a module imported on the path is listed (the tests above would catch it)."""
    assert "json" in loaded("import prefnav, json") and "fractions" in loaded("import fractions")
