"""Normal estimation for clouds that come without normals.

PCA over the k nearest neighbours gives each point an unoriented normal (the direction of least
variance). Orientation then comes from the caller's viewpoints (a scanner knows where each camera
was) or, failing that, from propagation along a minimum spanning tree of the neighbour graph
(Hoppe et al. 1992), with each connected component's root pointed away from its centroid.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from bpa._config import NORMAL_NEIGHBOURS, NUMBA_OPTS
from bpa._grid import distinct_rows
from bpa._validate import as_points

__all__ = ["estimate_normals"]


def _pca_normals(points, neighbours):
    """PCA normal of each row of ``neighbours`` ((m, k) indices into ``points``): (m, 3)."""
    n = len(neighbours)
    normals = np.empty((n, 3))
    chunk = 65536
    for s in range(0, n, chunk):
        idx = neighbours[s:s + chunk]
        nbh = points[idx]                                # (c, k, 3)
        centred = nbh - nbh.mean(axis=1, keepdims=True)
        cov = np.einsum("cki,ckj->cij", centred, centred)
        _, vecs = np.linalg.eigh(cov)                    # ascending eigenvalues
        normals[s:s + chunk] = vecs[:, :, 0]
    return normals


@nb.njit(**NUMBA_OPTS)
def _propagate_signs(indptr, indices, normals, roots, sign):
    """Breadth-first over the (symmetric) tree from each root, flipping to agree with the parent."""
    n = normals.shape[0]
    visited = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    for r in roots:
        if visited[r]:
            continue
        visited[r] = True
        head = 0
        tail = 0
        queue[tail] = r
        tail += 1
        while head < tail:
            u = queue[head]
            head += 1
            for p in range(indptr[u], indptr[u + 1]):
                w = indices[p]
                if visited[w]:
                    continue
                visited[w] = True
                d = (normals[u, 0] * normals[w, 0] + normals[u, 1] * normals[w, 1]
                     + normals[u, 2] * normals[w, 2])
                sign[w] = sign[u] if d >= 0.0 else -sign[u]
                queue[tail] = w
                tail += 1


def _mst_forest(normals, neighbours):
    """Minimum spanning forest of the k-nearest-neighbour graph, weighted 1 - |cos| of the
    normals: (symmetric CSR tree, number of components, component label per point).

    ``neighbours`` (n, k): row i lists point i itself, then its neighbours; entries < 0 are
    left out (:mod:`bpa.distributed` drops the points of a tile whose neighbours it does not
    know exactly).
    """
    n, k = neighbours.shape
    rows = np.repeat(np.arange(n), k - 1)
    cols = neighbours[:, 1:].ravel()
    if (cols < 0).any():
        keep = cols >= 0
        rows, cols = rows[keep], cols[keep]
    dots = np.abs(np.einsum("ij,ij->i", normals[rows], normals[cols]))
    # 1 - |cos| is 0 for parallel normals, and scipy drops explicit zeros: keep a floor
    weights = 1.0 - dots + 1e-9
    graph = coo_matrix((weights, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    tree = minimum_spanning_tree(graph)
    tree = (tree + tree.T).tocsr()
    ncomp, labels = connected_components(tree, directed=False)
    return tree, ncomp, labels


def _propagate(tree, normals, roots, sign):
    """Signs (in place) that agree along ``tree`` with each root's sign."""
    _propagate_signs(tree.indptr.astype(np.int64), tree.indices.astype(np.int64),
                     np.ascontiguousarray(normals), np.asarray(roots, dtype=np.int64), sign)


def _orient_toward(normals, toward):
    """PCA normals turned toward where their points were seen from (flipped in place).

    Parameters
    ----------
    normals : (m, 3) float64
        Unoriented unit normals (PCA eigenvectors); rows that point away are negated in place.
    toward : (m, 3) float64
        A direction from each point toward its viewer: ``viewpoint - point``, or a scanner's
        per-point view direction.

    Returns
    -------
    (m, 3) float64
        ``normals``, with ``normal · toward >= 0``. Not divided by their lengths again: LAPACK's
        eigenvectors are unit to rounding, and a second division would only move the last bit
        (and the camera clouds' normals, which the scan loop estimates here, with it).
    """
    flip = np.einsum("ij,ij->i", normals, toward) < 0
    normals[flip] *= -1.0
    return normals


def _toward_viewpoints(points, viewpoints):
    """(m, 3) directions from ``points`` toward ``viewpoints`` ((3,) or (m, 3), checked)."""
    return np.broadcast_to(viewpoints, points.shape) - points


def _orient_mst(points, normals, neighbours):
    n = len(neighbours)
    tree, ncomp, labels = _mst_forest(normals, neighbours)
    # root of each component: its point farthest from the component's centroid, whose outward
    # normal points away from that centroid
    counts = np.bincount(labels, minlength=ncomp).astype(np.float64)
    centroid = np.stack([np.bincount(labels, points[:, a], ncomp) for a in range(3)], 1) / counts[:, None]
    dist = np.linalg.norm(points - centroid[labels], axis=1)
    order = np.lexsort((-dist, labels))
    first = np.searchsorted(labels[order], np.arange(ncomp))
    roots = order[first]
    sign = np.ones(n)
    out_dir = points[roots] - centroid[labels[roots]]
    root_dot = np.einsum("ij,ij->i", normals[roots], out_dir)
    sign[roots] = np.where(root_dot < 0, -1.0, 1.0)
    _propagate(tree, normals, roots, sign)
    return normals * sign[:, None]


def estimate_normals(points, *, k: int = NORMAL_NEIGHBOURS, viewpoints=None,
                     view_dirs=None) -> np.ndarray:
    """Estimate unit normals by PCA and orient them consistently.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud; n >= 3. Not modified.
    k : int
        Neighbours per PCA fit (including the point itself), at least 3.
    viewpoints : (3,) or (n, 3) array_like of float, optional
        Where the point was seen from (a camera centre). Normals are turned toward it. Without
        viewpoints, signs propagate along a minimum spanning tree of the k-nearest-neighbour
        graph, each component's root pointing away from the component's centroid (outward on
        closed surfaces).
    view_dirs : (n, 3) array_like of float, optional
        Instead of ``viewpoints``: a direction from each point toward the camera that saw it
        (need not be unit), as a scanner records it (``triangulation.CameraPoints.view_dirs``).
        Normals are turned so that ``normal · view_dir >= 0``.

    Returns
    -------
    normals : (n, 3) float64
        Unit normals (to rounding: oriented PCA eigenvectors are not divided again). Exact
        duplicates (rows equal in all three coordinates) are fitted once, over the k nearest
        distinct points, and share that normal (turned toward each copy's own viewer when
        ``viewpoints`` or ``view_dirs`` are given): copies would otherwise fill a point's
        neighbourhood with itself, and the cost stays O(n log n) however many copies there
        are. A cloud without duplicates gets the same normals as the plain fit.

    Raises
    ------
    ValueError
        Bad ``points``, ``k`` < 3, ``viewpoints`` or ``view_dirs`` of the wrong shape, not
        finite, or (``view_dirs``) of zero length; both ``viewpoints`` and ``view_dirs`` given.
    TypeError
        ``points`` or ``view_dirs`` do not hold real numbers.

    Examples
    --------
    >>> import numpy as np, bpa
    >>> rng = np.random.default_rng(0)
    >>> p = rng.normal(size=(500, 3)); p /= np.linalg.norm(p, axis=1, keepdims=True)
    >>> n = bpa.estimate_normals(p)
    >>> bool((np.einsum('ij,ij->i', n, p) > 0.9).mean() > 0.95)
    True
    """
    pts = as_points(points)
    if not isinstance(k, (int, np.integer)) or k < 3:
        raise ValueError(f"k must be an integer >= 3, got {k!r}")
    return _estimated(pts, k, _viewer_directions(pts, viewpoints, view_dirs), distinct_rows(pts))


def _viewer_directions(pts, viewpoints, view_dirs):
    """(n, 3) directions from each checked point toward its viewer, or None; checks both."""
    n = len(pts)
    if viewpoints is not None and view_dirs is not None:
        raise ValueError("give viewpoints or view_dirs, not both")
    toward = None
    if view_dirs is not None:
        toward = as_points(view_dirs, "view_dirs", min_points=0)
        if toward.shape != pts.shape:
            raise ValueError(f"view_dirs must have the shape of points {pts.shape}, got {toward.shape}")
        if (np.einsum("ij,ij->i", toward, toward) == 0.0).any():
            raise ValueError("view_dirs contains zero-length vectors")
    elif viewpoints is not None:
        vp = np.asarray(viewpoints, dtype=np.float64)
        if vp.shape not in ((3,), (n, 3)):
            raise ValueError(f"viewpoints must have shape (3,) or ({n}, 3), got {vp.shape}")
        if not np.isfinite(vp).all():
            raise ValueError("viewpoints contain NaN or infinite values")
        toward = _toward_viewpoints(pts, vp)
    return toward


def _estimated(pts, k, toward, dup):
    """PCA normals of checked ``pts``, turned toward ``toward`` (or along the MST), with ``dup``
    from :func:`bpa._grid.distinct_rows` (None: no exact duplicates)."""
    if dup is None:
        return _pca_oriented(pts, k, toward)
    # exact duplicates: one fit per distinct point, shared by its copies (each copy still
    # turned toward its own viewer); a cKDTree over many copies is quadratic, and copies
    # would fill the neighbourhoods with one point
    distinct = pts[dup.keep]
    if toward is None:
        return _pca_oriented(distinct, k, None)[dup.inverse]
    return _orient_toward(_pca_normals_of(distinct, k)[0][dup.inverse], toward)


def _pca_normals_of(pts, k):
    """Unoriented PCA normals of ``pts`` (n, 3) over their ``min(k, n)`` nearest neighbours,
    and the neighbours (n, k) int64, row i starting with i."""
    n = len(pts)
    k = int(min(k, n))
    _, neighbours = cKDTree(pts).query(pts, k=k, workers=-1)
    neighbours = np.asarray(neighbours, dtype=np.int64).reshape(n, k)
    return _pca_normals(pts, neighbours), neighbours


def _pca_oriented(pts, k, toward):
    """PCA normals of ``pts``, turned toward ``toward`` or else oriented along the MST."""
    normals, neighbours = _pca_normals_of(pts, k)
    if toward is not None:
        return _orient_toward(normals, toward)
    normals = _orient_mst(pts, normals, neighbours)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)
