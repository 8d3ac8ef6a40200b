"""Camera intrinsics and board poses: Zhang's closed form, Levenberg–Marquardt, PnP."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares

from .._validate import as_points
from ..camera import CameraModel
from ._common import (CalibrationError, _check_planar, _homography, _pose_from_homography, _project,
                      _rodrigues, _rvec)

_MODELS = {"k1k2p1p2k3": 5, "k1k2p1p2": 4, "k1k2": 2, "none": 0}


@dataclass(frozen=True)
class CameraCalibration:
    """Result of :func:`calibrate_camera`.

    Attributes
    ----------
    camera : CameraModel
        Intrinsics and distortion; pose identity (its frame is the world until a rig is built).
    rotations : (m, 3, 3) float64
        Board-to-camera rotation per view (``X_cam = R X_board + t``).
    translations : (m, 3) float64
    rms : float
        Reprojection RMS over all corners, px.
    per_view_rms : (m,) float64
    std_errors : dict
        Standard errors of fx, fy, cx, cy (px) and the distortion terms, from the Gauss–Newton
        covariance scaled by the residual variance.
    outlier_views : tuple of int
        Views whose RMS exceeds 3× the median view RMS (+0.05 px): check them.
    """

    camera: CameraModel
    rotations: np.ndarray
    translations: np.ndarray
    rms: float
    per_view_rms: np.ndarray
    std_errors: dict
    outlier_views: tuple = ()

    @property
    def poses(self):
        """List of ``(R, t)`` board-to-camera poses."""
        return [(self.rotations[i], self.translations[i]) for i in range(len(self.rotations))]


def _as_views(object_points, image_points):
    if not isinstance(image_points, (list, tuple)) or len(image_points) == 0:
        raise ValueError("image_points must be a non-empty list of (n, 2) arrays, one per view")
    m = len(image_points)
    if isinstance(object_points, (list, tuple)):
        if len(object_points) != m:
            raise ValueError(f"object_points has {len(object_points)} views, image_points {m}")
        objs = [as_points(o, f"object_points[{i}]") for i, o in enumerate(object_points)]
    else:
        o = as_points(object_points, "object_points")
        objs = [o] * m
    imgs = [as_points(p, f"image_points[{i}]", 2) for i, p in enumerate(image_points)]
    for i, (o, p) in enumerate(zip(objs, imgs)):
        if o.shape[0] != p.shape[0]:
            raise ValueError(f"view {i}: {o.shape[0]} object points but {p.shape[0]} image points")
        _check_planar(o, f"view {i}")
    return objs, imgs


def calibrate_camera(object_points, image_points, image_size, *, model="k1k2p1p2k3",
                     use_opencv=False, max_rms=1.0, min_tilt_deg=5.0, max_rel_std=0.01):
    """Intrinsics, distortion and board poses from chessboard views.

    Parameters
    ----------
    object_points : (n, 3) float64 or list of (n_i, 3)
        Board-frame corners (z = 0), shared by all views or one array per view.
    image_points : list of (n_i, 2) float64
        Detected corners per view (e.g. from :func:`find_chessboard`).
    image_size : (width, height)
    model : {"k1k2p1p2k3", "k1k2p1p2", "k1k2", "none"}
        Distortion terms to estimate (the others are held at 0).
    use_opencv : bool
        Use ``cv2.calibrateCamera`` (same model) instead of the NumPy/SciPy solver.
    max_rms : float
        Quality gate: the reprojection RMS (px) above which the calibration is refused.
    min_tilt_deg : float
        Degeneracy gate: the board normals of the views must spread over more than this angle
        (parallel or coplanar views do not determine the focal length and principal point).
    max_rel_std : float
        Degeneracy gate: the standard error of fx, fy, cx and cy must stay below this fraction
        of fx (a good set of views gives ~0.1 %; parallel boards give several %).

    Returns
    -------
    CameraCalibration

    Raises
    ------
    ValueError
        Fewer than 3 views, too few points, mismatched views.
    CalibrationError
        All views coplanar/parallel, RMS above ``max_rms``, or an unconstrained parameter.
    """
    objs, imgs = _as_views(object_points, image_points)
    m = len(imgs)
    if m < 3:
        raise ValueError(f"image_points: need at least 3 views of the board, got {m}")
    if model not in _MODELS:
        raise ValueError(f"model must be one of {sorted(_MODELS)}, got {model!r}")
    w, h = (int(v) for v in image_size)
    if w < 1 or h < 1:
        raise ValueError(f"image_size must be positive (width, height), got {image_size}")
    nd = _MODELS[model]

    # --- Zhang's closed form with the principal point at the image centre (linear in 1/f²)
    hs = [_homography(o[:, :2], p) for o, p in zip(objs, imgs)]
    cx0, cy0 = (w - 1) / 2.0, (h - 1) / 2.0
    tc = np.array([[1, 0, -cx0], [0, 1, -cy0], [0, 0, 1.0]])
    rows, rhs = [], []
    for hh in hs:
        g = tc @ hh
        a, b = g[:, 0], g[:, 1]
        # with K = diag(f_x, f_y, 1): a_x b_x / fx² + a_y b_y / fy² + a_z b_z = 0, and
        # (a_x² - b_x²) / fx² + (a_y² - b_y²) / fy² + (a_z² - b_z²) = 0
        rows.append([a[0] * b[0], a[1] * b[1]])
        rhs.append(-a[2] * b[2])
        rows.append([a[0] ** 2 - b[0] ** 2, a[1] ** 2 - b[1] ** 2])
        rhs.append(-(a[2] ** 2 - b[2] ** 2))
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    if np.all(sol > 0):
        fx0, fy0 = 1.0 / math.sqrt(sol[0]), 1.0 / math.sqrt(sol[1])
    else:  # fronto-parallel-ish views: a rough focal length, the refinement decides
        fx0 = fy0 = float(max(w, h))
    k0 = np.array([[fx0, 0, cx0], [0, fy0, cy0], [0, 0, 1.0]])
    poses = [_pose_from_homography(k0, hh) for hh in hs]
    normals = np.array([r[:, 2] for r, _ in poses])
    spread = max(math.degrees(math.acos(min(1.0, abs(float(normals[i] @ normals[j])))))
                 for i in range(m) for j in range(i + 1, m))
    if spread < min_tilt_deg:
        raise CalibrationError(
            f"degenerate calibration: all {m} views are coplanar or parallel (board normals "
            f"within {spread:.2f}° of each other, need > {min_tilt_deg}°); tilt the board")

    if use_opencv:
        import cv2  # optional extra "camera": the use_opencv cross-check only

        flags = 0
        if nd < 5:
            flags |= cv2.CALIB_FIX_K3
        if nd < 4:
            flags |= cv2.CALIB_ZERO_TANGENT_DIST
        if nd == 0:
            flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2
        rms, kk, dd, rv, tv = cv2.calibrateCamera(
            [o.astype(np.float32) for o in objs], [p.astype(np.float32) for p in imgs], (w, h),
            None, None, flags=flags)
        intr = np.array([kk[0, 0], kk[1, 1], kk[0, 2], kk[1, 2]])
        dist = np.zeros(5)
        dist[:nd] = np.asarray(dd).ravel()[:nd]
        rots = np.array([_rodrigues(np.asarray(r).ravel()) for r in rv])
        trans = np.array([np.asarray(t).ravel() for t in tv])
        x_intr = np.concatenate([intr, dist[:nd]])
        std = {}
    else:
        x_intr, rots, trans, std = _refine(objs, imgs, np.array([fx0, fy0, cx0, cy0]), poses, nd)
        dist = np.zeros(5)
        dist[:nd] = x_intr[4:4 + nd]
    per_view = np.array([
        float(np.sqrt(np.mean(np.sum((_project(x_intr, nd, rots[i], trans[i], objs[i]) - imgs[i]) ** 2,
                                     axis=1))))
        for i in range(m)])
    n_tot = sum(len(p) for p in imgs)
    rms = float(np.sqrt(sum(per_view[i] ** 2 * len(imgs[i]) for i in range(m)) / n_tot))
    cam = CameraModel(x_intr[0], x_intr[1], x_intr[2], x_intr[3], w, h, dist)
    med = float(np.median(per_view))
    outliers = tuple(int(i) for i in np.flatnonzero(per_view > 3.0 * med + 0.05))
    if not rms <= max_rms:
        worst = int(np.argmax(per_view))
        raise CalibrationError(f"reprojection RMS {rms:.3f} px exceeds max_rms={max_rms} px "
                               f"(worst: view {worst} at {per_view[worst]:.3f} px)")
    for key in ("fx", "fy", "cx", "cy"):
        if key in std and not std[key] < max_rel_std * x_intr[0]:
            raise CalibrationError(
                f"degenerate calibration: {key} is not constrained by these views (standard "
                f"error {std[key]:.3g} px); the views are (nearly) parallel or coplanar: tilt "
                f"the board in different directions")
    return CameraCalibration(cam, rots, trans, rms, per_view, std, outliers)


def _refine(objs, imgs, intr0, poses, nd):
    m = len(objs)
    x0 = np.concatenate([intr0, np.zeros(nd)] + [np.concatenate([_rvec(r), t]) for r, t in poses])
    ni = 4 + nd

    def resid(x):
        out = []
        for i in range(m):
            rv = x[ni + 6 * i: ni + 6 * i + 3]
            t = x[ni + 6 * i + 3: ni + 6 * i + 6]
            out.append((_project(x[:ni], nd, _rodrigues(rv), t, objs[i]) - imgs[i]).ravel())
        return np.concatenate(out)

    # sparsity: each view's residuals depend on the intrinsics and on its own pose only
    n_res = [2 * len(p) for p in imgs]
    sp = np.zeros((sum(n_res), len(x0)), dtype=bool)
    r0 = 0
    for i in range(m):
        sp[r0:r0 + n_res[i], :ni] = True
        sp[r0:r0 + n_res[i], ni + 6 * i: ni + 6 * i + 6] = True
        r0 += n_res[i]
    res = least_squares(resid, x0, jac_sparsity=sp, method="trf", x_scale="jac",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=100)
    x = res.x
    rots = np.array([_rodrigues(x[ni + 6 * i: ni + 6 * i + 3]) for i in range(m)])
    trans = np.array([x[ni + 6 * i + 3: ni + 6 * i + 6] for i in range(m)])
    j = res.jac.toarray() if hasattr(res.jac, "toarray") else np.asarray(res.jac)
    dof = max(len(res.fun) - len(x), 1)
    s2 = float(res.fun @ res.fun) / dof
    try:
        cov = np.linalg.pinv(j.T @ j) * s2
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:  # pragma: no cover
        se = np.full(len(x), np.inf)
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"][:ni]
    std = {k: float(v) for k, v in zip(names, se[:ni])}
    return x[:ni], rots, trans, std


class BoardPose(NamedTuple):
    """Result of :func:`board_pose` (unpacks as ``rotation, translation, rms, covariance``).

    Attributes
    ----------
    rotation : (3, 3) float64
    translation : (3,) float64
        ``X_cam = rotation @ X_board + translation``.
    rms : float
        Reprojection RMS, px.
    covariance : (6, 6) float64
        Covariance of ``(rotation vector, translation)`` from the Gauss–Newton fit scaled by the
        residual variance (for propagating the pose's uncertainty, e.g. into the laser-plane gate).
    """

    rotation: np.ndarray
    translation: np.ndarray
    rms: float
    covariance: np.ndarray


def board_pose(camera, object_points, image_points):
    """Pose of a planar board in a calibrated camera (PnP: homography, then LM).

    Parameters
    ----------
    camera : CameraModel
        Only intrinsics and distortion are used.
    object_points : (n, 3) float64, z = 0
    image_points : (n, 2) float64

    Returns
    -------
    BoardPose
        ``(rotation, translation, rms, covariance)``; ``X_cam = rotation @ X_board + translation``.
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
    obj = as_points(object_points, "object_points")
    img = as_points(image_points, "image_points", 2)
    if obj.shape[0] != img.shape[0]:
        raise ValueError(f"{obj.shape[0]} object points but {img.shape[0]} image points")
    _check_planar(obj, "object_points")
    ident = camera.with_pose(np.eye(3), np.zeros(3))
    xy = ident.undistort_pixels(img)
    hh = _homography(obj[:, :2], xy)
    r0, t0 = _pose_from_homography(np.eye(3), hh)
    intr = np.concatenate([[camera.fx, camera.fy, camera.cx, camera.cy], camera.distortion])

    def resid(x):
        return (_project(intr, 5, _rodrigues(x[:3]), x[3:], obj) - img).ravel()

    res = least_squares(resid, np.concatenate([_rvec(r0), t0]), method="lm", xtol=1e-15,
                        ftol=1e-15, gtol=1e-15)
    r = _rodrigues(res.x[:3])
    dof = max(res.fun.size - 6, 1)
    cov = np.linalg.pinv(res.jac.T @ res.jac) * float(res.fun @ res.fun) / dof
    rms = float(np.sqrt(np.mean(res.fun.reshape(-1, 2) ** 2) * 2))
    return BoardPose(r, res.x[3:].copy(), rms, cov)


def relative_pose(pose_a, pose_b):
    """Rigid map from camera A's frame to camera B's, from boards seen by both.

    Parameters
    ----------
    pose_a, pose_b : (R, t) or lists of (R, t)
        The same board poses in camera A and camera B (``X_cam = R X_board + t``). With several
        views all corners' positions are aligned at once (Kabsch on a 3 × 3 grid of board points).

    Returns
    -------
    rotation : (3, 3), translation : (3,)
        ``X_b = rotation @ X_a + translation`` (for camera A as world, the pose of camera B).
    """
    if isinstance(pose_a, tuple) and len(pose_a) == 2 and np.ndim(pose_a[0]) == 2:
        pose_a, pose_b = [pose_a], [pose_b]
    if len(pose_a) != len(pose_b) or len(pose_a) == 0:
        raise ValueError("pose_a and pose_b must list the same views")
    grid = np.array([[x, y, 0.0] for x in (-1, 0, 1) for y in (-1, 0, 1)]) * 100.0
    pa = np.concatenate([grid @ np.asarray(r).T + t for r, t in pose_a])
    pb = np.concatenate([grid @ np.asarray(r).T + t for r, t in pose_b])
    ca, cb = pa.mean(axis=0), pb.mean(axis=0)
    u, _, vt = np.linalg.svd((pa - ca).T @ (pb - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1, 1, d]) @ u.T
    return r, cb - r @ ca
