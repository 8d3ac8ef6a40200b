"""The point spacing d(P): the mean distance from each point to its nearest other point.

The one implementation of the paper's "average minimum distance" in the project: the radius rule
of :func:`bpa.reconstruct` (r = 2.5·d), the averaging package's d(P_i) and region size, and the
benchmarks all call it.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from bpa._grid import distinct_rows
from bpa._validate import as_points

__all__ = ["mean_spacing", "nearest_neighbour_distances", "spatial_tree"]


def spatial_tree(points: np.ndarray) -> cKDTree:
    """A cKDTree over ``points`` ((n, 3) float64), built the way the spacing queries want it.

    Sliding-midpoint splits without node compaction: builds 3x faster than SciPy's balanced
    default and answers nearest-neighbour queries on scanner clouds just as fast. Pass it to
    :func:`mean_spacing` or :func:`nearest_neighbour_distances` to query the same cloud again
    without a second build.
    """
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def _nn_distances(points: np.ndarray, tree: cKDTree | None, *, input_order: bool) -> np.ndarray:
    """Nearest-neighbour distance of every checked point; (n,) float64, n >= 2.

    In input order, or (``input_order=False``, enough for a sum) in the tree's leaf order.
    """
    if tree is None:
        tree = spatial_tree(points)
    order = tree.indices
    # Query in the tree's own (spatially sorted) order: 3-4x faster than input order because
    # consecutive queries walk the same leaves. k=[2]: only the second neighbour (the first is
    # the point itself, or a duplicate of it at distance 0, which is then the right answer).
    dist = tree.query(points[order], k=[2], workers=-1)[0][:, 0]
    if not input_order:
        return dist
    out = np.empty(len(points), dtype=np.float64)
    out[order] = dist
    return out


def _distinct_nn(points: np.ndarray, dup):
    """Nearest-neighbour distances of the rows that occur once, for a cloud with duplicates
    ``dup`` (:func:`bpa._grid.distinct_rows`): (singles, distances), both (s,).

    A duplicated row is at distance 0 from its copy; a row that occurs once has the same
    nearest other point among the distinct rows as among all rows. So only the distinct rows
    go into the tree: a cKDTree over many copies of a point degenerates into one leaf that
    every query scans (quadratic: 100 s for 100,000 copies).
    """
    single = np.flatnonzero(dup.counts == 1)
    if len(dup.keep) < 2 or len(single) == 0:
        return single, np.zeros(len(single), dtype=np.float64)
    distinct = points[dup.keep]
    tree = spatial_tree(distinct)
    dist = tree.query(distinct[single], k=[2], workers=-1)[0][:, 0]
    return single, dist


def _checked(points, tree) -> np.ndarray:
    pts = as_points(points, "points", min_points=1)
    if tree is not None and (not isinstance(tree, cKDTree) or tree.n != len(pts)):
        raise ValueError(f"tree must be a cKDTree over the {len(pts)} points (spatial_tree(points))")
    return pts


def nearest_neighbour_distances(points, *, tree: cKDTree | None = None) -> np.ndarray:
    """Distance from every point to its nearest other point.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud, n >= 1. Not modified.
    tree : cKDTree, optional
        A tree over exactly these points (:func:`spatial_tree`), to save building one.

    Returns
    -------
    (n,) float64
        ``out[i] = min over j != i of |points[i] - points[j]|``. A duplicated point has
        distance 0. For a single point (no other point exists) the distance is defined as 0.
        O(n log n) whatever the duplicates: only the distinct rows are searched.

    Raises
    ------
    ValueError
        ``points`` is empty, not (n, 3), or holds NaN/inf; ``tree`` is not a tree over them.
    TypeError
        ``points`` does not hold real numbers.
    """
    pts = _checked(points, tree)
    if len(pts) == 1:
        return np.zeros(1, dtype=np.float64)
    dup = distinct_rows(pts)
    if dup is None:
        return _nn_distances(pts, tree, input_order=True)
    single, dist = _distinct_nn(pts, dup)
    out = np.zeros(len(dup.keep), dtype=np.float64)
    out[single] = dist
    return out[dup.inverse]


def mean_spacing(points, *, tree: cKDTree | None = None) -> float:
    """The mean nearest-neighbour distance d(P), the paper's average minimum distance.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud, n >= 1. Not modified.
    tree : cKDTree, optional
        A tree over exactly these points (:func:`spatial_tree`), to save building one.

    Returns
    -------
    float
        ``d = (1/n) * sum_i min_{j != i} |p_i - p_j|``, summed exactly (``math.fsum``), so the
        value does not depend on the order of the points. A single point gives 0.0 (it has no
        neighbour), and so does a cloud whose points all coincide.

    Raises
    ------
    ValueError
        ``points`` is empty, not (n, 3), or holds NaN/inf; ``tree`` is not a tree over them.
    TypeError
        ``points`` does not hold real numbers.

    Notes
    -----
    One cKDTree build and one batched query on all cores (``workers=-1``), issued in the
    tree's leaf order. Cost O(n log n); about 1.5 s per million points on 2 cores.

    Exact duplicates (rows equal in all three coordinates) each contribute 0, and only the
    distinct rows are searched, so the cost stays O(n log n) however many copies a point has
    (2,000,000 copies of one point: d = 0.0 in a fraction of a second). ``tree`` is then not
    used. One hash pass finds them (about 30 ms per million points); a cloud without
    duplicates is summed exactly as before.

    Examples
    --------
    >>> round(mean_spacing([(0, 0, 0), (1, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)]), 4)
    1.0828
    """
    pts = _checked(points, tree)
    if len(pts) == 1:
        return 0.0
    dup = distinct_rows(pts)
    if dup is None:
        return distinct_spacing(pts, tree)
    return math.fsum(_distinct_nn(pts, dup)[1]) / len(pts)


def distinct_spacing(points: np.ndarray, tree: cKDTree | None = None) -> float:
    """d(P) of checked points ((n, 3) float64, n >= 2) known to hold no exact duplicate."""
    return math.fsum(_nn_distances(points, tree, input_order=False)) / len(points)
