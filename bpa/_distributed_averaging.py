"""Averaging on Dask, tile by tile, identical to :func:`averaging.average_clouds`.

``bpa.distributed.average_clouds`` is defined here and re-exported by :mod:`bpa.distributed`.

``"grid"``: the cubes are independent, so slabs of whole cubes are averaged on the workers.

``"match"`` and ``"pairs"``: the single-machine call joins cross-cloud candidate edges shortest
first (:func:`averaging._kernels._greedy_clusters`), a global sequence. Each tile (a slab along x
and a halo) runs the same candidate search, sort and greedy pass on its points, and then replays
the pass to find which of its clusters are *certain*, i.e. provably the clusters of the global
pass (:func:`_uncertainty`):

* A point has the global candidate edges if it lies at least 2·match_radius inside the tile's
  region (its own k-NN and those of its neighbours see every point they would see globally).
  Points nearer the region's boundary start uncertain.
* k-NN results that an exact tie of distances could resolve differently in the tile's KD-tree
  than in the global one (a k-th and (k+1)-th neighbour at the same distance), and groups of
  edges with identical sort keys (coincident points) whose order could change the outcome, make
  their points uncertain as well.
* An edge processed with an uncertain side makes the other side uncertain too, unless the other
  side's cluster would reject the edge's end point whatever that point's cluster is (a second
  point of the same cloud, or one farther than match_radius): then the global pass rejects it too.
  An edge between two certain clusters is decided as in the global pass (induction over the
  sorted edges). Uncertainty thus spreads only along chains of ever longer edges.

Every global cluster is emitted by one tile: the tile whose home slab holds the cluster's label
(the representative point of ``_greedy_clusters``), once every home point of that tile is in a
certain cluster. A tile that cannot show this is run again with twice the halo, and after
``_RETRIES`` doublings (or at once, when exact ties are the cause) its home points go to one
final task that holds every point in the caller's order, whose KD-trees and edges are therefore
the global ones. Means, normals and counts come from the same ``_sort_groups``/``_accumulate``
calls in the same member order, and the output order from the same canonical sort, so the result
is bit-for-bit that of the single-machine call.
"""
from __future__ import annotations

import time

import numba as nb
import numpy as np

from bpa._config import NUMBA_LEAF_OPTS, NUMBA_OPTS

#: Initial halo of a tile for ``"match"``/``"pairs"``, in units of match_radius.
_HALO = 8.0
#: Doublings of a tile's halo before its home points go to the whole-cloud task.
_RETRIES = 3
#: A point this many match radii inside its tile's region has exactly the global candidate edges.
_SAFE = 2.0

_BOUNDARY = np.uint8(1)     # uncertainty from the tile's boundary: a wider halo helps
_TIE = np.uint8(2)          # uncertainty from exact ties: only the global KD-trees resolve them


def _unpacked(fn, payload, *args):
    """Run ``fn(*payload, *args)``: the payload travels scattered, not inside the task graph."""
    return fn(*payload, *args)


def _scatter(client, *payload):
    return client.scatter([payload], hash=False)[0]


# ---------------------------------------------------------------------------------------------
# kernels


@nb.njit(**NUMBA_LEAF_OPTS)
def _rejects(points, cloud, nxt, c, w, radius2):
    """True when the cluster listed from ``c`` cannot take point ``w``, whatever else joins it.

    The test of ``_greedy_clusters`` between one point and a cluster: a member of the same cloud,
    or a member farther than ``sqrt(radius2)``, with the same arithmetic.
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


@nb.njit(**NUMBA_LEAF_OPTS)
def _step(points, cloud, rep, nxt, tail, unc, label, u, v, radius2):
    """Replay one edge of the greedy pass and propagate uncertainty (flags per representative)."""
    ru = rep[u]
    rv = rep[v]
    if ru == rv:
        return
    if label[u] == label[v]:
        # The pair ends in one cluster, and a rejected pair never can: this edge merged them.
        b = rv
        while b >= 0:
            rep[b] = ru
            b = nxt[b]
        nxt[tail[ru]] = rv
        tail[ru] = tail[rv]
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


@nb.njit(**NUMBA_OPTS)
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


@nb.njit(**NUMBA_OPTS)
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


# ---------------------------------------------------------------------------------------------
# tasks (run on workers)


def _mean_nn_task(points):
    from bpa.spacing import mean_spacing as _mean_nn

    return _mean_nn(points)


def _grid_tile_task(parts, normal_parts, size, origin, k):
    from averaging._kernels import _accumulate, _sort_groups
    from averaging.merge import _cell_keys, _groups

    sizes = [len(p) for p in parts]
    allp = np.ascontiguousarray(np.concatenate(parts))
    has_n = normal_parts is not None
    alln = np.ascontiguousarray(np.concatenate(normal_parts)) if has_n else np.zeros((0, 3))
    cloud = np.repeat(np.arange(k, dtype=np.int32), sizes)
    if len(allp) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, k), np.int32), np.zeros(0, np.int64)
    order, starts, group = _groups(_cell_keys(allp, size, origin))
    _sort_groups(allp, order, starts)
    out, out_n, counts = _accumulate(allp, alln, has_n, cloud, k, order, starts)
    return out, out_n, counts, group


def _tie_taint(parts, trees, offsets, ne, radius, k_nn, unc, degree=None):
    """Flag points whose k-NN within ``radius`` an exact distance tie makes tree-dependent.

    A tie between the k-th and the (k+1)-th neighbour lets a KD-tree return either: the point and
    every neighbour at that distance get the ``_TIE`` flag. ``degree`` (n, k) int, optional:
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
            unc[offsets[i] + tied] |= _TIE
            balls = trees[j].query_ball_point(parts[i][tied], dist[hit, 1] * (1.0 + 1e-9))
            for b in balls:
                unc[offsets[j] + np.asarray(b, dtype=np.int64)] |= _TIE


@nb.njit(**NUMBA_LEAF_OPTS)
def _same_row(points, a, b):
    return (points[a, 0] == points[b, 0] and points[a, 1] == points[b, 1]
            and points[a, 2] == points[b, 2])


@nb.njit(**NUMBA_OPTS)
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


def _match_tile_task(parts, normal_parts, gids, homes, bounds, margin, radius, method, k, whole):
    """Greedy clusters of one tile; the certain ones whose label is a home point, or a failure.

    ``bounds``: (lo, hi) x-range of the points given (±inf at the ends); a point within
    ``margin`` of a finite bound starts uncertain. ``whole``: the parts are the complete clouds
    in the caller's order, so the KD-trees and edges are the global ones and nothing is uncertain.
    """
    from averaging import _config as acfg
    from averaging._kernels import _accumulate, _greedy_clusters, _sort_groups
    from bpa.spacing import spatial_tree as _tree
    from averaging.merge import _candidate_edges, _groups, _sorted_edges

    sizes = [len(p) for p in parts]
    offsets = np.concatenate(([0], np.cumsum(sizes))).astype(np.int64)
    allp = np.ascontiguousarray(np.concatenate(parts))
    has_n = normal_parts is not None
    alln = np.ascontiguousarray(np.concatenate(normal_parts)) if has_n else np.zeros((0, 3))
    cloud = np.repeat(np.arange(k, dtype=np.int32), sizes)
    gid = np.concatenate(gids)
    home = np.concatenate(homes)
    t0 = time.perf_counter()
    info = {"points": len(allp), "home": int(home.sum())}
    ne = [i for i in range(k) if sizes[i]]
    trees = {i: _tree(parts[i]) for i in ne}
    eu, ev, ed = _candidate_edges([parts[i] for i in ne], [trees[i] for i in ne], offsets[ne],
                                  radius, method)
    eu, ev = _sorted_edges(allp, eu, ev, ed)
    del ed
    r2 = radius * radius
    label = _greedy_clusters(allp, cloud, eu, ev, r2)
    t1 = time.perf_counter()
    unc = np.zeros(len(allp), np.uint8)
    if whole:
        glo = ghi = np.zeros(0, np.int64)
    else:
        x = allp[:, 0]
        unc[(x < bounds[0] + margin) | (x > bounds[1] - margin)] = _BOUNDARY
        if method == "match":
            degree = (np.bincount(eu * k + cloud[ev], minlength=len(allp) * k)
                      + np.bincount(ev * k + cloud[eu], minlength=len(allp) * k)).reshape(-1, k)
            _tie_taint(parts, trees, offsets, ne, radius, acfg.MATCH_CANDIDATES, unc, degree)
        else:
            _tie_taint(parts, trees, offsets, ne, radius, 1, unc)
        glo, ghi = _key_groups(allp, eu, ev)
    unc, same = _uncertainty(allp, cloud, eu, ev, label, unc, glo, ghi, r2)
    if not same:
        raise RuntimeError("bpa.distributed.average_clouds: the certainty replay did not rebuild "
                           "the greedy clusters (a bug; please report it)")
    flags = int(np.bitwise_or.reduce(unc[home])) if home.any() else 0
    t2 = time.perf_counter()
    info["seconds"] = {"greedy": t1 - t0, "verify": t2 - t1, "means": 0.0}
    info["uncertain"] = int(np.count_nonzero(unc))
    info["uncertain_home"] = int(np.count_nonzero(unc[home]))
    if flags:
        info["status"] = "tie" if flags & _TIE else "boundary"
        return {"info": info}
    info["status"] = "ok"
    sel = np.flatnonzero(home[label])
    if len(sel) == 0:
        return {"info": info, "points": np.zeros((0, 3)), "normals": np.zeros((0, 3)),
                "counts": np.zeros((0, k), np.int32), "label": np.zeros(0, np.int64),
                "members": np.zeros(0, np.int64), "group": np.zeros(0, np.int64)}
    lab = label[sel]
    order, starts, group = _groups(lab)
    pts = np.ascontiguousarray(allp[sel])
    _sort_groups(pts, order, starts)
    out, out_n, counts = _accumulate(pts, np.ascontiguousarray(alln[sel]) if has_n else alln, has_n,
                                     cloud[sel], k, order, starts)
    info["seconds"]["means"] = time.perf_counter() - t2
    return {"info": info, "points": out, "normals": out_n, "counts": counts,
            "label": gid[lab[order[starts[:-1]]]], "members": gid[sel], "group": group}


# ---------------------------------------------------------------------------------------------
# driver


def _positive_int(value, name):
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer))
                              or value < 1):
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def average_clouds(clouds, *, normals=None, region_size=None, method="match", match_radius=None,
                   origin=None, client=None, tiles: int | None = None, workers: int | None = None):
    """:func:`averaging.average_clouds` on Dask, tile by tile, with an identical result.

    The clouds are cut into slabs along x. ``"grid"``: slabs of whole cubes, which are
    independent. ``"match"`` (default) and ``"pairs"``: each slab travels with a halo (8 match
    radii); its worker runs the single-machine candidate search, sort and greedy pass and proves,
    by replaying the pass, which clusters are those of the global pass; a tile whose home clusters
    it cannot prove is rerun with twice the halo, and after three doublings, or when exact
    distance ties are the cause, its points go to one task that holds the whole clouds (see
    docs/distributed.md and :mod:`bpa._distributed_averaging`).

    Parameters
    ----------
    clouds : sequence of k (n_i, 3) array_like of float
        As :func:`averaging.average_clouds`. Not modified.
    normals : sequence of k (n_i, 3) array_like of float, optional
    region_size : float, optional
    method : {"match", "pairs", "grid"}
    match_radius : float, optional
        ``"match"``/``"pairs"`` only; defaults as :func:`averaging.average_clouds`.
    origin : (3,) array_like of float, optional
        ``"grid"`` only.
    client : distributed.Client, optional
        ``None`` starts a LocalCluster of ``workers`` processes and closes it afterwards.
    tiles : int, optional
        Slabs (default: 4 per worker for ``"grid"``, 2 per worker otherwise).
    workers : int, optional
        Worker processes of the LocalCluster started when ``client`` is None (default: the
        number of cores).

    Returns
    -------
    averaging.AveragedCloud
        Identical, bit for bit, to ``averaging.average_clouds`` with the same arguments: the same
        ``points`` (m, 3) float64 in the same order, ``normals`` (m, 3) float64 or None,
        ``counts`` (m, k) int32, ``inverse`` (k arrays (n_i,) int64), ``region_size``,
        ``max_shift``, ``d_clouds``, ``d_estimate`` and ``d_measured``.

    Raises
    ------
    ValueError
        As :func:`averaging.average_clouds` (malformed or non-finite clouds or normals,
        region_size or match_radius <= 0, an unknown method, match_radius with ``"grid"``,
        origin without it); ``tiles`` or ``workers`` not a positive integer.

    Notes
    -----
    Exact distance ties (coincident points within a cloud, lattices) are the one thing a tile's
    KD-tree may resolve differently from the global one; a tile detects them where they could
    matter and hands those points to the whole-cloud task, so they cost time, not exactness.

    Examples
    --------
    >>> import numpy as np
    >>> import averaging, bpa.distributed
    >>> rng = np.random.default_rng(0)
    >>> a = rng.random((2000, 3))
    >>> b = a + rng.normal(scale=0.003, size=a.shape)
    >>> out = bpa.distributed.average_clouds([a, b], tiles=3, workers=2)  # doctest: +SKIP
    >>> ref = averaging.average_clouds([a, b])  # doctest: +SKIP
    >>> np.array_equal(out.points, ref.points)  # doctest: +SKIP
    True
    """
    return _average_clouds(clouds, normals=normals, region_size=region_size, method=method,
                           match_radius=match_radius, origin=origin, client=client, tiles=tiles,
                           workers=workers)[0]


def _average_clouds(clouds, *, normals=None, region_size=None, method="match", match_radius=None,
                    origin=None, client=None, tiles=None, workers=None, halo=_HALO,
                    retries=_RETRIES):
    """:func:`average_clouds` and a dict of what the tiles did (``halo`` in match radii)."""
    from averaging import _config as acfg
    from averaging.merge import _validate_clouds, _validate_options, default_region_size

    from bpa.distributed import get_client

    pts, nrm = _validate_clouds(clouds, normals)
    region_size, match_radius, origin = _validate_options(method, region_size, match_radius, origin)
    _positive_int(tiles, "tiles")
    _positive_int(workers, "workers")
    client, cluster = get_client(client, workers)
    try:
        t0 = time.perf_counter()
        futs = client.scatter(pts, hash=False)
        d_clouds = tuple(client.gather(client.map(_mean_nn_task, futs, pure=False)))
        t_d = time.perf_counter() - t0
        s = default_region_size(d_clouds, region_size)
        nw = max(1, len(client.scheduler_info()["workers"]))
        if method == "grid":
            del futs
            return _grid(client, pts, nrm, s, origin, tiles or 4 * nw, d_clouds), {"tiles": tiles}
        factor = acfg.MATCH_RADIUS_FACTOR if method == "match" else acfg.PAIRS_RADIUS_FACTOR
        radius = match_radius if match_radius is not None else factor * s
        res, info = _greedy(client, pts, futs, nrm, s, radius, method, tiles or 2 * nw, d_clouds,
                            halo * radius, retries)
        info["seconds"]["d_clouds"] = t_d
        return res, info
    finally:
        if cluster is not None:
            client.close()
            cluster.close()


def _result(method, out, out_n, counts, inverse, s, max_shift, d_clouds):
    from bpa.spacing import mean_spacing as _mean_nn
    from averaging.merge import AveragedCloud, paper_d_estimate

    return AveragedCloud(points=out, normals=out_n, counts=counts, inverse=tuple(inverse),
                         method=method, region_size=float(s), max_shift=float(max_shift),
                         d_clouds=d_clouds, d_estimate=paper_d_estimate(d_clouds),
                         d_measured=_mean_nn(out))


def _grid(client, pts, nrm, s, origin, ntiles, d_clouds):
    from averaging import _config as acfg

    allx = np.concatenate([p[:, 0] for p in pts])
    if np.abs((allx - origin[0]) / s).max(initial=0.0) >= acfg.MAX_CELL_INDEX:
        raise ValueError(f"region_size {s!r} is too small for the coordinate range of the clouds")
    ix = [np.floor((p[:, 0] - origin[0]) / s).astype(np.int64) for p in pts]
    allix = np.concatenate(ix)
    cuts = np.unique(np.quantile(allix, np.arange(1, ntiles) / ntiles).astype(np.int64))
    home = [np.searchsorted(cuts, v, side="right") for v in ix]
    jobs = []
    for t in range(len(cuts) + 1):
        sel = [np.flatnonzero(h == t) for h in home]
        parts = [p[m] for p, m in zip(pts, sel)]
        nparts = [q[m] for q, m in zip(nrm, sel)] if nrm is not None else None
        jobs.append((sel, client.submit(_unpacked, _grid_tile_task, _scatter(client, parts, nparts),
                                        s, origin, len(pts), pure=False)))
    res = client.gather([j[1] for j in jobs])
    inverse = [np.empty(len(p), np.int64) for p in pts]
    base = 0
    for (sel, _), (o, on, cnt, group) in zip(jobs, res):
        pos = 0
        for i, m in enumerate(sel):
            inverse[i][m] = group[pos:pos + len(m)] + base
            pos += len(m)
        base += len(o)
    out = np.concatenate([r[0] for r in res])
    out_n = np.concatenate([r[1] for r in res]) if nrm is not None else None
    counts = np.concatenate([r[2] for r in res])
    return _result("grid", out, out_n, counts, inverse, s, s * np.sqrt(3.0), d_clouds)


def _greedy(client, pts, pts_futures, nrm, s, radius, method, ntiles, d_clouds, halo0, retries):
    from averaging._kernels import _sort_groups
    from averaging.merge import _cell_keys, _groups

    k = len(pts)
    offsets = np.concatenate(([0], np.cumsum([len(p) for p in pts]))).astype(np.int64)
    xs = [p[:, 0] for p in pts]
    allx = np.concatenate(xs)
    cuts = np.unique(np.quantile(allx, np.arange(1, ntiles) / ntiles))
    homes = [np.searchsorted(cuts, x, side="right") for x in xs]
    lo = np.concatenate(([-np.inf], cuts))
    hi = np.concatenate((cuts, [np.inf]))
    # 2 match radii, and room for rounding in the coordinates and in the distances.
    margin = _SAFE * radius * (1.0 + 1e-6) + 16.0 * np.finfo(float).eps * float(np.abs(allx).max())

    def submit(t, h):
        bounds = (lo[t] - h, hi[t] + h)
        sel = [np.flatnonzero((x >= bounds[0]) & (x < bounds[1])) for x in xs]
        payload = _scatter(client, [p[m] for p, m in zip(pts, sel)],
                           [q[m] for q, m in zip(nrm, sel)] if nrm is not None else None,
                           [m + offsets[i] for i, m in enumerate(sel)],
                           [hm[m] == t for hm, m in zip(homes, sel)])
        return client.submit(_unpacked, _match_tile_task, payload, bounds, margin, radius, method,
                             k, all(len(m) == len(p) for m, p in zip(sel, pts)), pure=False)

    tiles = [t for t in range(len(cuts) + 1) if any((hm == t).any() for hm in homes)]
    info = {"tiles": len(tiles), "halo": halo0, "attempts": {t: 0 for t in tiles}, "status": {},
            "uncertain_home": {}, "whole": [], "points": {}}
    t0 = time.perf_counter()
    pending = {t: (halo0, submit(t, halo0)) for t in tiles}
    done = []
    whole = []
    while pending:
        res = client.gather([f for _, f in pending.values()])
        nxt = {}
        for (t, (h, _)), r in zip(pending.items(), res):
            info["attempts"][t] += 1
            info["status"].setdefault(t, []).append(r["info"]["status"])
            info["uncertain_home"].setdefault(t, []).append(r["info"]["uncertain_home"])
            info["points"].setdefault(t, []).append(r["info"]["points"])
            if r["info"]["status"] == "ok":
                done.append(r)
            elif r["info"]["status"] == "boundary" and info["attempts"][t] <= retries:
                nxt[t] = (2 * h, submit(t, 2 * h))
            else:
                whole.append(t)
        pending = nxt
    if whole:
        info["whole"] = whole
        # The clouds are on the workers already (d(P_i)); Dask resolves the futures in the lists.
        gids, own = client.scatter([[np.arange(o, o + len(p)) for o, p in zip(offsets, pts)],
                                    [np.isin(hm, whole) for hm in homes]], hash=False)
        nrm_futures = None if nrm is None else client.scatter(nrm, hash=False)
        done.append(client.submit(_match_tile_task, pts_futures, nrm_futures, gids, own,
                                  (-np.inf, np.inf), margin, radius, method, k, True,
                                  pure=False).result())

    t1 = time.perf_counter()
    # The single-machine order: groups by label, then the canonical sort by cell and coordinates.
    label = np.concatenate([r["label"] for r in done])
    by_label = np.argsort(label, kind="stable")
    out = np.ascontiguousarray(np.concatenate([r["points"] for r in done])[by_label])
    o_order, o_starts, _ = _groups(_cell_keys(out, s, np.zeros(3)))
    _sort_groups(out, o_order, o_starts)
    rank = np.empty(len(out), dtype=np.int64)
    rank[by_label[o_order]] = np.arange(len(out))
    out = out[o_order]
    counts = np.concatenate([r["counts"] for r in done])[by_label[o_order]]
    out_n = None if nrm is None else np.concatenate([r["normals"] for r in done])[by_label[o_order]]
    inv = np.full(offsets[-1], -1, dtype=np.int64)
    base = 0
    for r in done:
        if (inv[r["members"]] >= 0).any():
            raise RuntimeError("bpa.distributed.average_clouds: a point was emitted twice (a bug)")
        inv[r["members"]] = rank[r["group"] + base]
        base += len(r["label"])
    sorted_label = label[by_label]
    if (inv < 0).any() or (sorted_label[1:] == sorted_label[:-1]).any():
        raise RuntimeError("bpa.distributed.average_clouds: a point or cluster was lost (a bug)")
    inverse = [inv[offsets[i]:offsets[i + 1]] for i in range(k)]
    t2 = time.perf_counter()
    res = _result(method, out, out_n, counts, inverse, s, radius, d_clouds)
    info["seconds"] = {"tiles": t1 - t0, "order": t2 - t1, "d_measured": time.perf_counter() - t2,
                       "tile_tasks": [r["info"]["seconds"] for r in done]}
    return res, info
