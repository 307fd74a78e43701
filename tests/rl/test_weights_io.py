import json

import numpy as np
import pytest

from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PAPER_LEARNED_WEIGHTS
from prefnav.rl.weights_io import load_weights


def _write(tmp_path, **fields):
    data = {"feature_names": list(FEATURE_NAMES), "w_scaled": [0.1] * 6, "w_raw": [0.5, 1, 2, 3, 4, 5],
            "scale": [1] * 6, **fields}
    path = tmp_path / "weights.json"
    path.write_text(json.dumps(data))
    return path


def test_presets():
    np.testing.assert_array_equal(load_weights("hand").array, HAND_DESIGNED_WEIGHTS)
    np.testing.assert_array_equal(load_weights("paper").array, PAPER_LEARNED_WEIGHTS)


def test_file_uses_w_raw(tmp_path):
    w = load_weights(_write(tmp_path))
    np.testing.assert_array_equal(w.array, [0.5, 1, 2, 3, 4, 5])
    assert w.source.endswith("weights.json")


@pytest.mark.parametrize("fields, match", [
    ({"feature_names": ["a"] * 6}, "feature_names"),
    ({"feature_names": list(FEATURE_NAMES)[::-1]}, "feature_names"),
    ({"w_raw": [1, 2, 3]}, "6 weights"),
    ({"w_raw": [1, 2, 3, 4, 5, float("nan")]}, "finite"),
    ({"w_raw": ["x"] * 6}, "numbers"),
])
def test_bad_files(tmp_path, fields, match):
    with pytest.raises(ValueError, match=match):
        load_weights(_write(tmp_path, **fields))


def test_missing_and_not_json(tmp_path):
    with pytest.raises(ValueError, match="neither"):
        load_weights(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        load_weights(bad)
    no_raw = tmp_path / "noraw.json"
    no_raw.write_text(json.dumps({"feature_names": list(FEATURE_NAMES)}))
    with pytest.raises(ValueError, match="w_raw"):
        load_weights(no_raw)
