"""Ball radii that fit a cloud's resolution: the paper's r = c·d(P) first, then the larger radii
that its gaps need (``radii="auto"``).

A laser scanner on a turntable samples a surface along lines: one laser line per platform step,
points ``s`` apart along a line (the in-line spacing) and lines ``g`` apart (the line gap: the
platform step times a point's distance from the turntable axis). d(P), the mean distance to
the nearest point, measures ``s`` only, so the paper's radius r = c·d(P) knows nothing of
``g``: when the lines are far apart the ball drops between them and Ball-Pivoting makes almost
nothing.

When does a ball bridge two lines? A ball of radius r that rests on two neighbouring points of
one line, ``s`` apart, reaches a point of the next line ``g`` away when the circle through the
three points is no larger than the ball. The next line holds a point within ``s/2`` of the
perpendicular bisector of the two, so the circle is never larger than the one over the
diagonal of the ``g × s`` cell (:func:`bridging_radius`)::

    r >= ½ · sqrt(g² + s²)        equivalently        g <= sqrt(4 r² − s²)   (bridged_gap)

:func:`auto_radii` starts with the paper's radius and adds radii, each at most
:data:`RADIUS_STEP` times the one before, up to the radius that bridges the gaps (multi-radius
Ball-Pivoting, Bernardini et al. 1999, §4.2: each larger ball only re-opens the boundary that
the smaller balls left, so the places that the paper's radius meshes keep its faces). The gaps
come from the scan (``line_gap``) or, without one, are measured on the cloud
(:func:`resting_radii`).

This module is part of the Ball-Pivoting core: it imports nothing of ours outside ``bpa``.
"""
from __future__ import annotations

import math

import numpy as np

from bpa._config import DEFAULT_RADIUS_FACTOR
from bpa._grid import distinct_rows
from bpa._validate import as_points
from bpa.spacing import distinct_spacing, nearest_neighbour_distances, spatial_tree

__all__ = ["auto_radii", "resting_radii", "bridging_radius", "bridged_gap", "normal_reach",
           "normal_neighbours", "ResolutionWarning",
           "RADIUS_STEP", "MAX_RADIUS_FACTOR", "RESTING_QUANTILE",
           "OBLIQUE_GAP_FACTOR", "LOST_LINE_GAP_FACTOR"]

class ResolutionWarning(UserWarning):
    """The cloud's lines lie farther apart than the ball (or the normals' neighbourhood) reaches:
    the mesh will cover little of the surface."""


#: Most a radius of :func:`auto_radii` exceeds the one before it. Each pass meshes what the
#: balls of the passes before could not reach, with the smallest ball of the list that does.
RADIUS_STEP = 1.5

#: The largest radius of :func:`auto_radii` is at most this times the paper's radius: lines
#: farther apart than this leave too little of the surface for any ball to follow (and the
#: pivoting's neighbourhoods grow with the cube of the radius).
MAX_RADIUS_FACTOR = 8.0

#: The quantile of the gaps measured on a cloud (:func:`resting_radii`) that :func:`auto_radii`
#: without ``line_gap`` takes for the line gap; the radii then follow the rules of a recorded
#: gap (:data:`OBLIQUE_GAP_FACTOR`, :data:`LOST_LINE_GAP_FACTOR`). The measured gaps already hold
#: the surfaces' obliquity; the quantile leaves out the widest, points at the border of the
#: cloud or of its holes, whose nearest point off their line is across the hole. Measured at
#: 60 steps on the four bundled meshes (docs/resolution.md), the 90th percentile taken to 2
#: gaps covers 0.2 to 4 percentage points more of the true surface than 1.05 times the 99th
#: percentile did.
RESTING_QUANTILE = 0.9

#: A line gap recorded by a scanner is the platform step times the distance from the axis:
#: the gap seen across the rotation. On a surface that faces away from the axis by an angle α
#: (a rib's flank, a chamfer) the lines lie 1/cos α farther apart: :func:`auto_radii` adds
#: larger radii to a recorded gap when the paper's ball does not bridge this factor times it
#: (surfaces up to 48° off), and returns the paper's radius alone otherwise.
OBLIQUE_GAP_FACTOR = 1.5

#: Once larger radii are needed, they go on until they bridge this many recorded gaps: where
#: a line is lost to occlusion (a rib hides the wall beside it from the laser or a camera) the
#: gap doubles. Measured at 60 steps on the four bundled meshes (docs/resolution.md), going on
#: to 2 gaps covers 0.3 to 4.9 percentage points more of what the 400-step scan covers than
#: stopping at 1.5 gaps; 2.5 or 3 gaps add at most 0.7 points more on the pencil holder and
#: the fandisk, for triangles that cut corners by up to 0.9 mm more.
LOST_LINE_GAP_FACTOR = 2.0

#: A larger radius is added only when the gaps need a ball this much larger than the paper's
#: (a pass for a few per cent more radius adds next to nothing and costs a pass).
_LEAST_GAIN = 0.1

#: A third point counts as off the line of a point and its nearest neighbour when it is at
#: least 30° off that line, seen from the point (the sine of that angle).
_OFF_LINE_SINE = 0.5

#: Neighbours searched for each point's nearest point off its line: first the fewest, then
#: more for the points still without one (lines far apart hold many points between them).
_NEIGHBOUR_COUNTS = (16, 64, 256)

#: Neighbour pairs held at once while measuring (bounds the memory to some 200 MB).
_PAIRS_PER_CHUNK = 1 << 21


def _positive(value, name: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def bridging_radius(line_gap, line_spacing) -> float:
    """The smallest ball radius that bridges lines ``line_gap`` apart: ½ · sqrt(g² + s²).

    Parameters
    ----------
    line_gap : float
        Distance between neighbouring lines, g > 0 (length units of the cloud).
    line_spacing : float
        Distance between neighbouring points along a line, s > 0.

    Returns
    -------
    float
        A ball of this radius resting on two neighbouring points of one line touches a point
        of the next line (the circle over the diagonal of the g × s cell; see the module).

    Raises
    ------
    ValueError, TypeError
        An argument is not a finite number > 0.

    Examples
    --------
    >>> bridging_radius(4.0, 3.0)
    2.5
    """
    g, s = _positive(line_gap, "line_gap"), _positive(line_spacing, "line_spacing")
    return 0.5 * math.hypot(g, s)


def bridged_gap(radius, line_spacing) -> float:
    """The widest line gap a ball of ``radius`` bridges: sqrt(4 r² − s²) (inverse of
    :func:`bridging_radius`).

    Parameters
    ----------
    radius : float
        Ball radius, > 0.
    line_spacing : float
        Distance between neighbouring points along a line, > 0.

    Returns
    -------
    float
        0.0 when the ball cannot even span two neighbouring points of a line (r < s / 2).

    Examples
    --------
    >>> bridged_gap(2.5, 3.0)
    4.0
    """
    r, s = _positive(radius, "radius"), _positive(line_spacing, "line_spacing")
    return math.sqrt(max(0.0, 4.0 * r * r - s * s))


def normal_reach(k, line_spacing) -> float:
    """How far along its line a point's k nearest neighbours reach on a line scan: (k − 1)/2 · s.

    A PCA normal over the k nearest neighbours sees the next line only when this exceeds the
    line gap; over one line alone the normal's direction across the line is arbitrary.

    Parameters
    ----------
    k : int
        Neighbours of the fit, the point included (>= 3).
    line_spacing : float
        Distance between neighbouring points along a line, > 0.

    Returns
    -------
    float

    Examples
    --------
    >>> normal_reach(16, 0.2)
    1.5
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 3:
        raise ValueError(f"k must be an integer >= 3, got {k!r}")
    return 0.5 * (int(k) - 1) * _positive(line_spacing, "line_spacing")


def normal_neighbours(line_gap, line_spacing, *, least: int = 16) -> int:
    """How many neighbours a PCA normal needs to reach the lines on both sides of a point.

    A point's k nearest neighbours on a line scan lie along its own line until k passes about
    2 g / s + 1 (:func:`normal_reach`); a PCA fit over one line has no normal direction (any
    direction across the line fits). Twice that reach takes in a stretch of the next line on
    either side.

    Parameters
    ----------
    line_gap, line_spacing : float
        As in :func:`bridging_radius`.
    least : int
        The fewest neighbours returned (the core's default fit uses 16).

    Returns
    -------
    int
        ``max(least, ceil(4 g / s))``, at most 256.

    Examples
    --------
    >>> normal_neighbours(0.6, 0.2), normal_neighbours(4.0, 0.2)
    (16, 80)
    """
    g, s = _positive(line_gap, "line_gap"), _positive(line_spacing, "line_spacing")
    if isinstance(least, bool) or not isinstance(least, (int, np.integer)) or least < 3:
        raise ValueError(f"least must be an integer >= 3, got {least!r}")
    return int(min(256, max(int(least), math.ceil(4.0 * g / s - 1e-9))))


def _circle_radii(pts: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Smallest circumradius of (p, nearest neighbour, q off their line) for each row of
    ``idx`` ((m, k) int64 neighbours of m points, first column the point itself, second its
    nearest neighbour); inf where no q is off the line.

    With u = a − p and v = q − p: (2·area)² = |u|²|v|² − (u·v)² (Lagrange's identity; exact
    enough here, since only triangles at least 30° off the line count) and
    R² = |u|²|v|²|v − u|² / (2·area)², so that only dot products of the (m, k, 3) block are
    formed and one square root per point is taken.
    """
    p = pts[idx[:, 0]]
    u = pts[idx[:, 1]] - p
    v = pts[idx[:, 2:]] - p[:, None, :]
    uu = np.einsum("ij,ij->i", u, u)[:, None]
    vv = np.einsum("ijk,ijk->ij", v, v)
    uv = np.einsum("ijk,ik->ij", v, u)
    area_sq = uu * vv - uv * uv
    off_line = area_sq >= (_OFF_LINE_SINE * _OFF_LINE_SINE) * uu * vv
    with np.errstate(divide="ignore", invalid="ignore"):
        radius_sq = np.where(off_line, uu * vv * (vv - 2.0 * uv + uu) / (4.0 * area_sq), np.inf)
    return np.sqrt(radius_sq.min(axis=1))


def _resting_distinct(pts: np.ndarray) -> np.ndarray:
    """:func:`resting_radii` of checked points without exact duplicates, n >= 3."""
    tree = spatial_tree(pts)
    out = np.full(len(pts), np.inf)
    todo = np.arange(len(pts))
    for k in _NEIGHBOUR_COUNTS:
        k = min(k, len(pts))
        chunk = max(1, _PAIRS_PER_CHUNK // k)
        for start in range(0, len(todo), chunk):
            rows = todo[start:start + chunk]
            _, idx = tree.query(pts[rows], k=k, workers=-1)
            # a point is its own first neighbour (the points are distinct)
            out[rows] = _circle_radii(pts, np.asarray(idx, dtype=np.int64).reshape(len(rows), k))
        todo = todo[~np.isfinite(out[todo])]
        if len(todo) == 0 or k == len(pts):
            break
    return out


def resting_radii(points) -> np.ndarray:
    """For each point, the smallest ball that rests on it, its nearest neighbour and a third
    point off their line: what the ball must reach across the gap beside the point.

    On an even sampling this is about the spacing; on a line scan it is ½·sqrt(g² + s²) of the
    gap g to the next line (:func:`bridging_radius`): the nearest neighbour lies on the point's
    own line, and the nearest point at least 30° off that line on the next one.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud, n >= 3. Not modified. Exact duplicates count once (a copy shares its
        point's value).

    Returns
    -------
    (n,) float64
        Circumradius of the smallest triangle (point, nearest neighbour, q) with q among the
        point's 256 nearest neighbours and at least 30° off the line of the other two; inf
        where there is none (all neighbours in one line).

    Raises
    ------
    ValueError, TypeError
        ``points`` is not an (n, 3) array of finite real numbers with n >= 3.

    Examples
    --------
    >>> import numpy as np
    >>> lines = np.array([(x, y, 0.0) for x in (0.0, 4.0) for y in np.arange(0.0, 30.0, 3.0)])
    >>> float(np.median(resting_radii(lines)))
    2.5
    """
    pts = as_points(points)
    dup = distinct_rows(pts)
    if dup is None:
        return _resting_distinct(pts)
    if len(dup.keep) < 3:
        return np.full(len(pts), np.inf)
    return _resting_distinct(pts[dup.keep])[dup.inverse]


def _ladder(first: float, last: float) -> tuple:
    """``first``, then radii at most :data:`RADIUS_STEP` apart (equal ratios) up to ``last``;
    ``first`` alone when ``last`` exceeds it by :data:`_LEAST_GAIN` or less."""
    if not last > first * (1.0 + _LEAST_GAIN):
        return (first,)
    steps = max(1, math.ceil(math.log(last / first) / math.log(RADIUS_STEP) - 1e-9))
    ratio = (last / first) ** (1.0 / steps)
    radii = [first * ratio ** i for i in range(steps)] + [last]
    return tuple(float(r) for r in radii)


def auto_radii(points, *, c: float = DEFAULT_RADIUS_FACTOR, d=None, line_gap=None,
               line_spacing=None) -> tuple[float, ...]:
    """Ball radii for ``points``: the paper's r = c·d first, then the larger radii its gaps need.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud, n >= 3 (not modified; not read when ``d``, ``line_gap`` and
        ``line_spacing`` are all given).
    c : float
        The paper's constant (2.5).
    d : float, optional
        The spacing of the paper's rule: the pipeline passes d(P') of the averaged cloud.
        Default d(P), the mean nearest-neighbour distance of the distinct points (what
        :func:`bpa.reconstruct` takes).
    line_gap : float, optional
        The widest gap between scan lines to bridge, as a scanner records it (the platform
        step times the distance from the axis, of the points farthest from it). Where the
        paper's ball, give or take 10 %, bridges :data:`OBLIQUE_GAP_FACTOR` times this gap,
        the paper's radius alone; otherwise the last radius bridges
        :data:`LOST_LINE_GAP_FACTOR` times it (a lost line). Default: measured on the
        cloud, the gap that the :data:`RESTING_QUANTILE` quantile of :func:`resting_radii`
        bridges (:func:`bridged_gap`), with the same rules.
    line_spacing : float, optional
        The distance between neighbouring points along a line (with ``line_gap``). Default:
        the median nearest-neighbour distance.

    Returns
    -------
    tuple of float
        Strictly increasing; the first is c·d; neighbours at most :data:`RADIUS_STEP` apart;
        the last at most :data:`MAX_RADIUS_FACTOR` · c·d. One radius, c·d, where that ball,
        give or take 10 %, already bridges :data:`OBLIQUE_GAP_FACTOR` gaps (an even sampling,
        a scan whose lines are close enough).

    Raises
    ------
    ValueError, TypeError
        Bad ``points``, a ``c``, ``d``, ``line_gap`` or ``line_spacing`` that is not a finite
        number > 0, ``line_spacing`` without ``line_gap``, or a cloud whose points all
        coincide (no spacing).

    Examples
    --------
    >>> import numpy as np
    >>> lines = np.array([(x, y, 0.0) for x in np.arange(0.0, 40.0, 4.0)
    ...                   for y in np.arange(0.0, 30.0, 0.5)])
    >>> [round(r, 3) for r in auto_radii(lines)]    # 2.5 * 0.5, ..., ½·sqrt((2 · 4)² + 0.5²)
    [1.25, 1.843, 2.718, 4.008]
    >>> [round(r, 3) for r in auto_radii(lines, line_gap=4.0, line_spacing=0.5)]
    [1.25, 1.843, 2.718, 4.008]
    """
    c = _positive(c, "c")
    if line_spacing is not None and line_gap is None:
        raise ValueError("line_spacing is used with line_gap only; pass both, or neither")
    needs_points = d is None or line_gap is None or line_spacing is None
    pts = None
    if needs_points:
        pts = as_points(points)
        dup = distinct_rows(pts)
        pts = pts if dup is None else pts[dup.keep]
        if len(pts) < 2:
            raise ValueError("points all coincide: there is no spacing to take a radius from")
    d = distinct_spacing(pts) if d is None else _positive(d, "d")
    if not d > 0:
        raise ValueError("points all coincide: there is no spacing to take a radius from")
    first = c * d
    if line_gap is not None:
        gap = _positive(line_gap, "line_gap")
        s = float(np.median(nearest_neighbour_distances(pts))) if line_spacing is None else \
            _positive(line_spacing, "line_spacing")
    else:
        radii = _resting_distinct(pts) if len(pts) >= 3 else np.zeros(0)
        finite = radii[np.isfinite(radii)]
        if len(finite) == 0:
            return (first,)
        s = float(np.median(nearest_neighbour_distances(pts)))
        gap = bridged_gap(float(np.quantile(finite, RESTING_QUANTILE)), s)
    # whether: the paper's ball, give or take _LEAST_GAIN, falls short of an oblique gap;
    # how far: to a lost line
    if not (gap > 0 and bridging_radius(OBLIQUE_GAP_FACTOR * gap, s) > first * (1.0 + _LEAST_GAIN)):
        return (first,)
    return _ladder(first, min(bridging_radius(LOST_LINE_GAP_FACTOR * gap, s), MAX_RADIUS_FACTOR * first))
