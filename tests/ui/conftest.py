"""Fixtures for the UI tests; helpers live in ui_sets.py beside this file."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="session")
def town_trajset():
    pytest.importorskip("cv2")
    pytest.importorskip("gymnasium")
    from ui_sets import town_set

    return town_set(10, 150)
