"""Calibration from images: camera intrinsics and poses, laser plane, turntable axis; JSON files.

Pipeline (each step usable on its own):

1. :func:`find_chessboard` (OpenCV, optional extra ``camera``) gives the inner corners of each
   view; :func:`calibrate_camera` fits pinhole + Brown–Conrady intrinsics and one board pose per
   view (Zhang's closed form, then Levenberg–Marquardt on the reprojection error; NumPy/SciPy
   only; ``use_opencv=True`` runs ``cv2.calibrateCamera`` instead).
2. :func:`board_pose` (PnP) gives the board's pose in an already calibrated camera.
3. :func:`calibrate_turntable`: a board standing on the platform, seen at several commanded
   platform angles; every corner moves on a circle about the axis. One common plane normal (SVD
   of all centred trajectories), one circle per corner, the axis through the circle centres.
4. :func:`calibrate_laser_plane`: the stripe on the board at several poses, back-projected onto
   the board's plane, then one robust plane fit.
5. :class:`RigCalibration` holds the cameras, one plane per laser and the turntable axis, saves
   to and loads from a readable JSON file, and re-expresses everything in the paper's frame
   (:meth:`RigCalibration.in_paper_frame`).

Quality gates come from statistics, never from an expected position: reprojection RMS and
per-view outliers (a view > 3× the median RMS), parameter standard errors from the
Gauss–Newton covariance (a degenerate set of views shows as a huge standard error), the laser
plane's residual against the scatter of each view's stripe about its own 3-D line, and the
turntable's circle-centre spread against the circle-fit residuals and the fitted rotation angles
against the commanded ones.

Modules, one per step: :mod:`.chessboard`, :mod:`.intrinsics` (camera and board poses),
:mod:`.turntable`, :mod:`.laser`, :mod:`.rig` (the file).
"""
from __future__ import annotations

from ._common import CalibrationError
from .chessboard import find_chessboard, refine_corners
from .intrinsics import BoardPose, CameraCalibration, board_pose, calibrate_camera, relative_pose
from .laser import LaserPlaneCalibration, calibrate_laser_plane
from .rig import FORMAT, VERSION, RigCalibration
from .turntable import TurntableCalibration, calibrate_turntable

__all__ = ["find_chessboard", "refine_corners", "calibrate_camera", "CameraCalibration", "board_pose", "BoardPose",
           "calibrate_laser_plane", "LaserPlaneCalibration", "calibrate_turntable",
           "TurntableCalibration", "RigCalibration", "relative_pose", "CalibrationError", "FORMAT",
           "VERSION"]
