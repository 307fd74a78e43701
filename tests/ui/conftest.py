"""Fixtures for the UI tests: real preference sessions on small trajectory sets, and a live server."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from prefnav.session import PreferenceSession, SessionConfig  # noqa: E402
from prefnav.trajectory import synthetic_set  # noqa: E402

TOKEN = "test-token-123"


def make_session(run_dir: Path, trajset=None, *, n_queries: int = 4, weak: bool = False,
                 n_samples: int = 200, seed: int = 0) -> PreferenceSession:
    trajset = trajset if trajset is not None else synthetic_set(12, 6, np.random.default_rng(seed))
    cfg = SessionConfig(n_queries=n_queries, optimizer="mutual_information", belief="nuts", batch_size=1,
                        beta=1.0, weak=weak, n_samples=n_samples, seed=seed)
    return PreferenceSession.create(run_dir, trajset, cfg)


@pytest.fixture(scope="session")
def town_trajset():
    pytest.importorskip("cv2")
    pytest.importorskip("gymnasium")
    from ui_sets import town_set

    return town_set(10, 150)
