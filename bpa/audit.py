"""Audits of a triangle mesh over a point cloud, as the acceptance checks make them.

One place for the checks that the pipeline's report, the benchmarks and ``bpa bench`` all use
(the tests keep their own brute-force references in ``tests/naive.py``): edge counts (boundary,
non-manifold, misoriented, holes) and the empty-ball guarantee of Ball-Pivoting on a seeded
sample of faces, decided as exact arithmetic on the float64 inputs decides it (a float64 filter
with a rigorous error bound, rational arithmetic for the cases it cannot settle), so that the
audit is at least as exact as the algorithm it judges, far from the origin and on slivers too.

Every edge count of the project comes from one walk over the directed edges
(:func:`_edge_walk`): :func:`boundary_edge_count` for the statistics of a reconstruction,
:func:`boundary_edges` for :meth:`bpa.Mesh.boundary_edges`, and :func:`edge_report`.
"""
from __future__ import annotations

import math
from fractions import Fraction

import numba as nb
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from bpa._config import NUMBA_OPTS
from bpa._validate import as_cloud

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
    label = np.empty(n, dtype=np.int64)
    for v in range(n):   # a loop, not np.full: one Numba library function fewer to compile
        label[v] = -1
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


#: A point is inside a face's ball when |p - c|² < r² · (1 - AUDIT_RTOL) exactly (c the exact
#: centre of the ball through the face's three vertices, on its normal side): points on the
#: sphere (co-spherical ties, duplicates of a vertex) never count, and the audit is looser than
#: the pivoting kernel's own predicate (``EMPTY_BALL_RTOL``), so it never flags a face the
#: algorithm was right to make.
AUDIT_RTOL = 1e-7

#: A face has no ball of radius r when its circumradius ρ has ρ² > r² · (1 + NO_BALL_RTOL)
#: exactly; between r² and that bound the ball is the circumsphere itself (h = 0).
NO_BALL_RTOL = 1e-9

_EPS = np.finfo(np.float64).eps / 2      # unit roundoff
_TINY = 1e-300                           # covers underflow once a face is scaled to about 1
_PAIR_CHUNK = 2_000_000                  # (face, candidate point) pairs decided at a time


def _gamma(k: int) -> float:
    """A bound on the relative error of a k-deep expression, doubled to cover its own rounding."""
    return 2.0 * k * _EPS / (1.0 - k * _EPS)


def _cross_abs(a, b):
    """|a| × |b| in the sense of error bounds: each component as a sum of absolute products."""
    a, b = np.abs(a), np.abs(b)
    return np.stack([a[..., 1] * b[..., 2] + a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] + a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] + a[..., 1] * b[..., 0]], axis=-1)


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _face_terms(points, faces, radius):
    """Per face, scaled by a power of two so that |u|, |v|, r <= 1 (exact): the float values and
    error bounds of N = |u×v|², O (4N·circumcentre), T (no-ball test) and H = 4N(r² - ρ²)."""
    a = points[faces[:, 0]]
    u = points[faces[:, 1]] - a
    v = points[faces[:, 2]] - a
    big = np.maximum(np.maximum(np.abs(u).max(axis=1), np.abs(v).max(axis=1)), radius)
    shift = -np.frexp(big)[1]
    u, v, r = np.ldexp(u, shift[:, None]), np.ldexp(v, shift[:, None]), np.ldexp(radius, shift)
    n, nbar = np.cross(u, v), _cross_abs(u, v)
    N, Nbar = _dot(n, n), _dot(nbar, nbar)
    uu, vv = _dot(u, u), _dot(v, v)
    d = u - v
    dd, ddbar = _dot(d, d), _dot(np.abs(u) + np.abs(v), np.abs(u) + np.abs(v))
    O = vv[:, None] * np.cross(n, u) + uu[:, None] * np.cross(v, n)
    Obar = vv[:, None] * _cross_abs(nbar, u) + uu[:, None] * _cross_abs(v, nbar)
    r2 = r * r
    prod, prodbar = uu * vv * dd, uu * vv * ddbar
    T = prod - 4.0 * N * (r2 + NO_BALL_RTOL * r2)
    Tbar = prodbar + 4.0 * Nbar * (r2 + NO_BALL_RTOL * r2)
    H = 4.0 * N * r2 - prod
    Hbar = 4.0 * Nbar * r2 + prodbar
    return dict(shift=shift, n=n, nbar=nbar, N=N, eN=_gamma(12) * Nbar + _TINY, O=O, Obar=Obar,
                r2=r2, Nbar=Nbar, T=T, eT=_gamma(20) * Tbar + _TINY, H=H, Hbar=Hbar,
                eH=_gamma(20) * Hbar + _TINY)


@nb.njit(**NUMBA_OPTS)
def _pair_kernel(points, faces, fi, pi, shift, n, nbar, N, Nbar, O, Obar, r2, H, Hbar, eH,
                 decided_face, rtol, g12, g24, g64, tiny):
    """(inside, decided) of each pair (face fi[k], point pi[k]) in float64 with rigorous bounds.

    With w the point relative to the face's first vertex (scaled as the face), the point is
    inside iff A < D·sqrt(H) (H >= 0), or A - H/4 < 0 (H < 0: the ball is the circumsphere),
    where A = N|w|² - w·O + rtol·r²·N and D = w·n; each sign is trusted only beyond its bound.
    """
    m = fi.shape[0]
    inside = np.zeros(m, dtype=np.bool_)
    decided = np.zeros(m, dtype=np.bool_)
    for k in range(m):
        f = fi[k]
        if not decided_face[f]:
            continue
        v0 = faces[f, 0]
        w0 = math.ldexp(points[pi[k], 0] - points[v0, 0], shift[f])
        w1 = math.ldexp(points[pi[k], 1] - points[v0, 1], shift[f])
        w2 = math.ldexp(points[pi[k], 2] - points[v0, 2], shift[f])
        ww = w0 * w0 + w1 * w1 + w2 * w2
        b0, b1, b2 = abs(w0), abs(w1), abs(w2)
        A = N[f] * ww - (w0 * O[f, 0] + w1 * O[f, 1] + w2 * O[f, 2]) + rtol * r2[f] * N[f]
        Abar = Nbar[f] * ww + (b0 * Obar[f, 0] + b1 * Obar[f, 1] + b2 * Obar[f, 2]) \
            + rtol * r2[f] * Nbar[f]
        D = w0 * n[f, 0] + w1 * n[f, 1] + w2 * n[f, 2]
        Dbar = b0 * nbar[f, 0] + b1 * nbar[f, 1] + b2 * nbar[f, 2]
        eA = g24 * Abar + tiny
        eD = g12 * Dbar + tiny
        h = H[f]
        if h < 0:  # circumradius in (r, r·sqrt(1 + NO_BALL_RTOL)]: h = 0
            Aeff = A - 0.25 * h
            if math.isfinite(Aeff) and abs(Aeff) > 2.0 * (eA + 0.25 * eH[f]):
                inside[k] = Aeff < 0
                decided[k] = True
            continue
        if not (math.isfinite(A) and math.isfinite(D)):
            continue
        a_neg, a_pos, d_neg, d_pos = A < -eA, A > eA, D < -eD, D > eD
        if (a_neg and d_pos) or (a_pos and d_neg):
            inside[k] = a_neg
            decided[k] = True
        elif (a_neg or a_pos) and not (d_neg or d_pos):
            # D too small to tell its sign: decided when |D|·sqrt(H) cannot move A across zero
            if abs(A) - eA > 2.0 * eD * math.sqrt(Hbar[f]):
                inside[k] = a_neg
                decided[k] = True
        elif a_neg or a_pos:  # A and D of one sign: compare A² with D²H
            Q = A * A - D * D * h
            eQ = g64 * (Abar * Abar + Dbar * Dbar * Hbar[f]) + tiny
            if math.isfinite(Q) and abs(Q) > eQ:
                inside[k] = (Q > 0) if a_neg else (Q < 0)
                decided[k] = True
    return inside, decided


def _pair_inside(points, faces, ft, fi, pi, decided_face):
    """For the pairs (face fi, point pi): (inside, decided), see :func:`_pair_kernel`."""
    return _pair_kernel(points, faces, fi, pi, ft["shift"].astype(np.int64), ft["n"], ft["nbar"],
                        ft["N"], ft["Nbar"], ft["O"], ft["Obar"], ft["r2"], ft["H"], ft["Hbar"],
                        ft["eH"], decided_face, AUDIT_RTOL, _gamma(12), _gamma(24), _gamma(64), _TINY)


def _exact_face(a, b, c, r):
    """Exact (no_ball, terms) of one face from its float64 vertices and radius (Fractions)."""
    F = Fraction
    a, b, c = [F(float(x)) for x in a], [F(float(x)) for x in b], [F(float(x)) for x in c]
    u = [b[i] - a[i] for i in range(3)]
    v = [c[i] - a[i] for i in range(3)]
    n = _xcross(u, v)
    N = _xdot(n, n)
    if N == 0:
        return True, None
    uu, vv = _xdot(u, u), _xdot(v, v)
    d = [u[i] - v[i] for i in range(3)]
    prod = uu * vv * _xdot(d, d)
    r2 = F(float(r)) ** 2
    if prod > 4 * N * r2 * (1 + F(NO_BALL_RTOL)):
        return True, None
    nu, vn = _xcross(n, u), _xcross(v, n)
    O = [vv * nu[i] + uu * vn[i] for i in range(3)]
    return False, (a, n, N, O, 4 * N * r2 - prod, r2)


def _exact_inside(terms, p) -> bool:
    """Exactly: is the float64 point ``p`` strictly inside the face's shrunk ball (AUDIT_RTOL)?"""
    a, n, N, O, H, r2 = terms
    w = [Fraction(float(p[i])) - a[i] for i in range(3)]
    A = N * _xdot(w, w) - _xdot(w, O) + Fraction(AUDIT_RTOL) * r2 * N
    if H < 0:
        return A - H / 4 < 0
    D = _xdot(w, n)
    if A < 0 and D >= 0:
        return True
    if A >= 0 and D <= 0:
        return False
    Q = A * A - D * D * H
    return Q > 0 if A < 0 else Q < 0


def _xcross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _xdot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _candidates(tree, centres, reach):
    """Chunks of (face, point) pairs: every point within ``reach`` of each face's first vertex."""
    counts = np.asarray(tree.query_ball_point(centres, reach, return_length=True), dtype=np.int64)
    start = 0
    while start < len(centres):
        stop = start + 1 + int(np.searchsorted(np.cumsum(counts[start + 1:]), _PAIR_CHUNK))
        lists = tree.query_ball_point(centres[start:stop], reach[start:stop])
        lens = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
        fi = np.repeat(np.arange(start, stop), lens)
        pi = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists]) if lens.sum() else fi
        yield fi, pi
        start = stop


def _ball_status(points, faces, radius, tree):
    """(holds_point, no_ball), both (m,) bool: see :func:`faces_with_nonempty_ball`.

    Decided in float64 where a rigorous error bound allows it (scaled local coordinates, so the
    offset of the cloud from the origin costs nothing), and in exact rational arithmetic on the
    float64 inputs otherwise: the answer is the exact one for the predicates of
    ``AUDIT_RTOL`` and ``NO_BALL_RTOL``.
    """
    m = len(faces)
    rad = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=np.float64), (m,)))
    holds, no_ball = np.zeros(m, dtype=bool), np.zeros(m, dtype=bool)
    if m == 0:
        return holds, no_ball
    if not np.all(np.isfinite(rad) & (rad > 0)):
        raise ValueError("radius must be finite and > 0")
    ft = _face_terms(points, faces, rad)
    finite = np.isfinite(ft["N"]) & np.isfinite(ft["T"]) & np.isfinite(ft["H"]) & np.isfinite(ft["eT"])
    sure_no_ball = finite & (ft["N"] > ft["eN"]) & (ft["T"] > ft["eT"])
    decided_face = (finite & (ft["N"] > ft["eN"]) & (ft["T"] < -ft["eT"])
                    & (np.abs(ft["H"]) > ft["eH"]))
    no_ball |= sure_no_ball
    exact = {}                            # face -> exact terms, for the faces float cannot settle
    for f in np.flatnonzero(~decided_face & ~sure_no_ball):
        nob, terms = _exact_face(*points[faces[f]], rad[f])
        no_ball[f] = nob
        if not nob:
            exact[int(f)] = terms
    live = np.flatnonzero(~no_ball)
    if len(live) == 0:
        return holds, no_ball
    a = points[faces[live, 0]]
    for fi, pi in _candidates(tree, a, 2.0 * rad[live] * (1 + 1e-6)):
        fi = live[fi]
        keep = (pi != faces[fi, 0]) & (pi != faces[fi, 1]) & (pi != faces[fi, 2])
        fi, pi = fi[keep], pi[keep]
        inside, decided = _pair_inside(points, faces, ft, fi, pi, decided_face)
        holds[fi[inside & decided]] = True
        for f, p in zip(fi[~decided].tolist(), pi[~decided].tolist()):
            if holds[f]:
                continue
            if f not in exact:
                exact[f] = _exact_face(*points[faces[f]], rad[f])[1]
            holds[f] = _exact_inside(exact[f], points[p])
    return holds, no_ball


def _ball_inputs(points, faces):
    """``points`` as finite (n, 3) float64 and ``faces`` as (m, 3) int64 indexing them."""
    pts = as_cloud(points).points  # arrays and the clouds users hold; shape checked
    if not np.isfinite(pts).all():
        raise ValueError("points must be finite (no NaN or inf)")
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(pts)):
        raise ValueError(f"faces hold vertex index {int(f.min() if f.min() < 0 else f.max())}, "
                         f"not in 0..{len(pts) - 1}")
    return pts, f


def faces_with_nonempty_ball(points, faces, radius, tree=None):
    """Which faces have no empty ball of ``radius`` on their normal side, decided exactly.

    Parameters
    ----------
    points : (n, 3) float64
    faces : (m, 3) int64
    radius : float or (m,) float64
        The ball radius, one for all faces or one per face (finite, > 0).
    tree : scipy.spatial.cKDTree, optional
        A tree over ``points``, to reuse between calls.

    Returns
    -------
    bad : (m,) bool
        True where the ball through the face's three vertices, on the side of its normal, holds
        another point p, |p - c|² < r²(1 - ``AUDIT_RTOL``), or where no such ball exists (a
        degenerate face, or circumradius ρ with ρ² > r²(1 + ``NO_BALL_RTOL``); up to that bound
        the ball is the circumsphere). Points on the sphere (co-spherical ties, copies of a
        vertex) never count.

    Notes
    -----
    The answer is that of exact arithmetic on the float64 inputs, wherever the cloud lies and
    however thin the face: each face is decided in local coordinates scaled by a power of two,
    with a rigorous bound on the rounding error, and the cases the bound cannot settle are
    decided in rational arithmetic (``fractions.Fraction``). The candidates are the points
    within 2r of the face's first vertex (some 70 per face at the default radius); finding them
    takes most of the time: about 50 µs per face (5 s for the 100,000 faces of a 50,000-point
    sphere), so sample faces with :func:`empty_ball_check` on large meshes.

    Raises
    ------
    ValueError
        Points not finite or not (n, 3), a face index outside them, a radius not finite and > 0.
    """
    points, f = _ball_inputs(points, faces)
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
        radius can touch. Each face is decided exactly, as :func:`faces_with_nonempty_ball`
        decides it.

    Raises
    ------
    ValueError
        As :func:`faces_with_nonempty_ball`.
    """
    pts, f = _ball_inputs(points, faces)
    if len(f) == 0:
        return {"checked": 0, "violations": 0, "no_ball": 0}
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
