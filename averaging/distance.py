"""The paper's average minimum distance d(P): the mean nearest-neighbour distance of a cloud."""
from __future__ import annotations

import numpy as np

from bpa import spacing

from ._checks import as_points

__all__ = ["average_minimum_distance", "nearest_neighbour_distances"]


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
    TypeError
        ``points`` is a complex or boolean array.
    ValueError
        ``points`` is empty, not (n, 3), or holds NaN/inf.
    """
    return spacing.nearest_neighbour_distances(as_points(points, "points"))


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
    TypeError
        ``points`` is a complex or boolean array.
    ValueError
        ``points`` is empty, not (n, 3), or holds NaN/inf.

    Notes
    -----
    The Ball-Pivoting core's :func:`bpa.mean_spacing`, after this package's input checks: one
    cKDTree build and one batched query on all cores. Cost O(n log n); about 1.5 s per million
    points on 2 cores.

    Examples
    --------
    The paper's worked example (with its fifth point corrected, see docs/averaging.md):

    >>> pts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)]
    >>> round(average_minimum_distance(pts), 4)
    1.0828
    """
    return spacing.mean_spacing(as_points(points, "points"))
