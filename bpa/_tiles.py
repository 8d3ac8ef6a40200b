"""Ball pivoting on one tile of a larger cloud, and the stitch across a seam between tiles.

Two functions on local, in-memory arrays (no Dask here; :mod:`bpa.distributed` ships them to
workers). They reuse the single-machine kernels of :mod:`bpa._kernels` unchanged, through the
``owner``/``me`` mechanism of the slab threads:

* :func:`reconstruct_tile` runs the radius passes on a tile's points with ``owner = 0`` for the
  points the tile owns (its core) and ``1`` for its halo. ``advance(me=0)`` then only makes faces
  whose three vertices are owned, reads only owned vertices' chains, seeds only in grid cells whose
  points are all owned, and freezes an edge whose pivot lands on a halo point. A pivot only sees
  the points within 2ρ of its edge's midpoint and a seed ball the points within 2ρ of the seed, so
  a halo at least 2ρ wide (the caller uses 4ρ) makes every ball test exactly the one the whole
  cloud would give.
* :func:`stitch` rebuilds the front from the faces that tiles made around a seam, re-opens the
  frozen edges and continues pivoting with ``owner = 0`` for the *editable* points (those whose
  faces it holds completely) and ``1`` for the rest, so that it never edits a chain it does not
  fully hold; then the larger radii re-open boundary edges between editable points.

Two more for normal estimation without a global neighbour graph:

* :func:`tile_normals` estimates PCA normals on a tile with a halo, exactly those of
  :func:`bpa.estimate_normals` for every point whose k nearest neighbours all lie in the tile
  (checked: the k-th neighbour is closer than the tile's outer edge), and orients them by
  propagation over the minimum spanning forest of those points' neighbour graph;
* :func:`join_components` turns the sign votes of the points that neighbouring tiles share into
  one relative sign per tile component.

And the tasks of a tiled run built on them (:func:`quantile_cuts`, :func:`tile_task`,
:func:`stitch_task`), which :mod:`bpa.distributed` runs on Dask workers and the slab sweep of
:func:`bpa.reconstruct` (:mod:`bpa._sweep`) runs in threads.

Why the results are valid: every face made here passed the same kernel tests as in
:func:`bpa.reconstruct` against all points that can touch its ball; a face is only added if none
of its directed half-edges exists among the faces that share its (editable) vertices, which are
all present, so the union over tiles and seams stays edge-manifold and consistently oriented as
long as the editable sets of different seams are disjoint (the caller guarantees that).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from bpa import _kernels as K
from bpa._config import NORMAL_NEIGHBOURS, NUMBA_OPTS
from bpa._front import grown, new_front, run
from bpa._grid import bounds, build_grid, distinct_rows, in_cell_order, local_origin
from bpa._pages import in_small_pages
from bpa.normals import _mst_forest, _orient_toward, _pca_normals, _propagate, _toward_viewpoints

__all__ = ["TileResult", "StitchResult", "TileNormals", "Band", "TileTaskResult", "SeamTaskResult",
           "reconstruct_tile", "stitch",
           "tile_normals", "join_components", "quantile_cuts", "tile_task", "stitch_task",
           "HALO_FACTOR", "BAND_FACTOR"]


class TileResult(NamedTuple):
    """What :func:`reconstruct_tile` returns.

    Attributes
    ----------
    faces : (m, 3) int64
        Faces in the tile's local indices; all three vertices are owned.
    face_radius : (m,) float64
        The radius of the pass that made each face.
    frozen : (k, 2) int64
        Directed half-edges u→w (local indices, both owned) whose pivot landed on a halo point:
        the stitch continues from them.
    counters : (NCOUNTERS,) int64
        The kernel counters (seeds, pivots, rejections; see :mod:`bpa._kernels`).
    duplicates : int
        Owned points that repeat an earlier point of the tile exactly, merged into it.
    """

    faces: np.ndarray
    face_radius: np.ndarray
    frozen: np.ndarray
    counters: np.ndarray
    duplicates: int = 0


class StitchResult(NamedTuple):
    """What :func:`stitch` returns: only the new faces (local indices) and their radii."""

    faces: np.ndarray
    face_radius: np.ndarray
    counters: np.ndarray


@nb.njit(**NUMBA_OPTS)
def _load_faces(faces, f):
    """Add existing faces (m, 3) int32 to an empty front: half-edges chained per vertex, twins
    glued to INTERIOR, every other edge BOUNDARY; nothing queued. Returns the number of directed
    half-edges that already existed (0 for an edge-manifold, oriented input)."""
    clashes = 0
    he = f.he
    for t in range(faces.shape[0]):
        n = f.sc[K.SC_NFACES]
        for c in range(3):
            f.faces[n, c] = faces[t, c]
        f.sc[K.SC_NFACES] += 1
        for c in range(3):
            u = np.int64(faces[t, c])   # int64, as every caller of the helpers passes
            w = np.int64(faces[t, (c + 1) % 3])
            o = np.int64(faces[t, (c + 2) % 3])
            if K._find_he(u, w, f.v_head, he) != -1:
                clashes += 1
            e = f.sc[K.SC_NHE]
            f.sc[K.SC_NHE] += 1
            he[e, K.HE_FROM] = u
            he[e, K.HE_TO] = w
            he[e, K.HE_OPP] = o
            he[e, K.HE_NEXT] = f.v_head[u]
            f.v_head[u] = e
            twin = K._find_he(w, u, f.v_head, he)
            if twin != -1:
                he[e, K.HE_STATE] = K.INTERIOR
                he[twin, K.HE_STATE] = K.INTERIOR
            else:
                he[e, K.HE_STATE] = K.BOUNDARY
            f.v_used[u] = True
    return clashes


@nb.njit(**NUMBA_OPTS)
def _open_frozen(frozen, editable, f):
    """Queue the half-edges u→w of ``frozen`` (k, 2) that exist, are on the front and have two
    editable ends. Returns how many were queued."""
    m = 0
    for t in range(frozen.shape[0]):
        u = np.int64(frozen[t, 0])
        w = np.int64(frozen[t, 1])
        if not (editable[u] and editable[w]):
            continue
        e = K._find_he(u, w, f.v_head, f.he)
        if e == -1 or f.he[e, K.HE_STATE] == K.INTERIOR:
            continue
        f.he[e, K.HE_STATE] = K.ACTIVE
        K._push(e, f)
        m += 1
    return m


def _local_origin(points, origin):
    """The point ((3,) float64) that a tile's kernels measure ``points`` from: ``origin``,
    checked, or (None) their own local origin; see :func:`bpa._grid.local_origin` for why the
    translation is exact and when it applies."""
    if origin is None:
        origin = local_origin(*bounds(points))
    origin = np.asarray(origin, dtype=np.float64)
    if origin.shape != (3,) or not np.isfinite(origin).all():
        raise ValueError(f"origin must be one finite (3,) point, got {origin!r}")
    return origin


def _internal_order(points, normals, mask, rho0, origin):
    """The cell-sorted internal order of :func:`bpa.reconstruct` for a tile's points, measured
    from ``origin`` (the grid's gather translates them, as in :func:`bpa.reconstruct`)."""
    first = in_cell_order(points, normals, 2.0 * rho0, origin=origin)
    m = np.ascontiguousarray(mask[first.order])
    return first.order, first.perm, first.grid, first.points, first.rows, m


def _passes(f, P, N, radii, grid, perm, mine):
    """Run the radius passes on ``f`` (its first pass prepared: seeds or opened frozen edges),
    re-opening the editable boundary edges before each larger radius."""
    owner = np.where(mine, 0, 1).astype(np.int8)
    counts = []
    for i, rho in enumerate(radii):
        if i > 0:
            grid, _ = build_grid(P, 2.0 * rho, perm=perm)
            f = grown(f, queue_room=int(f.sc[K.SC_NHE]) + 3)
            K.reactivate(P, rho, grid, f, owner, 0)
        f = run(f, P, N, rho, grid, owner, 0, 0, len(grid.cell_start) - 1, None)
        counts.append(int(f.sc[K.SC_NFACES]))
    return f, counts


def _check(points, normals, mask, radii, name):
    pts = np.ascontiguousarray(points, dtype=np.float64)
    nrm = np.ascontiguousarray(normals, dtype=np.float64)
    msk = np.ascontiguousarray(mask, dtype=np.bool_)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
        raise ValueError(f"points must be of shape (n, 3) with n >= 1, got {pts.shape}")
    if nrm.shape != pts.shape:
        raise ValueError(f"normals must be of shape {pts.shape}, got {nrm.shape}")
    if msk.shape != (len(pts),):
        raise ValueError(f"{name} must be of shape ({len(pts)},), got {msk.shape}")
    r = np.atleast_1d(np.asarray(radii, dtype=np.float64))
    if r.ndim != 1 or len(r) == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0) or \
            np.any(np.diff(r) <= 0):
        raise ValueError(f"radii must be positive, finite and strictly increasing, got {radii!r}")
    return pts, nrm, msk, tuple(float(x) for x in r)


@in_small_pages
def reconstruct_tile(points, normals, owned, radii, *, origin=None) -> TileResult:
    """Ball pivoting on one tile: faces among the owned points, frozen edges toward the halo.

    Parameters
    ----------
    points : (n, 3) float64
        The tile's core points and its halo (at least 2·max(radii) wide around the core).
    normals : (n, 3) float64
        Oriented normals, non-zero (not normalised here: the kernels only use their signs).
    owned : (n,) bool
        True for the core points. With all True the result equals
        ``bpa.reconstruct(points, radii, normals=normals, workers=1)``.
    radii : sequence of float
        Positive, strictly increasing.
    origin : (3,) float64, optional
        The local origin the kernels measure from (:func:`bpa._grid.local_origin` of the
        whole cloud, so that every tile of it measures alike); None: that of ``points``.

    Returns
    -------
    TileResult
        Every face has three owned vertices and an empty ball of its radius among ``points``;
        the faces are edge-manifold and consistently oriented.

    Raises
    ------
    ValueError
        Shapes that do not match, or radii not positive and increasing.
    """
    pts, nrm, own, radii = _check(points, normals, owned, radii, "owned")
    dup = distinct_rows(pts)
    if dup is not None:
        # exact copies are one point, as in bpa.reconstruct: faces use the first occurrence
        # (copies share x, so they are all owned or all halo)
        r = reconstruct_tile(pts[dup.keep], nrm[dup.keep], own[dup.keep], radii, origin=origin)
        return r._replace(faces=dup.keep[r.faces], frozen=dup.keep[r.frozen],
                          duplicates=int(own.sum() - own[dup.keep].sum()))
    n = len(pts)
    order, perm, grid, P, N, mine = _internal_order(pts, nrm, own, radii[0],
                                                    _local_origin(pts, origin))
    f = new_front(np.full(n, -1, np.int32), np.zeros(n, np.bool_), int(mine.sum()))
    f, counts = _passes(f, P, N, radii, grid, perm, mine)
    nf = int(f.sc[K.SC_NFACES])
    he = f.he[: int(f.sc[K.SC_NHE])]
    fr = he[he[:, K.HE_STATE] == K.FROZEN]
    return TileResult(
        faces=order[f.faces[:nf]].astype(np.int64),
        face_radius=np.repeat(np.asarray(radii), np.diff(np.concatenate(([0], counts)))),
        frozen=np.stack([order[fr[:, K.HE_FROM]], order[fr[:, K.HE_TO]]], axis=1).astype(np.int64),
        counters=f.counters.copy(),
    )


@in_small_pages
def stitch(points, normals, faces, frozen, editable, radii, *, origin=None) -> StitchResult:
    """Continue the fronts of existing faces across a seam; return only the new faces.

    Parameters
    ----------
    points : (n, 3) float64
        The points around the seam: the editable ones and every point within 2·max(radii) of
        them.
    normals : (n, 3) float64
        Their oriented normals.
    faces : (m, 3) int
        Existing faces (local indices), edge-manifold and oriented; they must include every
        existing face that has an editable vertex.
    frozen : (k, 2) int
        Directed half-edges u→w of ``faces`` whose pivot left their tile; those with two
        editable ends are pivoted again at the first radius.
    editable : (n,) bool
        The points the stitch may add faces to.
    radii : sequence of float
        The radii of the tiles' passes, positive and strictly increasing.
    origin : (3,) float64, optional
        As for :func:`reconstruct_tile`.

    Returns
    -------
    StitchResult
        New faces (local indices, three editable vertices each, none of their directed edges in
        ``faces``), each with an empty ball of its radius among ``points``.

    Raises
    ------
    ValueError
        Shapes that do not match, radii not positive and increasing, face indices out of range,
        or ``faces`` that are not edge-manifold and oriented.
    """
    pts, nrm, edit, radii = _check(points, normals, editable, radii, "editable")
    n = len(pts)
    fc = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    fz = np.asarray(frozen, dtype=np.int64).reshape(-1, 2)
    for name, arr in (("faces", fc), ("frozen", fz)):
        if arr.size and (arr.min() < 0 or arr.max() >= n):
            raise ValueError(f"{name} index out of range for {n} points")
    dup = distinct_rows(pts)
    if dup is not None:
        # exact copies are one point (the first occurrence), as in reconstruct_tile
        s = stitch(pts[dup.keep], nrm[dup.keep], dup.inverse[fc], dup.inverse[fz],
                   edit[dup.keep], radii, origin=origin)
        return s._replace(faces=dup.keep[s.faces])
    order, perm, grid, P, N, mine = _internal_order(pts, nrm, edit, radii[0],
                                                    _local_origin(pts, origin))
    inv = np.empty(n, dtype=np.int64)
    inv[order] = np.arange(n)
    f = new_front(np.full(n, -1, np.int32), np.zeros(n, np.bool_), int(mine.sum()))
    cap = len(fc) + f.faces.shape[0]
    f = f._replace(faces=np.empty((cap, 3), np.int32), he=np.empty((3 * cap, 5), np.int32),
                   queue=np.empty(len(fz) + f.queue.shape[0], np.int32))
    clashes = _load_faces(np.ascontiguousarray(inv[fc].astype(np.int32)), f)
    if clashes:
        raise ValueError(f"faces are not edge-manifold and oriented: {clashes} directed edges repeat")
    n0 = int(f.sc[K.SC_NFACES])
    _open_frozen(np.ascontiguousarray(inv[fz].astype(np.int32)), mine, f)
    f, counts = _passes(f, P, N, radii, grid, perm, mine)
    nf = int(f.sc[K.SC_NFACES])
    return StitchResult(
        faces=order[f.faces[n0:nf]].astype(np.int64),
        face_radius=np.repeat(np.asarray(radii), np.diff(np.concatenate(([n0], counts)))),
        counters=f.counters.copy(),
    )


class TileNormals(NamedTuple):
    """What :func:`tile_normals` returns, per point of the tile (core and halo).

    Attributes
    ----------
    exact : (n,) bool
        The point's k nearest neighbours all lie in the tile, so its normal is the one that
        :func:`bpa.estimate_normals` computes on the whole cloud (up to sign).
    normals : (n, 3) float64
        Unit normals, oriented consistently within each component; NaN where not ``exact``.
    labels : (n,) int32
        Component of the neighbour graph among the exact points; -1 where not ``exact``.
    ncomp : int
    grow : float
        0 when every owned point is exact; else how much wider the halo must be (on both
        sides) so that they are: the most by which an owned point's k-th neighbour distance
        exceeds its distance to the tile's outer edge, or ``inf`` when the tile holds fewer
        than k points.
    """

    exact: np.ndarray
    normals: np.ndarray
    labels: np.ndarray
    ncomp: int
    grow: float


def tile_normals(points, owned, axis, lo, hi, *, k=NORMAL_NEIGHBOURS, viewpoint=None,
                 whole=False) -> TileNormals:
    """PCA normals on one tile, oriented by an MST over its exactly known neighbour graph.

    Parameters
    ----------
    points : (n, 3) float64
        The tile's points, core and halo, every one with ``lo <= points[:, axis] < hi``; in the
        order of the whole cloud (neighbour ties then break as in :func:`bpa.estimate_normals`).
    owned : (n,) bool
        The core: every owned point must be exact, else ``grow`` > 0 and nothing is oriented.
    axis : int
    lo, hi : float
        The slab the tile's points were taken from (``-inf``/``inf`` at the ends of the cloud).
    k : int
        Neighbours per PCA fit, the point itself included (``min(k, n_cloud)``, as the single
        machine takes it).
    viewpoint : (3,) float64, optional
        Orient every normal toward it instead (one component).
    whole : bool
        The tile holds the whole cloud: every point is exact.

    Returns
    -------
    TileNormals
        Each exact point's normal equals :func:`bpa.estimate_normals`'s up to sign; within a
        component the signs follow that function's propagation rule (agree with the parent in
        the minimum spanning tree), from an arbitrary root: the caller fixes one sign per
        component (:func:`join_components`).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    own = np.asarray(owned, dtype=np.bool_)
    dup = distinct_rows(pts)
    if dup is not None:
        # one fit per distinct point, shared by its copies, as bpa.estimate_normals does
        r = tile_normals(pts[dup.keep], own[dup.keep], axis, lo, hi, k=k, viewpoint=viewpoint,
                         whole=whole)
        if r.grow > 0:
            return r._replace(exact=r.exact[dup.inverse])
        return r._replace(exact=r.exact[dup.inverse], normals=r.normals[dup.inverse],
                          labels=r.labels[dup.inverse])
    n = len(pts)
    kk = min(k, n)
    dist, nb = cKDTree(pts).query(pts, k=kk)
    dist, nb = dist.reshape(n, kk), nb.reshape(n, kk)
    if whole:
        exact = np.ones(n, np.bool_)
        grow = 0.0
    else:
        x = pts[:, axis]
        edge = np.minimum(x - lo, hi - x)
        dk = dist[:, -1] if kk == k else np.full(n, np.inf)
        exact = dk * (1.0 + 1e-9) < edge
        short = own & ~exact
        grow = float((dk[short] - edge[short]).max() * 1.01 + 1e-12) if short.any() else 0.0
    del dist
    if grow > 0:
        return TileNormals(exact, np.zeros((0, 3)), np.zeros(0, np.int32), 0, grow)
    ids = np.flatnonzero(exact)
    raw = _pca_normals(pts, nb[ids])
    normals = np.full((n, 3), np.nan)
    labels = np.full(n, -1, np.int32)
    if viewpoint is not None:
        normals[ids] = _orient_toward(raw, _toward_viewpoints(pts[ids], np.asarray(viewpoint, dtype=np.float64)))
        labels[ids] = 0
        return TileNormals(exact, normals, labels, 1, 0.0)
    local = np.full(n, -1, np.int64)
    local[ids] = np.arange(len(ids))
    tree, ncomp, lab = _mst_forest(raw, local[nb[ids]])
    del nb
    roots = np.unique(lab, return_index=True)[1]
    sign = np.ones(len(ids))
    _propagate(tree, raw, roots, sign)
    oriented = raw * sign[:, None]
    normals[ids] = oriented / np.linalg.norm(oriented, axis=1, keepdims=True)
    labels[ids] = lab
    return TileNormals(exact, normals, labels, int(ncomp), 0.0)


def join_components(ncomp, votes):
    """One relative sign per tile component, from the votes of the points tiles share.

    Parameters
    ----------
    ncomp : sequence of int
        Components per tile.
    votes : sequence of (tile_a, comp_a, tile_b, comp_b, agree, disagree)
        For a pair of components of two tiles: how many shared points got the same sign in
        both, and how many opposite signs.

    Returns
    -------
    offsets : (T + 1,) int64
        Node ``offsets[t] + c`` is component c of tile t.
    parity : (N,) float64
        ±1: flip each component by its parity and the components of one group agree.
    group : (N,) int64
        The group (a set of components joined by votes) of each node, numbered by its
        smallest node.

    The votes are taken strongest first (|agree - disagree|), as in Kruskal's algorithm: a vote
    that contradicts the stronger ones already taken (a cycle of tiles with an odd number of
    flips) is outvoted. Ties are taken in node order, so the result is deterministic.
    """
    offsets = np.concatenate(([0], np.cumsum(np.asarray(ncomp, dtype=np.int64))))
    nodes = int(offsets[-1])
    parent = np.arange(nodes)
    rel = np.ones(nodes)              # sign relative to the parent

    def find(u):
        path = []
        while parent[u] != u:
            path.append(u)
            u = parent[u]
        root = u
        acc = 1.0
        for w in reversed(path):      # from the root down: compress, keeping signs to the root
            acc *= rel[w]
            rel[w] = acc
            parent[w] = root
        return root

    edges = sorted(((-abs(ag - dis), int(offsets[ta] + ca), int(offsets[tb] + cb), ag >= dis)
                    for ta, ca, tb, cb, ag, dis in votes if ag != dis))
    for _, u, w, same in edges:
        ru, rw = find(u), find(w)
        if ru == rw:
            continue
        # sign(w) * sign(u) should be +1 when the shared points agree
        s = rel[u] * rel[w] * (1.0 if same else -1.0)
        lo_root, hi_root = min(ru, rw), max(ru, rw)
        parent[hi_root] = lo_root
        rel[hi_root] = s
    roots = np.array([find(u) for u in range(nodes)], dtype=np.int64)
    return offsets, rel.copy(), roots


# ---------------------------------------------------------------------------------------------
# A tiled run's tasks, on plain arrays: bpa.distributed ships them to Dask workers, the slab
# sweep of bpa.reconstruct (bpa._sweep) runs them in threads.

#: Halo around a tile, in units of max(radii): 2 is the least that keeps every ball test exact.
HALO_FACTOR = 4.0
#: Editable half-width of a seam's stitch, in units of max(radii).
BAND_FACTOR = 6.0


def quantile_cuts(sample_x, ntiles, min_gap):
    """Cut positions at quantiles of the sample, dropping cuts closer than ``min_gap``."""
    qs = np.quantile(sample_x, np.arange(1, ntiles) / ntiles) if ntiles > 1 else np.zeros(0)
    lo, hi = sample_x.min(), sample_x.max()
    cuts = []
    for q in qs:
        if q - (cuts[-1] if cuts else lo) >= min_gap and hi - q >= min_gap:
            cuts.append(float(q))
    return np.asarray(cuts, dtype=np.float64)


class Band(NamedTuple):
    """The owned points of a tile within reach of one of its cuts, for that seam's stitch.

    Attributes
    ----------
    points, normals : (b, 3) float64
    ids : (b,) int64
        Their indices in the whole cloud.
    faces : (f, 3) int64
        The tile's faces among them, in the whole cloud's indices.
    frozen : (k, 2) int64
        The tile's frozen half-edges among them, likewise.
    """

    points: np.ndarray
    normals: np.ndarray
    ids: np.ndarray
    faces: np.ndarray
    frozen: np.ndarray


class TileTaskResult(NamedTuple):
    """What :func:`tile_task` returns.

    Attributes
    ----------
    faces : (m, 3) int64 or None
        The tile's faces in the whole cloud's indices; None when written to files.
    face_radius : (m,) float64 or None
        The radius of the pass that made each face; None when written to files.
    left, right : Band or None
        The bands at the tile's lower and upper cut; None at an end of the cloud.
    info : dict
        ``tile``, ``points``, ``halo_points``, ``faces``, ``frozen``, ``duplicates`` (owned
        points merged into an exact copy), ``seconds`` and the kernel ``counters`` ((NCOUNTERS,) int64), for the run's manifest and statistics.
    """

    faces: np.ndarray | None
    face_radius: np.ndarray | None
    left: Band | None
    right: Band | None
    info: dict


class SeamTaskResult(NamedTuple):
    """What :func:`stitch_task` returns: like :class:`TileTaskResult`, without bands; ``info``
    holds ``seam``, ``points``, ``editable``, ``frozen``, ``faces``, ``seconds``, ``counters``."""

    faces: np.ndarray | None
    face_radius: np.ndarray | None
    info: dict


def _band(pts, nrm, gid, faces, frozen, keep):
    """The owned points selected by ``keep`` and the faces / frozen edges among them (global)."""
    sel = gid[keep]
    inside = np.zeros(len(gid), bool)
    inside[keep] = True
    loc_ok = lambda e: inside[e].all(axis=1)  # noqa: E731
    return Band(pts[keep], nrm[keep], sel, gid[faces[loc_ok(faces)]], gid[frozen[loc_ok(frozen)]])


def tile_task(t, cut_lo, cut_hi, axis, radii, reach, out, save_normals, *pieces,
              origin=None) -> TileTaskResult:
    """Reconstruct tile ``t`` (its core between ``cut_lo`` and ``cut_hi`` along ``axis``).

    ``pieces``: (points, normals, global ids, owned) tuples that together hold the core and its
    halo. The faces are written to files in the folder ``out`` instead of returned when it is
    not None (and the owned points' normals too with ``save_normals``); the bands are those
    within ``reach`` of each cut. ``origin``: the whole cloud's local origin, see
    :func:`reconstruct_tile`.
    """
    pts = np.concatenate([p[0] for p in pieces])
    nrm = np.concatenate([p[1] for p in pieces])
    gid = np.concatenate([p[2] for p in pieces])
    own = np.concatenate([p[3] for p in pieces])
    if len(gid) > 1 and (np.diff(gid) <= 0).any():
        # pieces from neighbouring tiles: the cloud's order, as the split pieces come
        order = np.argsort(gid, kind="stable")
        pts, nrm, gid, own = pts[order], nrm[order], gid[order], own[order]
    t0 = time.perf_counter()
    if own.any():
        r = reconstruct_tile(pts, nrm, own, radii, origin=origin)
        faces, frozen, frad, counters = r.faces, r.frozen, r.face_radius, r.counters
        duplicates = r.duplicates
    else:
        faces, frozen = np.zeros((0, 3), np.int64), np.zeros((0, 2), np.int64)
        frad, counters = np.zeros(0), np.zeros(K.NCOUNTERS, np.int64)
        duplicates = 0
    x = pts[:, axis]
    left = _band(pts, nrm, gid, faces, frozen, own & (x < cut_lo + reach)) if np.isfinite(cut_lo) else None
    right = _band(pts, nrm, gid, faces, frozen, own & (x >= cut_hi - reach)) if np.isfinite(cut_hi) else None
    gfaces = gid[faces]
    info = {"tile": t, "points": int(own.sum()), "halo_points": int((~own).sum()),
            "faces": len(faces), "frozen": len(frozen), "duplicates": duplicates,
            "seconds": time.perf_counter() - t0, "counters": counters}
    if out is not None:
        np.save(Path(out) / f"faces_tile_{t:05d}.npy", gfaces)
        np.save(Path(out) / f"radius_tile_{t:05d}.npy", frad)
        if save_normals:
            np.save(Path(out) / f"vertex_ids_tile_{t:05d}.npy", gid[own])
            np.save(Path(out) / f"normals_tile_{t:05d}.npy", nrm[own])
        gfaces, frad = None, None
    return TileTaskResult(gfaces, frad, left, right, info)


def stitch_task(c, xc, axis, band, radii, out, a: Band, b: Band, *,
                origin=None) -> SeamTaskResult:
    """Stitch seam ``c`` at ``xc`` from the neighbouring tiles' bands ``a`` (left tile's right
    band) and ``b``: new faces among the points within ``band`` of the cut, global indices
    (written to files in ``out`` instead when it is not None); ``origin`` as for
    :func:`tile_task`."""
    t0 = time.perf_counter()
    pts = np.concatenate([a.points, b.points])
    nrm = np.concatenate([a.normals, b.normals])
    gid = np.concatenate([a.ids, b.ids])
    order = np.argsort(gid, kind="stable")
    sg = gid[order]

    def loc(e):
        return order[np.searchsorted(sg, e)]

    faces = loc(np.concatenate([a.faces, b.faces]).reshape(-1, 3))
    frozen = loc(np.concatenate([a.frozen, b.frozen]).reshape(-1, 2))
    editable = np.abs(pts[:, axis] - xc) < band
    if editable.any():
        s = stitch(pts, nrm, faces, frozen, editable, radii, origin=origin)
        gfaces, frad, counters = gid[s.faces], s.face_radius, s.counters
    else:
        gfaces, frad, counters = np.zeros((0, 3), np.int64), np.zeros(0), np.zeros(K.NCOUNTERS, np.int64)
    info = {"seam": c, "points": len(pts), "editable": int(editable.sum()),
            "frozen": len(frozen), "faces": len(gfaces), "seconds": time.perf_counter() - t0,
            "counters": counters}
    if out is not None:
        np.save(Path(out) / f"faces_seam_{c:05d}.npy", gfaces)
        np.save(Path(out) / f"radius_seam_{c:05d}.npy", frad)
        gfaces, frad = None, None
    return SeamTaskResult(gfaces, frad, info)
