"""Which greedy clusters of a tile are provably those of the global pass (the Dask twin's proof).

A tile of :mod:`averaging.distributed` runs :func:`averaging._kernels._greedy_clusters` on its
own points. :func:`_uncertainty` then replays that pass edge by edge and flags the clusters whose
outcome could differ from the pass over the whole clouds: flags start at the tile's boundary
(``BOUNDARY``) and at exact distance ties (``TIE``, :func:`tie_taint` and :func:`_key_groups`) and
spread along the edges (:func:`_step`). See the module docstring of :mod:`averaging.distributed`
for the argument.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ._config import MATCH_CANDIDATES, NUMBA_FLAGS, NUMBA_LEAF_FLAGS
from ._kernels import _join, _rejects

#: Uncertainty from the tile's boundary: a wider halo helps.
BOUNDARY = np.uint8(1)
#: Uncertainty from exact ties: only the global KD-trees resolve them.
TIE = np.uint8(2)


@nb.njit(**NUMBA_LEAF_FLAGS)
def _step(points, cloud, rep, nxt, tail, unc, label, u, v, radius2):
    """Replay one edge of the greedy pass and propagate uncertainty (flags per representative).

    Not the loop of ``_greedy_clusters`` run again: the outcome of every edge is read from the
    pass's ``label`` (an edge merged exactly when its two ends share a label), and the joining
    rule (``_rejects``) is asked only whether a certain cluster would refuse an uncertain point
    whatever that point's cluster is, which decides whether the uncertainty crosses the edge.
    """
    ru = rep[u]
    rv = rep[v]
    if ru == rv:
        return
    if label[u] == label[v]:
        # The pair ends in one cluster, and a rejected pair never can: this edge merged them.
        _join(rep, nxt, tail, ru, rv)
        unc[ru] |= unc[rv]
        return
    fu = unc[ru]
    fv = unc[rv]
    if fu == 0 and fv == 0:
        return
    if fu != 0 and fv != 0:
        unc[ru] = fu | fv
        unc[rv] = fu | fv
        return
    if fu == 0:
        if not _rejects(points, cloud, nxt, ru, v, radius2):
            unc[ru] = fv
    elif not _rejects(points, cloud, nxt, rv, u, radius2):
        unc[rv] = fu


@nb.njit(**NUMBA_FLAGS)
def _order_matters(rep, label, eu, ev, lo, hi):
    """Whether the edges ``lo:hi`` (identical sort keys) could end differently in another order.

    Edges joining the same two clusters are one test. The outcome is order-free when the pairs
    that merged touch pairwise different clusters and no rejected pair touches theirs: a merge
    then sees the same two clusters in any order, and a rejected pair the clusters it failed on.
    """
    m = hi - lo
    if m > 512:
        return True
    px = np.empty(m, dtype=np.int64)
    py = np.empty(m, dtype=np.int64)
    merged = np.empty(m, dtype=np.bool_)
    cnt = 0
    for f in range(lo, hi):
        a = rep[eu[f]]
        b = rep[ev[f]]
        if a == b:
            continue
        if a > b:
            a, b = b, a
        seen = False
        for q in range(cnt):
            if px[q] == a and py[q] == b:
                seen = True
                break
        if seen:
            continue
        px[cnt] = a
        py[cnt] = b
        merged[cnt] = label[eu[f]] == label[ev[f]]
        cnt += 1
    for q in range(cnt):
        if not merged[q]:
            continue
        for w in range(cnt):
            if w != q and (px[w] == px[q] or px[w] == py[q] or py[w] == px[q] or py[w] == py[q]):
                return True
    return False


@nb.njit(**NUMBA_FLAGS)
def _uncertainty(points, cloud, eu, ev, label, unc0, group_lo, group_hi, radius2):
    """Per-point uncertainty flags after replaying the greedy pass of ``_greedy_clusters``.

    ``eu``, ``ev``: the sorted edges the pass ran on; ``label``: its result; ``unc0``: (n,) uint8
    starting flags; ``group_lo``/``group_hi``: runs of edges with identical sort keys. Returns the
    (n,) uint8 flags (0: the point's cluster is the global one) and whether the replay rebuilt
    ``label`` exactly (a self-check: it must).
    """
    n = len(points)
    rep = np.arange(n)
    nxt = np.full(n, -1, dtype=np.int64)
    tail = np.arange(n)
    unc = unc0.copy()
    g = 0
    e = 0
    n_edges = len(eu)
    while e < n_edges:
        if g < len(group_lo) and e == group_lo[g]:
            hi = group_hi[g]
            tie = _order_matters(rep, label, eu, ev, e, hi)
            for f in range(e, hi):
                _step(points, cloud, rep, nxt, tail, unc, label, eu[f], ev[f], radius2)
            if tie:
                for f in range(e, hi):
                    unc[rep[eu[f]]] |= 2
                    unc[rep[ev[f]]] |= 2
            e = hi
            g += 1
        else:
            _step(points, cloud, rep, nxt, tail, unc, label, eu[e], ev[e], radius2)
            e += 1
    out = np.empty(n, dtype=np.uint8)
    same = True
    for p in range(n):
        out[p] = unc[rep[p]]
        if rep[p] != label[p]:
            same = False
    return out, same


@nb.njit(**NUMBA_LEAF_FLAGS)
def _same_row(points, a, b):
    return (points[a, 0] == points[b, 0] and points[a, 1] == points[b, 1]
            and points[a, 2] == points[b, 2])


@nb.njit(**NUMBA_FLAGS)
def _key_groups(points, eu, ev):
    """Runs ``lo:hi`` of sorted edges whose end points have identical coordinates, hence identical
    sort keys (the distance is a function of the two coordinate rows): (lo, hi) int64 arrays."""
    lo = np.empty(len(eu) // 2 + 1, dtype=np.int64)
    hi = np.empty(len(eu) // 2 + 1, dtype=np.int64)
    g = 0
    e = 1
    while e < len(eu):
        a, b, c, d = eu[e - 1], ev[e - 1], eu[e], ev[e]
        if (_same_row(points, a, c) and _same_row(points, b, d)) or (
                _same_row(points, a, d) and _same_row(points, b, c)):
            lo[g] = e - 1
            e += 1
            while e < len(eu):
                a, b, c, d = eu[e - 1], ev[e - 1], eu[e], ev[e]
                if not ((_same_row(points, a, c) and _same_row(points, b, d)) or (
                        _same_row(points, a, d) and _same_row(points, b, c))):
                    break
                e += 1
            hi[g] = e
            g += 1
        e += 1
    return lo[:g].copy(), hi[:g].copy()


def tie_taint(parts, trees, offsets, ne, radius, k_nn, unc, degree=None):
    """Flag points whose k-NN within ``radius`` an exact distance tie makes tree-dependent.

    A tie between the k-th and the (k+1)-th neighbour lets a KD-tree return either: the point and
    every neighbour at that distance get the ``TIE`` flag in ``unc`` ((N,) uint8, changed in
    place). ``parts``: the tile's clouds, with KD-trees ``trees`` and rows ``offsets[i]:`` in
    ``unc``; ``ne``: the indices of the non-empty ones. ``degree`` (N, k) int, optional:
    candidate edges per point and other cloud; a point with fewer than ``k_nn`` has fewer than
    ``k_nn + 1`` neighbours within the radius, hence no such tie, and is not queried.
    """
    for i in ne:
        for j in ne:
            if i == j or len(parts[j]) <= k_nn:
                continue
            src = trees[i].indices      # the tree's own order: consecutive queries share leaves
            if degree is not None:
                src = src[degree[offsets[i] + src, j] >= k_nn]
            if len(src) == 0:
                continue
            dist = trees[j].query(parts[i][src], k=[k_nn, k_nn + 1], distance_upper_bound=radius,
                                  workers=-1)[0]
            hit = np.isfinite(dist[:, 1]) & (dist[:, 0] == dist[:, 1])
            if not hit.any():
                continue
            tied = src[hit]
            unc[offsets[i] + tied] |= TIE
            balls = trees[j].query_ball_point(parts[i][tied], dist[hit, 1] * (1.0 + 1e-9))
            for b in balls:
                unc[offsets[j] + np.asarray(b, dtype=np.int64)] |= TIE


def uncertain_flags(allp, cloud, parts, trees, offsets, ne, eu, ev, label, *, bounds, margin,
                    radius, method, whole):
    """The uncertainty flags (N,) uint8 of a tile's N points after its greedy pass.

    ``allp``, ``cloud``: the tile's points and their cloud numbers; ``parts``, ``trees``,
    ``offsets``, ``ne``: as :func:`tie_taint`; ``eu``, ``ev``, ``label``: the sorted edges of the
    pass and its result. Points within ``margin`` of a finite bound of the tile's x-range
    ``bounds`` start with ``BOUNDARY``, tied k-NN with ``TIE``, and the replay spreads them.
    ``whole``: the tile holds the complete clouds in the caller's order, so its KD-trees and edges
    are the global ones and nothing starts uncertain (the replay still checks itself).

    Raises
    ------
    RuntimeError
        The replay did not rebuild ``label`` (a bug).
    """
    unc = np.zeros(len(allp), np.uint8)
    if whole:
        glo = ghi = np.zeros(0, np.int64)
    else:
        x = allp[:, 0]
        unc[(x < bounds[0] + margin) | (x > bounds[1] - margin)] = BOUNDARY
        if method == "match":
            k = len(parts)
            degree = (np.bincount(eu * k + cloud[ev], minlength=len(allp) * k)
                      + np.bincount(ev * k + cloud[eu], minlength=len(allp) * k)).reshape(-1, k)
            tie_taint(parts, trees, offsets, ne, radius, MATCH_CANDIDATES, unc, degree)
        else:
            tie_taint(parts, trees, offsets, ne, radius, 1, unc)
        glo, ghi = _key_groups(allp, eu, ev)
    unc, same = _uncertainty(allp, cloud, eu, ev, label, unc, glo, ghi, radius * radius)
    if not same:
        raise RuntimeError("averaging.distributed.average_clouds: the certainty replay did not "
                           "rebuild the greedy clusters (a bug; please report it)")
    return unc
