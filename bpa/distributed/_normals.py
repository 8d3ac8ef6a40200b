"""The normals phase: PCA normals tile by tile, oriented within each tile, then across tiles.

Each tile's owned points get their normals from :func:`bpa._tiles.tile_normals`, with a halo
checked to hold every owned point's neighbours (a tile whose halo was too narrow is redone
with a wider one). Without a viewpoint, each tile orients its normals per component of its
neighbour graph; neighbouring tiles vote on the exact points they share, the votes join the
components across tiles (:func:`bpa._tiles.join_components`), and each joined group is
turned so that its point farthest from the group's centroid points away from it, as on one
machine. See docs/distributed.md, "Normals".
"""
from __future__ import annotations

import operator
import time

import numpy as np

from bpa._tiles import join_components, tile_normals
from bpa.distributed._sources import _load_points

#: First halo for estimating normals, in units of the largest k-th neighbour distance among the
#: sampled points; a tile whose owned points need more is redone with a wider one.
_NORMALS_HALO = 2.0
#: Peak memory of one normals task per owned point: measured 1,671-1,703 B (bunny, 0.5 M and
#: 1.5 M owned points, as for _TILE_BYTES); most of it is the MST of the neighbour graph
#: (scipy's sparse matrices, 15 edges per point, symmetrised).
_NORMALS_BYTES = 1700


def _split_points_task(pspec, pdata, offset, axis, cuts, tiles, lo, hi):
    """The points of one chunk in the slab [lo[i], hi[i]) of each tile ``tiles[i]``:
    [(points, global ids, owned)]."""
    pts = _load_points(pspec, pdata)
    x = pts[:, axis]
    gid = offset + np.arange(len(pts), dtype=np.int64)
    home = np.searchsorted(cuts, x, side="right")
    out = []
    for t, a, b in zip(tiles, lo, hi):
        m = (x >= a) & (x < b)
        out.append((pts[m], gid[m], home[m] == t))
    return out


def _normals_task(t, n, k, axis, lo, hi, cut_lo, cut_hi, halo, viewpoint, *pieces):
    """PCA normals of one tile's owned points, oriented per component of the tile's graph.

    Returns {"summary": small dict for the driver, "data": (points, normals, ids, labels) of the
    owned points, "left"/"right": (ids, labels, normals) of the exact points within ``halo``
    of each cut, for the votes}; "data" is None when the halo was too narrow.
    """
    t0 = time.perf_counter()
    pts = np.concatenate([p[0] for p in pieces])
    gid = np.concatenate([p[1] for p in pieces])
    own = np.concatenate([p[2] for p in pieces])
    info = {"normals_tile": t, "halo": float(halo), "points": int(own.sum()),
            "halo_points": int((~own).sum())}
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, 3)))
    if not own.any():
        info["seconds"] = time.perf_counter() - t0
        return {"summary": {"ok": True, "grow": 0.0, "ncomp": 0, "count": np.zeros(0),
                            "sums": np.zeros((0, 3)), "info": info},
                "data": (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64),
                         np.zeros(0, np.int32)), "left": empty, "right": empty}
    r = tile_normals(pts, own, axis, lo, hi, k=k, viewpoint=viewpoint, whole=len(pts) == n)
    info["seconds"] = time.perf_counter() - t0
    if r.grow > 0:
        return {"summary": {"ok": False, "grow": r.grow, "info": info}, "data": None,
                "left": empty, "right": empty}
    lab = r.labels[own]
    count = np.bincount(lab, minlength=r.ncomp).astype(np.float64)
    sums = np.stack([np.bincount(lab, pts[own, a], r.ncomp) for a in range(3)], axis=1)
    x = pts[:, axis]

    def strip(m):
        m = m & r.exact
        return gid[m], r.labels[m], r.normals[m]

    info["components"] = r.ncomp
    return {"summary": {"ok": True, "grow": 0.0, "ncomp": r.ncomp, "count": count, "sums": sums,
                        "info": info},
            "data": (pts[own], r.normals[own], gid[own], lab),
            "left": strip(x < cut_lo + halo) if np.isfinite(cut_lo) else empty,
            "right": strip(x >= cut_hi - halo) if np.isfinite(cut_hi) else empty}


def _vote_task(a, b):
    """Over the exact points two neighbouring tiles share: for each pair of their components,
    (comp_a, comp_b, agree, disagree) counts of equal and opposite normals."""
    ga, la, na = a
    gb, lb, nb = b
    _, ia, ib = np.intersect1d(ga, gb, assume_unique=True, return_indices=True)
    same = np.einsum("ij,ij->i", na[ia], nb[ib]) > 0
    width = int(lb.max()) + 1 if len(lb) else 1
    pair, inv = np.unique(la[ia].astype(np.int64) * width + lb[ib], return_inverse=True)
    agree = np.bincount(inv, weights=same, minlength=len(pair)).astype(np.int64)
    total = np.bincount(inv, minlength=len(pair))
    return [(int(p // width), int(p % width), int(g), int(c - g))
            for p, g, c in zip(pair, agree, total)]


def _extreme_task(res, centroids):
    """Per component of a tile: its owned point farthest from the component group's centroid
    (ties: the lowest index), as (component, distance, index, normal · outward)."""
    pts, nrm, gid, lab = res["data"]
    cen = centroids[lab]
    ok = np.isfinite(cen[:, 0])
    pts, nrm, gid, lab, cen = pts[ok], nrm[ok], gid[ok], lab[ok], cen[ok]
    out_dir = pts - cen
    dist = np.linalg.norm(out_dir, axis=1)
    order = np.lexsort((gid, -dist, lab))
    first = order[np.flatnonzero(np.diff(np.concatenate(([-1], lab[order]))) != 0)]
    dots = np.einsum("ij,ij->i", nrm[first], out_dir[first])
    return lab[first], dist[first], gid[first], dots


def _oriented_piece(res, signs, axis, lo, hi, owned):
    """A tile's owned points within [lo, hi) with their final normals, as a BPA tile piece."""
    pts, nrm, gid, lab = res["data"]
    x = pts[:, axis]
    m = (x >= lo) & (x < hi)
    return pts[m], nrm[m] * signs[lab[m]][:, None], gid[m], np.full(int(m.sum()), owned)


def _piece_normals(piece):
    return piece[2], piece[1]


def first_halo(plan, override=None):
    """The first halo of the normals tasks: ``override``, or _NORMALS_HALO times the sampled
    k-th neighbour distance (the sample's extent where none was found), at least max(radii)."""
    if override is not None:
        return override
    return max(_NORMALS_HALO * plan.dk_max if np.isfinite(plan.dk_max) else plan.extent,
               plan.radii[-1])


def _estimate(client, uid, pspecs, pdata, offsets, n, cuts, axis, halo0, k, viewpoint, infos,
              max_rounds):
    """Run the normals tasks, widening the halo of each tile that needs it, until every tile
    has its normals: (one future per tile, their summaries, rounds)."""
    ntiles = len(cuts) + 1
    cut_lo = np.concatenate(([-np.inf], cuts))
    cut_hi = np.concatenate((cuts, [np.inf]))
    halos = np.full(ntiles, float(halo0))
    res, summary = [None] * ntiles, [None] * ntiles
    pending = list(range(ntiles))
    rounds = 0
    while pending:
        if rounds == max_rounds:
            raise RuntimeError(f"normals: tiles {pending} still lack their points' neighbours "
                               f"after {rounds} wider halos")
        lo = [cut_lo[t] - halos[t] for t in pending]
        hi = [cut_hi[t] + halos[t] for t in pending]
        splits = [client.submit(_split_points_task, pspecs[i], pdata[i], int(offsets[i]), axis,
                                cuts, pending, lo, hi, key=f"bpa-nsplit-{i}-{rounds}-{uid}")
                  for i in range(len(pspecs))]
        for j, t in enumerate(pending):
            pieces = [client.submit(operator.getitem, sp, j, key=f"bpa-npiece-{i}-{t}-{rounds}-{uid}")
                      for i, sp in enumerate(splits)]
            res[t] = client.submit(_normals_task, t, n, k, axis, lo[j], hi[j], cut_lo[t], cut_hi[t],
                                   halos[t], viewpoint, *pieces, key=f"bpa-pca-{t}-{rounds}-{uid}",
                                   retries=2)
        del splits, pieces
        got = client.gather([client.submit(operator.getitem, res[t], "summary",
                                           key=f"bpa-pca-summary-{t}-{rounds}-{uid}")
                             for t in pending])
        retry = []
        for t, sm in zip(pending, got):
            sm["info"]["round"] = rounds
            if sm["ok"]:
                summary[t] = sm
                infos.append(sm["info"])
            else:
                # widen by what the farthest k-th neighbour needs (enough: with more points the
                # k-th neighbour can only come closer), or double when the tile had < k points
                halos[t] = halos[t] + sm["grow"] if np.isfinite(sm["grow"]) else 2.0 * halos[t]
                retry.append(t)
        pending = retry
        rounds += 1
    return res, summary, rounds


def _orient(client, uid, res, summary):
    """One array of signs per tile, indexed by the tile's component label, that orients the
    components joined across tiles as one machine would."""
    ntiles = len(res)
    votes = []
    for c in range(ntiles - 1):
        a = client.submit(operator.getitem, res[c], "right", key=f"bpa-strip-r-{c}-{uid}")
        b = client.submit(operator.getitem, res[c + 1], "left", key=f"bpa-strip-l-{c}-{uid}")
        votes.append(client.submit(_vote_task, a, b, key=f"bpa-vote-{c}-{uid}"))
    votes = [(c, ca, c + 1, cb, ag, dis) for c, v in enumerate(client.gather(votes))
             for ca, cb, ag, dis in v]
    offs, parity, group = join_components([sm["ncomp"] for sm in summary], votes)
    nodes = len(parity)
    # the single-machine rule per group of components: the point farthest from the group's
    # centroid gets the normal that points away from it
    count = np.concatenate([sm["count"] for sm in summary])
    sums = np.concatenate([sm["sums"] for sm in summary]).reshape(-1, 3)
    gcount = np.bincount(group, count, nodes)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.stack([np.bincount(group, sums[:, a], nodes) for a in range(3)], 1) / gcount[:, None]
    ext = client.gather([client.submit(_extreme_task, res[t], centroid[group[offs[t]:offs[t + 1]]],
                                       key=f"bpa-extreme-{t}-{uid}") for t in range(ntiles)])
    best = {}
    for t, (lab, dist, gid, dots) in enumerate(ext):
        for c, d, g, v in zip(lab, dist, gid, dots):
            node = offs[t] + c
            key = (-d, g)
            grp = group[node]
            if grp not in best or key < best[grp][0]:
                best[grp] = (key, v * parity[node])
    gsign = np.ones(nodes)
    for grp, (_, v) in best.items():
        gsign[grp] = -1.0 if v < 0 else 1.0
    signs = parity * gsign[group]
    return [signs[offs[t]:offs[t + 1]] for t in range(ntiles)]


def normals_phase(client, uid, pspecs, pdata, offsets, n, cuts, axis, halo0, k, viewpoint,
                  infos, max_rounds=40):
    """Estimate and orient the normals tile by tile (see docs/distributed.md, "Normals").

    Returns one future per tile (the ``_normals_task`` result with its final halo), one
    array of signs per tile, indexed by the tile's component label, and the rounds taken.
    Appends each tile's task info to ``infos``.
    """
    res, summary, rounds = _estimate(client, uid, pspecs, pdata, offsets, n, cuts, axis, halo0,
                                     k, viewpoint, infos, max_rounds)
    if viewpoint is not None:
        return res, [np.ones(1)] * len(res), rounds
    return res, _orient(client, uid, res, summary), rounds


def oriented_tile_pieces(client, uid, plan, nres, signs):
    """Futures of each tile's BPA pieces with the oriented normals: its own owned points, and
    its neighbours' owned points within its halo: [[piece]]."""
    lo, hi, axis, halo = plan.lo, plan.hi, plan.axis, plan.halo
    tile_pieces = []
    for ti in range(len(plan.cuts) + 1):
        own = client.submit(_oriented_piece, nres[ti], signs[ti], axis, -np.inf, np.inf,
                            True, key=f"bpa-opiece-{ti}-{ti}-{uid}")
        pcs = [own]
        if ti > 0:
            pcs.append(client.submit(_oriented_piece, nres[ti - 1], signs[ti - 1], axis,
                                     lo[ti] - halo, np.inf, False,
                                     key=f"bpa-opiece-{ti - 1}-{ti}-{uid}"))
        if ti < len(plan.cuts):
            pcs.append(client.submit(_oriented_piece, nres[ti + 1], signs[ti + 1], axis,
                                     -np.inf, hi[ti] + halo, False,
                                     key=f"bpa-opiece-{ti + 1}-{ti}-{uid}"))
        tile_pieces.append(pcs)
    return tile_pieces


def owned_normals(client, uid, tile_pieces):
    """Futures of (ids, normals) of each tile's owned points, from its first piece."""
    return [client.submit(_piece_normals, pcs[0], key=f"bpa-onormals-{ti}-{uid}")
            for ti, pcs in enumerate(tile_pieces)]
