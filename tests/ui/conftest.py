"""Fixtures for the UI tests; helpers live in ui_sets.py beside this file."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="session")
def town_trajset():
    """Ten trajectories from the real generator (modular, special and random policies) in the town."""
    pytest.importorskip("cv2")
    generation = pytest.importorskip("prefnav.generation")
    return generation.generate_set(generation.GenerationConfig(n=10, town={"max_steps": 200}), seed=1)
