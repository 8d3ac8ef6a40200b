"""Audits of a triangle mesh over a point cloud, as the acceptance checks make them.

One place for the checks that the pipeline's report, the benchmarks and ``bpa bench`` all use
(the tests keep their own brute-force references in ``tests/naive.py``): edge counts (boundary,
non-manifold, misoriented, holes) and the empty-ball guarantee of Ball-Pivoting on a seeded
sample of faces.

Every edge count of the project comes from one walk over the directed edges
(:func:`_edge_walk`): :func:`boundary_edge_count` for the statistics of a reconstruction,
:func:`boundary_edges` for :meth:`bpa.Mesh.boundary_edges`, and :func:`edge_report`.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from bpa._config import NUMBA_OPTS

__all__ = ["edge_report", "boundary_edge_count", "boundary_edges", "faces_with_nonempty_ball",
           "empty_ball_check"]

# what _edge_walk counts, by index
_DIRECTED_BOUNDARY = 0   # directed edges u→w of which no w→u exists
_BOUNDARY = 1            # undirected edges used by one face
_NON_MANIFOLD = 2        # undirected edges used by more than two faces
_MISORIENTED = 3         # undirected edges used by two faces running the same way


@nb.njit(**NUMBA_OPTS)
def _directed_csr(faces, n):
    """The directed edges of ``faces`` by their first vertex (CSR): (vertex, start, to).

    Vertices are renumbered by first use: faces come slab by slab in pivoting order, so the new
    numbers are spatially coherent and the lookups of :func:`_edge_walk` stay in cache (in the
    caller's numbering, random on a shuffled cloud, they missed it: 19 s for 38 M faces).
    ``vertex[i]`` is the caller's index of new vertex i. About 56 bytes per face and 8 per
    vertex (no sort of all edges).
    """
    m = faces.shape[0]
    label = np.full(n, -1, dtype=np.int64)
    local = np.empty((m, 3), dtype=np.int64)
    used = 0
    for f in range(m):
        for k in range(3):
            v = faces[f, k]
            if label[v] < 0:
                label[v] = used
                used += 1
            local[f, k] = label[v]
    vertex = np.empty(used, dtype=np.int64)
    for v in range(n):
        if label[v] >= 0:
            vertex[label[v]] = v
    start = np.zeros(used + 1, dtype=np.int64)
    for f in range(m):
        for k in range(3):
            start[local[f, k] + 1] += 1
    for v in range(used):
        start[v + 1] += start[v]
    fill = start[:used].copy()
    to = np.empty(3 * m, dtype=np.int64)
    for f in range(m):
        for k in range(3):
            u = local[f, k]
            to[fill[u]] = local[f, (k + 1) % 3]
            fill[u] += 1
    return vertex, start, to


@nb.njit(**NUMBA_OPTS)
def _edge_walk(vertex, start, to, pairs):
    """Visit each undirected edge once; return the counts indexed by ``_DIRECTED_BOUNDARY`` etc.

    When ``pairs`` has rows, the edges used by one face are written into it as (low, high)
    caller indices (it must have room for all of them: call once with an empty array to count).
    """
    counts = np.zeros(4, dtype=np.int64)
    nb_pairs = 0
    for u in range(start.shape[0] - 1):
        for e in range(start[u], start[u + 1]):
            w = to[e]
            fwd = 0            # uses u→w, counted at the first of them only
            first = True
            for e2 in range(start[u], start[u + 1]):
                if to[e2] == w:
                    if e2 < e:
                        first = False
                        break
                    fwd += 1
            if not first:
                continue
            bwd = 0            # uses w→u
            if w != u:
                for e2 in range(start[w], start[w + 1]):
                    if to[e2] == u:
                        bwd += 1
                if u > w and bwd > 0:
                    continue   # visited from w
            uses = fwd + bwd
            if bwd == 0 and w != u:   # a loop u→u is its own reverse
                counts[_DIRECTED_BOUNDARY] += fwd
            if uses == 1:
                counts[_BOUNDARY] += 1
                if pairs.shape[0] > 0:
                    a, b = vertex[u], vertex[w]
                    pairs[nb_pairs, 0] = min(a, b)
                    pairs[nb_pairs, 1] = max(a, b)
                    nb_pairs += 1
            elif uses > 2:
                counts[_NON_MANIFOLD] += 1
            elif uses == 2 and bwd != 1:   # both uses run the same way
                counts[_MISORIENTED] += 1
    return counts


def _faces(faces) -> np.ndarray:
    f = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    if f.size and f.min() < 0:
        raise ValueError(f"faces must hold vertex indices >= 0, got {int(f.min())}")
    return f


def _walk(f, n_points, want_pairs):
    """(counts, boundary pairs or None) of the (m, 3) int64 faces ``f``, m > 0."""
    n = int(f.max()) + 1 if n_points is None else int(n_points)
    if f.max() >= n:
        raise ValueError(f"faces hold vertex index {int(f.max())}, not below n_points = {n}")
    vertex, start, to = _directed_csr(f, n)
    counts = _edge_walk(vertex, start, to, np.zeros((0, 2), np.int64))
    if not want_pairs:
        return counts, None
    pairs = np.empty((int(counts[_BOUNDARY]), 2), np.int64)
    if len(pairs):
        _edge_walk(vertex, start, to, pairs)
    return counts, pairs


def boundary_edge_count(faces, n_points: int | None = None) -> int:
    """Directed edges u→w of ``faces`` whose reverse w→u is not an edge.

    On an oriented, edge-manifold mesh (what :func:`bpa.reconstruct` makes) these are its
    boundary edges, each counted once. Linear time, about 56 bytes per face and 8 per vertex.

    Parameters
    ----------
    faces : (m, 3) array_like of int
        Vertex indices >= 0.
    n_points : int, optional
        Number of vertices (indices are below it); default ``faces.max() + 1``.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        A negative vertex index, or one not below ``n_points``.

    Examples
    --------
    >>> from bpa.audit import boundary_edge_count
    >>> boundary_edge_count([[0, 1, 2], [0, 2, 3]])
    4
    """
    f = _faces(faces)
    if len(f) == 0:
        return 0
    return int(_walk(f, n_points, False)[0][_DIRECTED_BOUNDARY])


def boundary_edges(faces) -> np.ndarray:
    """The undirected edges used by exactly one face.

    Parameters
    ----------
    faces : (m, 3) array_like of int
        Vertex indices >= 0.

    Returns
    -------
    (b, 2) int64
        Each edge as (low, high) vertex index; rows sorted lexicographically.

    Raises
    ------
    ValueError
        A negative vertex index.

    Examples
    --------
    >>> from bpa.audit import boundary_edges
    >>> boundary_edges([[0, 1, 2], [0, 2, 3]]).tolist()
    [[0, 1], [0, 3], [1, 2], [2, 3]]
    """
    f = _faces(faces)
    if len(f) == 0:
        return np.zeros((0, 2), np.int64)
    pairs = _walk(f, None, True)[1]
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def edge_report(faces) -> dict:
    """Edge counts of a triangle mesh.

    Parameters
    ----------
    faces : (m, 3) array_like of int
        Vertex indices >= 0.

    Returns
    -------
    dict
        ``faces``; ``boundary_edges`` (used by one face); ``non_manifold_edges`` (more than
        two); ``misoriented_edges`` (interior edges whose two faces run the same way: 0 means
        consistently oriented); ``holes`` (connected components of the boundary-edge graph,
        i.e. boundary loops, the outer rim of an open surface included).

    Raises
    ------
    ValueError
        A negative vertex index.
    """
    f = _faces(faces)
    if len(f) == 0:
        return {"faces": 0, "boundary_edges": 0, "non_manifold_edges": 0, "misoriented_edges": 0,
                "holes": 0}
    counts, bnd = _walk(f, None, True)
    holes = 0
    if len(bnd):
        ids, local = np.unique(bnd, return_inverse=True)
        local = local.reshape(-1, 2)
        g = coo_matrix((np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(len(ids), len(ids)))
        holes = int(connected_components(g, directed=False)[0])
    return {"faces": int(len(f)), "boundary_edges": int(counts[_BOUNDARY]),
            "non_manifold_edges": int(counts[_NON_MANIFOLD]),
            "misoriented_edges": int(counts[_MISORIENTED]), "holes": holes}


def _ball_status(points, faces, radius, tree):
    """(holds_point, no_ball), both (m,) bool: see :func:`faces_with_nonempty_ball`."""
    f = faces
    rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(f),))
    a, b, c = points[f[:, 0]], points[f[:, 1]], points[f[:, 2]]
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    n2 = np.einsum("ij,ij->i", n, n)
    good = n2 > 0
    n2 = np.where(good, n2, 1.0)
    off = (np.cross(n, ab) * np.einsum("ij,ij->i", ac, ac)[:, None]
           + np.cross(ac, n) * np.einsum("ij,ij->i", ab, ab)[:, None]) / (2 * n2[:, None])
    h2 = rad * rad - np.einsum("ij,ij->i", off, off)
    no_ball = ~good | (h2 < -1e-9 * rad * rad)
    centre = a + off + n / np.sqrt(n2)[:, None] * np.sqrt(np.clip(h2, 0, None))[:, None]
    inside = tree.query_ball_point(centre, rad * (1 - 1e-7), return_length=True)
    return (np.asarray(inside) > 0) & ~no_ball, no_ball


def faces_with_nonempty_ball(points, faces, radius, tree=None):
    """Which faces have no empty ball of ``radius`` on their normal side.

    Parameters
    ----------
    points : (n, 3) float64
    faces : (m, 3) int64
    radius : float or (m,) float64
        The ball radius, one for all faces or one per face.
    tree : scipy.spatial.cKDTree, optional
        A tree over ``points``, to reuse between calls.

    Returns
    -------
    bad : (m,) bool
        True where the ball through the face's three vertices, on the side of its normal, holds
        another point (1e-7 relative slack), or where no such ball exists (circumradius larger
        than the radius, or a degenerate face).
    """
    points = np.asarray(points, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    holds, no_ball = _ball_status(points, f, radius, cKDTree(points) if tree is None else tree)
    return holds | no_ball


def empty_ball_check(points, faces, radii, *, sample: int = 5000, seed: int = 0,
                     tree=None) -> dict:
    """Check Ball-Pivoting's guarantee on a seeded sample of faces.

    Parameters
    ----------
    points : (n, 3) float64
    faces : (m, 3) int64
    radii : float, (m,) float64, or tuple/list of float
        The radius of each face's ball: one for all, one per face (``Mesh.face_radius``), or a
        tuple of candidate radii for an implementation that does not say which pass made a
        face (a face then passes if its ball of any of them is empty).
    sample, seed : int
        How many faces to check, and the seed that picks them.
    tree : scipy.spatial.cKDTree, optional
        A tree over ``points``, to reuse between calls on the same cloud.

    Returns
    -------
    dict
        ``checked`` faces; ``violations``: faces whose ball holds another input point (with
        candidate radii: a ball exists for some radius, but none is empty); ``no_ball``: faces
        whose circumradius exceeds every radius (or degenerate faces), which no ball of that
        radius can touch.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return {"checked": 0, "violations": 0, "no_ball": 0}
    pts = np.asarray(points, dtype=np.float64)
    pick = np.random.default_rng(seed).choice(len(f), size=min(int(sample), len(f)), replace=False)
    tree = cKDTree(pts) if tree is None else tree
    if isinstance(radii, (tuple, list)):
        empty_any = np.zeros(len(pick), dtype=bool)
        ball_any = np.zeros(len(pick), dtype=bool)
        for r in radii:
            holds, no_ball = _ball_status(pts, f[pick], float(r), tree)
            empty_any |= ~holds & ~no_ball
            ball_any |= ~no_ball
        violations = ball_any & ~empty_any
        no_ball = ~ball_any
    else:
        r = np.asarray(radii, dtype=np.float64)
        violations, no_ball = _ball_status(pts, f[pick], r if r.ndim == 0 else r[pick], tree)
    return {"checked": int(len(pick)), "violations": int(violations.sum()),
            "no_ball": int(no_ball.sum())}
