"""The declared TrajectorySet.meta schema: pre-schema sets are upgraded on load, writers that break it fail."""

import json

import numpy as np
import pytest

from prefnav import set_meta
from prefnav.states import speed_kmh, step_dt
from prefnav.trajectory import TrajectoryFileError, TrajectorySet


def _set(meta, n=2, rows=3):
    rng = np.random.default_rng(0)
    return TrajectorySet(phi=rng.standard_normal((n, 6)), offsets=np.array([0, 2, rows]),
                         states=rng.standard_normal((rows, 4)).astype(np.float32), meta=meta)


def test_a_pre_schema_drive_set_is_read_with_the_step_time_it_was_driven_at(tmp_path):
    old = {"source": "town", "town_config": {"town_seed": 0}, "state_names": ["x_m", "y_m", "yaw_rad", "speed_kmh"]}
    up = set_meta.upgrade(old)
    assert up == {**old, "meta_version": 2, "dt_s": set_meta.LEGACY_DT_S}
    assert set_meta.upgrade(up) == up  # already declared: unchanged
    _set(up).save(tmp_path / "t.npz")
    assert TrajectorySet.load(tmp_path / "t.npz").meta["dt_s"] == 0.1


def test_readers_use_only_the_declared_names():
    ts = _set({"meta_version": 2, "source": "custom", "dt_s": 0.5, "state_names": ["x", "y", "yaw", "speed"]})
    assert step_dt(ts) == 0.5
    assert speed_kmh(ts, 0) is None  # "x", "y", "speed" are not declared names: not guessed at
    ts = _set({"meta_version": 2, "source": "custom", "dt_s": 0.5, "state_names": ["x_m", "y_m", "a", "b"]})
    st = ts.states[:2].astype(np.float64)
    expected = np.hypot(*np.diff(st[:, :2], axis=0).T) / 0.5 * 3.6
    np.testing.assert_allclose(speed_kmh(ts, 0), [expected[0], expected[0]])


@pytest.mark.parametrize("meta, key", [
    ({"dt_s": -1}, "dt_s"),
    ({"start_xy": [[0, 0]]}, "start_xy"),
    ({"goal_xy": [[0, 0], "here"]}, "goal_xy"),
    ({"state_names": "x_m"}, "state_names"),
    ({"source": "town"}, "town_config"),
    ({"source": "simulator"}, "source"),
])
def test_a_set_that_breaks_the_schema_is_refused_on_write_and_on_read(tmp_path, meta, key):
    full = {"meta_version": 2, "source": "custom", **meta}
    with pytest.raises(ValueError, match=key):
        _set(full).save(tmp_path / "bad.npz")
    _set({}).save(tmp_path / "t.npz")  # forge a file with the bad meta: the reader names the key
    with np.load(tmp_path / "t.npz") as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays["header_json"].tobytes().decode())
    header["meta"] = full
    arrays["header_json"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(tmp_path / "forged.npz", **arrays)
    with pytest.raises(TrajectoryFileError, match=key):
        TrajectorySet.load(tmp_path / "forged.npz")
