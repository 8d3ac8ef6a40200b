"""The public Ball-Pivoting entry point: validation, neighbour grid, radius passes, growth.

The work itself happens in :mod:`bpa._kernels`; this module validates the input, builds the
bucket-sorted grid once per radius, owns the growable state arrays and turns the kernels'
counters into :class:`~bpa._mesh.ReconstructionStats`.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from bpa import _kernels as K
from bpa._config import DEFAULT_RADIUS_FACTOR
from bpa._grid import build_grid
from bpa._mesh import Mesh, ReconstructionStats
from bpa._validate import as_normals, as_points, as_radii

__all__ = ["reconstruct", "mean_spacing"]

# Pivots and seed steps per kernel call: large enough that call overhead is invisible, small
# enough that a progress bar moves and Ctrl-C is honoured within a fraction of a second.
_BUDGET = 200_000


def mean_spacing(points: np.ndarray) -> float:
    """Mean distance from each point to its nearest other point, d(P) (0.0 when all coincide)."""
    dist, _ = cKDTree(points).query(points, k=2, workers=-1)
    return float(np.mean(dist[:, 1]))


class _State:
    """Growable arrays of the front and the mesh, shared by successive kernel calls."""

    def __init__(self, n: int):
        faces = 2 * n + 64
        self.faces = np.empty((faces, 3), dtype=np.int64)
        self._alloc_edges(3 * faces)
        self.v_head = np.full(n, -1, dtype=np.int64)
        self.v_used = np.zeros(n, dtype=np.bool_)
        self.sc = np.zeros(K.NSC, dtype=np.int64)
        self.counters = np.zeros(K.NCOUNTERS, dtype=np.int64)
        self.nb_ids = np.empty(8192, dtype=np.int64)
        self.nb_d2 = np.empty(8192, dtype=np.float64)

    def _alloc_edges(self, cap: int, old=None):
        new = dict(
            he_from=np.empty(cap, np.int64), he_to=np.empty(cap, np.int64),
            he_opp=np.empty(cap, np.int64), he_next=np.empty(cap, np.int64),
            he_state=np.empty(cap, np.int8), he_center=np.empty((cap, 3), np.float64),
            queue=np.empty(cap, np.int64),
        )
        if old is not None:
            m = int(self.sc[K.SC_NHE])
            for key in ("he_from", "he_to", "he_opp", "he_next", "he_state", "he_center"):
                new[key][:m] = getattr(self, key)[:m]
            # unroll the ring buffer into the new queue
            head, count, q = int(self.sc[K.SC_QHEAD]), int(self.sc[K.SC_QCOUNT]), self.queue
            new["queue"][:count] = q[(head + np.arange(count)) % q.shape[0]]
            self.sc[K.SC_QHEAD] = 0
        for key, value in new.items():
            setattr(self, key, value)

    def grow(self):
        if self.sc[K.SC_NFACES] + 1 > self.faces.shape[0]:
            faces = np.empty((2 * self.faces.shape[0], 3), dtype=np.int64)
            faces[: self.faces.shape[0]] = self.faces
            self.faces = faces
        if self.sc[K.SC_NHE] + 3 > self.he_from.shape[0]:
            self._alloc_edges(2 * self.he_from.shape[0], old=True)

    def run(self, pts, nrm, rho, grid, progress):
        while True:
            status = K.advance(pts, nrm, rho, grid.points, grid.ids, grid.cell_start,
                               grid.table_keys, grid.table_cells, grid.geometry, grid.dims,
                               self.faces, self.he_from, self.he_to, self.he_opp, self.he_next,
                               self.he_state, self.he_center, self.v_head, self.v_used,
                               self.queue, self.sc, self.counters, self.nb_ids, self.nb_d2,
                               _BUDGET)
            if status == K.STATUS_DONE:
                return
            if status == K.STATUS_FULL:
                self.grow()
            if progress is not None:
                progress(int(self.sc[K.SC_NFACES]))


def _progress_bar(enabled, n):
    if not enabled:
        return None, None
    from tqdm.auto import tqdm

    bar = tqdm(total=2 * n, unit="face", desc="ball pivoting", leave=False)

    def update(faces):
        bar.total = max(bar.total, faces)
        bar.update(faces - bar.n)

    return bar, update


def reconstruct(points, radii=None, *, normals=None, viewpoints=None,
                radius_factor: float = DEFAULT_RADIUS_FACTOR, progress: bool = False) -> Mesh:
    """Reconstruct a triangle mesh from a point cloud with the Ball-Pivoting Algorithm.

    Bernardini, Mittleman, Rushmeier, Silva, Taubin (1999): a ball of radius ρ that touches
    three points and holds no other point makes a triangle; the ball pivots about the edges of
    the growing mesh until it touches a new point; when no edge can pivot, a new seed triangle
    is searched; then the next, larger radius re-opens the boundary edges and seeds again.

    Parameters
    ----------
    points : (n, 3) array_like of float
        The cloud, n >= 3. Never modified or reordered: faces index it as given.
    radii : float or sequence of float, optional
        Ball radii, positive and strictly increasing, one pass each. ``None`` takes the paper's
        rule r = c·d(P), with d(P) the average minimum (nearest-neighbour) distance and
        c = ``radius_factor`` (2.5, the best value of Koyuncu & Küllü's set (a)).
    normals : (n, 3) array_like of float, optional
        Oriented vertex normals (normalised here; zero length is an error). ``None`` estimates
        them (PCA over 16 neighbours), oriented toward ``viewpoints`` if given, otherwise by
        propagation over a minimum spanning tree.
    viewpoints : (3,) or (n, 3) array_like of float, optional
        Where each point was seen from; only used when ``normals`` is None.
    radius_factor : float
        c in r = c·d(P) when ``radii`` is None.
    progress : bool
        Show a progress bar (tqdm) while pivoting.

    Returns
    -------
    Mesh
        ``faces`` (m, 3) int64 counter-clockwise seen from the normal side. Guarantees: every
        face's ρ-ball on its normal side touches its three vertices and holds no input point
        (ρ the radius of the pass that made it; on co-spherical ties, points on the sphere do
        not count as inside); every face agrees with its three vertex normals (positive dot
        product); every undirected edge is used by at most two faces, in opposite directions
        (edge-manifold, consistently oriented). ``stats`` says what happened and, for an empty
        mesh, why.

    Raises
    ------
    ValueError
        ``points`` not of shape (n, 3), fewer than 3 points, NaN or infinite coordinates;
        ``radii`` not positive, not finite or not increasing; ``normals`` of another shape,
        non-finite or of zero length; ``radius_factor`` not positive.
    TypeError
        Non-numeric input.

    Examples
    --------
    >>> import numpy as np, bpa
    >>> g = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0), [0.0]), -1).reshape(-1, 3)
    >>> mesh = bpa.reconstruct(g, 0.8, normals=np.tile([0.0, 0.0, 1.0], (100, 1)))
    >>> mesh.faces.shape
    (162, 3)
    """
    t_start = time.perf_counter()
    timings = {}
    pts = as_points(points)
    caller_points = points if isinstance(points, np.ndarray) else pts
    n = len(pts)
    if not (np.isfinite(radius_factor) and radius_factor > 0):
        raise ValueError(f"radius_factor must be a positive number, got {radius_factor!r}")
    if radii is not None:
        radii = as_radii(radii)
    if normals is not None:
        nrm = as_normals(normals, n)
    timings["validate"] = time.perf_counter() - t_start

    t = time.perf_counter()
    estimated = normals is None
    if estimated:
        from bpa.normals import estimate_normals

        nrm = estimate_normals(pts, viewpoints=viewpoints)
    timings["normals"] = time.perf_counter() - t

    spacing = None
    if radii is None:
        spacing = mean_spacing(pts)
        rule = f"r = {radius_factor:g} * d(P), d(P) = {spacing:.6g} (mean nearest-neighbour distance)"
        if spacing <= 0:
            stats = ReconstructionStats(radius_rule=rule, normals_estimated=estimated,
                                        reason="all points coincide: d(P) = 0, no ball radius can be chosen",
                                        timings=timings)
            return Mesh(caller_points, np.zeros((0, 3), np.int64), nrm, stats, np.zeros(0))
        radii = (radius_factor * spacing,)
    else:
        rule = "given"

    state = _State(n)
    bar, update = _progress_bar(progress, n)
    t_grid = t_pivot = 0.0
    faces_after_pass = []
    try:
        for i, rho in enumerate(radii):
            t = time.perf_counter()
            grid = build_grid(pts, 2.0 * rho)
            t_grid += time.perf_counter() - t
            t = time.perf_counter()
            if i > 0:
                if state.sc[K.SC_NHE] + 1 > state.queue.shape[0]:
                    state.grow()
                K.reactivate(pts, rho, grid.points, grid.ids, grid.cell_start, grid.table_keys,
                             grid.table_cells, grid.geometry, grid.dims, state.he_from,
                             state.he_to, state.he_opp, state.he_state, state.he_center,
                             state.queue, state.sc, state.counters)
            state.sc[K.SC_CURSOR] = 0
            state.run(pts, nrm, rho, grid, update)
            faces_after_pass.append(int(state.sc[K.SC_NFACES]))
            t_pivot += time.perf_counter() - t
    finally:
        if bar is not None:
            bar.close()
    timings["grid"] = t_grid
    timings["pivot_and_seed"] = t_pivot

    nf = int(state.sc[K.SC_NFACES])
    faces = state.faces[:nf].copy()
    face_radius = np.repeat(np.asarray(radii, dtype=np.float64),
                            np.diff(np.concatenate(([0], faces_after_pass))))
    c = state.counters
    stats = ReconstructionStats(
        radii=tuple(radii), radius_rule=rule, seeds=int(c[K.C_SEEDS]), pivots=int(c[K.C_PIVOTS]),
        seed_candidates=int(c[K.C_SEED_TRIED]), reactivated=int(c[K.C_REACTIVATED]),
        boundary_edges=int(K.count_front(state.he_state, state.sc[K.SC_NHE])),
        rejections={"no_hit": int(c[K.C_NO_HIT]), "normal": int(c[K.C_NORMAL]),
                    "interior_vertex": int(c[K.C_INTERIOR]),
                    "non_manifold": int(c[K.C_NONMANIFOLD]), "degenerate": int(c[K.C_DEGENERATE])},
        normals_estimated=estimated, timings=timings,
        faces_per_radius=tuple(int(x) for x in np.diff(np.concatenate(([0], faces_after_pass)))),
    )
    if nf == 0:
        spacing = mean_spacing(pts) if spacing is None else spacing
        if spacing <= 0:
            stats.reason = "all points coincide: no triangle can be formed"
        elif max(radii) < 0.5 * spacing:
            stats.reason = (f"no seed triangle found: the largest radius {max(radii):.6g} is smaller than "
                            f"half the mean point spacing d(P) = {spacing:.6g}, so no ball touches three points")
        else:
            stats.reason = (f"no seed triangle found with radii {[round(r, 9) for r in radii]} "
                            f"(d(P) = {spacing:.6g}): the points may be collinear, their normals may "
                            "disagree with every candidate triangle, or the radius is too small")
    stats.timings["total"] = time.perf_counter() - t_start
    return Mesh(caller_points, faces, nrm, stats, face_radius)
