"""The laser plane from the stripe on a board at several poses."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._types import LaserLine
from .._validate import rows_at
from ..camera import CameraModel
from ..geometry import LaserPlane, fit_plane
from ._common import CalibrationError, _rodrigues, _rvec


@dataclass(frozen=True)
class LaserPlaneCalibration:
    """Result of :func:`calibrate_laser_plane`.

    Attributes
    ----------
    plane : LaserPlane
        With ``residual_rms`` and ``n_inliers`` from the robust fit.
    points : (n, 3) float64
        All back-projected stripe points (world frame).
    inliers : (n,) bool
    line_rms : float
        RMS scatter of each view's points about its own 3-D line (the measurement noise).
    per_view_points : (m,) int64
    """

    plane: LaserPlane
    points: np.ndarray
    inliers: np.ndarray
    line_rms: float
    per_view_points: np.ndarray


def _stripe_points_on_board(camera, rot, t, line, extent):
    px = line.pixels
    if len(px) == 0:
        return np.empty((0, 3))
    d = camera.pixel_rays(px)
    n = rot[:, 2]
    c = camera.center
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (n @ t - n @ c) / (d @ n)
    p = c + s[:, None] * d
    ok = np.isfinite(s) & (s > 0)
    if extent is not None:
        local = rows_at(p - t, rot)
        x0, x1, y0, y1 = extent
        ok &= (local[:, 0] >= x0) & (local[:, 0] <= x1) & (local[:, 1] >= y0) & (local[:, 1] <= y1)
    return p[ok]


def calibrate_laser_plane(camera, board_poses, lines, *, board_extent=None, max_ratio=3.0,
                          pose_covariances=None, seed=0):
    """Laser plane from the stripe on a board seen at several poses.

    Parameters
    ----------
    camera : CameraModel
        Calibrated camera (pose included: world frame = the frame of ``board_poses``).
    board_poses : list of (R, t)
        Board-to-world poses (``X_world = R X_board + t``) of each stripe image.
    lines : list of LaserLine
        The stripe profiled in each stripe image (laser-on minus laser-off).
    board_extent : (x_min, x_max, y_min, y_max), optional
        Board-frame rectangle whose stripe points are used (drops the stripe on the background).
    max_ratio : float
        Gate: the plane residual may exceed its expectation at most this many times. The
        expectation is each view's own stripe scatter about its 3-D line, plus, when
        ``pose_covariances`` are given, the board-pose uncertainty propagated to the
        stripe points (a small board's pose is typically the larger error).
    pose_covariances : list of (6, 6) float64, optional
        :attr:`BoardPose.covariance` of each board pose (rotation vector and translation of
        ``board_poses``, which must then be the camera-frame poses of :func:`board_pose`).
    seed : int
        Seed of the robust fit.

    Returns
    -------
    LaserPlaneCalibration

    Raises
    ------
    ValueError
        Fewer than 2 poses, a view without stripe points, mismatched lists.
    CalibrationError
        Stripe points of all views collinear (boards not moved), or the residual gate fails.
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
    m = len(board_poses)
    if len(lines) != m:
        raise ValueError(f"lines has {len(lines)} entries, board_poses {m}")
    if m < 2:
        raise ValueError(f"board_poses: need the stripe at 2 or more board poses, got {m}")
    if pose_covariances is not None and len(pose_covariances) != m:
        raise ValueError(f"pose_covariances has {len(pose_covariances)} entries, board_poses {m}")
    pts, counts, line_res = [], [], []
    board_poses = [(p[0], p[1]) for p in board_poses]
    for i, ((r, t), ln) in enumerate(zip(board_poses, lines)):
        if not isinstance(ln, LaserLine):
            raise TypeError(f"lines[{i}] must be a LaserLine, got {type(ln).__name__}")
        p = _stripe_points_on_board(camera, np.asarray(r, float), np.asarray(t, float), ln,
                                    board_extent)
        if len(p) < 3:
            raise ValueError(f"view {i}: only {len(p)} stripe points on the board "
                             f"(no stripe found, or it misses the board)")
        c = p.mean(axis=0)
        _, s, vt = np.linalg.svd(p - c, full_matrices=False)
        q = (p - c) - np.outer((p - c) @ vt[0], vt[0])
        line_res.append(np.sum(q ** 2, axis=1))
        pts.append(p)
        counts.append(len(p))
    allp = np.concatenate(pts)
    line_rms = float(np.sqrt(np.mean(np.concatenate(line_res))))
    try:
        # no point can be expected nearer the plane than its own scatter about its stripe line
        fit = fit_plane(allp, robust=True, min_threshold=3.0 * line_rms, seed=seed)
    except ValueError as exc:
        raise CalibrationError(f"laser plane: {exc} (move the board between the stripe views)") from exc
    # the points of all views must not lie on one line
    cen = allp.mean(axis=0)
    sv = np.linalg.svd(allp - cen, compute_uv=False)
    if sv[1] / math.sqrt(len(allp)) < 10.0 * max(line_rms, 1e-12 * sv[0]):
        raise CalibrationError("laser plane: the stripe points of all views lie on one line "
                               "(the board did not move between the views)")
    # a view whose stripe the robust fit rejects: the laser (or that board pose) moved
    start = 0
    for i, c in enumerate(counts):
        frac = float(fit.inliers[start:start + c].mean())
        start += c
        if frac < 0.5:
            raise CalibrationError(
                f"laser plane: view {i}: {100 * (1 - frac):.0f} % of its stripe points are "
                f"outliers of the plane through the other views (the laser or the board pose moved)")
    expected = line_rms
    if pose_covariances is not None:
        pose_var = [_pose_variance_along(fit.normal, camera, np.asarray(r, float),
                                         np.asarray(t, float), p, np.asarray(cv, float))
                    for (r, t), p, cv in zip(board_poses, pts, pose_covariances)]
        expected = math.sqrt(line_rms ** 2 + float(np.mean(np.concatenate(pose_var))))
    expected = max(expected, 1e-12 * sv[0])
    if fit.rms > max_ratio * expected:
        raise CalibrationError(
            f"laser plane: residual {fit.rms:.4g} is {fit.rms / expected:.1f}× its expectation "
            f"{expected:.4g} from the stripe scatter and board poses (gate {max_ratio}×): the "
            f"laser or the boards moved between the images")
    plane = LaserPlane(fit.normal, fit.offset, residual_rms=fit.rms, n_inliers=fit.n_inliers)
    return LaserPlaneCalibration(plane, allp, fit.inliers, line_rms,
                                 np.array(counts, dtype=np.int64))


def _pose_variance_along(normal, camera, r, t, points, cov):
    """Variance along ``normal`` of stripe points on a board from the board pose's covariance.

    A board displacement δX moves the ray's hit along the ray by ``(n_b·δX)/(n_b·d)``; its
    component along the laser normal is ``(n_l·d)(n_b·δX)/(n_b·d)``.
    """
    rv = _rvec(r)
    xb = rows_at(points - t, r)                       # board-frame coordinates
    nb = r[:, 2]
    d = points - camera.center
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    gain = (d @ normal) / (d @ nb)
    jac = np.zeros((len(points), 6))
    h = 1e-7
    for k in range(3):
        dr = np.zeros(3)
        dr[k] = h
        dx = (rows_at(xb, _rodrigues(rv + dr).T) - rows_at(xb, _rodrigues(rv - dr).T)) / (2 * h)
        jac[:, k] = dx @ nb
    jac[:, 3:] = nb
    g = gain[:, None] * jac
    return np.einsum("ij,jk,ik->i", g, cov, g)
