"""Kernels of :func:`averaging.register`: moving points and the point-to-plane normal equations.

The nearest neighbours come from a SciPy cKDTree (queried outside, with a distance bound);
these kernels take its answer as contiguous arrays.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ._config import NUMBA_FLAGS


@nb.njit(**NUMBA_FLAGS)
def _moved(points, rotation, translation):
    """``points @ rotation.T + translation``: (n, 3) float64, in one pass."""
    n = points.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        for r in range(3):
            out[i, r] = (rotation[r, 0] * x + rotation[r, 1] * y + rotation[r, 2] * z
                         + translation[r])
    return out


@nb.njit(**NUMBA_FLAGS)
def _pair(i, j, moved, moved_normals, target, target_normals, limit, min_cos, check_normals,
          bisect):
    """One pair of :func:`_plane_system`: (kept, residual r, |s - q|², the normal n of r)."""
    dx = moved[i, 0] - target[j, 0]
    dy = moved[i, 1] - target[j, 1]
    dz = moved[i, 2] - target[j, 2]
    d2 = dx * dx + dy * dy + dz * dz
    nx, ny, nz = target_normals[j, 0], target_normals[j, 1], target_normals[j, 2]
    if d2 > limit:
        return False, 0.0, d2, nx, ny, nz
    if check_normals:
        mx, my, mz = moved_normals[i, 0], moved_normals[i, 1], moved_normals[i, 2]
        if mx * nx + my * ny + mz * nz < min_cos:
            return False, 0.0, d2, nx, ny, nz
        if bisect:
            nx, ny, nz = nx + mx, ny + my, nz + mz
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
            if norm == 0.0:          # opposite normals: no bisector (only when min_cos <= -1)
                return False, 0.0, d2, nx, ny, nz
            nx, ny, nz = nx / norm, ny / norm, nz / norm
    return True, dx * nx + dy * ny + dz * nz, d2, nx, ny, nz


@nb.njit(**NUMBA_FLAGS)
def _plane_system(moved, moved_normals, target, target_normals, index, max_distance, min_cos,
                  centre, scale, symmetric=False, robust_scale=np.inf):
    """Normal equations of one point-to-plane Gauss-Newton step, over the kept pairs.

    A pair (source point s, its nearest target point q with normal n) is kept when
    |s - q| <= ``max_distance`` and, where ``moved_normals`` has rows, when the moved source
    normal m has m·n >= ``min_cos``. Its residual is r = (s - q)·n and its Jacobian row, for a
    small rotation ω about ``centre`` (scaled by ``scale``) and a translation τ, is
    J = [((s - centre) / scale) × n, n]; the step solves (Σ JᵀJ) x = -Σ Jᵀr.

    With ``symmetric`` (and source normals), n is the unit bisector of m and the target normal
    (the symmetric objective of Rusinkiewicz, SIGGRAPH 2019): two samples of one sphere or
    cylinder give r = 0 however far apart on it they lie, where the plane of q alone puts the
    source off the surface by about |s - q|²/(2 R), a bias that pushes a scan sampled in lines
    away from the other. With a finite ``robust_scale`` c, each pair's row and residual are
    weighted by Tukey's biweight w = (1 - (r/c)²)², and pairs with |r| >= c are not kept: the
    points a scan put off its surface (at silhouettes and occlusions) do not pull, and the
    weights fade smoothly, so that a pair crossing c does not make the step jump.

    Parameters
    ----------
    moved : (k, 3) float64
        Source points under the current transform.
    moved_normals : (k, 3) or (0, 3) float64
        Their normals under the current rotation, or none.
    target, target_normals : (n, 3) float64
    index : (k,) int64
        Nearest target point of each source point; ``n`` where none lies within the bound.
    max_distance, min_cos, scale : float
    centre : (3,) float64
    symmetric : bool
    robust_scale : float

    Returns
    -------
    system : (6, 6) float64
    rhs : (6,) float64
    kept : int
    sum_sq_plane : float
        Σ r² over the kept pairs.
    sum_sq_point : float
        Σ |s - q|² over the kept pairs.
    """
    system = np.zeros((6, 6))
    rhs = np.zeros(6)
    row = np.empty(6)
    kept = 0
    sum_plane = 0.0
    sum_point = 0.0
    limit = max_distance * max_distance
    check_normals = moved_normals.shape[0] == moved.shape[0]
    bisect = symmetric and check_normals
    n_target = target.shape[0]
    for i in range(moved.shape[0]):
        j = index[i]
        if j >= n_target:
            continue
        ok, r, d2, nx, ny, nz = _pair(i, j, moved, moved_normals, target, target_normals, limit,
                                      min_cos, check_normals, bisect)
        if not ok:
            continue
        w = 1.0
        if robust_scale < np.inf:
            u = r / robust_scale
            if u * u >= 1.0:
                continue
            w = (1.0 - u * u) ** 2
        px = (moved[i, 0] - centre[0]) / scale
        py = (moved[i, 1] - centre[1]) / scale
        pz = (moved[i, 2] - centre[2]) / scale
        row[0] = py * nz - pz * ny
        row[1] = pz * nx - px * nz
        row[2] = px * ny - py * nx
        row[3], row[4], row[5] = nx, ny, nz
        for a in range(6):
            rhs[a] -= w * row[a] * r
            for b in range(a, 6):
                system[a, b] += w * row[a] * row[b]
        kept += 1
        sum_plane += r * r
        sum_point += d2
    for a in range(6):
        for b in range(a):
            system[a, b] = system[b, a]
    return system, rhs, kept, sum_plane, sum_point


@nb.njit(**NUMBA_FLAGS)
def _plane_residuals(moved, moved_normals, target, target_normals, index, max_distance, min_cos,
                     symmetric):
    """Residuals r of the pairs :func:`_plane_system` keeps, before any ``robust_scale``:
    (k,) float64, NaN where a pair is not kept."""
    out = np.full(moved.shape[0], np.nan)
    limit = max_distance * max_distance
    check_normals = moved_normals.shape[0] == moved.shape[0]
    bisect = symmetric and check_normals
    n_target = target.shape[0]
    for i in range(moved.shape[0]):
        j = index[i]
        if j < n_target:
            ok, r, _, _, _, _ = _pair(i, j, moved, moved_normals, target, target_normals, limit,
                                      min_cos, check_normals, bisect)
            if ok:
                out[i] = r
    return out


@nb.njit(**NUMBA_FLAGS)
def _robust_cost(residuals, robust_scale, max_distance):
    """Mean robust cost of one step's pairs: the objective whose fall accepts a step.

    With a finite ``robust_scale`` c, a kept pair costs Tukey's biweight loss
    ρ(r) = c²/6 (1 - (1 - (r/c)²)³), which is c²/6 from |r| >= c on; otherwise it costs r².
    A source point with no pair (NaN) costs as much as the farthest pair can (c²/6, or
    ``max_distance``²), so that a step is never rewarded for losing pairs.

    Parameters
    ----------
    residuals : (k,) float64
        The residuals of :func:`_plane_residuals`, NaN where a point has no pair.
    robust_scale, max_distance : float

    Returns
    -------
    float
        The mean cost over all ``k`` source points (0 when ``k`` is 0).
    """
    n = residuals.shape[0]
    if n == 0:
        return 0.0
    robust = robust_scale < np.inf
    ceiling = robust_scale * robust_scale / 6.0 if robust else max_distance * max_distance
    total = 0.0
    for i in range(n):
        r = residuals[i]
        if not np.isfinite(r):
            total += ceiling
        elif robust:
            u = r / robust_scale
            if u * u >= 1.0:
                total += ceiling
            else:
                v = 1.0 - u * u
                total += ceiling * (1.0 - v * v * v)
        else:
            total += min(r * r, ceiling)
    return total / n
