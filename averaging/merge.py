"""Averaging the cameras' clouds into one reduced cloud P' (the paper's Section 5, and better).

Three methods, all returning an :class:`AveragedCloud`:

``"grid"``
    The paper's routine: a fixed grid of cubes of side s (origin at the world origin, the
    turntable centre, unless ``origin`` is given); all points in one cube are averaged.
``"pairs"``
    Mutual nearest neighbours across clouds within ``match_radius`` (default s) are averaged.
``"match"`` (default)
    Greedy matching by distance: candidate partners in the other clouds within
    ``match_radius`` (default s*sqrt(3), the region's diagonal) are joined shortest edge
    first, each output averaging at most one point of each cloud. It merges the pairs that
    mutual nearest neighbours miss when noise pushed them apart; see docs/averaging.md for
    the measurements behind the default.

Colours (optional, sRGB uint8 per point) follow the points: once the methods have decided which
points average together, each output's colour is the mean of its members' valid colours in
linear light, weighted by |cos incidence| when normals and viewing directions are given
(:func:`_colour_means`). They change nothing else.

Confidences (optional, a predicted standard deviation sigma per point) change how the members
are averaged, not which: each output becomes the inverse-variance weighted mean of its members
(weights 1/sigma²) and carries the merged sigma 1/sqrt(sum 1/sigma²) (:func:`_sigma_weighted`).
Without them the outputs are the plain means, bit for bit as before.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from bpa import spacing
from bpa.colour import linear_to_srgb, srgb_to_linear

from . import _config
from ._checks import _as_list, as_clouds, as_options
from ._kernels import (_accumulate, _coincident_runs, _greedy_clusters,
                       _inverse_variance_means, _mean_colours, _sort_groups)

__all__ = ["AveragedCloud", "average_clouds", "MAX_COINCIDENT_PAIRS"]

#: "match" and "pairs" search neighbours in a tree that cannot split copies of one point, so a
#: query among m copies compares all m of them: m² in all. A cloud whose runs of copies add up to
#: more than this many pairs (a few seconds of search; 31,622 copies of one point) is refused with
#: the advice to use "grid" or to merge the copies, instead of searching for minutes or hours.
MAX_COINCIDENT_PAIRS = 1_000_000_000
#: Runs of copies shorter than this stay within a tree leaf of ordinary size and are not counted.
_COINCIDENT_MIN_RUN = 32


@dataclass(frozen=True)
class AveragedCloud:
    """The reduced cloud P' and how it was made.

    Attributes
    ----------
    points : (m, 3) float64
        The averaged points, in a canonical order that depends neither on the order of the
        input points nor on the order of the clouds.
    normals : (m, 3) float64 or None
        Mean of the members' normals, re-normalised (None when no normals were given).
    counts : (m, k) int32
        ``counts[o, i]`` = number of points of cloud i averaged into output o. A row with
        entries from two or more clouds is the paper's category (i); a row with a single
        non-zero entry is category (ii), seen by one camera. Column sums equal the cloud sizes.
    inverse : tuple of k (n_i,) int64 arrays
        ``inverse[i][j]`` = the output that point j of cloud i went into: every input point is
        accounted for exactly once.
    method : str
        ``"match"``, ``"pairs"`` or ``"grid"``.
    region_size : float
        The region size s.
    max_shift : float
        Guaranteed bound: every output point lies within this distance of every input point it
        averages. ``s*sqrt(3)`` (the region's diagonal) for ``"grid"``, the matching radius for
        ``"match"`` and ``"pairs"``.
    d_clouds : tuple of k float
        d(P_i) of every input cloud.
    d_estimate : float
        The paper's estimate of d(P') = 2 * min_i d(P_i) (over clouds with d > 0).
    d_measured : float
        d(P') measured on ``points``.
    colors : (m, 3) uint8 or None
        sRGB colour of every output: the mean of its members' valid colours in linear light,
        weighted by how squarely each camera saw the surface (see :func:`average_clouds`);
        (0, 0, 0) where ``color_valid`` is False. None when no colours were given.
    color_valid : (m,) bool or None
        False for outputs none of whose members had a valid colour. None without colours.
    sigma : (m,) float64 or None
        With ``sigma`` given to :func:`average_clouds`: the predicted standard deviation of every
        output, ``1 / sqrt(sum 1 / sigma_i²)`` over its members (a single member keeps its own);
        ``points`` are then the inverse-variance weighted means. None without.
    """

    points: np.ndarray
    normals: np.ndarray | None
    counts: np.ndarray
    inverse: tuple
    method: str
    region_size: float
    max_shift: float
    d_clouds: tuple
    d_estimate: float
    d_measured: float
    colors: np.ndarray | None = None
    color_valid: np.ndarray | None = None
    sigma: np.ndarray | None = None

    @property
    def n_sources(self) -> np.ndarray:
        """(m,) int64: how many clouds contributed to each output point."""
        return np.count_nonzero(self.counts, axis=1)

    @property
    def merged(self) -> np.ndarray:
        """(m,) bool: output points seen by more than one cloud (the paper's category (i))."""
        return self.n_sources > 1


def _cell_keys(points, size, origin):
    """Integer cell key per point for cubes of side ``size``; keys sort like (ix, iy, iz)."""
    rel = (points - origin) / size
    if np.abs(rel).max(initial=0.0) >= _config.MAX_CELL_INDEX:
        raise ValueError(f"region_size {size!r} is too small for the coordinate range of the clouds")
    idx = np.floor(rel).astype(np.int64)
    lo = idx.min(axis=0)
    idx -= lo
    dims = [int(v) + 1 for v in idx.max(axis=0)]
    if dims[0] * dims[1] * dims[2] < 2 ** 62:
        return (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    return np.unique(idx, axis=0, return_inverse=True)[1].ravel().astype(np.int64)


def _groups(keys):
    """Stable order of points by key, the start of each group, and each point's group number."""
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    starts = np.flatnonzero(sk[1:] != sk[:-1]) + 1
    starts = np.concatenate(([0], starts, [len(keys)])).astype(np.int64)
    group = np.empty(len(keys), dtype=np.int64)
    group[order] = np.repeat(np.arange(len(starts) - 1), np.diff(starts))
    return order, starts, group


def _query_tree_order(tree_from, pts_from, tree_to, k, radius):
    """k nearest points of ``tree_to`` within ``radius`` for every point of ``pts_from``.

    Returns (query index, neighbour index, distance) arrays of the finite hits, and the k-th
    distance per query point (inf when fewer than k lie within the radius).
    """
    k = min(k, tree_to.n)
    src = tree_from.indices
    dist, idx = tree_to.query(pts_from[src], k=list(range(1, k + 1)), distance_upper_bound=radius,
                              workers=-1)
    kth = np.empty(len(src), dtype=np.float64)
    kth[src] = dist[:, -1]
    hit = np.isfinite(dist)
    qi = np.broadcast_to(src[:, None], dist.shape)[hit].astype(np.int64)
    return qi, idx[hit].astype(np.int64), dist[hit], kth


def _sorted_edges(points, eu, ev, ed):
    """Edges shortest first; exact ties ordered by their end points' coordinates, not by index."""
    order = np.argsort(ed, kind="stable")
    sd = ed[order]
    eq = sd[1:] == sd[:-1]
    if eq.any():
        tie = np.zeros(len(sd), dtype=bool)
        tie[1:] |= eq
        tie[:-1] |= eq
        pos = np.flatnonzero(tie)
        sub = order[pos]
        pu, pv = points[eu[sub]], points[ev[sub]]
        gt = (pu[:, 0] > pv[:, 0]) | ((pu[:, 0] == pv[:, 0]) & (
            (pu[:, 1] > pv[:, 1]) | ((pu[:, 1] == pv[:, 1]) & (pu[:, 2] > pv[:, 2]))))
        lo = np.where(gt[:, None], pv, pu)
        hi = np.where(gt[:, None], pu, pv)
        keys = np.lexsort((hi[:, 2], hi[:, 1], hi[:, 0], lo[:, 2], lo[:, 1], lo[:, 0], ed[sub]))
        order[pos] = sub[keys]
    return np.ascontiguousarray(eu[order]), np.ascontiguousarray(ev[order])


def _candidate_edges(pts, trees, offsets, radius, method):
    """Cross-cloud candidate edges (global indices u, v and length) for "match" or "pairs"."""
    eu, ev, ed = [], [], []
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            if method == "pairs":
                a, b, dab, _ = _query_tree_order(trees[i], pts[i], trees[j], 1, radius)
                c, e, _, _ = _query_tree_order(trees[j], pts[j], trees[i], 1, radius)
                nn_of_b = np.full(len(pts[j]), -1, dtype=np.int64)
                nn_of_b[c] = e
                mutual = nn_of_b[b] == a
                a, b, dab = a[mutual], b[mutual], dab[mutual]
                eu += [a + offsets[i]]
                ev += [b + offsets[j]]
                ed += [dab]
            else:
                k = _config.MATCH_CANDIDATES
                a, b, dab, kth_i = _query_tree_order(trees[i], pts[i], trees[j], k, radius)
                c, e, dce, _ = _query_tree_order(trees[j], pts[j], trees[i], k, radius)
                # An edge found from cloud j is new unless it was among its cloud-i end's k
                # nearest; at an exact tie with the k-th distance keep it (a duplicate is harmless).
                new = dce >= kth_i[e]
                eu += [a + offsets[i], e[new] + offsets[i]]
                ev += [b + offsets[j], c[new] + offsets[j]]
                ed += [dab, dce[new]]
    if not eu:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0, dtype=np.float64)
    return np.concatenate(eu), np.concatenate(ev), np.concatenate(ed)


def _check_coincident_copies(pts, trees, method, clouds=None) -> None:
    """Refuse "match"/"pairs" on clouds with more coincident copies than they can search.

    ``pts`` and ``trees`` are the checked clouds and their :func:`bpa.spacing.spatial_tree`;
    ``clouds`` their numbers in the caller's list (default 0, 1, ...). A pass over each tree's
    order (a few ms per million points). See :data:`MAX_COINCIDENT_PAIRS`.
    """
    runs = np.zeros(3, dtype=np.int64)
    for i, p, tree in zip(range(len(pts)) if clouds is None else clouds, pts, trees):
        _coincident_runs(p, np.ascontiguousarray(tree.indices, dtype=np.int64),
                         _COINCIDENT_MIN_RUN, runs)
        if runs[2] > MAX_COINCIDENT_PAIRS:
            x, y, z = p[runs[1]].tolist()
            raise ValueError(
                f"clouds[{i}] holds {int(runs[0]):,} copies of the point ({x:g}, {y:g}, {z:g}): "
                f"method={method!r} compares coincident copies pairwise, "
                f"{int(runs[2]):.2e} pairs, more than {MAX_COINCIDENT_PAIRS:.0e}; use "
                f"method='grid' or merge the duplicates first")


def _region_size(d_clouds, region_size=None) -> float:
    """The paper's region size s = min d(P_i) over the clouds with d > 0, unless one is given.

    Shared by both ``average_clouds`` so that the rule cannot drift between the single-machine
    and the tiled call.
    """
    if region_size is not None:
        return region_size
    positive = [d for d in d_clouds if d > 0.0]
    if not positive:
        raise ValueError("region_size cannot be derived: every cloud has d = 0 (a single point or "
                         "coincident points); pass region_size")
    return min(positive)


def _match_radius(method, match_radius, s) -> float:
    """The largest distance between points averaged together by "match" or "pairs"."""
    if match_radius is not None:
        return match_radius
    factor = _config.MATCH_RADIUS_FACTOR if method == "match" else _config.PAIRS_RADIUS_FACTOR
    return factor * s


def _stacked(pts, nrm):
    """The clouds as one array: points, normals ((0, 3) without), cloud per point, offsets.

    Returns (N, 3) float64, (N, 3) or (0, 3) float64, (N,) int32 and (k + 1,) int64, with
    cloud i at rows ``offsets[i]:offsets[i + 1]``.
    """
    sizes = [len(p) for p in pts]
    offsets = np.concatenate(([0], np.cumsum(sizes))).astype(np.int64)
    allp = np.ascontiguousarray(np.concatenate(pts))
    alln = np.ascontiguousarray(np.concatenate(nrm)) if nrm is not None else np.zeros((0, 3))
    cloud = np.repeat(np.arange(len(pts), dtype=np.int32), sizes)
    return allp, alln, cloud, offsets


def _grid_means(allp, alln, has_normals, cloud, k, s, origin):
    """The paper's grid: mean of every occupied cube of side ``s`` with a corner at ``origin``.

    Returns the outputs (m, 3), their normals (m, 3) or (0, 3), counts (m, k) int32 and the
    output of every point (N,) int64, outputs ordered by cube (ix, iy, iz).
    """
    order, starts, group = _groups(_cell_keys(allp, s, origin))
    _sort_groups(allp, order, starts)
    out, out_n, counts = _accumulate(allp, alln, has_normals, cloud, k, order, starts)
    return out, out_n, counts, group


def _canonical_order(out, s):
    """The output order of "match" and "pairs": by grid cell of side ``s`` (corner at the world
    origin), then by coordinates within a cell. It depends only on the coordinates in ``out``.

    Returns a permutation (m,) int64 of the rows of ``out``.
    """
    o_order, o_starts, _ = _groups(_cell_keys(out, s, np.zeros(3)))
    _sort_groups(out, o_order, o_starts)
    return o_order


def _match_means(pts, trees, allp, alln, has_normals, cloud, offsets, radius, method, s):
    """Greedy clusters of the candidate edges ("match" or "pairs") and their means, in the
    canonical output order; the same four arrays as :func:`_grid_means`."""
    eu, ev, ed = _candidate_edges(pts, trees, offsets, radius, method)
    eu, ev = _sorted_edges(allp, eu, ev, ed)
    label = _greedy_clusters(allp, cloud, eu, ev, radius * radius)
    order, starts, group = _groups(label)
    _sort_groups(allp, order, starts)
    out, out_n, counts = _accumulate(allp, alln, has_normals, cloud, len(pts), order, starts)
    # The cluster labels above depend on the input order; the canonical order does not.
    o_order = _canonical_order(out, s)
    rank = np.empty(len(out), dtype=np.int64)
    rank[o_order] = np.arange(len(out))
    out, counts = out[o_order], counts[o_order]
    if has_normals:
        out_n = out_n[o_order]
    return out, out_n, counts, rank[group]


def _averaged(method, out, out_n, counts, inverse, s, max_shift, d_clouds) -> AveragedCloud:
    """The :class:`AveragedCloud` of checked outputs; measures d(P') on ``out``."""
    positive = [d for d in d_clouds if d > 0.0]
    return AveragedCloud(
        points=out,
        normals=out_n,
        counts=counts,
        inverse=tuple(inverse),
        method=method,
        region_size=float(s),
        max_shift=float(max_shift),
        d_clouds=d_clouds,
        # The paper's estimate d(P') = 2 min d(P_i), over the clouds with d > 0.
        d_estimate=2.0 * min(positive) if positive else 0.0,
        d_measured=spacing.mean_spacing(out),
    )


def _colour_list(value, name: str, k: int) -> list:
    """``value`` (one entry per cloud) as a list of ``k`` entries, or all None when None."""
    if value is None:
        return [None] * k
    entries = _as_list(value, f"{name} must be a sequence with one entry per cloud (or None)",
                       "; wrap a single cloud's array in a list")
    if len(entries) != k:
        raise ValueError(f"{name} has {len(entries)} entries but there are {k} clouds")
    return entries


def _checked_colours(colors, color_valid, sizes):
    """The colours of ``average_clouds`` stacked like :func:`_stacked`'s points.

    Returns (N, 3) float64 colours in linear light and (N,) bool validity, or (None, None) when
    no cloud has colours. A cloud whose entry is None has no valid colour.
    """
    k = len(sizes)
    if colors is None and color_valid is not None:
        raise ValueError("color_valid needs colors: give colors too, or leave color_valid out")
    colors = _colour_list(colors, "colors", k)
    color_valid = _colour_list(color_valid, "color_valid", k)
    for i, (c, v) in enumerate(zip(colors, color_valid)):
        if c is None and v is not None:
            raise ValueError(f"color_valid[{i}] is given but colors[{i}] is None")
    if all(c is None for c in colors):
        return None, None
    linear, valid = [], []
    for i, (c, v, n) in enumerate(zip(colors, color_valid, sizes)):
        if c is None:
            linear.append(np.zeros((n, 3)))
            valid.append(np.zeros(n, dtype=bool))
            continue
        try:
            c = np.asarray(c)
        except (TypeError, ValueError) as exc:  # ragged lists and the like
            raise ValueError(f"colors[{i}] must be an ({n}, 3) array: {exc}") from None
        if c.shape != (n, 3):
            raise ValueError(f"colors[{i}] must have shape ({n}, 3) like clouds[{i}], "
                             f"got {c.shape}")
        linear.append(srgb_to_linear(c, name=f"colors[{i}]"))
        if v is None:
            valid.append(np.ones(n, dtype=bool))
            continue
        v = np.asarray(v)
        if v.dtype != np.bool_:
            raise TypeError(f"color_valid[{i}] must be a bool array, got dtype {v.dtype}")
        if v.shape != (n,):
            raise ValueError(f"color_valid[{i}] must have shape ({n},) like clouds[{i}], "
                             f"got {v.shape}")
        valid.append(v)
    return np.concatenate(linear), np.concatenate(valid)


def _unit_rows(rows: np.ndarray) -> np.ndarray:
    """Rows divided by their length, scaled by their largest component first (no overflow)."""
    big = np.abs(rows).max(axis=1, keepdims=True)
    scaled = rows / big
    return scaled / np.sqrt(np.einsum("ij,ij->i", scaled, scaled))[:, None]


def _real_entry(value, name: str, expected: str) -> np.ndarray:
    """One cloud's entry of a per-point argument as a new float64 array; ``expected`` words the
    shape for the error of a ragged entry. Refuses what is not real numbers."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged lists and the like
        raise ValueError(f"{name} must be {expected}: {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def _incidence_weights(view_dirs, nrm, sizes):
    """(N,) float64 |cos incidence| = |n . v| / (|n| |v|) per point, or None for equal weights.

    ``view_dirs`` is checked whenever it is given; the weights need normals as well.
    """
    if view_dirs is None:
        return None
    entries = _colour_list(view_dirs, "view_dirs", len(sizes))
    rows = []
    for i, (v, n) in enumerate(zip(entries, sizes)):
        name = f"view_dirs[{i}]"
        if v is None:
            raise ValueError(f"{name} is None: give a viewing direction for every cloud or none")
        arr = _real_entry(v, name, f"a (3,) or ({n}, 3) array")
        if arr.shape == (3,):
            arr = np.broadcast_to(arr, (n, 3))
        if arr.shape != (n, 3):
            raise ValueError(f"{name} must have shape (3,) or ({n}, 3) like clouds[{i}], "
                             f"got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or infinite values")
        if n and (np.abs(arr).max(axis=1) == 0.0).any():
            raise ValueError(f"{name} contains zero-length directions")
        rows.append(arr)
    if nrm is None:
        return None
    view = _unit_rows(np.concatenate(rows))
    normal = _unit_rows(np.concatenate(nrm))
    return np.abs(np.einsum("ij,ij->i", view, normal))


def _colour_means(allp, linear, valid, weight, group, m):
    """The colour of every output: the weighted mean of its members' valid linear colours.

    Members are summed in a canonical order (by coordinates, then colour and weight: the sort
    of :func:`_sort_groups`), so that the result depends neither on the order of the points nor
    on how they were tiled. An output whose valid members all have weight 0 (every camera saw
    it edge-on) takes their plain mean.

    Returns (m, 3) uint8 sRGB ((0, 0, 0) where invalid) and (m,) bool validity.
    """
    keep = np.flatnonzero(valid)
    g = group[keep]
    lin = np.ascontiguousarray(linear[keep])
    w = np.ones(len(keep)) if weight is None else np.ascontiguousarray(weight[keep])
    order = np.argsort(g, kind="stable").astype(np.int64)
    starts = np.concatenate(([0], np.cumsum(np.bincount(g, minlength=m)))).astype(np.int64)
    keys = np.ascontiguousarray(np.column_stack([allp[keep], lin, w]))
    _sort_groups(keys, order, starts)
    mean, has = _mean_colours(lin, w, order, starts)
    colours = linear_to_srgb(mean, dtype=np.uint8)
    colours[~has] = 0
    return colours, has


def _coloured(result: AveragedCloud, allp, linear, valid, weight) -> AveragedCloud:
    """``result`` with the averaged colours of its members (``linear`` None: unchanged).

    ``allp``, ``linear``, ``valid`` and ``weight`` are stacked cloud after cloud; the members of
    each output are read from ``result.inverse``. Shared by both ``average_clouds``.
    """
    if linear is None:
        return result
    group = np.concatenate(result.inverse) if result.inverse else np.zeros(0, np.int64)
    colours, has = _colour_means(allp, linear, valid, weight, group, len(result.points))
    return dataclasses.replace(result, colors=colours, color_valid=has)


def _checked_sigma(sigma, sizes):
    """The per-point sigmas of ``average_clouds`` stacked like :func:`_stacked`'s points:
    (N,) float64, finite and > 0, or None when not given (or every entry is None)."""
    if isinstance(sigma, np.ndarray) and sigma.ndim == 1 and sigma.dtype != object:
        raise ValueError("sigma must be a sequence with one (n_i,) array per cloud; wrap a "
                         "single cloud's array in a list")
    entries = _colour_list(sigma, "sigma", len(sizes))
    if all(v is None for v in entries):
        return None
    rows = []
    for i, (v, n) in enumerate(zip(entries, sizes)):
        name = f"sigma[{i}]"
        if v is None:
            raise ValueError(f"{name} is None: give sigma for every cloud or for none")
        arr = _real_entry(v, name, f"an ({n},) array")
        if arr.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},) like clouds[{i}], got {arr.shape}")
        bad = ~(np.isfinite(arr) & (arr > 0.0))
        if bad.any():
            raise ValueError(f"{name} must be finite and > 0: {int(bad.sum())} of {n} values "
                             f"are not (first {arr[bad][0]!r})")
        rows.append(arr)
    return np.ascontiguousarray(np.concatenate(rows))


def _sigma_weighted(result: AveragedCloud, allp, sigma) -> AveragedCloud:
    """``result`` with inverse-variance weighted points and their merged sigma (``sigma`` None:
    unchanged).

    ``allp`` and ``sigma`` are stacked cloud after cloud; the members of each output are read
    from ``result.inverse`` and summed in a canonical order (by coordinates, then sigma), so the
    result depends neither on the order of the points nor on how they were tiled. d(P') is
    measured again on the new points; counts, inverse, normals and the output order stay.
    """
    if sigma is None:
        return result
    m = len(result.points)
    group = np.concatenate(result.inverse) if result.inverse else np.zeros(0, np.int64)
    order = np.argsort(group, kind="stable").astype(np.int64)
    starts = np.concatenate(([0], np.cumsum(np.bincount(group, minlength=m)))).astype(np.int64)
    _sort_groups(np.ascontiguousarray(np.column_stack([allp, sigma])), order, starts)
    points, merged = _inverse_variance_means(allp, sigma, order, starts)
    return dataclasses.replace(result, points=points, sigma=merged,
                               d_measured=spacing.mean_spacing(points))


def average_clouds(clouds, *, normals=None, colors=None, color_valid=None, view_dirs=None,
                   sigma=None, region_size=None, method=_config.DEFAULT_METHOD,
                   match_radius=None, origin=None) -> AveragedCloud:
    """Fuse the cameras' clouds into one averaged cloud P'.

    Parameters
    ----------
    clouds : sequence of k (n_i, 3) array_like of float
        One cloud per camera (k >= 1), all in the same world frame. Not modified.
    normals : sequence of k (n_i, 3) array_like of float, optional
        Per-point normals for every cloud (or None for no normals). Must be finite, non-zero
        and match their cloud's length. Any finite length works, up to the largest float:
        where the squares of a sum would overflow (above ~1.3e154) the members are scaled first.
    colors : sequence of k entries, each (n_i, 3) array_like or None, optional
        sRGB colour (RGB order) of every point: uint8 (or other integers) 0..255, or floats
        0..1; None for a cloud without colour, whose points then have no valid colour. The
        members of an output average their valid colours in linear light (IEC 61966-2-1), not
        in sRGB, and the mean is encoded back to 8-bit sRGB. Colours do not change the points,
        normals, counts or inverse, bit for bit.
    color_valid : sequence of k entries, each (n_i,) bool array or None, optional
        False for points whose colour could not be sampled: they take no part in the means.
        None (the default, or an entry): every colour given is valid.
    view_dirs : sequence of k entries, each (n_i, 3) or (3,) array_like of float, optional
        The direction from the camera to each point (or one direction for a whole cloud), any
        non-zero length. With ``normals`` as well, each member's colour is weighted by
        |cos incidence| = |n . v| / (|n| |v|), how squarely its camera saw the surface; without
        normals (or without view_dirs) all valid members weigh the same. An output whose
        members all have weight 0 takes their plain mean.
    sigma : sequence of k (n_i,) array_like of float, optional
        The predicted standard deviation of every point (``CameraPoints.sigma``, mm), finite
        and > 0, for every cloud or for none (all entries None is the same as none). Each
        output is then the inverse-variance weighted mean of its members (weights 1/sigma²),
        so a camera that saw the surface edge-on counts for less, and ``sigma`` of the result
        holds 1/sqrt(sum 1/sigma²). Which points average together, the counts, inverse and
        normals do not change; without ``sigma`` the points are the plain means, bit for bit.
    region_size : float, optional
        The region size s > 0. Default: the paper's reading s = min_i d(P_i), taken over the
        clouds with d > 0.
    method : {"match", "pairs", "grid"}
        ``"match"`` (default): greedy one-point-per-cloud matching by distance within
        ``match_radius``. ``"pairs"``: mutual nearest neighbours across clouds within
        ``match_radius``. ``"grid"``: the paper's fixed grid of cubes of side s.
    match_radius : float, optional
        Largest distance between two points averaged together (``"match"``, ``"pairs"``
        only). Default s*sqrt(3) for ``"match"``, s for ``"pairs"``.
    origin : (3,) array_like of float, optional
        A corner of the grid (``"grid"`` only). Default (0, 0, 0), the world origin.

    Returns
    -------
    AveragedCloud
        Guarantees: every input point is in exactly one output (``inverse``, ``counts``); every
        output lies within ``max_shift`` of each input it averages; outputs of ``"match"`` and
        ``"pairs"`` average at most one point per cloud; the output is independent of the order
        of the points within each cloud and of the order of the clouds (up to the matching
        permutation of ``counts`` columns and ``inverse``), except that ``"match"``/``"pairs"``
        may break exact ties between candidate distances among coincident points differently.
        With ``colors``: ``colors`` (m, 3) uint8 and ``color_valid`` (m,) bool, an output being
        invalid exactly when none of its members has a valid colour; without (or when every
        entry is None), both None. With ``sigma``: ``sigma`` (m,) float64, else None.

    Raises
    ------
    TypeError
        A cloud or its normals are complex or boolean arrays; colours that are neither
        integers nor floats; ``color_valid`` not bool; ``view_dirs`` not real numbers.
    ValueError
        An empty or malformed cloud, NaN/inf, normals not matching their cloud, region_size or
        match_radius <= 0, an unknown method, or no region_size given when every cloud has
        d = 0 (single or coincident points) so that none can be derived; ``"match"`` or
        ``"pairs"`` on a cloud with more coincident copies than they can search
        (:data:`MAX_COINCIDENT_PAIRS`: 31,623 copies of one point; ``"grid"`` averages them in
        O(n log n)); colours, validity or view_dirs whose shape does not match their cloud,
        colours outside 0..255 (integers) or 0..1 (floats), NaN, zero-length view_dirs,
        ``color_valid`` without ``colors``; ``sigma`` of the wrong shape, not finite or <= 0,
        or given for some clouds but None for others (a TypeError when not real numbers).

    Examples
    --------
    >>> import numpy as np
    >>> a = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    >>> b = a + [0.1, 0.05, 0]
    >>> out = average_clouds([a, b])
    >>> out.points.shape, out.counts.sum(axis=0).tolist()
    ((3, 3), [3, 3])

    A point seen red by one camera and black by the other averages to linear half red:

    >>> red = np.array([[255, 0, 0]] * 3, np.uint8)
    >>> out = average_clouds([a, b], colors=[red, np.zeros_like(red)])
    >>> out.colors[0].tolist(), out.color_valid.tolist()
    ([188, 0, 0], [True, True, True])

    With sigma, the point of half the sigma (0.1 against 0.2) weighs four times as much:

    >>> out = average_clouds([a, b], sigma=[np.full(3, 0.1), np.full(3, 0.2)])
    >>> round(float(out.points[0, 0]), 4), round(float(out.sigma[0]), 4)
    (0.02, 0.0894)
    """
    pts, nrm = as_clouds(clouds, normals)
    region_size, match_radius, origin = as_options(method, region_size, match_radius, origin)
    sizes = [len(p) for p in pts]
    linear, valid = _checked_colours(colors, color_valid, sizes)
    weight = _incidence_weights(view_dirs, nrm, sizes)
    sig = _checked_sigma(sigma, sizes)

    trees = [spacing.spatial_tree(p) for p in pts]
    if method != "grid":
        _check_coincident_copies(pts, trees, method)
    d_clouds = tuple(spacing.mean_spacing(p, tree=t) for p, t in zip(pts, trees))
    s = _region_size(d_clouds, region_size)
    allp, alln, cloud, offsets = _stacked(pts, nrm)
    if method == "grid":
        max_shift = s * np.sqrt(3.0)
        out, out_n, counts, group = _grid_means(allp, alln, nrm is not None, cloud, len(pts), s,
                                                origin)
    else:
        max_shift = radius = _match_radius(method, match_radius, s)
        out, out_n, counts, group = _match_means(pts, trees, allp, alln, nrm is not None, cloud,
                                                 offsets, radius, method, s)
    inverse = [group[offsets[i]:offsets[i + 1]] for i in range(len(pts))]
    result = _averaged(method, out, out_n if nrm is not None else None, counts, inverse, s,
                       max_shift, d_clouds)
    return _coloured(_sigma_weighted(result, allp, sig), allp, linear, valid, weight)
