"""Numba kernels of the camera model (contiguous float64 arrays only)."""
from __future__ import annotations

import numba as nb
import numpy as np

from ._config import NUMBA_FLAGS, UNDISTORT_MAX_ITER, UNDISTORT_TOL


@nb.njit(**NUMBA_FLAGS)
def _distort_one(x, y, k1, k2, p1, p2, k3):
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


@nb.njit(**NUMBA_FLAGS)
def _distort_jacobian(x, y, k1, k2, p1, p2, k3):
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    # d r2/dx = 2x, d r2/dy = 2y
    jxx = radial + x * dradial * 2.0 * x + 2.0 * p1 * y + p2 * (2.0 * x + 4.0 * x)
    jxy = x * dradial * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y
    jyx = y * dradial * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y
    jyy = radial + y * dradial * 2.0 * y + p1 * (2.0 * y + 4.0 * y) + 2.0 * p2 * x
    return jxx, jxy, jyx, jyy


@nb.njit(**NUMBA_FLAGS)
def _project_kernel(points_cam, fx, fy, cx, cy, dist, out_pix):
    """points_cam (n,3) camera frame -> out_pix (n,2) distorted pixels (NaN behind camera)."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    for i in range(points_cam.shape[0]):
        z = points_cam[i, 2]
        if not z > 0.0:
            out_pix[i, 0] = np.nan
            out_pix[i, 1] = np.nan
            continue
        x = points_cam[i, 0] / z
        y = points_cam[i, 1] / z
        xd, yd = _distort_one(x, y, k1, k2, p1, p2, k3)
        out_pix[i, 0] = fx * xd + cx
        out_pix[i, 1] = fy * yd + cy


@nb.njit(**NUMBA_FLAGS)
def _undistort_kernel(pixels, fx, fy, cx, cy, dist, out_xy):
    """Newton inverse of the Brown-Conrady model; returns the number of points not converged."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    failed = 0
    for i in range(pixels.shape[0]):
        xt = (pixels[i, 0] - cx) / fx
        yt = (pixels[i, 1] - cy) / fy
        x = xt
        y = yt
        ok = False
        for _ in range(UNDISTORT_MAX_ITER):
            xd, yd = _distort_one(x, y, k1, k2, p1, p2, k3)
            ex = xd - xt
            ey = yd - yt
            if abs(ex) <= UNDISTORT_TOL * (1.0 + abs(xt)) and abs(ey) <= UNDISTORT_TOL * (1.0 + abs(yt)):
                ok = True
                break
            jxx, jxy, jyx, jyy = _distort_jacobian(x, y, k1, k2, p1, p2, k3)
            det = jxx * jyy - jxy * jyx
            if det == 0.0 or not np.isfinite(det):
                break
            dx = (jyy * ex - jxy * ey) / det
            dy = (-jyx * ex + jxx * ey) / det
            x -= dx
            y -= dy
        if not ok:
            # accept a residual at the double-precision floor after the last step
            xd, yd = _distort_one(x, y, k1, k2, p1, p2, k3)
            if abs(xd - xt) < 1e-12 and abs(yd - yt) < 1e-12:
                ok = True
        if ok:
            out_xy[i, 0] = x
            out_xy[i, 1] = y
        else:
            out_xy[i, 0] = np.nan
            out_xy[i, 1] = np.nan
            failed += 1
    return failed
