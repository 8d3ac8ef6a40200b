"""Pinhole camera with Brown-Conrady lens distortion, in OpenCV's conventions.

``X_cam = rotation @ X_world + translation``; the camera looks along +z_cam with x to the right and
y down; pixel ``(u, v) = (column, row)`` with pixel centres at integer coordinates. The distortion
vector is OpenCV's ``(k1, k2, p1, p2, k3)``::

    r² = x² + y²,   radial = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x' = x radial + 2 p1 x y + p2 (r² + 2 x²)
    y' = y radial + p1 (r² + 2 y²) + 2 p2 x y
    u = fx x' + cx,  v = fy y' + cy

Horus never undistorts its stripe points; every back-projection here goes through
:meth:`CameraModel.undistort_pixels`, a Newton inverse of this forward model accurate to the
double-precision floor (far below the 1e-6 px the issue asks for).
"""
from __future__ import annotations

import numpy as np

from ._camera_kernels import _project_kernel, _undistort_kernel
from ._validate import as_int, as_points, as_rotation, as_scalar, as_vector, rows_at, unit

__all__ = ["CameraModel"]


class CameraModel:
    """A calibrated camera: intrinsics, distortion and world-to-camera pose.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels (> 0).
    cx, cy : float
        Principal point in pixels.
    width, height : int
        Image size in pixels (> 0).
    distortion : (5,) float64, optional
        ``(k1, k2, p1, p2, k3)``, zeros by default.
    rotation : (3, 3) float64, optional
        World-to-camera rotation, identity by default.
    translation : (3,) float64, optional
        World-to-camera translation, zeros by default.

    Raises
    ------
    ValueError
        Non-positive focal length or size, a non-rotation ``rotation``, wrong shapes, NaN.

    Examples
    --------
    >>> cam = CameraModel.look_at((0, 0, 500), (0, 0, 0), fx=800, width=640, height=480)
    >>> cam.project([[0.0, 0.0, 0.0]])
    array([[319.5, 239.5]])
    """

    __slots__ = ("fx", "fy", "cx", "cy", "width", "height", "distortion", "rotation", "translation")

    def __init__(self, fx, fy, cx, cy, width, height, distortion=None, rotation=None,
                 translation=None):
        self.fx = as_scalar(fx, "fx", positive=True)
        self.fy = as_scalar(fy, "fy", positive=True)
        self.cx = as_scalar(cx, "cx")
        self.cy = as_scalar(cy, "cy")
        self.width = as_int(width, "width", minimum=1)
        self.height = as_int(height, "height", minimum=1)
        self.distortion = as_vector(np.zeros(5) if distortion is None else distortion,
                                    "distortion", 5)
        self.rotation = as_rotation(np.eye(3) if rotation is None else rotation, "rotation")
        self.translation = as_vector(np.zeros(3) if translation is None else translation,
                                     "translation", 3)

    # ------------------------------------------------------------------ construction
    @classmethod
    def look_at(cls, eye, target, up=(0.0, 1.0, 0.0), *, fx, fy=None, cx=None, cy=None, width,
                height, distortion=None):
        """A camera at ``eye`` looking at ``target`` with image "up" toward world ``up``.

        Parameters
        ----------
        eye, target, up : (3,) float64
            Camera centre, a point on the optical axis, and the world direction that appears up in
            the image (must not be parallel to the viewing direction).
        fx, fy, cx, cy : float
            Intrinsics; ``fy`` defaults to ``fx``, the principal point to the image centre
            ``((width - 1) / 2, (height - 1) / 2)``.
        width, height : int
        distortion : (5,) float64, optional

        Returns
        -------
        CameraModel
        """
        eye = as_vector(eye, "eye", 3)
        target = as_vector(target, "target", 3)
        upv = unit(up, "up")
        fwd = target - eye
        if not np.linalg.norm(fwd) > 0:
            raise ValueError("target must differ from eye")
        z = fwd / np.linalg.norm(fwd)
        y = -(upv - np.dot(upv, z) * z)
        ny = np.linalg.norm(y)
        if ny < 1e-9:
            raise ValueError("up must not be parallel to the viewing direction target - eye")
        y /= ny
        x = np.cross(y, z)
        rot = np.stack([x, y, z])
        width = as_int(width, "width", minimum=1)
        height = as_int(height, "height", minimum=1)
        fx = as_scalar(fx, "fx", positive=True)
        return cls(fx, fx if fy is None else fy,
                   (width - 1) / 2.0 if cx is None else cx,
                   (height - 1) / 2.0 if cy is None else cy,
                   width, height, distortion, rot, -rot @ eye)

    def with_pose(self, rotation, translation):
        """The same intrinsics with another world-to-camera pose."""
        return CameraModel(self.fx, self.fy, self.cx, self.cy, self.width, self.height,
                      self.distortion, rotation, translation)

    # ------------------------------------------------------------------ properties
    @property
    def K(self):
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def center(self):
        """(3,) float64 camera centre in the world frame, ``-Rᵀ t``."""
        return -self.rotation.T @ self.translation

    @property
    def image_size(self):
        """``(width, height)``."""
        return (self.width, self.height)

    # ------------------------------------------------------------------ geometry
    def world_to_camera(self, points_world):
        """(n, 3) world points -> (n, 3) float64 camera-frame points."""
        p = as_points(points_world, "points_world")
        return rows_at(p, self.rotation.T) + self.translation

    def camera_to_world(self, points_cam):
        """(n, 3) camera-frame points -> (n, 3) float64 world points."""
        p = as_points(points_cam, "points_cam")
        return rows_at(p - self.translation, self.rotation)

    def project_with_depth(self, points_world):
        """Project world points to distorted pixels and return their depth.

        Parameters
        ----------
        points_world : (n, 3) float64

        Returns
        -------
        pixels : (n, 2) float64
            ``(u, v)``; NaN for points with ``z_cam <= 0`` (behind the camera).
        depth : (n,) float64
            ``z_cam``.
        """
        pc = np.ascontiguousarray(self.world_to_camera(points_world))
        out = np.empty((pc.shape[0], 2), dtype=np.float64)
        _project_kernel(pc, self.fx, self.fy, self.cx, self.cy,
                        np.ascontiguousarray(self.distortion), out)
        return out, pc[:, 2].copy()

    def project(self, points_world):
        """(n, 3) world points -> (n, 2) float64 distorted pixel coordinates ``(u, v)``.

        Points behind the camera give NaN. See :meth:`project_with_depth`.
        """
        return self.project_with_depth(points_world)[0]

    def undistort_pixels(self, pixels):
        """Normalised undistorted image coordinates of distorted pixels.

        Parameters
        ----------
        pixels : (n, 2) float64
            ``(u, v)`` pixel coordinates.

        Returns
        -------
        (n, 2) float64
            ``(x / z, y / z)`` in the camera frame; :meth:`project` of the corresponding ray gives
            back ``pixels`` to the double-precision floor (Newton iterations on the forward model).
            NaN where the inverse does not exist (beyond the fold of a strongly distorting model).
        """
        px = as_points(pixels, "pixels", 2)
        out = np.empty_like(px)
        _undistort_kernel(px, self.fx, self.fy, self.cx, self.cy,
                          np.ascontiguousarray(self.distortion), out)
        return out

    def pixel_rays(self, pixels):
        """World-frame unit ray directions through pixels; the rays start at :attr:`center`.

        Parameters
        ----------
        pixels : (n, 2) float64

        Returns
        -------
        (n, 3) float64
            Unit directions in the world frame (NaN rows where undistortion fails).
        """
        xy = self.undistort_pixels(pixels)
        d = np.empty((xy.shape[0], 3))
        d[:, :2] = xy
        d[:, 2] = 1.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return rows_at(d, self.rotation)  # Rᵀ d for each row

    def in_image(self, pixels, margin=0.0):
        """(n,) bool: pixel inside ``[-0.5 + margin, size - 0.5 - margin]`` on both axes."""
        px = np.asarray(pixels, dtype=np.float64)
        return ((px[:, 0] >= -0.5 + margin) & (px[:, 0] <= self.width - 0.5 - margin)
                & (px[:, 1] >= -0.5 + margin) & (px[:, 1] <= self.height - 0.5 - margin))

    # ------------------------------------------------------------------ serialisation
    def to_dict(self):
        """JSON-friendly dict (plain floats and lists)."""
        return {
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "width": self.width, "height": self.height,
            "distortion": [float(v) for v in self.distortion],
            "rotation": [[float(v) for v in row] for row in self.rotation],
            "translation": [float(v) for v in self.translation],
        }

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`; raises ValueError naming a missing key."""
        if not isinstance(d, dict):
            raise TypeError(f"d must be a dict, got {type(d).__name__}")
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in d]
        if missing:
            raise ValueError(f"camera dict is missing keys {missing}")
        return cls(d["fx"], d["fy"], d["cx"], d["cy"], int(d["width"]), int(d["height"]),
                   d.get("distortion"), d.get("rotation"), d.get("translation"))

    def __eq__(self, other):
        if not isinstance(other, CameraModel):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self):
        return (f"CameraModel(fx={self.fx:.6g}, fy={self.fy:.6g}, cx={self.cx:.6g}, cy={self.cy:.6g}, "
                f"width={self.width}, height={self.height}, center={np.round(self.center, 6).tolist()})")
