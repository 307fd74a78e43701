"""sim.ranges: free distances along beams, against hand geometry and a fine brute-force march on the real town."""

import math

import numpy as np
import pytest

from prefnav.sim.ranges import RANGE_MAX_M, beam_angles, free_ranges_m


def test_beam_angles_spread_over_the_half_plane_ahead():
    np.testing.assert_allclose(beam_angles(5), np.deg2rad([-90, -45, 0, 45, 90]))
    np.testing.assert_allclose(beam_angles(1), [0.0])
    with pytest.raises(ValueError):
        beam_angles(0)


def test_a_wall_ahead_and_the_map_edges():
    blocked = np.zeros((100, 100), dtype=bool)  # 25 m x 25 m at 0.25 m a pixel
    blocked[:, 60:] = True  # a wall from x = 15 m
    r = free_ranges_m(blocked, 0.25, 10.0, 12.5, 0.0, beam_angles(5))
    # ahead: the wall 5 m away (the last free step before it); at 45°: 5 / cos 45°; sideways: the map's edges
    np.testing.assert_allclose(r, [12.5, 5 * math.sqrt(2), 5.0, 5 * math.sqrt(2), 12.5], atol=1e-9)
    far = free_ranges_m(np.zeros((400, 400), dtype=bool), 0.25, 50.0, 50.0, 0.0, beam_angles(3), max_m=10.0)
    np.testing.assert_allclose(far, 10.0)  # free as far as the beams reach
    assert np.all(free_ranges_m(blocked, 0.25, 20.0, 12.5, 0.0, beam_angles(3)) == 0.0)  # standing in the wall


def test_matches_a_fine_march_on_town10hd():
    from prefnav.sim.town10hd import load_town10hd

    town = load_town10hd()
    rng = np.random.default_rng(0)
    angles = beam_angles(9)
    h, w = town.blocked.shape
    checked = 0
    for x, y, yaw in town.spawn[rng.choice(len(town.spawn), 12, replace=False), :3]:
        r = free_ranges_m(town.blocked, town.mpp, float(x), float(y), float(yaw), angles)
        assert np.all((r >= 0) & (r <= RANGE_MAX_M))
        for a, got in zip(angles, r, strict=True):
            t = np.arange(0.01, RANGE_MAX_M, 0.01)
            col = np.floor((x + t * math.cos(yaw + a)) / town.mpp).astype(int)
            row = np.floor((y + t * math.sin(yaw + a)) / town.mpp).astype(int)
            out = (col < 0) | (col >= w) | (row < 0) | (row >= h)
            hit = out | town.blocked[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)]
            want = t[np.argmax(hit)] if hit.any() else RANGE_MAX_M
            assert want - 0.01 - 1e-9 <= got <= want + 1e-9  # the exact entry, to the reference's 1 cm step
            checked += 1
    assert checked == 12 * 9
