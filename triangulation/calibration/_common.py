"""Shared pieces of the calibration steps: the error type, rotations, projection, homographies."""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from .._validate import rows_at
from ..geometry import rotation_about_axis


class CalibrationError(ValueError):
    """A calibration that cannot be trusted (degenerate views, a failed quality gate)."""


# ----------------------------------------------------------------------------- small helpers
def _rodrigues(rvec):
    th = float(np.linalg.norm(rvec))
    if th < 1e-15:
        return np.eye(3)
    return rotation_about_axis(np.asarray(rvec) / th, th)


def _rvec(r):
    return Rotation.from_matrix(r).as_rotvec()


def _project(params_intr, model_n, rot, t, obj):
    fx, fy, cx, cy = params_intr[:4]
    dist = np.zeros(5)
    dist[[0, 1, 2, 3, 4][:model_n]] = params_intr[4:4 + model_n]
    pc = rows_at(obj, rot.T) + t
    x = pc[:, 0] / pc[:, 2]
    y = pc[:, 1] / pc[:, 2]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([fx * xd + cx, fy * yd + cy])


def _normalize2d(p):
    c = p.mean(axis=0)
    s = math.sqrt(2.0) / max(np.sqrt(((p - c) ** 2).sum(axis=1)).mean(), 1e-300)
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def _homography(src, dst):
    """DLT homography src (n,2) -> dst (n,2), Hartley-normalised."""
    ts, td = _normalize2d(src), _normalize2d(dst)
    s = np.column_stack([src, np.ones(len(src))]) @ ts.T
    d = np.column_stack([dst, np.ones(len(dst))]) @ td.T
    a = np.zeros((2 * len(src), 9))
    a[0::2, 0:3] = s
    a[0::2, 6:9] = -d[:, :1] * s
    a[1::2, 3:6] = s
    a[1::2, 6:9] = -d[:, 1:2] * s
    _, _, vt = np.linalg.svd(a)
    h = vt[-1].reshape(3, 3)
    h = np.linalg.inv(td) @ h @ ts
    return h / h[2, 2]


def _pose_from_homography(k, h):
    m = np.linalg.inv(k) @ h
    lam = 1.0 / np.linalg.norm(m[:, 0])
    if m[2, 2] * lam < 0:  # the board must be in front of the camera
        lam = -lam
    r1, r2, t = lam * m[:, 0], lam * m[:, 1], lam * m[:, 2]
    r = np.column_stack([r1, r2, np.cross(r1, r2)])
    u, _, vt = np.linalg.svd(r)
    r = u @ vt
    if np.linalg.det(r) < 0:
        r = u @ np.diag([1, 1, -1]) @ vt
    return r, t


def _check_planar(obj, name):
    if obj.shape[0] < 4:
        raise ValueError(f"{name}: need at least 4 points, got {obj.shape[0]}")
    if np.abs(obj[:, 2]).max() > 1e-9 * max(1.0, np.abs(obj).max()):
        raise ValueError(f"{name}: board points must lie in the board plane z = 0")
    q = obj[:, :2] - obj[:, :2].mean(axis=0)
    s = np.linalg.svd(q, compute_uv=False)
    if s[1] <= 1e-9 * s[0]:
        raise ValueError(f"{name}: board points are collinear")


def _point_covariances(r, xb, cov):
    """(n, 3, 3) covariances of board points ``R xb + t`` from a (rvec, t) pose covariance."""
    rv = _rvec(r)
    h = 1e-7
    jac = np.zeros((len(xb), 3, 6))
    for k in range(3):
        dr = np.zeros(3)
        dr[k] = h
        jac[:, :, k] = (rows_at(xb, _rodrigues(rv + dr).T) - rows_at(xb, _rodrigues(rv - dr).T)) / (2 * h)
    jac[:, :, 3:] = np.eye(3)
    return np.einsum("nij,jk,nlk->nil", jac, cov, jac)
