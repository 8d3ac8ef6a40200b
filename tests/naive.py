"""Naive, brute-force references that the fast code is checked against.

Written for clarity, not speed: O(m·n) loops in NumPy, no spatial index, no Numba.
"""
from __future__ import annotations

import numpy as np


def ball_centres(points, faces, radius):
    """Centres of the radius-balls through each face, on the side of its normal.

    Returns (centres (m, 3), ok (m,) bool): ok is False where the face is degenerate or its
    circumradius exceeds the radius.
    """
    a, b, c = (points[faces[:, i]] for i in range(3))
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    n2 = np.einsum("ij,ij->i", n, n)
    ok = n2 > 0
    n2s = np.where(ok, n2, 1.0)
    offset = (np.cross(n, ab) * np.einsum("ij,ij->i", ac, ac)[:, None]
              + np.cross(ac, n) * np.einsum("ij,ij->i", ab, ab)[:, None]) / (2 * n2s[:, None])
    h2 = radius ** 2 - np.einsum("ij,ij->i", offset, offset)
    ok &= h2 >= -1e-9 * radius ** 2
    centre = a + offset + n / np.sqrt(n2s)[:, None] * np.sqrt(np.clip(h2, 0, None))[:, None]
    return centre, ok


def empty_ball_violations(points, faces, radius, rtol=1e-7):
    """Indices of faces whose ball (normal side) holds another input point, by brute force."""
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    centre, ok = ball_centres(points, faces, radius)
    bad = list(np.flatnonzero(~ok))
    lim = radius ** 2 * (1 - rtol)
    for f in np.flatnonzero(ok):
        d2 = ((points - centre[f]) ** 2).sum(axis=1)
        d2[faces[f]] = np.inf
        if (d2 < lim).any():
            bad.append(int(f))
    return np.array(sorted(bad), dtype=np.int64)


def edge_report(faces):
    """Counts of boundary, non-manifold and misoriented edges, by a dictionary over edges."""
    uses = {}
    for f in np.asarray(faces, dtype=np.int64):
        for i in range(3):
            u, w = int(f[i]), int(f[(i + 1) % 3])
            uses.setdefault((min(u, w), max(u, w)), []).append((u, w))
    boundary = sum(1 for v in uses.values() if len(v) == 1)
    nonmanifold = sum(1 for v in uses.values() if len(v) > 2)
    misoriented = sum(1 for v in uses.values() if len(v) == 2 and v[0] == v[1])
    return {"boundary": boundary, "nonmanifold": nonmanifold, "misoriented": misoriented,
            "edges": len(uses)}


def normal_disagreements(points, normals, faces):
    """Faces whose normal has a non-positive dot product with any of its vertices' normals."""
    a, b, c = (points[faces[:, i]] for i in range(3))
    fn = np.cross(b - a, c - a)
    dots = np.stack([np.einsum("ij,ij->i", fn, normals[faces[:, i]]) for i in range(3)], 1)
    return np.flatnonzero((dots <= 0).any(axis=1))


def nearest_neighbour_distances(points):
    """Distance from each point to its nearest other point, O(n²)."""
    p = np.asarray(points, dtype=np.float64)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return np.sqrt(d2.min(axis=1))
