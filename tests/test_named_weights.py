"""named_weights: the one preset registry and matching weights to a feature set by name."""

import numpy as np
import pytest

from prefnav.cli import CliError
from prefnav.commands.common import parse_weights
from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PERSONAS_RAW
from prefnav.named_weights import PRESETS, align, check_names, get_preset, highway_linear_weights, mismatch


def test_align_reorders_by_name_and_names_the_difference():
    np.testing.assert_array_equal(align([1, 2, 3], ("a", "b", "c"), ("c", "a", "b")), [3, 1, 2])
    assert mismatch(("a", "b"), ("a", "b")) == ""
    assert mismatch(("a", "x"), ("a", "b")) == "missing ['b']; extra ['x']"
    with pytest.raises(ValueError, match=r"not \['a', 'b', 'c'\]: missing \['c'\]"):
        align([1, 2], ("a", "b"), ("a", "b", "c"))
    with pytest.raises(ValueError, match="twice"):
        check_names(("a", "a"))
    with pytest.raises(ValueError, match="non-empty strings"):
        check_names(("a", ""))


def test_registry():
    assert {"hand", "paper", "navigator", "cautious", "hurried", "highway"} <= set(PRESETS)
    assert get_preset("hand").units == "scaled" and get_preset("navigator").units == "raw"
    with pytest.raises(ValueError, match="known: cautious"):
        get_preset("reckless")


def test_highway_weights_are_its_normalised_reward():
    # lmap(r, [-1, 0.5], [0, 1]) = (r + 1) / 1.5 with r = -collision + 0.1 right_lane + 0.4 high_speed
    w = np.array(highway_linear_weights())
    terms = np.array([[0.0, 1.0, 0.5, 1.0], [1.0, 0.0, 1.0, 1.0], [0.0, 0.5, 0.0, 1.0]])
    r = -terms[:, 0] + 0.1 * terms[:, 1] + 0.4 * terms[:, 2]
    np.testing.assert_allclose(terms @ w, (r + 1) / 1.5)
    with pytest.raises(ValueError, match="empty"):
        highway_linear_weights({"collision_reward": 1.0, "right_lane_reward": 0.0, "high_speed_reward": 0.0})


def test_parse_weights_by_names_or_by_count():
    names = ("progress", "energy", "crash", "goal")
    w, units = parse_weights("crash=2,goal=3,progress=1,energy=0.5", names, 0)
    np.testing.assert_array_equal(w, [1, 0.5, 2, 3])
    assert units == "scaled"
    w, units = parse_weights("navigator", FEATURE_NAMES[::-1], 0)  # a preset, matched by name
    np.testing.assert_array_equal(w, PERSONAS_RAW["navigator"][::-1])
    assert units == "raw"
    np.testing.assert_array_equal(parse_weights("hand", 6, 0)[0], HAND_DESIGNED_WEIGHTS)  # only a count: as before
    np.testing.assert_array_equal(parse_weights("1,2,3,4", names, 0)[0], [1, 2, 3, 4])
    for spec, match in (("navigator", r"missing \['progress'"), ("crash=2,goal=3", r"missing \['progress', 'energy'"),
                        ("crash=2,crash=3,goal=1,progress=1", "given twice|missing"), ("1,2", "has 2 numbers"),
                        ("crash=x,goal=3,progress=1,energy=1", "could not convert"),
                        ("a,b", "not a list of numbers")):
        with pytest.raises(CliError, match=match):
            parse_weights(spec, names, 0)
    with pytest.raises(CliError, match="needs the trajectory set's feature names"):
        parse_weights("crash=2", 4, 0)
