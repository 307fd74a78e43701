"""Forward camera: homography, sky/ground/walls placement, resolutions."""

import math

import numpy as np
import pytest

from prefnav.sim.camera import ForwardCamera
from prefnav.sim.town import CLASS_COLORS, ROAD, TownSpec, build_town

TOWN = build_town(TownSpec())


def test_scalar_homography_matches_matrix_product():
    cam = ForwardCamera(TOWN, (48, 64))
    for x, y, yaw in [(100.0, 120.0, 0.3), (50.0, 60.0, -2.0), (10.0, 200.0, 3.1)]:
        assert np.allclose(cam.homography(x, y, yaw), cam.homography_reference(x, y, yaw))


def test_ground_point_ahead_projects_below_centre():
    cam = ForwardCamera(TOWN, (64, 64))
    x, y, yaw = 100.0, 100.0, 0.7
    d = 12.0
    px = x + (cam.params.forward_m + d) * math.cos(yaw)
    py = y + (cam.params.forward_m + d) * math.sin(yaw)
    g = cam._ground_mpp
    uvw = cam.homography(x, y, yaw) @ np.array([px / g - 0.5, py / g - 0.5, 1.0])
    u, v = uvw[:2] / uvw[2]
    assert u == pytest.approx(cam.cx, abs=1e-6)
    assert cam.horizon_row < v < 64
    # a point to the car's left lands left of centre
    lx, ly = px - 3 * math.sin(yaw), py + 3 * math.cos(yaw)
    uvw = cam.homography(x, y, yaw) @ np.array([lx / g - 0.5, ly / g - 0.5, 1.0])
    assert uvw[0] / uvw[2] < cam.cx


@pytest.mark.parametrize("hw", [(64, 64), (120, 160), (640, 640)])
def test_render_shapes_sky_and_road(hw):
    cam = ForwardCamera(TOWN, hw)
    x, y, yaw = TOWN.spawn[0]
    img = cam.render(x, y, yaw)
    assert img.shape == (*hw, 3) and img.dtype == np.uint8
    top = img[0].astype(int)
    assert (top[:, 2] > top[:, 0]).mean() > 0.5  # mostly blue sky (or walls) in the top row
    bottom = img[-1, hw[1] // 2].astype(int)
    assert np.abs(bottom - CLASS_COLORS[ROAD].astype(int)).max() < 25  # road right in front


def test_walls_appear_when_facing_a_building():
    cam = ForwardCamera(TOWN, (64, 64))
    x0, y0, x1, y1, h = TOWN.buildings[np.argmax(TOWN.buildings[:, 4])]
    cx = (x0 + x1) / 2
    # stand 20 m south of the building, looking north, and 20 m away looking south (away from it)
    facing = cam.render(cx, y0 - 20.0 - cam.params.forward_m, math.pi / 2)
    away = cam.render(cx, y0 - 20.0, -math.pi / 2)
    col = facing[int(cam.horizon_row) - 3, 32].astype(int)
    assert np.abs(col - away[int(cam.horizon_row) - 3, 32].astype(int)).max() > 20


def test_render_returns_fresh_arrays():
    cam = ForwardCamera(TOWN, (32, 32))
    a = cam.render(*TOWN.spawn[0])
    b = cam.render(*TOWN.spawn[5])
    assert a is not b and not np.array_equal(a, b)


def test_the_camera_puts_opencv_on_one_thread_by_default():
    import cv2

    from prefnav.sim.camera import ForwardCamera
    from prefnav.sim.town import TownSpec, build_town

    town = build_town(TownSpec())
    cv2.setNumThreads(2)
    ForwardCamera(town, (32, 32), cv2_threads=None)
    assert cv2.getNumThreads() == 2  # None leaves it alone
    ForwardCamera(town, (32, 32))
    assert cv2.getNumThreads() == 1
