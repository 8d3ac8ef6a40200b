"""Naive references for the triangulation tests: per-point loops, forward models only.

Nothing here calls the package's undistortion or ray code, so that the tests compare the fast
path against an independent computation.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq


def rodrigues(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def project_point(cam_dict, x):
    """Forward OpenCV model, one point, plain Python."""
    r = np.asarray(cam_dict["rotation"])
    t = np.asarray(cam_dict["translation"])
    k1, k2, p1, p2, k3 = cam_dict["distortion"]
    xc = r @ x + t
    a, b = xc[0] / xc[2], xc[1] / xc[2]
    r2 = a * a + b * b
    rad = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    ad = a * rad + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
    bd = b * rad + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
    return cam_dict["fx"] * ad + cam_dict["cx"], cam_dict["fy"] * bd + cam_dict["cy"]


def sphere_stripe_truth(cam_dict, plane_n, plane_d, center_world, radius, rows, n_scan=2000):
    """World points on (laser plane ∩ sphere) whose projection lies exactly on integer ``rows``.

    The circle of intersection is parametrised by φ; for each requested row every bracketed root
    of ``v(φ) - row`` is refined with Brent's method on the forward projection only.

    Returns (points (m, 3), rows (m,) int, cols (m,) float).
    """
    n = np.asarray(plane_n, float) / np.linalg.norm(plane_n)
    c = np.asarray(center_world, float)
    dist = float(n @ c - plane_d)
    rc = math.sqrt(radius ** 2 - dist ** 2)
    cc = c - dist * n
    e1 = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    cam_center = -np.asarray(cam_dict["rotation"]).T @ np.asarray(cam_dict["translation"])

    def pt(phi):
        return cc + rc * (math.cos(phi) * e1 + math.sin(phi) * e2)

    def visible(x):
        return (x - c) @ (cam_center - x) > 1e-9 * radius  # on the camera-facing hemisphere

    phis = np.linspace(0, 2 * math.pi, n_scan + 1)
    vs = np.array([project_point(cam_dict, pt(p))[1] for p in phis])
    out_p, out_r, out_c = [], [], []
    for row in rows:
        f = vs - row
        for i in range(n_scan):
            if f[i] == 0 or f[i] * f[i + 1] < 0:
                phi = brentq(lambda q: project_point(cam_dict, pt(q))[1] - row, phis[i],
                             phis[i + 1], xtol=1e-15, rtol=1e-15, maxiter=200)
                x = pt(phi)
                if not visible(x):
                    continue
                u, _ = project_point(cam_dict, x)
                out_p.append(x)
                out_r.append(int(row))
                out_c.append(u)
    return np.array(out_p).reshape(-1, 3), np.array(out_r, dtype=np.int64), np.array(out_c)


def naive_triangulate(cam_dict, pixels_undistorted_xy, plane_n, plane_d):
    """Ray-plane intersection from normalised camera coordinates by a 3x3 solve per point."""
    r = np.asarray(cam_dict["rotation"])
    t = np.asarray(cam_dict["translation"])
    out = []
    for x, y in pixels_undistorted_xy:
        # unknown world X: R X + t = s (x, y, 1)  and  n·X = d   -> 4 equations, unknowns X, s
        a = np.zeros((4, 4))
        a[:3, :3] = r
        a[:3, 3] = -np.array([x, y, 1.0])
        a[3, :3] = plane_n
        b = np.concatenate([-t, [plane_d]])
        out.append(np.linalg.solve(a, b)[:3])
    return np.array(out)


def naive_three_point(image, method, baseline=0.0):
    """Per-row argmax + the textbook 3-point formula (parabolic or log-parabolic).

    ``baseline`` is subtracted first (the parabola does not depend on it, the log-parabola does).
    Returns (rows, cols) for rows whose argmax is not on the border.
    """
    img = np.asarray(image, dtype=np.float64)
    rows, cols = [], []
    for r in range(img.shape[0]):
        p = img[r] - baseline
        m = int(np.argmax(p))
        if m == 0 or m == len(p) - 1:
            continue
        a, b, c = p[m - 1], p[m], p[m + 1]
        if method == "gaussian":
            a, b, c = math.log(a), math.log(b), math.log(c)
        rows.append(r)
        cols.append(m + 0.5 * (a - c) / (a - 2 * b + c))
    return np.array(rows), np.array(cols)
