"""`import prefnav`: the public names, the Gymnasium ids, an in-memory study, and the README's library example."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import prefnav

README = Path(__file__).parents[1] / "README.md"


def test_public_names_resolve_and_unknown_names_raise():
    for name in prefnav.__all__:
        assert getattr(prefnav, name) is not None, name
    assert prefnav.PreferenceSession.__name__ == "PreferenceSession"
    assert "mutual_information" in prefnav.OPTIMIZERS and "nuts" in prefnav.BELIEFS
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        prefnav.nope  # noqa: B018


def test_import_prefnav_registers_the_envs_without_importing_the_simulator():
    code = ("import sys, prefnav, gymnasium; "
            "assert 'prefnav/Town-v0' in gymnasium.registry and 'prefnav/Carla-v0' in gymnasium.registry; "
            "assert 'prefnav.sim.env' not in sys.modules and 'jax' not in sys.modules; "
            "env = gymnasium.make('prefnav/Town-v0', config={'camera': False}); env.reset(seed=0); "
            "print(type(env.unwrapped).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "TownEnv"


def test_in_memory_study_matches_one_in_a_run_folder(tmp_path):
    ts = prefnav.synthetic_set(10, 4, np.random.default_rng(0), names=("a", "b", "c", "d"))
    cfg = prefnav.SessionConfig(n_queries=5, n_samples=200, seed=3)
    user = prefnav.SoftmaxUser(np.array([0.5, -0.5, 0.5, 0.5]))
    mem = prefnav.PreferenceSession.in_memory(ts, cfg)
    disk = prefnav.PreferenceSession.create(tmp_path / "run", ts, cfg)
    prefnav.run_simulated(mem, user, seed=1)
    prefnav.run_simulated(disk, user, seed=1)
    assert mem.answers == disk.answers and mem.done and mem.run_dir is None
    np.testing.assert_allclose(mem.estimate().mean, disk.estimate().mean)
    assert mem.undo() == disk.undo()
    assert not any(tmp_path.glob("*.jsonl")) and (tmp_path / "run" / "answers.jsonl").is_file()
    with pytest.raises(ValueError, match="give write_weights a path"):
        mem.write_weights()
    assert mem.write_weights(tmp_path / "w.json").is_file()


def test_the_readme_library_example_runs():
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    example = next(b for b in blocks if "import prefnav" in b or "from prefnav import" in b)
    assert len(example.strip().splitlines()) <= 20
    out = subprocess.run([sys.executable, "-c", example], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "cosine" in out.stdout
    cos = float(re.search(r"cosine ([0-9.]+)", out.stdout).group(1))
    assert cos > 0.8  # 20 queries on 4 features recover the person's weights
