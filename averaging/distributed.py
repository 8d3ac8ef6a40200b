"""Averaging on Dask, tile by tile, identical to :func:`averaging.average_clouds`.

Public name: :func:`average_clouds`, which needs the optional ``distributed`` extra (Dask is
imported only when a cluster is started, by :func:`bpa.distributed.get_client`).

``"grid"``: the cubes are independent, so slabs of whole cubes are averaged on the workers.

``"match"`` and ``"pairs"``: the single-machine call joins cross-cloud candidate edges shortest
first (:func:`averaging._kernels._greedy_clusters`), a global sequence. Each tile (a slab along x
and a halo) runs the same candidate search, sort and greedy pass on its points, and then replays
the pass to find which of its clusters are *certain*, i.e. provably the clusters of the global
pass (:mod:`averaging._certainty`):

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

import numpy as np

from bpa import spacing
from bpa.distributed import get_client

from . import _config
from ._certainty import TIE, uncertain_flags
from ._checks import as_clouds, as_options, positive_int
from ._kernels import _accumulate, _greedy_clusters, _sort_groups
from .merge import (AveragedCloud, _averaged, _candidate_edges, _canonical_order,
                    _check_coincident_copies, _checked_colours, _checked_sigma, _coloured,
                    _grid_means, _groups, _incidence_weights, _match_radius, _region_size,
                    _sigma_weighted, _sorted_edges, _stacked)

__all__ = ["average_clouds"]

#: Initial halo of a tile for ``"match"``/``"pairs"``, in units of match_radius.
_HALO = 8.0
#: Doublings of a tile's halo before its home points go to the whole-cloud task.
_RETRIES = 3
#: A point this many match radii inside its tile's region has exactly the global candidate edges.
_SAFE = 2.0


def _unpacked(fn, payload, *args):
    """Run ``fn(*payload, *args)``: the payload travels scattered, not inside the task graph."""
    return fn(*payload, *args)


def _scatter(client, *payload):
    return client.scatter([payload], hash=False)[0]


# ---------------------------------------------------------------------------------------------
# tasks (run on workers)


def _grid_tile_task(parts, normal_parts, size, origin, k):
    """Means of the grid cubes of one slab: (m, 3) points, (m, 3) or (0, 3) normals, (m, k) int32
    counts and the output (N,) int64 of each of the slab's points, clouds one after the other."""
    allp, alln, cloud, _ = _stacked(parts, normal_parts)
    if len(allp) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, k), np.int32), np.zeros(0, np.int64)
    return _grid_means(allp, alln, normal_parts is not None, cloud, k, size, origin)


def _home_means(allp, alln, has_n, cloud, k, label, home, gid):
    """The means of a tile's clusters whose label (representative point) is a home point.

    Returns the part of a tile's result that the driver assembles: ``points``, ``normals``,
    ``counts``, ``label`` (the global index of each cluster's representative), ``members`` (the
    global indices of the points emitted) and ``group`` (each member's row in ``points``).
    """
    sel = np.flatnonzero(home[label])
    if len(sel) == 0:
        return {"points": np.zeros((0, 3)), "normals": np.zeros((0, 3)),
                "counts": np.zeros((0, k), np.int32), "label": np.zeros(0, np.int64),
                "members": np.zeros(0, np.int64), "group": np.zeros(0, np.int64)}
    lab = label[sel]
    order, starts, group = _groups(lab)
    pts = np.ascontiguousarray(allp[sel])
    _sort_groups(pts, order, starts)
    out, out_n, counts = _accumulate(pts, np.ascontiguousarray(alln[sel]) if has_n else alln, has_n,
                                     cloud[sel], k, order, starts)
    return {"points": out, "normals": out_n, "counts": counts,
            "label": gid[lab[order[starts[:-1]]]], "members": gid[sel], "group": group}


def _match_tile_task(parts, normal_parts, gids, homes, bounds, margin, radius, method, k, whole):
    """Greedy clusters of one tile; the certain ones whose label is a home point, or a failure.

    ``parts``, ``normal_parts``: the tile's points of each of the k clouds (checked arrays);
    ``gids``, ``homes``: their global indices and whether they lie in the tile's home slab.
    ``bounds``: (lo, hi) x-range of the points given (±inf at the ends); a point within
    ``margin`` of a finite bound starts uncertain. ``whole``: the parts are the complete clouds
    in the caller's order, so the KD-trees and edges are the global ones and nothing is uncertain.
    Returns a dict with ``info`` (``status`` "ok", "boundary" or "tie", counts and seconds) and,
    when "ok", the arrays of :func:`_home_means`.
    """
    allp, alln, cloud, offsets = _stacked(parts, normal_parts)
    gid = np.concatenate(gids)
    home = np.concatenate(homes)
    t0 = time.perf_counter()
    info = {"points": len(allp), "home": int(home.sum())}
    ne = [i for i in range(k) if len(parts[i])]
    trees = {i: spacing.spatial_tree(parts[i]) for i in ne}
    _check_coincident_copies([parts[i] for i in ne], [trees[i] for i in ne], method, clouds=ne)
    eu, ev, ed = _candidate_edges([parts[i] for i in ne], [trees[i] for i in ne], offsets[ne],
                                  radius, method)
    eu, ev = _sorted_edges(allp, eu, ev, ed)
    del ed
    label = _greedy_clusters(allp, cloud, eu, ev, radius * radius)
    t1 = time.perf_counter()
    unc = uncertain_flags(allp, cloud, parts, trees, offsets, ne, eu, ev, label, bounds=bounds,
                          margin=margin, radius=radius, method=method, whole=whole)
    flags = int(np.bitwise_or.reduce(unc[home])) if home.any() else 0
    t2 = time.perf_counter()
    info["seconds"] = {"greedy": t1 - t0, "verify": t2 - t1, "means": 0.0}
    info["uncertain"] = int(np.count_nonzero(unc))
    info["uncertain_home"] = int(np.count_nonzero(unc[home]))
    if flags:
        info["status"] = "tie" if flags & TIE else "boundary"
        return {"info": info}
    info["status"] = "ok"
    res = _home_means(allp, alln, normal_parts is not None, cloud, k, label, home, gid)
    info["seconds"]["means"] = time.perf_counter() - t2
    return {"info": info, **res}


# ---------------------------------------------------------------------------------------------
# driver


def average_clouds(clouds, *, normals=None, colors=None, color_valid=None, view_dirs=None,
                   sigma=None, region_size=None, method=_config.DEFAULT_METHOD, match_radius=None,
                   origin=None, client=None, tiles: int | None = None,
                   workers: int | None = None) -> AveragedCloud:
    """:func:`averaging.average_clouds` on Dask, tile by tile, with an identical result.

    The clouds are cut into slabs along x. ``"grid"``: slabs of whole cubes, which are
    independent. ``"match"`` (default) and ``"pairs"``: each slab travels with a halo (8 match
    radii); its worker runs the single-machine candidate search, sort and greedy pass and proves,
    by replaying the pass, which clusters are those of the global pass; a tile whose home clusters
    it cannot prove is rerun with twice the halo, and after three doublings, or when exact
    distance ties are the cause, its points go to one task that holds the whole clouds (see
    docs/distributed.md and the docstring of :mod:`averaging.distributed`).

    Parameters
    ----------
    clouds : sequence of k (n_i, 3) array_like of float
        As :func:`averaging.average_clouds`. Not modified.
    normals : sequence of k (n_i, 3) array_like of float, optional
    colors, color_valid, view_dirs : optional
        As :func:`averaging.average_clouds`. The tiles decide which points average together;
        the colours of every output are then averaged from the assembled index map
        (``inverse``) by the same function, in the same canonical member order, as the
        single-machine call, so they are identical to its colours bit for bit.
    sigma : sequence of k (n_i,) array_like of float, optional
        As :func:`averaging.average_clouds`: per-point standard deviations (mm); each output is
        then the inverse-variance weighted mean of its members, computed like the colours from
        the assembled index map, identical to the single-machine result bit for bit.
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
        ``max_shift``, ``d_clouds``, ``d_estimate``, ``d_measured``, ``colors`` (m, 3) uint8
        or None, ``color_valid`` (m,) bool or None and ``sigma`` (m,) float64 or None.

    Raises
    ------
    TypeError
        As :func:`averaging.average_clouds` (complex or boolean clouds or normals).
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
    >>> import averaging, averaging.distributed
    >>> rng = np.random.default_rng(0)
    >>> a = rng.random((2000, 3))
    >>> b = a + rng.normal(scale=0.003, size=a.shape)
    >>> out = averaging.distributed.average_clouds([a, b], tiles=3, workers=2)  # doctest: +SKIP
    >>> ref = averaging.average_clouds([a, b])  # doctest: +SKIP
    >>> np.array_equal(out.points, ref.points)  # doctest: +SKIP
    True
    """
    return _average_clouds(clouds, normals=normals, colors=colors, color_valid=color_valid,
                           view_dirs=view_dirs, sigma=sigma, region_size=region_size, method=method,
                           match_radius=match_radius, origin=origin, client=client, tiles=tiles,
                           workers=workers)[0]


def _average_clouds(clouds, *, normals=None, colors=None, color_valid=None, view_dirs=None,
                    sigma=None, region_size=None, method=_config.DEFAULT_METHOD, match_radius=None,
                    origin=None, client=None, tiles=None, workers=None, halo=_HALO,
                    retries=_RETRIES):
    """:func:`average_clouds` and a dict of what the tiles did (``halo`` in match radii)."""
    pts, nrm = as_clouds(clouds, normals)
    region_size, match_radius, origin = as_options(method, region_size, match_radius, origin)
    positive_int(tiles, "tiles")
    positive_int(workers, "workers")
    sizes = [len(p) for p in pts]
    linear, valid = _checked_colours(colors, color_valid, sizes)
    weight = _incidence_weights(view_dirs, nrm, sizes)
    sig = _checked_sigma(sigma, sizes)
    result, info = _uncoloured(client, workers, pts, nrm, region_size, method, match_radius,
                               origin, tiles, halo, retries)
    allp = np.concatenate(pts) if (linear is not None or sig is not None) else None
    return _coloured(_sigma_weighted(result, allp, sig), allp, linear, valid, weight), info


def _uncoloured(client, workers, pts, nrm, region_size, method, match_radius, origin, tiles,
                halo, retries):
    """The AveragedCloud of checked clouds, without colours, and what the tiles did."""
    client, cluster = get_client(client, workers)
    try:
        t0 = time.perf_counter()
        futs = client.scatter(pts, hash=False)
        d_clouds = tuple(client.gather(client.map(spacing.mean_spacing, futs, pure=False)))
        t_d = time.perf_counter() - t0
        s = _region_size(d_clouds, region_size)
        nw = max(1, len(client.scheduler_info()["workers"]))
        if method == "grid":
            del futs
            return _grid(client, pts, nrm, s, origin, tiles or 4 * nw, d_clouds), {"tiles": tiles}
        radius = _match_radius(method, match_radius, s)
        res, info = _greedy(client, pts, futs, nrm, s, radius, method, tiles or 2 * nw, d_clouds,
                            halo * radius, retries)
        info["seconds"]["d_clouds"] = t_d
        return res, info
    finally:
        if cluster is not None:
            client.close()
            cluster.close()


def _grid(client, pts, nrm, s, origin, ntiles, d_clouds):
    """``"grid"`` on slabs of whole cubes along x, ``ntiles`` of them at most."""
    for axis, name in enumerate("xyz"):   # the tiles' cell keys need every axis in bounds
        cells = max(np.abs((p[:, axis] - origin[axis]) / s).max(initial=0.0) for p in pts)
        if cells >= _config.MAX_CELL_INDEX:
            raise ValueError(f"region_size {s!r} is too small for the coordinate range of the "
                             f"clouds: {name} reaches {cells:.3g} cells from the origin, the "
                             f"limit is {_config.MAX_CELL_INDEX:.3g}")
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
    return _averaged("grid", out, out_n, counts, inverse, s, s * np.sqrt(3.0), d_clouds)


def _greedy(client, pts, pts_futures, nrm, s, radius, method, ntiles, d_clouds, halo0, retries):
    """``"match"``/``"pairs"`` on ``ntiles`` slabs along x with halos from ``halo0``: the
    AveragedCloud and a dict of what the tiles did."""
    offsets = np.concatenate(([0], np.cumsum([len(p) for p in pts]))).astype(np.int64)
    t0 = time.perf_counter()
    done, info = _run_tiles(client, pts, pts_futures, nrm, offsets, radius, method, ntiles, halo0,
                            retries)
    t1 = time.perf_counter()
    out, out_n, counts, inverse = _assemble(done, offsets, s, nrm is not None)
    t2 = time.perf_counter()
    res = _averaged(method, out, out_n, counts, inverse, s, radius, d_clouds)
    info["seconds"] = {"tiles": t1 - t0, "order": t2 - t1, "d_measured": time.perf_counter() - t2,
                       "tile_tasks": [r["info"]["seconds"] for r in done]}
    return res, info


def _run_tiles(client, pts, pts_futures, nrm, offsets, radius, method, ntiles, halo0, retries):
    """Run the tiles until each has emitted its home clusters; the "ok" results and the info."""
    k = len(pts)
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
    return done, info


def _assemble(done, offsets, s, has_normals):
    """The tiles' clusters in the single-machine order: points, normals or None, counts and the
    inverse per cloud, checked to hold every point exactly once."""
    # The single-machine order: groups by label, then the canonical sort by cell and coordinates.
    label = np.concatenate([r["label"] for r in done])
    by_label = np.argsort(label, kind="stable")
    out = np.ascontiguousarray(np.concatenate([r["points"] for r in done])[by_label])
    o_order = _canonical_order(out, s)
    rank = np.empty(len(out), dtype=np.int64)
    rank[by_label[o_order]] = np.arange(len(out))
    out = out[o_order]
    counts = np.concatenate([r["counts"] for r in done])[by_label[o_order]]
    out_n = (np.concatenate([r["normals"] for r in done])[by_label[o_order]] if has_normals
             else None)
    inv = np.full(offsets[-1], -1, dtype=np.int64)
    base = 0
    for r in done:
        if (inv[r["members"]] >= 0).any():
            raise RuntimeError("averaging.distributed.average_clouds: a point was emitted twice "
                               "(a bug)")
        inv[r["members"]] = rank[r["group"] + base]
        base += len(r["label"])
    sorted_label = label[by_label]
    if (inv < 0).any() or (sorted_label[1:] == sorted_label[:-1]).any():
        raise RuntimeError("averaging.distributed.average_clouds: a point or cluster was lost "
                           "(a bug)")
    return out, out_n, counts, [inv[offsets[i]:offsets[i + 1]] for i in range(len(offsets) - 1)]
