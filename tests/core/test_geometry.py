import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from icemap.config import CameraParams
from icemap.core.geometry import footprint, footprint_corners, pixel_to_world, vehicle_direction

W, H = 640, 480
# 90 degree fields of view at 1 m range: a 2 m x 2 m footprint
CAM = CameraParams(hfov_deg=90.0, vfov_deg=90.0)
POSE = {"width": W, "height": H, "x": 10.0, "y": 20.0, "range_m": 1.0}


def world(u, v, heading, camera=CAM):
    wx, wy = pixel_to_world(u, v, heading_deg=heading, camera=camera, **POSE)
    return np.round(np.stack([wx, wy], axis=-1), 9).tolist()


def test_footprint_formula():
    w, h = footprint(2.0, hfov_deg=80.0, vfov_deg=50.0)
    assert w == pytest.approx(4 * np.tan(np.radians(40)))
    assert h == pytest.approx(4 * np.tan(np.radians(25)))
    w, h = footprint(np.array([1.0, 3.0, np.nan]), hfov_deg=90.0, vfov_deg=60.0)
    np.testing.assert_allclose(w, [2.0, 6.0, np.nan])
    np.testing.assert_allclose(h, [2 / np.sqrt(3), 6 / np.sqrt(3), np.nan])
    with pytest.raises(ValueError, match="hfov_deg"):
        footprint(1.0, hfov_deg=180.0, vfov_deg=50.0)


def test_heading_0_default_mounting_right_is_port():
    assert world(320, 240, 0) == [10, 20]          # centre: the vehicle
    assert world(320, 0, 0) == [10, 21]            # top: forward = north
    assert world(640, 240, 0) == [9, 20]           # right edge: port = west
    assert world(0, 480, 0) == [11, 19]            # bottom-left: aft and starboard
    assert world(480, 120, 0) == [9.5, 20.5]


def test_heading_90_default_mounting():
    assert world(320, 0, 90) == [11, 20]           # forward = east
    assert world(640, 240, 90) == [10, 21]         # port = north
    assert world(0, 480, 90) == [9, 19]


def test_right_is_starboard():
    cam = CameraParams(hfov_deg=90.0, vfov_deg=90.0, image_right="starboard")
    assert world(640, 240, 0, cam) == [11, 20]     # starboard = east
    assert world(640, 240, 90, cam) == [10, 19]    # starboard = south
    assert world(320, 0, 90, cam) == [11, 20]


def test_rotated_mounting_top_is_aft():
    cam = CameraParams(hfov_deg=90.0, vfov_deg=90.0, image_top="aft", image_right="starboard")
    assert world(320, 0, 0, cam) == [10, 19]
    cam = CameraParams(hfov_deg=90.0, vfov_deg=90.0, image_top="port", image_right="aft")
    assert world(320, 0, 0, cam) == [9, 20]
    assert world(640, 240, 0, cam) == [10, 19]


def test_unequal_fields_of_view_scale_each_axis():
    cam = CameraParams(hfov_deg=90.0, vfov_deg=60.0)
    h = 2 / np.sqrt(3)
    np.testing.assert_allclose(world(320, 0, 0, cam), [10, 20 + h / 2], atol=1e-9)


def test_forward_camera_maps_to_the_vehicle():
    cam = CameraParams(model="forward")
    assert world([0, 640], [0, 480], 37.0, cam) == [[10, 20], [10, 20]]


def test_vectorised_over_pixels_and_poses():
    wx, wy = pixel_to_world(np.array([320, 320]), np.array([0, 0]), width=W, height=H,
                            x=np.array([0.0, 5.0]), y=np.array([0.0, 5.0]),
                            heading_deg=np.array([0.0, 90.0]), range_m=np.array([1.0, 2.0]),
                            camera=CAM)
    np.testing.assert_allclose(wx, [0, 7])
    np.testing.assert_allclose(wy, [1, 5])
    wx, wy = pixel_to_world(320, 0, width=W, height=H, x=0.0, y=0.0, heading_deg=45.0,
                            range_m=1.0, camera=CAM)
    np.testing.assert_allclose([wx, wy], [np.sqrt(0.5), np.sqrt(0.5)])


def test_footprint_corners():
    corners = footprint_corners(width=W, height=H, x=[10.0], y=[20.0], heading_deg=[0.0],
                                range_m=[1.0], camera=CAM)
    assert corners.shape == (1, 4, 2)
    np.testing.assert_allclose(corners[0], [[11, 21], [9, 21], [9, 19], [11, 19]])


def test_vehicle_direction():
    np.testing.assert_allclose(vehicle_direction("forward", 90.0), (1, 0), atol=1e-12)
    np.testing.assert_allclose(vehicle_direction("starboard", 0.0), (1, 0), atol=1e-12)
    np.testing.assert_allclose(vehicle_direction("port", 90.0), (0, 1), atol=1e-12)
    with pytest.raises(ValueError, match="up"):
        vehicle_direction("up", 0.0)


@given(u=st.floats(0, W), v=st.floats(0, H), heading=st.floats(-720, 720),
       rng=st.floats(0.1, 50))
def test_distance_from_the_vehicle_does_not_depend_on_heading(u, v, heading, rng):
    fw, fh = footprint(rng, hfov_deg=90.0, vfov_deg=90.0)
    expected = np.hypot((u - W / 2) * fw / W, (H / 2 - v) * fh / H)
    wx, wy = pixel_to_world(u, v, width=W, height=H, x=0.0, y=0.0, heading_deg=heading,
                            range_m=rng, camera=CAM)
    assert np.hypot(wx, wy) == pytest.approx(expected, abs=1e-9)
