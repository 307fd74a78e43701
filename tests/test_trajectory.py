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


def test_concat_appends_drives_of_the_same_world_and_refuses_another():
    import numpy as np
    import pytest

    from prefnav.generation import GenerationConfig, generate_set

    cfg = GenerationConfig(n=4, protocol="paper", town={"max_steps": 40, "blocks": (2, 2)})
    a, b = generate_set(cfg, seed=0), generate_set(cfg, seed=1)
    both = a.concat(b)
    assert both.n == 8 and both.kinds == a.kinds + b.kinds and both.outcomes == a.outcomes + b.outcomes
    np.testing.assert_array_equal(both.states[both.steps(5)], b.states[b.steps(1)])  # per-step records follow
    assert both.meta["start"] == a.meta["start"] + b.meta["start"] and both.meta["seed"] == a.meta["seed"]
    other = generate_set(GenerationConfig(n=2, protocol="paper", town={"max_steps": 40, "blocks": (3, 2)}), seed=0)
    with pytest.raises(ValueError, match="town_config"):
        a.concat(other)
    bare = type(b)(phi=b.phi, feature_names=b.feature_names, meta=b.meta)
    with pytest.raises(ValueError, match="per-step"):
        a.concat(bare)
