"""Stripe pixels -> rays -> laser-plane intersections -> object frame, plus oriented normals.

For a stripe centre ``(u, v)`` seen by ``camera`` at platform angle ``θ``:

1. undistort (Newton inverse of the lens model) and back-project to a world ray
   ``X(s) = C + s d``;
2. intersect with the laser plane ``n·X = offset``: ``s = (offset - n·C) / (n·d)``, kept when
   ``s > 0`` (in front of the camera) and the ray is not parallel to the plane;
3. rotate back by the platform angle about the turntable axis:
   ``X_obj = a + R(θ)ᵀ (X - a)``;
4. the view direction ``(C - X) / |C - X|`` is rotated the same way, so each point knows where
   the camera that saw it was (for normal orientation and for per-camera clouds);
5. each point's predicted standard deviation (:func:`triangulation.point_sigma`: the stripe
   centre's Cramér–Rao bound through the intersection's sensitivity, and the uncertainty along
   the stripe of a sample that dims against its neighbours at an edge) goes with it as
   ``sigma``.
"""
from __future__ import annotations

import numpy as np

from ._config import PARALLEL_TOL
from ._types import CameraPoints
from ._validate import as_int, as_scalar, rows_at
from .camera import CameraModel
from .confidence import DEFAULT_PIXEL_FLOOR, _checked_floor, _checked_line, _sigma_of_rays
from .geometry import LaserPlane, TurntableAxis

__all__ = ["triangulate", "intersect_plane"]


def intersect_plane(origin, directions, plane):
    """Intersect rays ``origin + s d`` with a plane.

    Parameters
    ----------
    origin : (3,) float64
    directions : (n, 3) float64
    plane : LaserPlane

    Returns
    -------
    points : (n, 3) float64
        Intersections; NaN rows where the ray is parallel to the plane or meets it behind the
        origin (``s <= 0``).
    """
    if not isinstance(plane, LaserPlane):
        raise TypeError(f"plane must be a LaserPlane, got {type(plane).__name__}")
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.ascontiguousarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise ValueError(f"directions must have shape (n, 3), got {d.shape}")
    denom = d @ plane.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (plane.offset - plane.normal @ o) / denom
        bad = ~(np.abs(denom) > PARALLEL_TOL) | ~(s > 0) | ~np.isfinite(s)
        out = o + s[:, None] * d
    out[bad] = np.nan
    return out


def triangulate(line, camera, plane, turntable, angle, *, camera_index=0, frame=0,
                pixel_floor=DEFAULT_PIXEL_FLOOR):
    """Triangulate one profiled stripe into object-frame points.

    Parameters
    ----------
    line : LaserLine
        From :func:`find_laser_line` on an image of ``camera``.
    camera : CameraModel
    plane : LaserPlane
        Laser plane in the world frame.
    turntable : TurntableAxis
    angle : float
        Platform angle of this frame in radians.
    camera_index, frame : int
        Provenance stored with every point.
    pixel_floor : float
        Floor of the stripe centre's standard deviation in pixels, for ``sigma``
        (:func:`triangulation.stripe_sigma`).

    Returns
    -------
    CameraPoints
        One point per stripe sample whose ray meets the plane in front of the camera (samples whose
        ray is parallel to the plane or undistortion fails are dropped, so ``len`` may be less than
        ``len(line)``), with ``sigma`` (n,) float64: each point's predicted standard deviation in
        world units (:func:`triangulation.point_sigma`). The points are those of the rays alone:
        ``sigma`` changes none of them.

    Raises
    ------
    TypeError
        Arguments of the wrong type.
    ValueError
        ``pixel_floor`` negative or not finite; a ``line`` whose arrays differ in length.

    Examples
    --------
    >>> from triangulation import CameraModel, LaserPlane, TurntableAxis, LaserLine
    >>> cam = CameraModel.look_at((200, 0, 400), (0, 0, 0), fx=1000, width=640, height=480)
    >>> line = LaserLine(np.array([239]), np.array([300.0]), np.ones(1), np.ones(1), np.ones(1))
    >>> pts = triangulate(line, cam, LaserPlane((1, 0, 0), 0.0), TurntableAxis(), 0.0)
    >>> bool(abs(pts.points[0, 0]) < 1e-9)
    True
    """
    line = _checked_line(line)
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
    if not isinstance(plane, LaserPlane):
        raise TypeError(f"plane must be a LaserPlane, got {type(plane).__name__}")
    if not isinstance(turntable, TurntableAxis):
        raise TypeError(f"turntable must be a TurntableAxis, got {type(turntable).__name__}")
    angle = as_scalar(angle, "angle")
    camera_index = as_int(camera_index, "camera_index", minimum=0)
    frame = as_int(frame, "frame", minimum=0)
    floor = _checked_floor(pixel_floor)
    if len(line) == 0:
        return CameraPoints.empty()._replace(sigma=np.empty(0, dtype=np.float64))
    pixels = line.pixels
    dirs = camera.pixel_rays(pixels)
    sigma = _sigma_of_rays(line, camera, plane, dirs, floor)
    center = camera.center
    world = intersect_plane(center, dirs, plane)
    ok = np.isfinite(world).all(axis=1) & np.isfinite(dirs).all(axis=1)
    world = world[ok]
    view = center - world
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    rot = turntable.rotation(angle)
    a = turntable.axis_point
    obj = a + rows_at(world - a, rot)    # Rᵀ (X - a) row-wise
    view_obj = rows_at(view, rot)
    n = obj.shape[0]
    return CameraPoints(np.ascontiguousarray(obj), np.ascontiguousarray(view_obj),
                        np.full(n, camera_index, dtype=np.int64),
                        np.full(n, frame, dtype=np.int64),
                        line.rows[ok].astype(np.int64), line.cols[ok].astype(np.float64),
                        sigma=sigma[ok])
