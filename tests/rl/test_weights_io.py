import json

import numpy as np
import pytest

from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PAPER_LEARNED_WEIGHTS, PERSONAS_RAW
from prefnav.named_weights import PRESETS
from prefnav.rl.weights_io import RewardWeights, load_weights


def _write(tmp_path, **fields):
    data = {"feature_names": list(FEATURE_NAMES), "w_scaled": [0.1] * 6, "w_raw": [0.5, 1, 2, 3, 4, 5],
            "scale": [1] * 6, **fields}
    path = tmp_path / "weights.json"
    path.write_text(json.dumps(data))
    return path


def test_presets_are_the_one_registry():
    np.testing.assert_array_equal(load_weights("hand").array, HAND_DESIGNED_WEIGHTS)
    np.testing.assert_array_equal(load_weights("paper").array, PAPER_LEARNED_WEIGHTS)
    for name, w in PERSONAS_RAW.items():  # `prefnav train --weights navigator` and `learn --true-weights navigator`
        got = load_weights(name, feature_names=FEATURE_NAMES)
        np.testing.assert_array_equal(got.array, w)
        assert got.feature_names == FEATURE_NAMES and PRESETS[name].units == "raw"
    hw = load_weights("highway")
    assert hw.feature_names == ("collision_reward", "right_lane_reward", "high_speed_reward", "on_road_reward")
    np.testing.assert_allclose(hw.array, [-2 / 3, 1 / 15, 4 / 15, 2 / 3])


def test_file_uses_w_raw(tmp_path):
    w = load_weights(_write(tmp_path))
    np.testing.assert_array_equal(w.array, [0.5, 1, 2, 3, 4, 5])
    assert w.source.endswith("weights.json") and w.feature_names == FEATURE_NAMES


def test_weights_are_matched_by_name_not_position(tmp_path):
    path = _write(tmp_path, feature_names=list(FEATURE_NAMES)[::-1])
    w = load_weights(path)
    assert w.feature_names == FEATURE_NAMES[::-1]
    np.testing.assert_array_equal(load_weights(path, feature_names=FEATURE_NAMES).array, [5, 4, 3, 2, 1, 0.5])
    four = _write(tmp_path, feature_names=["a", "b", "c", "d"], w_raw=[1, 2, 3, 4])
    assert load_weights(four, feature_names=("d", "c", "b", "a")).w_raw == (4.0, 3.0, 2.0, 1.0)
    with pytest.raises(ValueError, match=r"missing \['e'\]; extra \['a'\]"):
        load_weights(four, feature_names=("b", "c", "d", "e"))
    with pytest.raises(ValueError, match=r"missing \['success', .*extra \['a', 'b', 'c', 'd'\]"):
        load_weights(four, feature_names=FEATURE_NAMES)


@pytest.mark.parametrize("fields, match", [
    ({"feature_names": ["a"] * 6}, "twice"),
    ({"feature_names": "success"}, "feature_names"),
    ({"w_raw": [1, 2, 3]}, "3 weights for the 6 features"),
    ({"w_raw": [1, 2, 3, 4, 5, float("nan")]}, "finite"),
    ({"w_raw": [0] * 6}, "all zero"),
    ({"w_raw": ["x"] * 6}, "numbers"),
    ({"complete": False}, "not complete"),
])
def test_bad_files(tmp_path, fields, match):
    with pytest.raises(ValueError, match=match):
        load_weights(_write(tmp_path, **fields))


def test_incomplete_allowed_on_request(tmp_path):
    assert load_weights(_write(tmp_path, complete=False), allow_incomplete=True).w_raw[0] == 0.5


def test_missing_and_not_json(tmp_path):
    with pytest.raises(ValueError, match="neither a preset"):
        load_weights(tmp_path / "nope.json")
    with pytest.raises(ValueError, match="env's own reward"):
        load_weights("default")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        load_weights(bad)
    no_raw = tmp_path / "noraw.json"
    no_raw.write_text(json.dumps({"feature_names": list(FEATURE_NAMES)}))
    with pytest.raises(ValueError, match="w_raw"):
        load_weights(no_raw)


def test_reward_weights_value():
    w = RewardWeights((1.0, -2.0), "x", ("a", "b"))
    assert w.to_json() == {"feature_names": ["a", "b"], "w_raw": [1.0, -2.0], "source": "x"}
    assert RewardWeights(tuple(HAND_DESIGNED_WEIGHTS), source="config.json").feature_names == FEATURE_NAMES
    with pytest.raises(ValueError, match="2 weights for the 3 features"):
        RewardWeights((1.0, 2.0), "x", ("a", "b", "c"))
