"""Fixtures for the UI tests; helpers live in ui_sets.py beside this file."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from browsing import CHROMIUM, CHROMIUM_ARGS  # noqa: E402  (beside this file)
from ui_sets import make_session  # noqa: E402


@pytest.fixture(scope="session")
def town_trajset():
    """Ten trajectories from the real generator (modular, special and random policies) in the town."""
    pytest.importorskip("cv2")
    generation = pytest.importorskip("prefnav.generation")
    return generation.generate_set(generation.GenerationConfig(n=10, town={"max_steps": 200}), seed=1)


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium (Debian's, never a downloaded one), one per test module."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def media_template(town_trajset, tmp_path_factory):
    """The town set's media rendered once; each test's run folder starts with a copy (as on resuming)."""
    from prefnav.ui.media import MediaCache

    folder = tmp_path_factory.mktemp("media")
    cache = MediaCache(town_trajset, folder)
    for i in range(town_trajset.n):
        cache.manifest(i)
    return folder


@pytest.fixture
def new_study(tmp_path, town_trajset, media_template):
    """make(name, **session settings) → a run folder with a study on the town set and its media."""
    def make(name: str = "run", **kw) -> Path:
        run_dir = tmp_path / name
        make_session(run_dir, town_trajset, **kw)
        shutil.copytree(media_template, run_dir / "media")
        return run_dir

    return make
