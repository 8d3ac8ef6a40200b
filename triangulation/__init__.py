"""triangulation: camera model, laser-line profiler, turntable triangulation and calibration.

Imports only NumPy, SciPy and Numba (OpenCV optionally, inside the chessboard functions of
:mod:`triangulation.calibration`). Public names are imported on first use so that
``import triangulation`` stays cheap.

Conventions: OpenCV's camera model (``X_cam = R X_world + t``, x right, y down, pixel centres at
integer coordinates); the paper's world frame by default (origin at the platform centre, y up =
turntable axis, laser plane x = 0), but any calibrated plane and axis work.
"""
from __future__ import annotations

import importlib

_LAZY = {
    "CameraModel": "triangulation.camera",
    "LaserPlane": "triangulation.geometry",
    "TurntableAxis": "triangulation.geometry",
    "PlaneFit": "triangulation.geometry",
    "CircleFit": "triangulation.geometry",
    "fit_plane": "triangulation.geometry",
    "fit_circle_3d": "triangulation.geometry",
    "rotation_about_axis": "triangulation.geometry",
    "LaserLine": "triangulation._types",
    "CameraPoints": "triangulation._types",
    "find_laser_line": "triangulation.profiler",
    "METHODS": "triangulation.profiler",
    "triangulate": "triangulation.triangulator",
    "sample_colors": "triangulation.colour",
    "point_sigma": "triangulation.confidence",
    "stripe_sigma": "triangulation.confidence",
    "edge_sigma": "triangulation.confidence",
    "depth_per_pixel": "triangulation.confidence",
    "intersect_plane": "triangulation.triangulator",
    "RigCalibration": "triangulation.calibration",
    "CalibrationError": "triangulation.calibration",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'triangulation' has no attribute {name!r}")


def __dir__():
    return __all__
