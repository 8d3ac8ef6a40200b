"""World-frame geometry of the rig: the laser plane, the turntable, and robust plane/circle fits.

The paper's frame (Koyuncu & Küllü, Section 4): origin at the platform centre, platform = xz
plane, y up = rotation axis, laser plane = yz plane (x = 0). Nothing here assumes that frame:
any calibrated plane and axis work.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import as_points, as_scalar, as_vector, rows_at, unit

__all__ = ["LaserPlane", "TurntableAxis", "PlaneFit", "CircleFit", "fit_plane", "fit_circle_3d",
           "rotation_about_axis"]


def rotation_about_axis(axis, angle):
    """Rodrigues rotation matrix, right-hand rule about unit ``axis`` by ``angle`` radians.

    Parameters
    ----------
    axis : (3,) float64
    angle : float or (m,) float64

    Returns
    -------
    (3, 3) float64, or (m, 3, 3) float64 for an array of angles.
    """
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    th = np.asarray(angle, dtype=np.float64)
    kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    c = np.cos(th)[..., None, None]
    s = np.sin(th)[..., None, None]
    return c * np.eye(3) + s * kx + (1.0 - c) * np.outer(a, a)


def _canonical_sign(normal, offset):
    """Deterministic sign: offset > 0, or for a plane through the origin its largest component > 0."""
    if abs(offset) > 1e-12 * max(1.0, abs(offset)):
        if offset < 0:
            return -normal, -offset
        return normal, offset
    if normal[np.argmax(np.abs(normal))] < 0:
        return -normal, -offset
    return normal, offset


@dataclass(frozen=True)
class PlaneFit:
    """Result of :func:`fit_plane`.

    Attributes
    ----------
    normal : (3,) float64 unit normal.
    offset : float, the plane is ``normal · X == offset``.
    rms : float, RMS orthogonal residual of the inliers (world units).
    inliers : (n,) bool mask of the points kept by the robust fit.
    n_inliers : int
    """

    normal: np.ndarray
    offset: float
    rms: float
    inliers: np.ndarray
    n_inliers: int


def _lsq_plane(p):
    c = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[-1]
    return n, float(n @ c), s


def fit_plane(points, *, robust=True, threshold=None, min_threshold=0.0, iterations=256, seed=0):
    """Fit a plane ``n·X = d`` to points, robustly by default.

    Robust mode: seeded RANSAC on 3-point samples, then iterative re-fits on the inliers within
    ``threshold`` (default ``3 × 1.4826 × MAD`` of the residuals, recomputed each round).

    Parameters
    ----------
    points : (n, 3) float64, n >= 3, not all collinear.
    robust : bool
    threshold : float, optional
        Inlier distance; automatic from the MAD when None.
    min_threshold : float
        Floor of the automatic threshold (e.g. the known measurement noise: with nearly exact
        data the MAD alone would call every slightly noisier subset an outlier).
    iterations : int
        RANSAC samples.
    seed : int
        Seed of the RANSAC sampler (the fit is deterministic for a given seed).

    Returns
    -------
    PlaneFit

    Raises
    ------
    ValueError
        Fewer than 3 points, or the points are collinear (no unique plane).
    """
    p = as_points(points, "points")
    n_pts = p.shape[0]
    if n_pts < 3:
        raise ValueError(f"points: need at least 3 points to fit a plane, got {n_pts}")
    normal, offset, s = _lsq_plane(p)
    scale = s[0] if s[0] > 0 else 1.0
    if s[1] <= 1e-9 * scale:
        raise ValueError("points are collinear (or coincident): the plane is not determined")
    mask = np.ones(n_pts, dtype=bool)
    if robust and n_pts > 3:
        rng = np.random.default_rng(seed)
        best_score = -1.0
        r0 = np.abs(p @ normal - offset)
        thr0 = threshold if threshold is not None else max(3 * 1.4826 * np.median(r0),
                                                           min_threshold, 1e-12 * scale)
        for _ in range(int(iterations)):
            idx = rng.choice(n_pts, 3, replace=False)
            a, b, c = p[idx]
            nn = np.cross(b - a, c - a)
            ln = np.linalg.norm(nn)
            if ln <= 1e-12 * scale * scale:
                continue
            nn /= ln
            res = np.abs(p @ nn - nn @ a)
            score = float(np.sum(res < thr0))
            if score > best_score:
                best_score = score
                normal, offset = nn, float(nn @ a)
        for _ in range(20):
            res = np.abs(p @ normal - offset)
            if threshold is None:
                thr = max(3.0 * 1.4826 * np.median(res), min_threshold, 1e-12 * scale)
            else:
                thr = threshold
            new_mask = res <= thr
            if new_mask.sum() < 3:
                break
            normal, offset, s_in = _lsq_plane(p[new_mask])
            if s_in[1] <= 1e-9 * scale:
                break
            if np.array_equal(new_mask, mask):
                break
            mask = new_mask
        mask = np.abs(p @ normal - offset) <= (thr if threshold is None else threshold)
        if mask.sum() >= 3:
            normal, offset, _ = _lsq_plane(p[mask])
        else:
            mask = np.ones(n_pts, dtype=bool)
    normal, offset = _canonical_sign(normal, offset)
    res = p[mask] @ normal - offset
    rms = float(np.sqrt(np.mean(res * res)))
    return PlaneFit(np.array(normal), float(offset), rms, mask, int(mask.sum()))


@dataclass(frozen=True)
class CircleFit:
    """Result of :func:`fit_circle_3d`.

    Attributes
    ----------
    center : (3,) float64
    normal : (3,) float64 unit normal of the circle's plane.
    radius : float
    rms : float, RMS of the in-plane radial residuals.
    plane_rms : float, RMS distance of the points from the circle's plane.
    """

    center: np.ndarray
    normal: np.ndarray
    radius: float
    rms: float
    plane_rms: float


def fit_circle_3d(points, normal=None):
    """Least-squares circle through 3-D points (plane fit, then algebraic + geometric circle fit).

    Parameters
    ----------
    points : (n, 3) float64, n >= 3, not collinear.
    normal : (3,) float64, optional
        A known plane normal (e.g. a common axis fitted from several circles); the plane then only
        has its offset fitted.

    Returns
    -------
    CircleFit

    Raises
    ------
    ValueError
        Fewer than 3 points or collinear points.
    """
    p = as_points(points, "points")
    if p.shape[0] < 3:
        raise ValueError(f"points: need at least 3 points to fit a circle, got {p.shape[0]}")
    c0 = p.mean(axis=0)
    if normal is None:
        n, _, s = _lsq_plane(p)
        if s[1] <= 1e-9 * max(s[0], 1e-300):
            raise ValueError("points are collinear: the circle is not determined")
    else:
        n = np.array(unit(normal, "normal"))
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    q = p - c0
    x, y = q @ e1, q @ e2
    # Kåsa algebraic fit, then Gauss-Newton on the geometric distance.
    A = np.column_stack([x, y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    a, b = sol[0] / 2, sol[1] / 2
    r = np.sqrt(max(sol[2] + a * a + b * b, 0.0))
    for _ in range(50):
        dx, dy = x - a, y - b
        d = np.hypot(dx, dy)
        if np.any(d == 0):
            break
        res = d - r
        J = np.column_stack([-dx / d, -dy / d, -np.ones_like(d)])
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        a, b, r = a + step[0], b + step[1], r + step[2]
        if np.abs(step).max() < 1e-15 * max(1.0, r):
            break
    if not np.isfinite(r) or r <= 0:
        raise ValueError("points are collinear: the circle is not determined")
    res = np.hypot(x - a, y - b) - r
    center = c0 + a * e1 + b * e2
    plane_res = q @ n
    return CircleFit(center, n, float(r), float(np.sqrt(np.mean(res ** 2))),
                     float(np.sqrt(np.mean(plane_res ** 2))))


class LaserPlane:
    """The laser's light plane in the world frame: points ``X`` with ``normal · X == offset``.

    Parameters
    ----------
    normal : (3,) float64
        Normalised on construction (must be non-zero).
    offset : float
        Scaled with the normal, so that ``LaserPlane(2 * n, 2 * d)`` is the same plane.

    Attributes
    ----------
    residual_rms : float
        RMS residual of the fit that produced the plane (NaN when constructed directly).
    n_inliers : int
        Points kept by that fit (0 when constructed directly).
    """

    __slots__ = ("normal", "offset", "residual_rms", "n_inliers")

    def __init__(self, normal, offset, *, residual_rms=float("nan"), n_inliers=0):
        raw = as_vector(normal, "normal", 3)
        norm = float(np.linalg.norm(raw))
        if not norm > 1e-300:
            raise ValueError("normal must be non-zero")
        if abs(norm - 1.0) <= 2e-16:  # keep already-unit input bit-exact (JSON round trips)
            norm = 1.0
        self.offset = as_scalar(offset, "offset") / norm
        n = raw / norm
        n.setflags(write=False)
        self.normal = n
        self.residual_rms = float(residual_rms)
        self.n_inliers = int(n_inliers)

    @classmethod
    def from_points(cls, points, *, threshold=None, seed=0):
        """Robust plane fit (see :func:`fit_plane`); the result carries ``residual_rms``."""
        fit = fit_plane(points, robust=True, threshold=threshold, seed=seed)
        return cls(fit.normal, fit.offset, residual_rms=fit.rms, n_inliers=fit.n_inliers)

    def signed_distance(self, points):
        """(n,) float64 signed distances ``normal · X - offset``."""
        return as_points(points, "points") @ self.normal - self.offset

    def transformed(self, rotation, translation):
        """The plane after the rigid map ``X -> rotation @ X + translation``."""
        n = np.asarray(rotation, dtype=np.float64) @ self.normal
        return LaserPlane(n, self.offset + float(n @ np.asarray(translation, dtype=np.float64)),
                          residual_rms=self.residual_rms, n_inliers=self.n_inliers)

    def to_dict(self):
        d = {"normal": [float(v) for v in self.normal], "offset": float(self.offset)}
        if np.isfinite(self.residual_rms):
            d["residual_rms"] = self.residual_rms
            d["n_inliers"] = self.n_inliers
        return d

    @classmethod
    def from_dict(cls, d):
        if not isinstance(d, dict) or "normal" not in d or "offset" not in d:
            raise ValueError("laser plane dict needs keys 'normal' and 'offset'")
        return cls(d["normal"], d["offset"], residual_rms=d.get("residual_rms", float("nan")),
                   n_inliers=d.get("n_inliers", 0))

    def __repr__(self):
        return f"LaserPlane(normal={np.round(self.normal, 9).tolist()}, offset={self.offset:.9g})"


class TurntableAxis:
    """The rotating platform: an axis in the world frame.

    A point fixed to the platform with object-frame coordinates ``X`` is, at platform angle
    ``θ`` (radians, right-hand rule about ``axis_direction``), at world coordinates
    ``axis_point + R(axis, θ) @ (X - axis_point)``; the object frame is the world frame at θ = 0.

    Parameters
    ----------
    axis_point : (3,) float64, default (0, 0, 0)
    axis_direction : (3,) float64, default (0, 1, 0); normalised on construction.
    """

    __slots__ = ("axis_point", "axis_direction")

    def __init__(self, axis_point=(0.0, 0.0, 0.0), axis_direction=(0.0, 1.0, 0.0)):
        self.axis_point = as_vector(axis_point, "axis_point", 3)
        self.axis_direction = unit(axis_direction, "axis_direction")

    def rotation(self, angle):
        """(3, 3) float64 rotation of the platform at ``angle`` radians."""
        return rotation_about_axis(self.axis_direction, as_scalar(angle, "angle"))

    def to_world(self, points_object, angle):
        """Object-frame points -> world at platform ``angle``.

        Parameters
        ----------
        points_object : (n, 3) float64
        angle : float, radians

        Returns
        -------
        (n, 3) float64
        """
        p = as_points(points_object, "points_object")
        r = self.rotation(angle)
        return self.axis_point + rows_at(p - self.axis_point, r.T)

    def to_object(self, points_world, angle):
        """World points seen at platform ``angle`` -> object frame (inverse of :meth:`to_world`)."""
        p = as_points(points_world, "points_world")
        r = self.rotation(angle)
        return self.axis_point + rows_at(p - self.axis_point, r)

    def transformed(self, rotation, translation):
        """The turntable after the rigid map ``X -> rotation @ X + translation``."""
        r = np.asarray(rotation, dtype=np.float64)
        return TurntableAxis(r @ self.axis_point + np.asarray(translation, dtype=np.float64),
                         r @ self.axis_direction)

    def to_dict(self):
        return {"axis_point": [float(v) for v in self.axis_point],
                "axis_direction": [float(v) for v in self.axis_direction]}

    @classmethod
    def from_dict(cls, d):
        if not isinstance(d, dict):
            raise TypeError(f"d must be a dict, got {type(d).__name__}")
        return cls(d.get("axis_point", (0.0, 0.0, 0.0)), d.get("axis_direction", (0.0, 1.0, 0.0)))

    def __repr__(self):
        return (f"TurntableAxis(axis_point={np.round(self.axis_point, 9).tolist()}, "
                f"axis_direction={np.round(self.axis_direction, 9).tolist()})")
