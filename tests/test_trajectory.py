import numpy as np
import pytest

from prefnav.trajectory import TrajectoryFileError, TrajectorySet, synthetic_set


def test_roundtrip_with_steps(tmp_path):
    rng = np.random.default_rng(0)
    offsets = np.array([0, 3, 5])
    ts = TrajectorySet(phi=rng.standard_normal((2, 6)), kinds=("modular", "random"), outcomes=("success", ""),
                       offsets=offsets, states=rng.standard_normal((5, 4)).astype(np.float32),
                       actions=rng.standard_normal((5, 2)).astype(np.float32), step_phi=rng.standard_normal((5, 6)),
                       meta={"state_names": ["x", "y", "yaw", "v"], "starts": [1, 2]})
    ts.save(tmp_path / "t.npz")
    back = TrajectorySet.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.phi, ts.phi)
    np.testing.assert_array_equal(back.states, ts.states)
    assert back.kinds == ts.kinds and back.length(0) == 3
    assert back.meta == {**ts.meta, "meta_version": 2, "source": "custom"}  # written in the declared form
    assert back.fingerprint() == ts.fingerprint()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_features_rejected(bad):
    phi = np.ones((3, 6))
    phi[1, 2] = bad
    with pytest.raises(TrajectoryFileError, match="trajectories \\[1\\]"):
        TrajectorySet(phi=phi)


def test_shape_checks():
    with pytest.raises(TrajectoryFileError):
        TrajectorySet(phi=np.ones((1, 6)))
    with pytest.raises(TrajectoryFileError, match="feature names"):
        TrajectorySet(phi=np.ones((3, 4)))
    with pytest.raises(TrajectoryFileError, match="offsets"):
        TrajectorySet(phi=np.ones((2, 6)), offsets=np.array([0, 2]))


def test_corrupt_files(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(TrajectoryFileError, match="not a readable"):
        TrajectorySet.load(tmp_path / "junk.npz")
    with pytest.raises(TrajectoryFileError, match="no trajectory set"):
        TrajectorySet.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", a=np.ones(3))
    with pytest.raises(TrajectoryFileError, match="not a prefnav"):
        TrajectorySet.load(tmp_path / "other.npz")


def test_synthetic_set_names():
    ts = synthetic_set(10, 3, np.random.default_rng(1))
    assert ts.feature_names == ("f0", "f1", "f2") and ts.phi.shape == (10, 3)
