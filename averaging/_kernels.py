"""Numba kernels for averaging. Contiguous arrays and scalars in, arrays out; no validation here."""
from __future__ import annotations

import numba as nb
import numpy as np

from ._config import NORMAL_EPS, NUMBA_FLAGS, NUMBA_LEAF_FLAGS


@nb.njit(**NUMBA_FLAGS)
def _less(points, a, b):
    """Lexicographic order of rows a and b of ``points`` ((x, y, z) for points; any number of
    columns); equal rows are not less."""
    for k in range(points.shape[1]):
        if points[a, k] < points[b, k]:
            return True
        if points[a, k] > points[b, k]:
            return False
    return False


@nb.njit(**NUMBA_FLAGS)
def _sort_groups(points, order, starts):
    """Sort the members of every group lexicographically by coordinates, in place.

    ``points`` (N, 3) float64, or any (N, K) float64 rows to sort by (the colour means sort by
    coordinates, colour and weight). ``order[starts[g]:starts[g + 1]]`` are the point indices
    of group g. After the call each
    group lists its members in (x, y, z) order, which does not depend on the input order, so
    sums taken in that order are bit-for-bit independent of how the points were given.
    Small groups (the usual case: at most one point per cloud) use insertion sort; large ones
    are first sorted by x, which leaves insertion sort only the rare ties to fix.
    """
    n_groups = len(starts) - 1
    for g in range(n_groups):
        lo = starts[g]
        hi = starts[g + 1]
        if hi - lo > 32:
            seg = order[lo:hi].copy()
            xs = np.empty(hi - lo, dtype=np.float64)
            for i in range(hi - lo):
                xs[i] = points[seg[i], 0]
            perm = np.argsort(xs, kind="mergesort")
            for i in range(hi - lo):
                order[lo + i] = seg[perm[i]]
        for i in range(lo + 1, hi):
            cur = order[i]
            j = i - 1
            while j >= lo and _less(points, cur, order[j]):
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = cur


@nb.njit(**NUMBA_LEAF_FLAGS)
def _scaled_sum(normals, order, lo, hi):
    """The sum of the normals of members ``order[lo:hi]``, each divided by the largest component
    magnitude among them (which keeps their weights), and its length. Used only where the plain
    sum or its squares overflow (components above ~1.3e154), so that every other group keeps
    the bits it had."""
    big = 0.0
    for i in range(lo, hi):
        p = order[i]
        big = max(big, abs(normals[p, 0]), abs(normals[p, 1]), abs(normals[p, 2]))
    nx = 0.0
    ny = 0.0
    nz = 0.0
    for i in range(lo, hi):
        p = order[i]
        nx += normals[p, 0] / big
        ny += normals[p, 1] / big
        nz += normals[p, 2] / big
    return nx, ny, nz, np.sqrt(nx * nx + ny * ny + nz * nz)


@nb.njit(**NUMBA_FLAGS)
def _accumulate(points, normals, has_normals, cloud, n_clouds, order, starts):
    """Mean point, re-normalised mean normal and per-cloud counts of every group.

    Members are summed in the order given (callers pass the canonical order of
    :func:`_sort_groups`). A summed normal of (near) zero length, from opposing normals,
    falls back to the first member's normal.
    """
    n_groups = len(starts) - 1
    out = np.empty((n_groups, 3), dtype=np.float64)
    out_n = np.empty((n_groups if has_normals else 0, 3), dtype=np.float64)
    counts = np.zeros((n_groups, n_clouds), dtype=np.int32)
    for g in range(n_groups):
        lo = starts[g]
        hi = starts[g + 1]
        sx = 0.0
        sy = 0.0
        sz = 0.0
        nx = 0.0
        ny = 0.0
        nz = 0.0
        for i in range(lo, hi):
            p = order[i]
            sx += points[p, 0]
            sy += points[p, 1]
            sz += points[p, 2]
            counts[g, cloud[p]] += 1
            if has_normals:
                nx += normals[p, 0]
                ny += normals[p, 1]
                nz += normals[p, 2]
        m = hi - lo
        out[g, 0] = sx / m
        out[g, 1] = sy / m
        out[g, 2] = sz / m
        if has_normals:
            length = np.sqrt(nx * nx + ny * ny + nz * nz)
            if not length < np.inf:  # the sum or its squares overflowed: sum scaled members
                nx, ny, nz, length = _scaled_sum(normals, order, lo, hi)
            if length <= NORMAL_EPS * m:
                p = order[lo]
                nx = normals[p, 0]
                ny = normals[p, 1]
                nz = normals[p, 2]
                length = np.sqrt(nx * nx + ny * ny + nz * nz)
                if not length < np.inf:
                    nx, ny, nz, length = _scaled_sum(normals, order, lo, lo + 1)
            out_n[g, 0] = nx / length
            out_n[g, 1] = ny / length
            out_n[g, 2] = nz / length
    return out, out_n, counts


@nb.njit(**NUMBA_LEAF_FLAGS)
def _rejects(points, cloud, nxt, c, w, radius2):
    """True when the cluster listed from ``c`` cannot take point ``w``, whatever else joins it.

    The joining rule of :func:`_greedy_clusters` between one point and a cluster: a member of
    the same cloud as ``w``, or a member farther than ``sqrt(radius2)`` from it. ``nxt`` links
    the members of a cluster, -1 after the last.
    """
    a = c
    while a >= 0:
        if cloud[a] == cloud[w]:
            return True
        dx = points[a, 0] - points[w, 0]
        dy = points[a, 1] - points[w, 1]
        dz = points[a, 2] - points[w, 2]
        if dx * dx + dy * dy + dz * dz > radius2:
            return True
        a = nxt[a]
    return False


@nb.njit(**NUMBA_LEAF_FLAGS)
def _join(rep, nxt, tail, ru, rv):
    """Append the cluster listed from ``rv`` to the one listed from ``ru``; ``ru`` represents both.

    ``rep``: representative per point; ``nxt``: next member (-1 after the last); ``tail``: last
    member per representative. Only the entries of the two clusters change.
    """
    b = rv
    while b >= 0:
        rep[b] = ru
        b = nxt[b]
    nxt[tail[ru]] = rv
    tail[ru] = tail[rv]


@nb.njit(**NUMBA_FLAGS)
def _greedy_clusters(points, cloud, edge_u, edge_v, radius2):
    """Merge points along candidate edges, shortest first, into clusters of one point per cloud.

    Edges must be given shortest first. An edge joins the clusters of its two points when
    (1) no cloud would then contribute two points, and (2) every pair of points in the merged
    cluster is within ``sqrt(radius2)`` (complete linkage), so the cluster's mean lies within
    the radius of every member. For two clouds this is greedy matching by distance.

    Returns
    -------
    label : (n,) int64
        A representative point index per point; equal labels mean one cluster.
    """
    n = len(points)
    rep = np.arange(n)
    nxt = np.full(n, -1, dtype=np.int64)
    tail = np.arange(n)
    for e in range(len(edge_u)):
        ru = rep[edge_u[e]]
        rv = rep[edge_v[e]]
        if ru == rv:
            continue
        ok = True
        b = rv
        while b >= 0:
            if _rejects(points, cloud, nxt, ru, b, radius2):
                ok = False
                break
            b = nxt[b]
        if ok:
            _join(rep, nxt, tail, ru, rv)
    return rep


@nb.njit(**NUMBA_LEAF_FLAGS)
def _coincident_runs(points, order, min_run, out):
    """Runs of equal rows of ``points`` taken in ``order`` ((n,) int64, a cKDTree's ``indices``).

    A tree cannot split copies of one point, so more than a leaf's worth of copies lie next to
    each other in its order. Writes into ``out`` ((3,) int64): the longest run, the row of its
    first point, and the sum of squared lengths of the runs of at least ``min_run`` rows (the
    pairs of copies a neighbour search inside those leaves compares).
    """
    out[0] = 0
    out[1] = -1
    out[2] = 0
    n = order.shape[0]
    start = 0
    for t in range(1, n + 1):
        same = False
        if t < n:
            a = order[t]
            b = order[t - 1]
            same = points[a, 0] == points[b, 0] and points[a, 1] == points[b, 1] \
                and points[a, 2] == points[b, 2]
        if not same:
            run = t - start
            if run > out[0]:
                out[0] = run
                out[1] = order[start]
            if run >= min_run:
                out[2] += run * run
            start = t


@nb.njit(**NUMBA_FLAGS)
def _mean_colours(linear, weight, order, starts):
    """The weighted mean of the members' linear colours in every group.

    ``linear`` (N, 3) float64 colours in linear light and ``weight`` (N,) float64 >= 0 of the
    members; ``order[starts[g]:starts[g + 1]]`` the members of group g, summed in that order
    (callers sort them canonically with :func:`_sort_groups`). A group whose weights are all
    zero takes the plain mean of its members.

    Returns
    -------
    mean : (m, 3) float64
        Zero for groups without members.
    has : (m,) bool
        Whether the group has members.
    """
    n_groups = len(starts) - 1
    mean = np.zeros((n_groups, 3), dtype=np.float64)
    has = np.zeros(n_groups, dtype=np.bool_)
    for g in range(n_groups):
        lo = starts[g]
        hi = starts[g + 1]
        if hi == lo:
            continue
        has[g] = True
        total = 0.0
        wr = 0.0
        wg = 0.0
        wb = 0.0
        for i in range(lo, hi):
            p = order[i]
            w = weight[p]
            total += w
            wr += w * linear[p, 0]
            wg += w * linear[p, 1]
            wb += w * linear[p, 2]
        if total > 0.0:
            mean[g, 0] = wr / total
            mean[g, 1] = wg / total
            mean[g, 2] = wb / total
            continue
        for i in range(lo, hi):
            p = order[i]
            for c in range(3):
                mean[g, c] += linear[p, c]
        for c in range(3):
            mean[g, c] /= hi - lo
    return mean, has


@nb.njit(**NUMBA_FLAGS)
def _inverse_variance_means(points, sigma, order, starts):
    """The inverse-variance weighted mean point of every group and its standard deviation.

    ``points`` (N, 3) float64 and ``sigma`` (N,) float64 > 0 (finite) of the members;
    ``order[starts[g]:starts[g + 1]]`` the members of group g (non-empty), summed in that
    order (callers sort them canonically with :func:`_sort_groups`). Weights are
    ``(sigma_min / sigma_i)²`` with ``sigma_min`` the group's smallest sigma, which is
    ``1 / sigma_i²`` up to a common factor and cannot overflow.

    Returns
    -------
    mean : (m, 3) float64
        ``Σ p_i / σ_i² / Σ 1 / σ_i²``.
    merged : (m,) float64
        ``1 / sqrt(Σ 1 / σ_i²)``, the standard deviation of the mean.
    """
    n_groups = len(starts) - 1
    mean = np.empty((n_groups, 3), dtype=np.float64)
    merged = np.empty(n_groups, dtype=np.float64)
    for g in range(n_groups):
        lo = starts[g]
        hi = starts[g + 1]
        smin = np.inf
        for i in range(lo, hi):
            smin = min(smin, sigma[order[i]])
        total = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for i in range(lo, hi):
            p = order[i]
            r = smin / sigma[p]
            w = r * r
            total += w
            sx += w * points[p, 0]
            sy += w * points[p, 1]
            sz += w * points[p, 2]
        mean[g, 0] = sx / total
        mean[g, 1] = sy / total
        mean[g, 2] = sz / total
        merged[g] = smin / np.sqrt(total)
    return mean, merged
