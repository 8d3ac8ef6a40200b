"""The paper's average minimum distance d(P): the mean nearest-neighbour distance of a cloud."""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ._checks import as_points

__all__ = ["average_minimum_distance", "nearest_neighbour_distances"]


def _tree(points: np.ndarray) -> cKDTree:
    # Sliding-midpoint tree without node compaction: builds 3x faster than the balanced default
    # and answers nearest-neighbour queries on scanner clouds just as fast.
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def _nn_distances(points: np.ndarray, tree: cKDTree | None = None, *, input_order: bool = True) -> np.ndarray:
    """Nearest-neighbour distance of every point; (n,) float64, n >= 2.

    In input order, or (``input_order=False``, enough for a sum) in the tree's leaf order.
    """
    if tree is None:
        tree = _tree(points)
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


def _mean_nn(points: np.ndarray, tree: cKDTree | None = None) -> float:
    """d(P) of validated points: exact (order-independent) mean; 0.0 for a single point."""
    if len(points) == 1:
        return 0.0
    return math.fsum(_nn_distances(points, tree, input_order=False)) / len(points)


def nearest_neighbour_distances(points) -> np.ndarray:
    """Distance from every point to its nearest other point.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud, n >= 1. Not modified.

    Returns
    -------
    (n,) float64
        ``out[i] = min over j != i of |points[i] - points[j]|``. A duplicated point has
        distance 0. For a single point (no other point exists) the distance is defined as 0.

    Raises
    ------
    ValueError
        ``points`` is empty, not (n, 3), or holds NaN/inf.
    """
    pts = as_points(points, "points")
    if len(pts) == 1:
        return np.zeros(1, dtype=np.float64)
    return _nn_distances(pts)


def average_minimum_distance(points) -> float:
    """The paper's average minimum distance d(P) (Section 5): the mean nearest-neighbour distance.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud, n >= 1. Not modified.

    Returns
    -------
    float
        ``d = (1/n) * sum_i min_{j != i} |p_i - p_j|``, summed exactly (``math.fsum``), so the
        value does not depend on the order of the points. Defined cases without a spacing:
        a single point gives ``d = 0.0`` (it has no neighbour), and a cloud whose points are all
        identical gives ``d = 0.0`` (every nearest neighbour is at distance 0).

    Raises
    ------
    ValueError
        ``points`` is empty, not (n, 3), or holds NaN/inf.

    Notes
    -----
    One cKDTree build and one batched query on all cores (``workers=-1``), issued in the
    tree's leaf order. Cost O(n log n); about 1.5 s per million points on 2 cores.

    Examples
    --------
    The paper's worked example (with its fifth point corrected, see docs/averaging.md):

    >>> pts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)]
    >>> round(average_minimum_distance(pts), 4)
    1.0828
    """
    return _mean_nn(as_points(points, "points"))
