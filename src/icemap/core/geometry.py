"""Camera geometry (paper V): the footprint of a pinhole camera looking up at the ice (or down at
the sea floor, ``camera.model = "down"``: the same geometry at the altitude) and pixels on it.

World frame: x east, y north, metres; heading in degrees clockwise from north. The image's top
and right side show vehicle directions set by :class:`~icemap.config.CameraParams` (default:
top = forward, right = port, a mirror of a downward camera because it looks up).
"""

from __future__ import annotations

import numpy as np

from icemap.config import CameraParams

__all__ = ["footprint", "footprint_corners", "pixel_to_world", "vehicle_direction"]

# Each vehicle direction as (forward, starboard) components
_VEHICLE_AXES = {"forward": (1.0, 0.0), "aft": (-1.0, 0.0), "starboard": (0.0, 1.0),
                 "port": (0.0, -1.0)}


def footprint(range_m, *, hfov_deg: float, vfov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Width and height on the ice of an upward pinhole camera's view, m.

    ``width = 2 d tan(hfov / 2)``, ``height = 2 d tan(vfov / 2)``, ``d`` = range to the ice.

    Parameters
    ----------
    range_m : float or array
        Range from the camera to the ice, m (NaN gives NaN).
    hfov_deg, vfov_deg : float
        Horizontal and vertical field of view, degrees, in (0, 180).

    Returns
    -------
    (width, height) : float arrays shaped like ``range_m``

    Examples
    --------
    >>> w, h = footprint(2.0, hfov_deg=90.0, vfov_deg=60.0)
    >>> round(float(w), 6), round(float(h), 6)
    (4.0, 2.309401)
    """
    for name, fov in (("hfov_deg", hfov_deg), ("vfov_deg", vfov_deg)):
        if not (isinstance(fov, (int, float, np.floating)) and 0 < fov < 180):
            raise ValueError(f"{name} must be a field of view in (0, 180) degrees, got {fov!r}")
    d = np.asarray(range_m, dtype=float)
    return (2.0 * d * np.tan(np.radians(hfov_deg) / 2.0),
            2.0 * d * np.tan(np.radians(vfov_deg) / 2.0))


def vehicle_direction(name: str, heading_deg) -> tuple[np.ndarray, np.ndarray]:
    """World unit vector (east, north) of vehicle direction ``name`` at ``heading_deg``."""
    if name not in _VEHICLE_AXES:
        raise ValueError(f"direction {name!r} is invalid: choose one of "
                         f"{', '.join(_VEHICLE_AXES)}")
    a = np.radians(np.asarray(heading_deg, dtype=float))
    fwd, stbd = _VEHICLE_AXES[name]
    # forward = (sin h, cos h); starboard = forward turned 90 deg clockwise = (cos h, -sin h)
    return fwd * np.sin(a) + stbd * np.cos(a), fwd * np.cos(a) - stbd * np.sin(a)


def pixel_to_world(u, v, *, width: int, height: int, x, y, heading_deg, range_m,
                   camera: CameraParams) -> tuple[np.ndarray, np.ndarray]:
    """World position on the ice of pixel ``(u, v)`` of a frame taken at a vehicle pose.

    The point is ``vehicle + f * top + r * right``, with ``f = (H/2 - v) * fh / H`` and
    ``r = (u - W/2) * fw / W`` (``fw, fh`` the footprint), ``top`` and ``right`` the world
    directions of the vehicle directions ``camera.image_top`` and ``camera.image_right``.
    A forward-looking camera (``camera.model == "forward"``) maps every pixel to the vehicle.
    All arguments broadcast (one pose per detection, or one pose for many pixels).

    Parameters
    ----------
    u, v : float or array
        Pixel column and row (pixel centres are integers).
    width, height : int
        Frame size, px.
    x, y : float or array
        Vehicle position, m (x east, y north).
    heading_deg : float or array
        Heading, degrees clockwise from north.
    range_m : float or array
        Range from the camera to the ice, m.
    camera : CameraParams
        Model, fields of view and mounting.

    Returns
    -------
    (world_x, world_y) : float arrays

    Examples
    --------
    >>> wx, wy = pixel_to_world(640, 0, width=640, height=480, x=0.0, y=0.0, heading_deg=0.0,
    ...                         range_m=1.0, camera=CameraParams(hfov_deg=90, vfov_deg=90))
    >>> round(float(wx), 6), round(float(wy), 6)   # top right corner: forward 1 m, port 1 m
    (-1.0, 1.0)
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"width and height must be positive, got {width}x{height}")
    u, v, x, y, heading, rng = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (u, v, x, y, heading_deg, range_m)))
    if camera.model == "forward":
        return x.copy(), y.copy()
    fw, fh = footprint(rng, hfov_deg=camera.hfov_deg, vfov_deg=camera.vfov_deg)
    f = (height / 2.0 - v) * fh / height
    r = (u - width / 2.0) * fw / width
    top_e, top_n = vehicle_direction(camera.image_top, heading)
    right_e, right_n = vehicle_direction(camera.image_right, heading)
    return x + f * top_e + r * right_e, y + f * top_n + r * right_n


def footprint_corners(*, width: int, height: int, x, y, heading_deg, range_m,
                      camera: CameraParams) -> np.ndarray:
    """World corners of each frame's footprint, ``(N, 4, 2)``: image top-left, top-right,
    bottom-right, bottom-left (upward camera; a point at the vehicle for a forward one)."""
    x, y, heading, rng = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, heading_deg, range_m)))
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], dtype=float)
    wx, wy = pixel_to_world(corners[None, :, 0], corners[None, :, 1], width=width,
                            height=height, x=x[:, None], y=y[:, None],
                            heading_deg=heading[:, None], range_m=rng[:, None], camera=camera)
    return np.stack([wx, wy], axis=-1)
