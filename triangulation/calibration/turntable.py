"""The turntable axis from a board carried through several platform angles."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .._validate import as_points
from ..geometry import TurntableAxis, fit_circle_3d
from ._common import CalibrationError, _point_covariances


@dataclass(frozen=True)
class TurntableCalibration:
    """Result of :func:`calibrate_turntable`.

    Attributes
    ----------
    turntable : TurntableAxis
        ``axis_point`` is the centre of the circle of the board's first corner; the direction's
        sign makes the commanded angles right-handed.
    circle_rms : float
        RMS in-plane radial residual of all corner circles (world units).
    plane_rms : float
        RMS distance of the trajectories from their planes ⟂ axis.
    center_spread : float
        RMS distance of the circle centres from the fitted axis line (consistency).
    expected_spread : float
        What ``center_spread`` should be from the circle fits' covariance alone.
    angle_rms_deg : float
        RMS difference between fitted and commanded rotation angles (relative to view 0).
    angles_fitted : (m,) float64
        Fitted platform angles: the board's rotation about the axis relative to view 0 plus the
        commanded angle of view 0 (radians).
    rotation_noise_deg : float
        RMS per-axis tilt of the board's relative rotations (pose noise; a turntable cannot tilt).
    """

    turntable: TurntableAxis
    circle_rms: float
    plane_rms: float
    center_spread: float
    expected_spread: float
    angle_rms_deg: float
    angles_fitted: np.ndarray
    rotation_noise_deg: float


def calibrate_turntable(board_poses, angles, object_points, *, max_center_ratio=5.0,
                        max_angle_rms_deg=None, pose_covariances=None, max_residual_ratio=3.0):
    """Turntable axis from a board carried by the platform through several angles.

    Parameters
    ----------
    board_poses : list of (R, t)
        Board-to-world poses (``X_world = R X_board + t``) at each angle, e.g. from
        :func:`board_pose` in a camera whose frame is the world.
    angles : (m,) float64
        Commanded platform angles, radians (only differences matter; they fix the axis sign
        and are compared with the fitted angles).
    object_points : (n, 3) float64
        Board corners (board frame) whose trajectories are fitted.
    max_center_ratio : float
        Gate: the circle centres' RMS spread about the axis may exceed its expectation from the
        circle fits' covariance (their residual and arc length) at most this many times.
    pose_covariances : list of (6, 6) float64, optional
        :attr:`BoardPose.covariance` of each pose. With them, the circles' residual is gated
        against the corner-position noise they predict (``max_residual_ratio``); without them
        against the rotation noise measured from the poses times the circle radius.
    max_residual_ratio : float
        Gate: circle residual / its expectation.
    max_angle_rms_deg : float, optional
        Gate on the fitted-vs-commanded angle RMS (a platform that does not turn by the
        commanded steps); default: 5 × the rotation noise measured from the same poses (the
        tilt part of each relative rotation, which a turntable cannot produce).

    Returns
    -------
    TurntableCalibration

    Raises
    ------
    ValueError
        Fewer than 3 poses, angle count mismatch, all angles equal.
    CalibrationError
        A failed gate (inconsistent circles, angles that disagree with the commands).
    """
    m = len(board_poses)
    if m < 3:
        raise ValueError(f"board_poses: need at least 3 platform angles, got {m}")
    ang = np.asarray(angles, dtype=np.float64).ravel()
    if ang.shape != (m,):
        raise ValueError(f"angles must have {m} entries (one per pose), got {ang.shape[0]}")
    if np.ptp(ang) < 1e-6:
        raise ValueError("angles: the platform must turn between the poses")
    obj = as_points(object_points, "object_points")
    traj = np.stack([obj @ np.asarray(r).T + np.asarray(t) for r, t in board_poses], axis=1)  # (n, m, 3)
    centred = (traj - traj.mean(axis=1, keepdims=True)).reshape(-1, 3)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if s[1] <= 1e-9 * s[0]:
        raise CalibrationError("turntable: the board did not rotate (trajectories are collinear)")
    axis = vt[-1]
    fits = [fit_circle_3d(traj[k], normal=axis) for k in range(traj.shape[0])]
    centres = np.array([f.center for f in fits])
    radii = np.array([f.radius for f in fits])
    circle_rms = float(np.sqrt(np.mean([f.rms ** 2 for f in fits])))
    plane_rms = float(np.sqrt(np.mean([f.plane_rms ** 2 for f in fits])))
    # expected scatter of each circle centre from the circle fit's covariance (σ² (JᵀJ)⁻¹ of the
    # geometric fit in its plane): a partial arc leaves the centre poorly fixed along its bisector
    sigma = max(circle_rms * math.sqrt(m / max(m - 3, 1)), plane_rms, 1e-12 * float(radii.mean()))
    expected_spread = _expected_centre_spread(traj, fits, axis, sigma)
    # axis line through the centres along `axis`
    c_mean = centres.mean(axis=0)
    off = centres - c_mean
    perp = off - np.outer(off @ axis, axis)
    center_spread = float(np.sqrt(np.mean(np.sum(perp ** 2, axis=1))))
    # axis point: the first corner's circle centre, on the mean axis line
    a0 = c_mean + ((centres[0] - c_mean) @ axis) * axis
    # fitted angles from the board's relative rotations R_i R_0ᵀ: their component along the axis
    # is the platform angle, the rest (a tilt the platform cannot make) measures the pose noise
    r0 = np.asarray(board_poses[0][0], dtype=np.float64)
    w = np.array([Rotation.from_matrix(np.asarray(r, dtype=np.float64) @ r0.T).as_rotvec()
                  for r, _ in board_poses])
    dcmd = ang - ang[0]
    phi = w @ axis
    if np.dot(phi, dcmd) < 0:
        axis = -axis
        phi = -phi
    tilt = w - np.outer(w @ axis, axis)
    sigma_rot = float(np.sqrt(np.sum(tilt[1:] ** 2) / max(2 * (m - 1), 1)))
    fitted = ang[0] + phi
    angle_rms = float(np.degrees(np.sqrt(np.mean((phi[1:] - dcmd[1:]) ** 2))))
    # expected corner-position noise: from the pose covariances, or from the rotation noise
    if pose_covariances is not None:
        expected_res = _expected_residual(board_poses, pose_covariances, obj, axis)
    else:
        expected_res = sigma_rot * float(radii.max())
    expected_res = max(expected_res, 1e-9 * float(radii.mean()))
    if circle_rms > max_residual_ratio * expected_res:
        raise CalibrationError(
            f"turntable: the corners' paths are not circles about one axis (residual "
            f"{circle_rms:.4g}, {circle_rms / expected_res:.1f}× the pose noise {expected_res:.3g}; "
            f"gate {max_residual_ratio}×): the board slipped on the platform or the axis wobbles")
    if center_spread > max_center_ratio * expected_spread + 1e-9 * radii.mean():
        raise CalibrationError(
            f"turntable: circle centres scatter {center_spread:.4g} about the axis, "
            f"{center_spread / expected_spread:.1f}× what the circle residual {circle_rms:.4g} "
            f"allows (gate {max_center_ratio}×): the board slipped or the axis wobbles")
    if max_angle_rms_deg is None:
        max_angle_rms_deg = 5.0 * math.degrees(max(sigma_rot, sigma / float(radii.max())))
    if angle_rms > max_angle_rms_deg:
        raise CalibrationError(
            f"turntable: fitted rotation angles differ from the commanded ones by "
            f"{angle_rms:.3f}° RMS (gate {max_angle_rms_deg:.3f}°); check the angle list/steps")
    return TurntableCalibration(TurntableAxis(a0, axis), circle_rms, plane_rms, center_spread,
                                expected_spread, angle_rms, fitted, math.degrees(sigma_rot))


def _expected_centre_spread(traj, fits, axis, sigma):
    """RMS scatter of the circle centres that each circle fit's covariance predicts.

    ``traj`` (n, m, 3): the n corners at the m angles; ``fits``: their circles about ``axis``;
    ``sigma``: the point noise. σ² (JᵀJ)⁻¹ of the geometric circle fit, in its plane.
    """
    m = traj.shape[1]
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    var_c = []
    for k, f in enumerate(fits):
        dxy = np.column_stack([(traj[k] - f.center) @ e1, (traj[k] - f.center) @ e2])
        dn = dxy / np.linalg.norm(dxy, axis=1, keepdims=True)
        jac = np.column_stack([-dn, -np.ones(m)])
        cov = np.linalg.pinv(jac.T @ jac) * sigma ** 2
        var_c.append(cov[0, 0] + cov[1, 1])
    return float(np.sqrt(np.mean(var_c)))


def _expected_residual(board_poses, pose_covariances, obj, axis):
    """Circle residual that the board poses' covariances predict (noise across the axis)."""
    m = len(board_poses)
    if len(pose_covariances) != m:
        raise ValueError(f"pose_covariances has {len(pose_covariances)} entries, poses {m}")
    var = []
    for (r, t), cv in zip(board_poses, pose_covariances):
        pc = _point_covariances(np.asarray(r, float), obj, np.asarray(cv, float))
        var.append(np.trace(pc, axis1=1, axis2=2) - np.einsum("i,nij,j->n", axis, pc, axis))
    return float(np.sqrt(np.mean(np.concatenate(var)) / 2.0))
