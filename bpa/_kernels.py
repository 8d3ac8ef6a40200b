"""Numba kernels of the Ball-Pivoting Algorithm: seed search, pivot, join and glue.

Everything here takes contiguous arrays, scalars and tuples of arrays only; :mod:`bpa.pivoting`
owns validation and threads, :mod:`bpa._front` allocation and growth. Vertices are numbered in the internal, cell-
sorted order (spatially coherent memory); the caller's indices are restored at the end.

The mesh under construction is a set of directed half-edges u→w, each stored with the opposite
vertex o of its face (u, w, o). Half-edges leaving a vertex form a singly linked chain
(column HE_NEXT of ``he``, from ``v_head``), so "does u→w exist?" walks a chain of a few entries instead of a
hash map. A half-edge whose twin w→u exists is INTERIOR; otherwise it is on the front: ACTIVE
(waiting to pivot), BOUNDARY (pivoting failed) or FROZEN (its pivot landed in another thread's
slab; the stitch pass takes it up). A face is only added if none of its directed half-edges
exists already, so every undirected edge is used at most twice, in opposite directions: the
output is edge-manifold and consistently oriented by construction.

Face (u, w, o) is counter-clockwise seen from the side of its ball; the ball is not stored but
recomputed from the three points and ρ (it is unique on that side), which halves the memory of
the front. Pivoting u→w lands on k and adds face (w, u, k).

Threads: a kernel called with ``me >= 0`` works on the slab ``me`` only. It creates faces whose
three vertices it owns, reads and writes the chains of its own vertices only, and freezes any
edge whose pivot lands on another slab's vertex, so that two slabs never touch the same memory.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from bpa._config import (ANGLE_TIE, COLLINEAR_RTOL, EMPTY_BALL_RTOL, NUMBA_LEAF_OPTS, NUMBA_OPTS,
                         SEED_MAX_NEIGHBOURS, SEED_TRIES_PER_CELL)
from bpa._grid import lookup_cell

# half-edge states
ACTIVE = 0
BOUNDARY = 1
INTERIOR = 2
FROZEN = 3

# indices into the int64 scalar-state array ``sc``
SC_NHE = 0        # half-edges used
SC_NFACES = 1     # faces used
SC_QHEAD = 2      # ring-buffer head of the active queue
SC_QCOUNT = 3     # entries in the queue
SC_CURSOR = 4     # next grid cell to look at for a seed
SC_HE_END = 5     # half-edge rows this call may fill up to (0: the whole array)
SC_FACES_END = 6  # face rows this call may fill up to (0: the whole array)
NSC = 7

# indices into the int64 counter array (ReconstructionStats reads them by these names)
C_SEEDS = 0
C_PIVOTS = 1
C_NO_HIT = 2           # the ball rolled all the way round (or back onto the opposite vertex)
C_NORMAL = 3           # the landed triangle disagrees with its vertex normals
C_INTERIOR = 4         # the landed point is an interior vertex already
C_NONMANIFOLD = 5      # a directed edge of the new face exists already
C_SEED_TRIED = 6       # points tried as seeds
C_REACTIVATED = 7      # boundary edges re-opened by a larger radius
C_DEGENERATE = 8       # edges whose ball centre lies on the edge (cannot pivot)
C_FROZEN = 9           # pivots handed to the stitch pass
C_GLUED = 10           # glues: each turned two front half-edges interior (none turns back)
NCOUNTERS = 11

# columns of Front.he
HE_FROM = 0
HE_TO = 1
HE_NEXT = 2
HE_STATE = 3
HE_OPP = 4

#: "No cell known" for the hints of :func:`_cells_around`. An int64 value, not the literal -1, so
#: that the helper compiles once for every caller (Numba specialises on literals and on int32
#: against int64 arguments: every vertex index the kernels pass to a helper is an int64).
NO_CELL = np.int64(-1)

#: Points a pivot tests per chunk of a dense cell (its scratch array's length), and the points
#: from which a cell counts as dense (the uniform 1 M bunny has about 5 per cell within the
#: 27 around a pivot, five merged noisy scans of it about 23).
PIVOT_CHUNK = 64
PIVOT_DENSE_CELL = 16

#: ``me`` of :func:`reactivate` for the edges between two slabs only.
BETWEEN_SLABS = -2

STATUS_DONE = 0
STATUS_FULL = 1      # out of room for faces, half-edges or queue: grow and call again
STATUS_BUDGET = 2    # work budget spent: report progress and call again


#: ``Front.settled`` of a front that records no settled cells.
NO_SETTLED = np.zeros(0, dtype=np.bool_)


class Front(NamedTuple):
    """The growable state of one reconstruction (or of one slab's thread)."""

    faces: np.ndarray      # (F, 3) int32
    he: np.ndarray         # (E, 5) int32: from, to, next in the from-vertex's chain (-1 ends
                           # it), state, opposite vertex; one row per cache line or so, since
                           # chain walks are the main source of cache misses
    queue: np.ndarray      # (Q,) int32 ring buffer of ACTIVE half-edges
    v_head: np.ndarray     # (n,) int32, shared by all slabs (each writes its own vertices)
    v_used: np.ndarray     # (n,) bool, shared likewise
    sc: np.ndarray         # (NSC,) int64
    counters: np.ndarray   # (NCOUNTERS,) int64
    nb_ids: np.ndarray     # scratch for seed neighbours
    nb_d2: np.ndarray
    # (cells,) bool, or (0,) for none: cells whose seed search failed for a reason that lasts
    # (set by a slab thread of the first pass, read by the stitch's seed_cells)
    settled: np.ndarray = NO_SETTLED


@nb.njit(**NUMBA_LEAF_OPTS)
def _cell_coords(x, y, z, g):
    inv = 1.0 / g.geometry[3]
    c0 = int(math.floor((x - g.geometry[0]) * inv))
    c1 = int(math.floor((y - g.geometry[1]) * inv))
    c2 = int(math.floor((z - g.geometry[2]) * inv))
    p = g.perm
    i = c0 if p[0] == 0 else (c1 if p[0] == 1 else c2)
    j = c0 if p[1] == 0 else (c1 if p[1] == 1 else c2)
    k = c0 if p[2] == 0 else (c1 if p[2] == 1 else c2)
    return i, j, k


@nb.njit(**NUMBA_LEAF_OPTS)
def _within_reach(points, s0, s1, mx, my, mz, reach2, out):
    """Positions s in ``s0 .. s1`` (at most ``len(out)``) whose point lies within ``reach2`` (a
    squared distance) of (mx, my, mz), into ``out`` in ascending order; returns how many.
    Branch-free: the position is always written and the count advances by the comparison."""
    k = 0
    for s in range(s0, s1):
        dx = points[s, 0] - mx
        dy = points[s, 1] - my
        dz = points[s, 2] - mz
        out[k] = s
        k += dx * dx + dy * dy + dz * dz <= reach2
    return k


@nb.njit(**NUMBA_LEAF_OPTS)
def _cells_around(x, y, z, hint_a, hint_b, g, out):
    """The non-empty cells among the 27 around the cell of (x, y, z), into ``out``; returns count.

    The cell of a query is nearly always the cell of one of the edge's ends (``hint_a``,
    ``hint_b``): then its precomputed neighbour list is copied and the hash is not touched.
    """
    i, j, k = _cell_coords(x, y, z, g)
    c = -1
    if hint_a >= 0 and g.cell_ijk[hint_a, 0] == i and g.cell_ijk[hint_a, 1] == j and \
            g.cell_ijk[hint_a, 2] == k:
        c = hint_a
    elif hint_b >= 0 and g.cell_ijk[hint_b, 0] == i and g.cell_ijk[hint_b, 1] == j and \
            g.cell_ijk[hint_b, 2] == k:
        c = hint_b
    if c < 0 and 0 <= i < g.dims[0] and 0 <= j < g.dims[1] and 0 <= k < g.dims[2]:
        c = lookup_cell((i * g.dims[1] + j) * g.dims[2] + k, g.table_keys, g.table_cells)
    if c >= 0:
        m = 0
        for t in range(g.nbr_start[c], g.nbr_start[c + 1]):
            out[m] = g.nbr_cells[t]
            m += 1
        return m
    m = 0
    for ii in range(max(i - 1, 0), min(i + 2, g.dims[0])):
        for jj in range(max(j - 1, 0), min(j + 2, g.dims[1])):
            for kk in range(max(k - 1, 0), min(k + 2, g.dims[2])):
                cc = lookup_cell((ii * g.dims[1] + jj) * g.dims[2] + kk, g.table_keys, g.table_cells)
                if cc >= 0:
                    out[m] = cc
                    m += 1
    return m


@nb.njit(**NUMBA_LEAF_OPTS)
def _cell_first(cells, ncell, x, y, z, g):
    """Move the cell of (x, y, z), if it is among ``cells[:ncell]``, to the front (swapping it
    with the first entry); the set of cells is unchanged."""
    i, j, k = _cell_coords(x, y, z, g)
    for t in range(ncell):
        c = cells[t]
        if g.cell_ijk[c, 0] == i and g.cell_ijk[c, 1] == j and g.cell_ijk[c, 2] == k:
            cells[t] = cells[0]
            cells[0] = c
            return


@nb.njit(**NUMBA_LEAF_OPTS)
def _box_distance2(x, y, z, cell, g):
    """Squared distance from (x, y, z) to the box of grid cell ``cell``, widened by 1e-6 of the
    cell's side on every face: no point of the cell lies farther (a point's cell is the floor
    of its offset over the side, rounded well within that margin up to 10^7 cells across)."""
    side = g.geometry[3]
    eps = 1e-6 * side
    d2 = 0.0
    for k in range(3):
        axis = g.perm[k]
        v = x if axis == 0 else (y if axis == 1 else z)
        lo = g.geometry[axis] + g.cell_ijk[cell, k] * side - eps
        hi = lo + side + 2.0 * eps
        if v < lo:
            d2 += (lo - v) * (lo - v)
        elif v > hi:
            d2 += (v - hi) * (v - hi)
    return d2


@nb.njit(**NUMBA_LEAF_OPTS)
def _find_he(u, w, v_head, he):
    e = v_head[u]
    while e != -1:
        if he[e, HE_TO] == w:
            return e
        e = he[e, HE_NEXT]
    return -1


@nb.njit(**NUMBA_LEAF_OPTS)
def _landed_chain(k, a, b, v_head, he):
    """One walk of vertex k's chain for a pivot of a→b that landed on k: (k is on the front:
    one of its half-edges is not interior; k→b exists; the half-edge k→a or -1), the three
    questions of the landing checks and of the new face's twins in one walk."""
    on_front = False
    to_b = False
    to_a = -1
    e = v_head[k]
    while e != -1:
        w = he[e, HE_TO]
        if he[e, HE_STATE] != INTERIOR:
            on_front = True
        if w == b:
            to_b = True
        elif w == a and to_a == -1:
            to_a = e
        e = he[e, HE_NEXT]
    return on_front, to_b, to_a


@nb.njit(**NUMBA_LEAF_OPTS)
def _ring(i, cap):
    """``i % cap`` for i >= 0, with the integer division (tens of cycles, and a pivot takes one
    edge off the queue and puts up to three on) only when the ring buffer wraps."""
    return i if i < cap else i % cap


@nb.njit(**NUMBA_LEAF_OPTS)
def _push(e, f):
    f.queue[_ring(f.sc[SC_QHEAD] + f.sc[SC_QCOUNT], f.queue.shape[0])] = e
    f.sc[SC_QCOUNT] += 1


@nb.njit(**NUMBA_LEAF_OPTS)
def _add_half_edge(u, w, o, f):
    _add_half_edge_twin(u, w, o, _find_he(w, u, f.v_head, f.he), f)


@nb.njit(**NUMBA_LEAF_OPTS)
def _add_half_edge_twin(u, w, o, twin, f):
    """Half-edge u→w (opposite vertex o) whose twin w→u is the row ``twin`` (-1: none)."""
    e = f.sc[SC_NHE]
    f.sc[SC_NHE] += 1
    he = f.he
    he[e, HE_FROM] = u
    he[e, HE_TO] = w
    he[e, HE_OPP] = o
    he[e, HE_NEXT] = f.v_head[u]
    f.v_head[u] = e
    if twin != -1:
        # glue: the two coincident front edges of opposite direction leave the front
        he[e, HE_STATE] = INTERIOR
        he[twin, HE_STATE] = INTERIOR
        f.counters[C_GLUED] += 1
    else:
        he[e, HE_STATE] = ACTIVE
        _push(e, f)


@nb.njit(**NUMBA_LEAF_OPTS)
def _add_face(i, j, k, f):
    n = f.sc[SC_NFACES]
    f.faces[n, 0] = i
    f.faces[n, 1] = j
    f.faces[n, 2] = k
    f.sc[SC_NFACES] += 1
    _add_half_edge(i, j, k, f)
    _add_half_edge(j, k, i, f)
    _add_half_edge(k, i, j, f)
    f.v_used[i] = True
    f.v_used[j] = True
    f.v_used[k] = True


@nb.njit(**NUMBA_LEAF_OPTS)
def _add_pivot_face(b, a, k, e, k_to_a, f):
    """Face (b, a, k) of the pivot of half-edge e = a→b onto k, whose twins are known: e for
    b→a (a directed edge exists at most once) and ``k_to_a`` for a→k (-1: none); only the
    twin b→k of k→b is looked up. The same rows, states and queue as :func:`_add_face`."""
    n = f.sc[SC_NFACES]
    f.faces[n, 0] = b
    f.faces[n, 1] = a
    f.faces[n, 2] = k
    f.sc[SC_NFACES] += 1
    _add_half_edge_twin(b, a, k, np.int64(e), f)
    _add_half_edge_twin(a, k, b, k_to_a, f)
    _add_half_edge(k, b, a, f)
    f.v_used[b] = True
    f.v_used[a] = True
    f.v_used[k] = True


@nb.njit(**NUMBA_LEAF_OPTS)
def _ball_center(points, a, b, c, rho2, slack, out):
    """Centre of the ρ-ball through a, b, c on the side of (b - a) × (c - a), into ``out``.

    Returns False when the triangle is degenerate or its circumradius exceeds ρ by more than
    ``slack`` (relative, on ρ²); within the slack the ball is the circumcircle's centre.
    """
    abx = points[b, 0] - points[a, 0]
    aby = points[b, 1] - points[a, 1]
    abz = points[b, 2] - points[a, 2]
    acx = points[c, 0] - points[a, 0]
    acy = points[c, 1] - points[a, 1]
    acz = points[c, 2] - points[a, 2]
    nx = aby * acz - abz * acy
    ny = abz * acx - abx * acz
    nz = abx * acy - aby * acx
    n2 = nx * nx + ny * ny + nz * nz
    ab2 = abx * abx + aby * aby + abz * abz
    ac2 = acx * acx + acy * acy + acz * acz
    if n2 <= COLLINEAR_RTOL * ab2 * ac2 or n2 == 0.0:
        return False
    # circumcentre offset from a: (|ac|² (n × ab) + |ab|² (ac × n)) / (2 |n|²)
    t1x = ny * abz - nz * aby
    t1y = nz * abx - nx * abz
    t1z = nx * aby - ny * abx
    t2x = acy * nz - acz * ny
    t2y = acz * nx - acx * nz
    t2z = acx * ny - acy * nx
    inv = 1.0 / (2.0 * n2)
    ox = (ac2 * t1x + ab2 * t2x) * inv
    oy = (ac2 * t1y + ab2 * t2y) * inv
    oz = (ac2 * t1z + ab2 * t2z) * inv
    r2 = ox * ox + oy * oy + oz * oz
    h2 = rho2 - r2
    if h2 < 0.0:
        if h2 < -slack * rho2:
            return False
        h2 = 0.0
    s = math.sqrt(h2 / n2)
    out[0] = points[a, 0] + ox + s * nx
    out[1] = points[a, 1] + oy + s * ny
    out[2] = points[a, 2] + oz + s * nz
    return True


@nb.njit(**NUMBA_LEAF_OPTS)
def _ball_is_empty(cx, cy, cz, rho, a, b, c, hint, g, cells):
    """True when no point other than a, b, c lies strictly inside the ρ-ball at (cx, cy, cz)."""
    lim = rho * rho * (1.0 - EMPTY_BALL_RTOL)
    m = _cells_around(cx, cy, cz, hint, NO_CELL, g, cells)
    for t in range(m):
        cell = cells[t]
        for s in range(g.cell_start[cell], g.cell_start[cell + 1]):
            dx = g.points[s, 0] - cx
            dy = g.points[s, 1] - cy
            dz = g.points[s, 2] - cz
            if dx * dx + dy * dy + dz * dz < lim:
                q = g.ids[s]
                if q != a and q != b and q != c:
                    return False
    return True


@nb.njit(**NUMBA_LEAF_OPTS)
def _face_normal(points, i, j, k):
    """(j - i) × (k - i), unnormalised: the normal of face (i, j, k) counter-clockwise."""
    ax = points[j, 0] - points[i, 0]
    ay = points[j, 1] - points[i, 1]
    az = points[j, 2] - points[i, 2]
    bx = points[k, 0] - points[i, 0]
    by = points[k, 1] - points[i, 1]
    bz = points[k, 2] - points[i, 2]
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@nb.njit(**NUMBA_LEAF_OPTS)
def _normals_agree(points, normals, i, j, k):
    """Face (i, j, k) counter-clockwise agrees with the normals of all three of its vertices."""
    nx, ny, nz = _face_normal(points, i, j, k)
    if nx * normals[i, 0] + ny * normals[i, 1] + nz * normals[i, 2] <= 0.0:
        return False
    if nx * normals[j, 0] + ny * normals[j, 1] + nz * normals[j, 2] <= 0.0:
        return False
    if nx * normals[k, 0] + ny * normals[k, 1] + nz * normals[k, 2] <= 0.0:
        return False
    return True


@nb.njit(**NUMBA_LEAF_OPTS)
def _nearest_first(d2, m, k, order):
    """``order[:k]``: the indices of the k smallest of ``d2[:m]``, ascending, equal values in
    index order (the first k of a stable argsort). Insertion into a sorted prefix of at most k:
    O(m·k) steps, no allocation, and none of the compile time of Numba's ``argsort``. Returns k.
    """
    count = 0
    for i in range(m):
        v = d2[i]
        if count == k and not v < d2[order[k - 1]]:
            continue
        j = count if count < k else k - 1
        while j > 0 and d2[order[j - 1]] > v:
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
        if count < k:
            count += 1
    return count


@nb.njit(**NUMBA_OPTS)
def _seed_neighbours(p, points, rho, g, owner, me, v_used, nb_ids, nb_d2, cells):
    """The candidates of a seed search at point p: the unused points other than p within 2ρ
    of it (of slab ``me`` only, when ``me >= 0``), written to ``nb_ids`` with their squared
    distances in ``nb_d2``, at most as many as they hold; returns how many."""
    lim = 4.0 * rho * rho
    px = points[p, 0]
    py = points[p, 1]
    pz = points[p, 2]
    ncell = _cells_around(px, py, pz, np.int64(g.point_cell[p]), NO_CELL, g, cells)
    m = np.int64(0)   # not the literal 0: Numba would compile _nearest_first for it too
    for t in range(ncell):
        cell = cells[t]
        for s in range(g.cell_start[cell], g.cell_start[cell + 1]):
            q = g.ids[s]
            if q == p or (me >= 0 and owner[q] != me) or v_used[q]:
                continue
            dx = g.points[s, 0] - px
            dy = g.points[s, 1] - py
            dz = g.points[s, 2] - pz
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < lim and m < nb_ids.shape[0]:
                nb_ids[m] = q
                nb_d2[m] = d2
                m += 1
    return m


@nb.njit(**NUMBA_OPTS)
def _seed_among(p, m, points, normals, rho, g, nb_ids, nb_d2, nearest, center, cells):
    """The seed search at p over its ``m`` candidates of :func:`_seed_neighbours`: the first
    pair of its nearest :data:`SEED_MAX_NEIGHBOURS` whose triangle agrees with the three
    normals and has an empty ball; (found, b, c) with face (p, b, c)."""
    if m < 2:
        return False, -1, -1
    rho2 = rho * rho
    hint = np.int64(g.point_cell[p])
    kmax = _nearest_first(nb_d2, m, min(m, SEED_MAX_NEIGHBOURS), nearest)
    for jj in range(1, kmax):
        for ii in range(jj):
            b = nb_ids[nearest[ii]]
            c = nb_ids[nearest[jj]]
            # orient the face to agree with p's normal, then require all three to agree
            nx, ny, nz = _face_normal(points, p, b, c)
            if nx * normals[p, 0] + ny * normals[p, 1] + nz * normals[p, 2] < 0.0:
                b, c = c, b
            if not _normals_agree(points, normals, p, b, c):
                continue
            if not _ball_center(points, p, b, c, rho2, 0.0, center):
                continue
            if _ball_is_empty(center[0], center[1], center[2], rho, p, b, c, hint, g, cells):
                return True, b, c
    return False, -1, -1


@nb.njit(**NUMBA_LEAF_OPTS)
def _glues(q, a, b, owner, me, f):
    """1 when face (b, a, q) would glue to an existing front edge at q, else 0."""
    if me >= 0 and owner[q] != me:
        return 0   # another thread's vertex: its chains are not ours to read
    if _find_he(b, q, f.v_head, f.he) != -1 or _find_he(q, a, f.v_head, f.he) != -1:
        return 1
    return 0


@nb.njit(**NUMBA_LEAF_OPTS)
def _pivot(e, points, rho, g, owner, me, f, center, cells, near):
    """Roll the ρ-ball of half-edge e about its edge; return the first point hit.

    The ball centre moves on the circle γ (centre m = edge midpoint, radius r_γ = |c - m|) in
    the plane normal to the edge. The first point whose sphere γ enters, in the direction away
    from the face, is the answer: the ball is empty at that moment, because it was empty at
    the start and a point can only get in by crossing the sphere. The opposite vertex stays a
    candidate (the ball meets it again after nearly a full turn). Contacts are ordered by a
    trig-free pseudo-angle. Returns -1 when nothing is hit, -2 when the edge cannot pivot.
    ``near`` ((PIVOT_CHUNK,) int64) is scratch.
    """
    a = np.int64(f.he[e, HE_FROM])
    b = np.int64(f.he[e, HE_TO])
    o = np.int64(f.he[e, HE_OPP])
    rho2 = rho * rho
    if not _ball_center(points, a, b, o, rho2, 1e-9, center):
        return -2
    mx = 0.5 * (points[a, 0] + points[b, 0])
    my = 0.5 * (points[a, 1] + points[b, 1])
    mz = 0.5 * (points[a, 2] + points[b, 2])
    ex = points[b, 0] - points[a, 0]
    ey = points[b, 1] - points[a, 1]
    ez = points[b, 2] - points[a, 2]
    el = math.sqrt(ex * ex + ey * ey + ez * ez)
    ex /= el
    ey /= el
    ez /= el
    ux = center[0] - mx
    uy = center[1] - my
    uz = center[2] - mz
    d = ux * ex + uy * ey + uz * ez   # keep u exactly in the plane normal to the edge
    ux -= d * ex
    uy -= d * ey
    uz -= d * ez
    rg = math.sqrt(ux * ux + uy * uy + uz * uz)
    if rg <= 1e-12 * rho:
        return -2
    ux /= rg
    uy /= rg
    uz /= rg
    # v = e × u: the direction in which the centre starts to move, away from the face
    vx = ey * uz - ez * uy
    vy = ez * ux - ex * uz
    vz = ex * uy - ey * ux
    reach = rg + rho
    reach2 = reach * reach
    inv_2rg = 0.5 / rg
    best = np.int64(-1)   # not the literal -1: Numba would compile _glues for it too
    best_t = np.inf
    best_glue = -1
    # A point that enters the ball at angle θ is within ρ + (chord of γ from the start to θ) of
    # the start centre c. Once a contact at θ_b is known, points farther from c than
    # ρ + 2·r_γ·sin(min(θ_b, π)/2) cannot come first and skip the rest of the test; in merged,
    # dense clouds most touching points fall there, and a dense cell whose box lies beyond that
    # bound is skipped (five merged noisy scans: 7.9 of 13.8 cells a pivot, 178 of 323 points;
    # in a sparse cell the box test costs more than the few points it skips). (Slack keeps
    # co-spherical ties.)
    cx = center[0]
    cy = center[1]
    cz = center[2]
    bound2 = np.inf
    ncell = _cells_around(mx, my, mz, np.int64(g.point_cell[a]), np.int64(g.point_cell[b]), g,
                          cells)
    # The first contact usually lies just beyond the edge, away from o: scanning that cell first
    # finds a close contact early, and the chord bound then prunes most of the other cells'
    # points (five merged noisy scans: 38.5 of 93 points within reach passed it, now 23.5).
    _cell_first(cells, ncell, mx + 0.5 * (mx - points[o, 0]), my + 0.5 * (my - points[o, 1]),
                mz + 0.5 * (mz - points[o, 2]), g)
    # The points of a dense cell (merged scans) go in chunks through two passes: the first keeps
    # the positions of those within reach without a branch (a third of them, in no pattern a
    # branch predictor could learn), the second tests those, in the order one pass would. A
    # sparse cell is tested in one pass: there the chunking costs more than it saves.
    for t_ in range(ncell):
        cell = cells[t_]
        s0 = g.cell_start[cell]
        s1 = g.cell_start[cell + 1]
        dense = s1 - s0 >= PIVOT_DENSE_CELL
        if dense and bound2 < np.inf and _box_distance2(cx, cy, cz, cell, g) > bound2:
            continue   # every point of the cell is beyond the chord bound
        while s0 < s1:
            first = s0
            if dense:
                s0 = min(s1, first + near.shape[0])
                kept = _within_reach(g.points, first, s0, mx, my, mz, reach2, near)
            else:
                s0 = s1
                kept = s1 - first
            for j_ in range(kept):
                s = near[j_] if dense else first + j_
                xx = g.points[s, 0] - mx
                xy = g.points[s, 1] - my
                xz = g.points[s, 2] - mz
                d2 = xx * xx + xy * xy + xz * xz
                if d2 > reach2:
                    continue   # (a dense cell's chunk holds none of these)
                q = g.ids[s]
                if q == a or q == b:
                    continue
                dcx = g.points[s, 0] - cx
                dcy = g.points[s, 1] - cy
                dcz = g.points[s, 2] - cz
                if dcx * dcx + dcy * dcy + dcz * dcz > bound2:
                    continue
                xu = xx * ux + xy * uy + xz * uz
                xv = xx * vx + xy * vy + xz * vz
                r2 = xu * xu + xv * xv
                if r2 <= 1e-24 * rho2:
                    continue  # on the edge's line: never touched
                kk = (rg * rg + d2 - rho2) * inv_2rg
                if kk * kk > r2:
                    continue  # the sphere around q never meets γ
                sq = math.sqrt(r2 - kk * kk)
                # direction of the entry point φ - α on γ, (cos, sin) times r2 > 0: the pseudo-
                # angle does not depend on the length, so neither trigonometry nor division
                c_ = xu * kk + xv * sq
                s_ = xv * kk - xu * sq
                # a monotone, trig-free stand-in for the angle of (c_, s_) in [0, 4) (the
                # 'diamond angle'); it depends on the direction only, so (c_, s_) need not be
                # normalised
                if s_ >= 0.0:
                    t = s_ / (c_ + s_) if c_ >= 0.0 else 1.0 - c_ / (s_ - c_)
                else:
                    t = 2.0 - s_ / (-c_ - s_) if c_ < 0.0 else 3.0 + c_ / (c_ - s_)
                if t > 4.0 - ANGLE_TIE:
                    t -= 4.0   # entry just before the start: a co-spherical point, hit at once
                if t < best_t - ANGLE_TIE:
                    best = q
                    best_t = t
                    best_glue = -1   # not known yet: only ties need it, and it costs chain walks
                    if t < 2.0:      # θ < π: the chord bound prunes
                        cos_t = c_ / math.sqrt(c_ * c_ + s_ * s_)
                        if t < 0.0:
                            cos_t = 1.0
                        chord = 2.0 * rg * math.sqrt(max(0.5 * (1.0 - cos_t), 0.0))
                        lim = (rho + chord) * (1.0 + 1e-9) + 1e-12 * rho
                        bound2 = lim * lim
                elif t <= best_t + ANGLE_TIE:
                    # co-spherical tie: prefer a point that glues to the front, then the lowest
                    # index, so that lattices give the same mesh every time
                    if best_glue < 0:
                        best_glue = _glues(best, a, b, owner, me, f)
                    glue = _glues(q, a, b, owner, me, f)
                    if glue > best_glue or (glue == best_glue and q < best):
                        best = q
                        best_glue = glue
                    if t < best_t:
                        best_t = t
    return best


@nb.njit(**NUMBA_OPTS)
def advance(points, normals, rho, g, owner, me, cell_lo, cell_hi, f, budget):
    """Run pivots and seed searches for radius ρ until done, out of room, or out of budget.

    All state lives in ``f`` (a :class:`Front`), so the caller can grow it and call again.
    ``me`` is the slab this call owns (-1: everything); seeds are looked for in grid cells
    ``cell_lo`` to ``cell_hi``.
    """
    center = np.empty(3)
    cells = np.empty(27, dtype=np.int64)
    nearest = np.empty(SEED_MAX_NEIGHBOURS, dtype=np.int64)
    near = np.empty(PIVOT_CHUNK, dtype=np.int64)
    work = 0
    sc = f.sc
    # a slab thread of a later pass sees the whole arrays (its vertices' chains reach rows of
    # earlier passes anywhere) but appends only to its own room
    faces_end = sc[SC_FACES_END] if sc[SC_FACES_END] > 0 else f.faces.shape[0]
    he_end = sc[SC_HE_END] if sc[SC_HE_END] > 0 else f.he.shape[0]
    while True:
        if (sc[SC_NFACES] + 1 > faces_end or sc[SC_NHE] + 3 > he_end
                or sc[SC_QCOUNT] + 3 > f.queue.shape[0]):
            return STATUS_FULL
        if work >= budget:
            return STATUS_BUDGET
        work += 1
        if sc[SC_QCOUNT] > 0:
            # newest edge first (a stack): the next pivot is beside the last one, so the points
            # it scans are still in cache; first-in-first-out sweeps the whole front instead
            sc[SC_QCOUNT] -= 1
            e = f.queue[_ring(sc[SC_QHEAD] + sc[SC_QCOUNT], f.queue.shape[0])]
            he = f.he
            if he[e, HE_STATE] != ACTIVE:
                continue
            a = np.int64(he[e, HE_FROM])
            b = np.int64(he[e, HE_TO])
            k = _pivot(e, points, rho, g, owner, me, f, center, cells, near)
            if k == -2:
                he[e, HE_STATE] = BOUNDARY
                f.counters[C_DEGENERATE] += 1
                continue
            if k < 0 or k == he[e, HE_OPP]:
                he[e, HE_STATE] = BOUNDARY
                f.counters[C_NO_HIT] += 1
                continue
            if me >= 0 and owner[k] != me:
                he[e, HE_STATE] = FROZEN
                f.counters[C_FROZEN] += 1
                continue
            if not _normals_agree(points, normals, b, a, k):
                he[e, HE_STATE] = BOUNDARY
                f.counters[C_NORMAL] += 1
                continue
            # k's chain is walked once, for the checks and for the twin of a→k
            on_front, k_to_b, k_to_a = _landed_chain(k, a, b, f.v_head, he)
            if f.v_used[k]:
                if not on_front:
                    he[e, HE_STATE] = BOUNDARY
                    f.counters[C_INTERIOR] += 1
                    continue
                if k_to_b or _find_he(a, k, f.v_head, he) != -1:
                    he[e, HE_STATE] = BOUNDARY
                    f.counters[C_NONMANIFOLD] += 1
                    continue
            f.counters[C_PIVOTS] += 1
            _add_pivot_face(b, a, k, e, k_to_a, f)
            continue
        # the front is exhausted: look for a new seed, resuming where the last search stopped
        found = False
        while sc[SC_CURSOR] < cell_hi and not found:
            c = max(sc[SC_CURSOR], cell_lo)
            s0 = g.cell_start[c]
            s1 = g.cell_start[c + 1]
            used = False
            for s in range(s0, s1):
                if _v_used_or_foreign(g.ids[s], f.v_used, owner, me):
                    used = True
                    break
            if not used:
                tries = 0
                lasting = True   # every try failed with at most SEED_MAX_NEIGHBOURS candidates
                for s in range(s0, s1):
                    p = g.ids[s]
                    f.counters[C_SEED_TRIED] += 1
                    m = _seed_neighbours(p, points, rho, g, owner, me, f.v_used, f.nb_ids,
                                         f.nb_d2, cells)
                    lasting = lasting and m <= SEED_MAX_NEIGHBOURS
                    ok, b, c2 = _seed_among(p, m, points, normals, rho, g, f.nb_ids, f.nb_d2,
                                            nearest, center, cells)
                    if ok:
                        f.counters[C_SEEDS] += 1
                        _add_face(p, b, c2, f)
                        found = True
                        break
                    tries += 1
                    if tries >= SEED_TRIES_PER_CELL:
                        break
                if not found and lasting and me >= 0 and f.settled.shape[0] > 0 and \
                        _all_around_owned(c, g, owner, me):
                    f.settled[c] = True
            sc[SC_CURSOR] = c + 1
        if not found:
            return STATUS_DONE


@nb.njit(**NUMBA_LEAF_OPTS)
def _all_around_owned(c, g, owner, me):
    """True when every point of the cells around cell c belongs to slab ``me``: a seed search
    there with ``me`` left out no candidate that a search over every slab would have."""
    for t in range(g.nbr_start[c], g.nbr_start[c + 1]):
        cell = g.nbr_cells[t]
        for s in range(g.cell_start[cell], g.cell_start[cell + 1]):
            if owner[g.ids[s]] != me:
                return False
    return True


@nb.njit(**NUMBA_LEAF_OPTS)
def _v_used_or_foreign(q, v_used, owner, me):
    if me >= 0 and owner[q] != me:
        return True
    return v_used[q]


@nb.njit(**NUMBA_OPTS)
def reactivate(points, rho, g, f, owner, me):
    """Re-open boundary edges whose face has an empty ball of the new, larger radius ρ.

    FROZEN edges are left alone, so that they survive the larger radii for the stitch, and so
    are, with ``me >= 0``, edges with an end that ``owner`` does not give to ``me`` (a tile's
    halo, a seam's non-editable points, another slab thread's vertices), and with
    ``me = BETWEEN_SLABS`` the edges whose ends ``owner`` gives to one slab. The in-memory path
    calls it with ``me = -1`` after its stitch, when no edge is FROZEN any more, or in its slab
    threads and then with ``BETWEEN_SLABS``. An edge's ends are read before its state: the
    ends of a half-edge never change, its state may be changing in another slab's thread.
    """
    center = np.empty(3)
    cells = np.empty(27, dtype=np.int64)
    rho2 = rho * rho
    he = f.he
    for e in range(f.sc[SC_NHE]):
        a = np.int64(he[e, HE_FROM])
        b = np.int64(he[e, HE_TO])
        if me >= 0 and (owner[a] != me or owner[b] != me):
            continue
        if me == BETWEEN_SLABS and owner[a] == owner[b]:
            continue
        st = he[e, HE_STATE]
        if st == INTERIOR or st == FROZEN:
            continue
        o = np.int64(he[e, HE_OPP])
        if (_ball_center(points, a, b, o, rho2, 0.0, center) and
                _ball_is_empty(center[0], center[1], center[2], rho, a, b, o,
                               np.int64(g.point_cell[a]), g, cells)):
            if st != ACTIVE:
                f.counters[C_REACTIVATED] += 1
            he[e, HE_STATE] = ACTIVE
            _push(e, f)
        else:
            he[e, HE_STATE] = BOUNDARY


@nb.njit(**NUMBA_OPTS)
def thaw(f):
    """Turn the FROZEN edges of the slab threads ACTIVE and queue them, in edge order."""
    m = 0
    for e in range(f.sc[SC_NHE]):
        if f.he[e, HE_STATE] == FROZEN:
            f.he[e, HE_STATE] = ACTIVE
            _push(e, f)
            m += 1
    return m
