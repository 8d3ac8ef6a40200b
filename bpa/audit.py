"""Audits of a triangle mesh over a point cloud, as the acceptance checks make them.

One place for the checks that the pipeline's report, the benchmarks and ``bpa bench`` all use
(the tests keep their own brute-force references in ``tests/naive.py``): edge counts (boundary,
non-manifold, misoriented, holes) and the empty-ball guarantee of Ball-Pivoting on a seeded
sample of faces.
"""
from __future__ import annotations

import numpy as np

__all__ = ["edge_report", "faces_with_nonempty_ball", "empty_ball_check"]


def edge_report(faces) -> dict:
    """Edge counts of a triangle mesh.

    Parameters
    ----------
    faces : (m, 3) array_like of int

    Returns
    -------
    dict
        ``faces``; ``boundary_edges`` (used by one face); ``non_manifold_edges`` (more than
        two); ``misoriented_edges`` (interior edges whose two faces run the same way: 0 means
        consistently oriented); ``holes`` (connected components of the boundary-edge graph,
        i.e. boundary loops, the outer rim of an open surface included).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return {"faces": 0, "boundary_edges": 0, "non_manifold_edges": 0, "misoriented_edges": 0,
                "holes": 0}
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    und, inv, cnt = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True,
                              return_counts=True)
    inv = inv.ravel()
    signed = np.zeros(len(cnt), np.int64)
    np.add.at(signed, inv, np.where(directed[:, 0] < directed[:, 1], 1, -1))
    bnd = und[cnt == 1]
    holes = 0
    if len(bnd):
        ids, local = np.unique(bnd, return_inverse=True)
        local = local.reshape(-1, 2)
        g = coo_matrix((np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(len(ids), len(ids)))
        holes = int(connected_components(g, directed=False)[0])
    return {"faces": int(len(f)), "boundary_edges": int(len(bnd)),
            "non_manifold_edges": int((cnt > 2).sum()),
            "misoriented_edges": int((signed[cnt == 2] != 0).sum()), "holes": holes}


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
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    holds, no_ball = _ball_status(points, f, radius, cKDTree(points) if tree is None else tree)
    return holds | no_ball


def empty_ball_check(points, faces, radii, *, sample: int = 5000, seed: int = 0) -> dict:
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

    Returns
    -------
    dict
        ``checked`` faces; ``violations``: faces whose ball holds another input point (with
        candidate radii: a ball exists for some radius, but none is empty); ``no_ball``: faces
        whose circumradius exceeds every radius (or degenerate faces), which no ball of that
        radius can touch.
    """
    from scipy.spatial import cKDTree

    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return {"checked": 0, "violations": 0, "no_ball": 0}
    pts = np.asarray(points, dtype=np.float64)
    pick = np.random.default_rng(seed).choice(len(f), size=min(int(sample), len(f)), replace=False)
    tree = cKDTree(pts)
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
