"""Closing the holes of a mesh: fill boundary loops with new triangles, smoothed to fit.

:func:`close_holes` finds the boundary loops of an oriented, edge-manifold mesh (what
:func:`bpa.reconstruct` makes), fills each loop of at most ``max_edges`` edges with the
triangulation of least area (Liepa 2003, "Filling holes in meshes", with area as the weight),
refines the patch so that its triangles match the size of the edges around it (centroid
splits and Delaunay edge flips, as Liepa does) and moves the new vertices to the surface of
least bending that meets the old mesh (the bi-Laplacian of the cotangent Laplace-Beltrami
operator zero at each new vertex, the two rings of old vertices around the hole held fixed).
Old vertices and old faces are never changed: the new mesh's first rows are the old ones, in
the old order.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix, diags
from scipy.sparse.linalg import MatrixRankWarning, spsolve

from bpa import _holes_kernels as HK
from bpa._mesh import Mesh
from bpa.audit import edge_report
from bpa.colour import linear_to_srgb, srgb_to_linear

__all__ = ["HoleClosing", "boundary_loops", "close_holes"]

#: Default largest loop (in edges) that :func:`close_holes` fills.
DEFAULT_MAX_EDGES = 200

#: Liepa's density factor: a patch triangle is split at its centroid while sqrt(2) times the
#: distance from the centroid to each corner exceeds the edge length wanted there.
_SPLIT_FACTOR = math.sqrt(2.0)

#: Rounds of splitting and flipping per patch (each round at most triples the triangles; the
#: patch stops growing long before on every hole of the bundled meshes).
_REFINE_ROUNDS = 12

#: Sweeps of Delaunay flips after each round of splits.
_FLIP_SWEEPS = 8

#: Bounds of a cotangent weight (½·cot of the opposite angle): obtuse corners and slivers of
#: the patch as the refinement leaves it must neither flip nor swamp a vertex's neighbours.
_MIN_COTANGENT, _MAX_COTANGENT = 1e-3, 1e3

#: A face is flat (of no area) when twice its area is at most this times its longest edge
#: squared.
_FLAT_FACE = 1e-12


@dataclass(frozen=True)
class HoleClosing:
    """What :func:`close_holes` made and what it left.

    Attributes
    ----------
    mesh : Mesh
        The new mesh: the old vertices then the new ones, the old faces (unchanged, same
        order) then the new ones. ``normals`` of new vertices are the area-weighted normals
        of their faces; ``face_radius`` of new faces is NaN (no ball made them).
    closed : tuple of (k,) int64
        Each loop filled, as vertex indices in the direction of its boundary edges.
    left : tuple of (k,) int64
        Each loop left open.
    left_reasons : tuple of str
        Why each loop of ``left`` was left open (more edges than ``max_edges``, or a single
        triangle that would be closed onto itself).
    faces_added : int
    vertices_added : int
    boundary_edges : int
        Edges used by one face in the new mesh (0 when every hole was closed).
    non_manifold_edges : int
        Edges used by more than two faces in the new mesh (0 by construction).
    misoriented_edges : int
        Edges whose two faces run the same way (0 by construction).
    watertight : bool
        Faces present, no boundary, non-manifold or misoriented edge: a closed, consistently
        oriented surface (trimesh's ``is_watertight`` and ``is_winding_consistent``).
    """

    mesh: Mesh
    closed: tuple
    left: tuple
    left_reasons: tuple
    faces_added: int
    vertices_added: int
    boundary_edges: int
    non_manifold_edges: int
    misoriented_edges: int
    watertight: bool


def _checked_mesh(mesh):
    """(vertices (n, 3) float64, faces (m, 3) int64) of a bpa.Mesh, after checking them."""
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh must be a bpa.Mesh, got {type(mesh).__name__}")
    vertices = np.asarray(mesh.vertices)
    faces = np.asarray(mesh.faces)
    if vertices.dtype.kind not in "iuf" or vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"mesh.vertices must be an (n, 3) array of numbers, got shape "
                         f"{vertices.shape} and dtype {vertices.dtype}")
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        raise ValueError("mesh.vertices contain NaN or infinite coordinates")
    if faces.size == 0:
        return vertices, np.zeros((0, 3), np.int64)
    if faces.dtype.kind not in "iu" or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"mesh.faces must be an (m, 3) array of integers, got shape "
                         f"{faces.shape} and dtype {faces.dtype}")
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"mesh.faces index vertices outside 0..{len(vertices) - 1}")
    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 0] == faces[:, 2]))
    if repeated.any():
        raise ValueError(f"mesh.faces has {int(repeated.sum())} faces that repeat a vertex "
                         f"(first at row {int(np.argmax(repeated))})")
    return vertices, faces


def _half_edges(faces, n):
    """Sorted directed-edge keys, the half-edge of each, and the sorted boundary half-edges.

    Raises ValueError when a directed edge is used twice (the mesh is not oriented and
    edge-manifold, so a loop would have no one side to be filled from)."""
    heads = faces.ravel()
    tails = np.roll(faces, -1, axis=1).ravel()
    keys = heads * n + tails
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    twice = np.flatnonzero(sorted_keys[1:] == sorted_keys[:-1])
    if len(twice):
        a, b = divmod(int(sorted_keys[twice[0]]), n)
        raise ValueError(f"mesh is not oriented and edge-manifold: {len(twice)} directed edges "
                         f"are used by two faces (first {a}->{b}); holes can be closed only on a "
                         f"mesh whose faces agree on their orientation")
    reverse = tails * n + heads
    pos = np.minimum(np.searchsorted(sorted_keys, reverse), len(sorted_keys) - 1)
    boundary = np.flatnonzero(sorted_keys[pos] != reverse).astype(np.int64)
    return sorted_keys, order.astype(np.int64), boundary


def _simple_loops(walk):
    """Split a closed walk of vertices that passes a vertex twice into simple loops."""
    loops, stack, seen = [], [], {}
    for v in walk:
        if v in seen:
            start = seen[v]
            loops.append(np.array(stack[start:], np.int64))
            for u in stack[start + 1:]:
                del seen[u]
            del stack[start + 1:]
        else:
            seen[v] = len(stack)
            stack.append(v)
    if stack:
        loops.append(np.array(stack, np.int64))
    return loops


def _loops(faces, n, sorted_keys, order, boundary):
    """The simple boundary loops, each in the direction of its boundary half-edges."""
    if len(boundary) == 0:
        return []
    succ = HK._next_boundary(faces, n, sorted_keys, order, boundary)
    if (succ < 0).any():
        raise ValueError("mesh has a boundary that does not close into loops")
    heads = faces.ravel()[boundary]
    done = np.zeros(len(boundary), bool)
    loops = []
    for start in range(len(boundary)):
        if done[start]:
            continue
        walk, i = [], start
        while not done[i]:
            done[i] = True
            walk.append(int(heads[i]))
            i = succ[i]
        loops.extend(_simple_loops(walk))
    return loops


def boundary_loops(mesh) -> list:
    """The boundary loops of a mesh, each a simple cycle of vertices.

    Parameters
    ----------
    mesh : Mesh
        Oriented and edge-manifold: no directed edge in two faces.

    Returns
    -------
    list of (k,) int64
        Vertex indices along each loop, in the direction of its boundary edges (the faces
        next to the loop run the same way). A boundary that passes one vertex twice (two holes
        meeting at a corner) gives one loop per hole.

    Raises
    ------
    TypeError
        ``mesh`` is not a :class:`bpa.Mesh`.
    ValueError
        Bad vertices or faces, or a directed edge used by two faces.
    """
    vertices, faces = _checked_mesh(mesh)
    if len(faces) == 0:
        return []
    n = len(vertices)
    return _loops(faces, n, *_half_edges(faces, n))


class _Patch:
    """The triangles filling one loop, refined with new vertices (Liepa's density rule).

    Positions are handled as tuples of floats: the patches are small, and scalar arithmetic
    on tuples is several times faster than on NumPy rows of three."""

    def __init__(self, points, extra, sigma, has_edge):
        self.points, self.extra, self.sigma, self.has_edge = points, extra, sigma, has_edge
        self.n = len(points)
        self._old = {}

    def at(self, v):
        if v >= self.n:
            return self.extra[v - self.n]
        p = self._old.get(v)
        if p is None:
            p = self._old[v] = tuple(self.points[v].tolist())
        return p

    def split(self, tris):
        out, changed = [], False
        for a, b, c in tris:
            pa, pb, pc = self.at(a), self.at(b), self.at(c)
            centre = ((pa[0] + pb[0] + pc[0]) / 3.0, (pa[1] + pb[1] + pc[1]) / 3.0,
                      (pa[2] + pb[2] + pc[2]) / 3.0)
            s = (self.sigma[a] + self.sigma[b] + self.sigma[c]) / 3.0
            if all(_SPLIT_FACTOR * math.dist(centre, p) > max(s, self.sigma[v])
                   for v, p in ((a, pa), (b, pb), (c, pc))):
                x = self.n + len(self.extra)
                self.extra.append(centre)
                self.sigma[x] = s
                out += [[a, b, x], [b, c, x], [c, a, x]]
                changed = True
            else:
                out.append([a, b, c])
        return out, changed

    def _angle(self, at, u, w):
        """The angle at vertex ``at`` of the triangle (at, u, w), in radians."""
        o, p, q = self.at(at), self.at(u), self.at(w)
        d1 = (p[0] - o[0], p[1] - o[1], p[2] - o[2])
        d2 = (q[0] - o[0], q[1] - o[1], q[2] - o[2])
        denom = math.hypot(*d1) * math.hypot(*d2)
        if denom <= 0.0:
            return 0.0
        cos = (d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]) / denom
        return math.acos(max(-1.0, min(1.0, cos)))

    def flip(self, tris):
        """One sweep of Delaunay flips over the patch's inner edges; True when one flipped."""
        owner = {}
        for t, (a, b, c) in enumerate(tris):
            for u, w, opposite in ((a, b, c), (b, c, a), (c, a, b)):
                owner[(u, w)] = (t, opposite)
        flipped, dead, made = False, set(), set()
        for (a, b), (t1, c) in list(owner.items()):
            if a > b:                       # each inner edge once, from its lower vertex
                continue
            other = owner.get((b, a))
            if other is None or t1 in dead or other[0] in dead:
                continue
            t2, d = other
            if c == d or self._angle(c, a, b) + self._angle(d, b, a) <= math.pi + 1e-12:
                continue
            if ((c, d) in owner or (d, c) in owner or (min(c, d), max(c, d)) in made
                    or self.has_edge(c, d)):
                continue
            tris[t1], tris[t2] = [c, a, d], [d, b, c]
            dead.update((t1, t2))
            made.add((min(c, d), max(c, d)))
            flipped = True
        return flipped

    def fan(self, polygon):
        """Triangles from each edge of ``polygon`` to a new vertex at its centroid (used when
        every chord between its corners is an edge of the mesh already)."""
        corners = [self.at(v) for v in polygon]
        x = self.n + len(self.extra)
        self.extra.append(tuple(sum(p[i] for p in corners) / len(corners) for i in range(3)))
        self.sigma[x] = sum(self.sigma[v] for v in polygon) / len(polygon)
        k = len(polygon)
        return [[polygon[i], polygon[(i + 1) % k], x] for i in range(k)]

    def refine(self, tris):
        tris = [list(t) for t in tris]
        for _ in range(_REFINE_ROUNDS):
            tris, changed = self.split(tris)
            if not changed:
                break
            for _ in range(_FLIP_SWEEPS):
                if not self.flip(tris):
                    break
        return tris


def _edge_sigma(vertices, faces):
    """Mean length of the edges at each vertex (Liepa's σ), (n,) float64; 0 where none."""
    a, b = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    lengths = np.linalg.norm(vertices[a] - vertices[b], axis=1)
    total = np.bincount(a, lengths, len(vertices)) + np.bincount(b, lengths, len(vertices))
    count = np.bincount(a, minlength=len(vertices)) + np.bincount(b, minlength=len(vertices))
    return total / np.maximum(count, 1)


def _carried_colours(colors, n, vertices, faces, operator):
    """The vertex colours of the closed mesh: ``colors`` (n, 3) float64 sRGB in 0..1 for the old
    vertices, unchanged, and for the new ones the linear-light colours that make the
    bi-Laplacian ``operator`` of the positions' fairing zero there (built on ``vertices`` when
    None), clipped to the gamut (the bi-Laplacian may overshoot); None stays None."""
    if colors is None:
        return None
    old = np.asarray(colors, dtype=np.float64)
    n_all = len(vertices)
    if n_all == n:
        return old.copy()
    new = np.arange(n, n_all)
    if operator is None:
        operator = _bilaplacian(vertices, faces, new)
    linear = np.concatenate([srgb_to_linear(old, name="mesh.colors"), np.zeros((n_all - n, 3))])
    linear = _solve_fair(linear, operator, new)
    return np.concatenate([old, linear_to_srgb(np.clip(linear[n:], 0.0, 1.0))])


def _cotangent_weights(vertices, faces):
    """Cotangent weight of each half-edge of ``faces``: ½·cot of the angle opposite it, clipped
    to [:data:`_MIN_COTANGENT`, :data:`_MAX_COTANGENT`] (obtuse corners would give negative
    weights, slivers unbounded ones; either can make the fairing system singular), and 0 in
    the faces of no area (:data:`_FLAT_FACE`: three corners on a line, which the least-area
    triangulation of a straight rim makes; they bound no surface, and their cotangents, infinite,
    fold the patch)."""
    a, b = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    opposite = np.roll(faces, -2, axis=1).ravel()
    u, v = vertices[a] - vertices[opposite], vertices[b] - vertices[opposite]
    sine = np.linalg.norm(np.cross(u, v), axis=1)
    cosine = np.einsum("ij,ij->i", u, v)
    cot = np.divide(cosine, sine, out=np.full(len(a), _MAX_COTANGENT), where=sine > 0)
    p = vertices[faces]
    longest = np.max([np.einsum("ij,ij->i", d, d) for d in (p[:, 1] - p[:, 0], p[:, 2] - p[:, 1],
                                                             p[:, 0] - p[:, 2])], axis=0)
    flat = np.repeat(sine.reshape(-1, 3)[:, 0] <= _FLAT_FACE * longest, 3)
    return a, b, np.where(flat, 0.0, 0.5 * np.clip(cot, _MIN_COTANGENT, _MAX_COTANGENT))


def _bilaplacian(vertices, faces, new):
    """The rows at ``new`` of L·L, L the cotangent Laplace-Beltrami operator on the positions
    ``vertices``: (L x)_i = Σ_j w_ij (x_j − x_i) / A_i, A_i a third of the area of the faces
    at i (Meyer, Desbrun, Schröder & Barr 2003; Botsch & Kobbelt 2004 fair holes with it);
    (k, n) CSC. Only the faces around the new vertices and their neighbours are read."""
    n = len(vertices)
    is_new = np.zeros(n, bool)
    is_new[new] = True
    ring = np.zeros(n, bool)
    ring[faces[is_new[faces].any(axis=1)].ravel()] = True   # the new vertices and neighbours
    f = faces[ring[faces].any(axis=1)]                       # every face of ring vertices
    a, b, w = _cotangent_weights(vertices, f)
    weights = csr_matrix(coo_matrix((np.concatenate([w, w]), (np.concatenate([a, b]),
                                                              np.concatenate([b, a]))),
                                    shape=(n, n)))          # duplicates summed: both sides
    third = np.linalg.norm(np.cross(vertices[f[:, 1]] - vertices[f[:, 0]],
                                    vertices[f[:, 2]] - vertices[f[:, 0]]), axis=1) / 6.0
    area = np.bincount(f.ravel(), np.repeat(third, 3), n)
    rows = np.flatnonzero(ring)
    inv_area = np.zeros(n)                                   # rows outside the ring: zero
    inv_area[rows] = 1.0 / np.maximum(area[rows], np.finfo(np.float64).tiny)
    total = np.asarray(weights.sum(axis=1)).ravel()
    laplacian = csr_matrix(diags(inv_area) @ (weights - diags(total)))
    return (laplacian[new] @ laplacian).tocsc()


def _solve_fair(values, bilaplacian, new):
    """``values`` with the rows ``new`` replaced by those that make ``bilaplacian`` (its rows at
    ``new``) zero, every other row held fixed; ``values`` unchanged where the solve fails."""
    fixed = np.ones(len(values), bool)
    fixed[new] = False
    rhs = -(bilaplacian[:, np.flatnonzero(fixed)] @ values[fixed])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MatrixRankWarning)  # a singular system: NaN, kept as is
        solved = np.asarray(spsolve(bilaplacian[:, new].tocsc(), rhs)).reshape(len(new), -1)
    if not np.isfinite(solved).all():
        return values
    out = values.copy()
    out[new] = solved
    return out


def _fair(vertices, faces, new):
    """Positions of the vertices ``new`` on the surface of least bending that meets the rest
    (the cotangent bi-Laplacian zero there, the two rings of old vertices around them held
    fixed, and every other vertex), and the operator solved, (k, n) CSC, for the colours;
    (``vertices``, None) when ``new`` is empty.

    The weights are those of the patch as the refinement left it (flat over the hole). Uniform
    weights would tie each new vertex to the mean of its neighbours whatever their distances:
    the refinement's centroid splits leave vertices of very different valence and the
    triangles of a scan are long along its laser lines, and either bends the patch where the
    surface does not (docs/poses.md, *The patch over what no pose saw*, has the figures)."""
    if len(new) == 0:
        return vertices, None
    operator = _bilaplacian(vertices, faces, new)
    return _solve_fair(vertices, operator, new), operator


def _vertex_normals(vertices, faces, n_old):
    """Area-weighted unit normals of the vertices from ``n_old`` on, from ``faces``."""
    cross = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                     vertices[faces[:, 2]] - vertices[faces[:, 0]])
    acc = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(acc, faces[:, corner], cross)
    acc = acc[n_old:]
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def _chords_in_mesh(loop, n, edge_keys):
    """(k, k) bool: the chord between loop corners i and j is an edge of the mesh already."""
    low = np.minimum.outer(loop, loop)
    high = np.maximum.outer(loop, loop)
    keys = (low * n + high).ravel()
    pos = np.minimum(np.searchsorted(edge_keys, keys), len(edge_keys) - 1)
    return (edge_keys[pos] == keys).reshape(len(loop), len(loop))


def _fill_loops(vertices, faces, loops, max_edges, sorted_keys, order):
    """Triangulate and refine each loop; (new faces, new vertex positions, closed, left, why)."""
    n = len(vertices)
    undirected = np.sort(np.stack([faces.ravel(), np.roll(faces, -1, axis=1).ravel()], 1), 1)
    edge_keys = np.unique(undirected[:, 0] * n + undirected[:, 1])
    added = set()                                            # chords between old vertices

    def has_edge(u, w):
        if u >= n or w >= n:
            return False
        key = min(u, w) * n + max(u, w)
        pos = min(int(np.searchsorted(edge_keys, key)), len(edge_keys) - 1)
        return bool(edge_keys[pos] == key) or key in added

    sigma = dict(enumerate(_edge_sigma(vertices, faces)))
    patch = _Patch(vertices, [], sigma, has_edge)
    new_faces, closed, left, why = [], [], [], []
    for loop in loops:
        k = len(loop)
        if k > max_edges:
            left.append(loop)
            why.append(f"{k} edges, more than max_edges={max_edges}")
            continue
        if k == 3 and _lone_face(faces, loop, n, sorted_keys, order):
            left.append(loop)
            why.append("the loop is the rim of a lone face; closing it would glue a face onto "
                       "its own back")
            continue
        polygon = np.ascontiguousarray(loop[::-1])           # fill on the far side of the rim
        forbidden = _chords_in_mesh(polygon, n, edge_keys)
        for i in range(k):
            for j in range(i + 2, k):
                u, w = int(polygon[i]), int(polygon[j])
                if min(u, w) * n + max(u, w) in added:
                    forbidden[i, j] = forbidden[j, i] = True
        tris = HK._min_area_triangulation(vertices, polygon, forbidden).tolist()
        if not tris:                                         # every chord is taken: a fan
            tris = patch.fan(polygon.tolist())
        refined = patch.refine(tris)
        for a, b, c in refined:
            for u, w in ((a, b), (b, c), (c, a)):
                if u < n and w < n:
                    added.add(min(u, w) * n + max(u, w))
        new_faces.extend(refined)
        closed.append(loop)
    return new_faces, patch.extra, closed, left, why


def _lone_face(faces, loop, n, sorted_keys, order):
    """True when a three-edge loop is the rim of one face (its edges have no other face)."""
    pos = int(np.searchsorted(sorted_keys, loop[0] * n + loop[1]))
    face = faces[order[pos] // 3]
    return bool(np.isin(loop[2], face))


def close_holes(mesh, *, max_edges: int = DEFAULT_MAX_EDGES, smooth: bool = True) -> HoleClosing:
    """Fill the boundary loops of a mesh with new triangles.

    Each loop of at most ``max_edges`` edges gets the triangulation of least area over its
    vertices (no chord that is an edge of the mesh already; where every triangulation needs
    one, a fan around a new vertex at the loop's centroid), refined with new vertices so
    that its triangles are about the size of the edges around the hole, and (``smooth``) the
    new vertices are moved to the surface of least bending that meets the mesh around the
    hole. The new faces run the way their neighbours do, so the mesh stays oriented and
    edge-manifold.

    Parameters
    ----------
    mesh : Mesh
        Oriented and edge-manifold (no directed edge in two faces), as :func:`bpa.reconstruct`
        makes it. Not modified.
    max_edges : int
        Largest loop filled, in edges (>= 3). Larger loops (the open rim of a surface, a
        missing underside) are left and reported. The triangulation costs O(k³) for a loop of
        k edges.
    smooth : bool
        Move the new vertices to fit the surroundings (cotangent bi-Laplacian fairing); False
        keeps them at the centroids where the refinement put them.

    Returns
    -------
    HoleClosing
        The new mesh (old vertices and faces first, unchanged), the loops closed and left,
        and the edge counts and watertightness of the result. A mesh with vertex colours keeps
        them; the new vertices get the colours that make the bi-Laplacian zero there (as their
        positions), interpolated in linear light from the loop around them.

    Raises
    ------
    TypeError
        ``mesh`` is not a :class:`bpa.Mesh`; ``max_edges`` is not an integer.
    ValueError
        ``max_edges`` < 3; vertices not finite; faces out of range or repeating a vertex; a
        directed edge used by two faces.

    Examples
    --------
    >>> import numpy as np, trimesh, bpa
    >>> sphere = trimesh.creation.icosphere(2)
    >>> faces = np.asarray(sphere.faces)[1:]                 # cut a hole: one face
    >>> v = np.asarray(sphere.vertices)
    >>> mesh = bpa.Mesh(v, faces, v.copy(), bpa.ReconstructionStats(), np.zeros(len(faces)))
    >>> result = bpa.close_holes(mesh)
    >>> result.watertight, len(result.closed), bool((result.mesh.faces[:len(faces)] == faces).all())
    (True, 1, True)
    """
    if isinstance(max_edges, (bool, np.bool_)) or not isinstance(max_edges, numbers.Integral):
        raise TypeError(f"max_edges must be an integer, got {max_edges!r}")
    if max_edges < 3:
        raise ValueError(f"max_edges must be at least 3 (the smallest hole), got {max_edges}")
    vertices, faces = _checked_mesh(mesh)
    n = len(vertices)
    if len(faces):
        sorted_keys, order, boundary = _half_edges(faces, n)
        loops = _loops(faces, n, sorted_keys, order, boundary)
    else:
        sorted_keys, order, loops = np.zeros(0, np.int64), np.zeros(0, np.int64), []
    new_faces, extra, closed, left, why = _fill_loops(vertices, faces, loops, int(max_edges),
                                                      sorted_keys, order)
    added = np.asarray(new_faces, np.int64).reshape(-1, 3)
    all_faces = np.concatenate([faces, added]) if len(added) else faces.copy()
    all_vertices = np.concatenate([vertices, np.asarray(extra).reshape(-1, 3)]) if extra else vertices.copy()
    operator = None
    if smooth and extra:
        all_vertices, operator = _fair(all_vertices, all_faces, np.arange(n, len(all_vertices)))
    normals = np.asarray(mesh.normals, dtype=np.float64)
    if len(normals) != n:
        normals = np.zeros((n, 3))
    all_normals = np.concatenate([normals, _vertex_normals(all_vertices, all_faces, n)])
    radius = np.asarray(mesh.face_radius, dtype=np.float64).reshape(-1)
    if len(radius) != len(faces):
        radius = np.full(len(faces), np.nan)
    all_radius = np.concatenate([radius, np.full(len(added), np.nan)])
    report = edge_report(all_faces) if len(all_faces) else {
        "boundary_edges": 0, "non_manifold_edges": 0, "misoriented_edges": 0}
    stats = dataclasses.replace(mesh.stats, boundary_edge_count=report["boundary_edges"]) \
        if dataclasses.is_dataclass(mesh.stats) else mesh.stats
    result = Mesh(all_vertices, all_faces, all_normals, stats, all_radius,
                  colors=_carried_colours(mesh.colors, n, all_vertices, all_faces,
                                          operator))
    watertight = (len(all_faces) > 0 and report["boundary_edges"] == 0
                  and report["non_manifold_edges"] == 0 and report["misoriented_edges"] == 0)
    return HoleClosing(mesh=result, closed=tuple(closed), left=tuple(left),
                       left_reasons=tuple(why), faces_added=int(len(added)),
                       vertices_added=len(extra), boundary_edges=report["boundary_edges"],
                       non_manifold_edges=report["non_manifold_edges"],
                       misoriented_edges=report["misoriented_edges"], watertight=bool(watertight))
