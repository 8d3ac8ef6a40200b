"""Numba kernels of the Ball-Pivoting Algorithm: seed search, pivot, join and glue.

Everything here takes contiguous arrays and scalars only; :mod:`bpa.pivoting` owns validation,
allocation and growth. The mesh under construction is a set of directed half-edges, each stored
with its two ends, the opposite vertex of its face and the centre of the ball that touches all
three. Half-edges leaving a vertex form a singly linked chain (``he_next`` from ``v_head``), so
"does u→w exist?" walks a chain of a few entries instead of a hash map. A half-edge whose twin
(w→u) exists is INTERIOR; otherwise it is on the front: ACTIVE (waiting to pivot) or BOUNDARY
(pivoting failed). A new face is only ever added if none of its directed half-edges exists
already, so every undirected edge is used at most twice, in opposite directions: the output is
edge-manifold and consistently oriented by construction.

Orientation: the half-edge u→w with opposite vertex o belongs to face (u, w, o), counter-
clockwise seen from the side its ball lies on. Pivoting u→w around its ball lands on k and adds
face (w, u, k).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from bpa._config import (ANGLE_TIE, COLLINEAR_RTOL, EMPTY_BALL_RTOL, NUMBA_OPTS,
                         SEED_MAX_NEIGHBOURS, SEED_TRIES_PER_CELL)
from bpa._grid import lookup_cell

# half-edge states
ACTIVE = 0
BOUNDARY = 1
INTERIOR = 2

# indices into the int64 scalar-state array ``sc``
SC_NHE = 0        # half-edges used
SC_NFACES = 1     # faces used
SC_QHEAD = 2      # ring-buffer head of the active queue
SC_QCOUNT = 3     # entries in the queue
SC_CURSOR = 4     # next grid cell to look at for a seed
NSC = 5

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
NCOUNTERS = 9

STATUS_DONE = 0
STATUS_FULL = 1      # out of room for faces or half-edges: grow and call again
STATUS_BUDGET = 2    # work budget spent: report progress and call again

TWO_PI = 2.0 * math.pi


@nb.njit(**NUMBA_OPTS)
def _cell_of(x, y, z, geometry, dims):
    inv = 1.0 / geometry[3]
    i = int(math.floor((x - geometry[0]) * inv))
    j = int(math.floor((y - geometry[1]) * inv))
    k = int(math.floor((z - geometry[2]) * inv))
    return i, j, k


@nb.njit(**NUMBA_OPTS)
def _find_he(u, w, v_head, he_to, he_next):
    e = v_head[u]
    while e != -1:
        if he_to[e] == w:
            return e
        e = he_next[e]
    return -1


@nb.njit(**NUMBA_OPTS)
def _on_front(v, v_head, he_state, he_next):
    """True when vertex v has a half-edge that is not interior (it lies on the front)."""
    e = v_head[v]
    while e != -1:
        if he_state[e] != INTERIOR:
            return True
        e = he_next[e]
    return False


@nb.njit(**NUMBA_OPTS)
def _push(e, queue, sc):
    cap = queue.shape[0]
    queue[(sc[SC_QHEAD] + sc[SC_QCOUNT]) % cap] = e
    sc[SC_QCOUNT] += 1


@nb.njit(**NUMBA_OPTS)
def _add_half_edge(u, w, o, cx, cy, cz, he_from, he_to, he_opp, he_next, he_state, he_center,
                   v_head, queue, sc):
    e = sc[SC_NHE]
    sc[SC_NHE] += 1
    he_from[e] = u
    he_to[e] = w
    he_opp[e] = o
    he_center[e, 0] = cx
    he_center[e, 1] = cy
    he_center[e, 2] = cz
    twin = _find_he(w, u, v_head, he_to, he_next)
    he_next[e] = v_head[u]
    v_head[u] = e
    if twin != -1:
        # glue: the two coincident front edges of opposite direction leave the front
        he_state[e] = INTERIOR
        he_state[twin] = INTERIOR
    else:
        he_state[e] = ACTIVE
        _push(e, queue, sc)


@nb.njit(**NUMBA_OPTS)
def _add_face(i, j, k, cx, cy, cz, faces, he_from, he_to, he_opp, he_next, he_state, he_center,
              v_head, v_used, queue, sc):
    f = sc[SC_NFACES]
    faces[f, 0] = i
    faces[f, 1] = j
    faces[f, 2] = k
    sc[SC_NFACES] += 1
    _add_half_edge(i, j, k, cx, cy, cz, he_from, he_to, he_opp, he_next, he_state, he_center,
                   v_head, queue, sc)
    _add_half_edge(j, k, i, cx, cy, cz, he_from, he_to, he_opp, he_next, he_state, he_center,
                   v_head, queue, sc)
    _add_half_edge(k, i, j, cx, cy, cz, he_from, he_to, he_opp, he_next, he_state, he_center,
                   v_head, queue, sc)
    v_used[i] = True
    v_used[j] = True
    v_used[k] = True


@nb.njit(**NUMBA_OPTS)
def _ball_center(points, a, b, c, rho2, out):
    """Centre of the ρ-ball through a, b, c on the side of (b - a) × (c - a).

    Returns False when the triangle is degenerate or its circumradius exceeds ρ.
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
    # circumcentre offset from a: ((|ac|² (n × ab)) + (|ab|² (ac × n))) / (2 |n|²)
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
        return False
    s = math.sqrt(h2 / n2)
    out[0] = points[a, 0] + ox + s * nx
    out[1] = points[a, 1] + oy + s * ny
    out[2] = points[a, 2] + oz + s * nz
    return True


@nb.njit(**NUMBA_OPTS)
def _ball_is_empty(cx, cy, cz, rho, a, b, c, gpoints, gids, cell_start, tkeys, tcells,
                   geometry, dims):
    """True when no point other than a, b, c lies strictly inside the ρ-ball at (cx, cy, cz)."""
    lim = rho * rho * (1.0 - EMPTY_BALL_RTOL)
    ci, cj, ck = _cell_of(cx, cy, cz, geometry, dims)
    for i in range(max(ci - 1, 0), min(ci + 2, dims[0])):
        for j in range(max(cj - 1, 0), min(cj + 2, dims[1])):
            for k in range(max(ck - 1, 0), min(ck + 2, dims[2])):
                cell = lookup_cell((i * dims[1] + j) * dims[2] + k, tkeys, tcells)
                if cell < 0:
                    continue
                for s in range(cell_start[cell], cell_start[cell + 1]):
                    dx = gpoints[s, 0] - cx
                    dy = gpoints[s, 1] - cy
                    dz = gpoints[s, 2] - cz
                    if dx * dx + dy * dy + dz * dz < lim:
                        q = gids[s]
                        if q != a and q != b and q != c:
                            return False
    return True


@nb.njit(**NUMBA_OPTS)
def _normals_agree(points, normals, i, j, k):
    """Face (i, j, k) counter-clockwise agrees with the normals of all three of its vertices."""
    ax = points[j, 0] - points[i, 0]
    ay = points[j, 1] - points[i, 1]
    az = points[j, 2] - points[i, 2]
    bx = points[k, 0] - points[i, 0]
    by = points[k, 1] - points[i, 1]
    bz = points[k, 2] - points[i, 2]
    nx = ay * bz - az * by
    ny = az * bx - ax * bz
    nz = ax * by - ay * bx
    for v in (i, j, k):
        if nx * normals[v, 0] + ny * normals[v, 1] + nz * normals[v, 2] <= 0.0:
            return False
    return True


@nb.njit(**NUMBA_OPTS)
def _try_seed(p, points, normals, rho, gpoints, gids, cell_start, tkeys, tcells, geometry, dims,
              v_used, nb_ids, nb_d2, center):
    """Look for a seed triangle at unused point p; returns (found, b, c) with face (p, b, c)."""
    rho2 = rho * rho
    lim = 4.0 * rho2
    px = points[p, 0]
    py = points[p, 1]
    pz = points[p, 2]
    ci, cj, ck = _cell_of(px, py, pz, geometry, dims)
    m = 0
    for i in range(max(ci - 1, 0), min(ci + 2, dims[0])):
        for j in range(max(cj - 1, 0), min(cj + 2, dims[1])):
            for k in range(max(ck - 1, 0), min(ck + 2, dims[2])):
                cell = lookup_cell((i * dims[1] + j) * dims[2] + k, tkeys, tcells)
                if cell < 0:
                    continue
                for s in range(cell_start[cell], cell_start[cell + 1]):
                    q = gids[s]
                    if q == p or v_used[q]:
                        continue
                    dx = gpoints[s, 0] - px
                    dy = gpoints[s, 1] - py
                    dz = gpoints[s, 2] - pz
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < lim and m < nb_ids.shape[0]:
                        nb_ids[m] = q
                        nb_d2[m] = d2
                        m += 1
    if m < 2:
        return False, -1, -1
    order = np.argsort(nb_d2[:m], kind="mergesort")
    kmax = min(m, SEED_MAX_NEIGHBOURS)
    for jj in range(1, kmax):
        for ii in range(jj):
            b = nb_ids[order[ii]]
            c = nb_ids[order[jj]]
            # orient the face to agree with p's normal, then require all three to agree
            abx = points[b, 0] - px
            aby = points[b, 1] - py
            abz = points[b, 2] - pz
            acx = points[c, 0] - px
            acy = points[c, 1] - py
            acz = points[c, 2] - pz
            nx = aby * acz - abz * acy
            ny = abz * acx - abx * acz
            nz = abx * acy - aby * acx
            if nx * normals[p, 0] + ny * normals[p, 1] + nz * normals[p, 2] < 0.0:
                b, c = c, b
            if not _normals_agree(points, normals, p, b, c):
                continue
            if not _ball_center(points, p, b, c, rho2, center):
                continue
            if _ball_is_empty(center[0], center[1], center[2], rho, p, b, c, gpoints, gids,
                              cell_start, tkeys, tcells, geometry, dims):
                return True, b, c
    return False, -1, -1


@nb.njit(**NUMBA_OPTS)
def _pivot(e, points, rho, gpoints, gids, cell_start, tkeys, tcells, geometry, dims,
           he_from, he_to, he_opp, he_center, he_next, v_head, out):
    """Roll the ρ-ball of half-edge e about its edge; return the first point hit (or -1).

    The ball centre moves on the circle γ (centre m = edge midpoint, radius r_γ = |c - m|) in
    the plane normal to the edge. The first point whose sphere γ enters, in the direction away
    from the face, is the answer: the ball is empty at that moment, because it was empty at
    the start and a point can only get in by crossing the sphere. The opposite vertex stays a
    candidate (the ball meets it again after nearly a full turn). ``out`` receives the new centre.
    Returns -2 when the edge cannot pivot (ball centre on the edge).
    """
    a = he_from[e]
    b = he_to[e]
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
    ux = he_center[e, 0] - mx
    uy = he_center[e, 1] - my
    uz = he_center[e, 2] - mz
    # keep u exactly in the plane normal to the edge
    d = ux * ex + uy * ey + uz * ez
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
    rho2 = rho * rho
    reach = rg + rho
    reach2 = reach * reach
    best = -1
    best_t = np.inf
    best_glue = False
    ci, cj, ck = _cell_of(mx, my, mz, geometry, dims)
    for i in range(max(ci - 1, 0), min(ci + 2, dims[0])):
        for j in range(max(cj - 1, 0), min(cj + 2, dims[1])):
            for k in range(max(ck - 1, 0), min(ck + 2, dims[2])):
                cell = lookup_cell((i * dims[1] + j) * dims[2] + k, tkeys, tcells)
                if cell < 0:
                    continue
                for s in range(cell_start[cell], cell_start[cell + 1]):
                    q = gids[s]
                    if q == a or q == b:
                        continue
                    xx = gpoints[s, 0] - mx
                    xy = gpoints[s, 1] - my
                    xz = gpoints[s, 2] - mz
                    d2 = xx * xx + xy * xy + xz * xz
                    if d2 > reach2:
                        continue
                    xu = xx * ux + xy * uy + xz * uz
                    xv = xx * vx + xy * vy + xz * vz
                    r2 = xu * xu + xv * xv
                    if r2 <= 1e-24 * rho2:
                        continue  # on the edge's line: never touched
                    kk = (rg * rg + d2 - rho2) / (2.0 * rg)
                    if kk * kk > r2:
                        continue  # the sphere around q never meets γ
                    r = math.sqrt(r2)
                    cosa = kk / r
                    if cosa > 1.0:
                        cosa = 1.0
                    elif cosa < -1.0:
                        cosa = -1.0
                    t = math.atan2(xv, xu) - math.acos(cosa)
                    # first entry into the ball, measured from the start in [0, 2π)
                    t = t % TWO_PI
                    if t > TWO_PI - ANGLE_TIE:
                        t -= TWO_PI
                    if t < best_t - ANGLE_TIE:
                        best = q
                        best_t = t
                        best_glue = False
                        if _find_he(b, q, v_head, he_to, he_next) != -1 or \
                                _find_he(q, a, v_head, he_to, he_next) != -1:
                            best_glue = True
                    elif t <= best_t + ANGLE_TIE:
                        # co-spherical tie: prefer a point that glues to the front, then the
                        # lowest index, so that lattices give the same mesh every time
                        glue = _find_he(b, q, v_head, he_to, he_next) != -1 or \
                            _find_he(q, a, v_head, he_to, he_next) != -1
                        if (glue and not best_glue) or (glue == best_glue and q < best):
                            best = q
                            best_t = min(t, best_t)
                            best_glue = glue
    if best >= 0:
        ct = math.cos(best_t)
        st = math.sin(best_t)
        out[0] = mx + rg * (ct * ux + st * vx)
        out[1] = my + rg * (ct * uy + st * vy)
        out[2] = mz + rg * (ct * uz + st * vz)
    return best


@nb.njit(**NUMBA_OPTS)
def advance(points, normals, rho, gpoints, gids, cell_start, tkeys, tcells, geometry, dims,
            faces, he_from, he_to, he_opp, he_next, he_state, he_center, v_head, v_used, queue,
            sc, counters, nb_ids, nb_d2, budget):
    """Run pivots and seed searches for radius ρ until done, out of room, or out of budget.

    All state lives in the arrays passed in, so the caller can grow them and call again.
    """
    center = np.empty(3)
    ncells = cell_start.shape[0] - 1
    work = 0
    while True:
        if sc[SC_NFACES] + 1 > faces.shape[0] or sc[SC_NHE] + 3 > he_from.shape[0]:
            return STATUS_FULL
        if work >= budget:
            return STATUS_BUDGET
        work += 1
        if sc[SC_QCOUNT] > 0:
            e = queue[sc[SC_QHEAD]]
            sc[SC_QHEAD] = (sc[SC_QHEAD] + 1) % queue.shape[0]
            sc[SC_QCOUNT] -= 1
            if he_state[e] != ACTIVE:
                continue
            a = he_from[e]
            b = he_to[e]
            k = _pivot(e, points, rho, gpoints, gids, cell_start, tkeys, tcells, geometry, dims,
                       he_from, he_to, he_opp, he_center, he_next, v_head, center)
            if k == -2:
                he_state[e] = BOUNDARY
                counters[C_DEGENERATE] += 1
                continue
            if k < 0 or k == he_opp[e]:
                he_state[e] = BOUNDARY
                counters[C_NO_HIT] += 1
                continue
            if not _normals_agree(points, normals, b, a, k):
                he_state[e] = BOUNDARY
                counters[C_NORMAL] += 1
                continue
            if v_used[k]:
                if not _on_front(k, v_head, he_state, he_next):
                    he_state[e] = BOUNDARY
                    counters[C_INTERIOR] += 1
                    continue
                if _find_he(a, k, v_head, he_to, he_next) != -1 or \
                        _find_he(k, b, v_head, he_to, he_next) != -1:
                    he_state[e] = BOUNDARY
                    counters[C_NONMANIFOLD] += 1
                    continue
            counters[C_PIVOTS] += 1
            _add_face(b, a, k, center[0], center[1], center[2], faces, he_from, he_to, he_opp,
                      he_next, he_state, he_center, v_head, v_used, queue, sc)
            continue
        # the front is exhausted: look for a new seed, resuming where the last search stopped
        found = False
        while sc[SC_CURSOR] < ncells and not found:
            c = sc[SC_CURSOR]
            s0 = cell_start[c]
            s1 = cell_start[c + 1]
            used = False
            for s in range(s0, s1):
                if v_used[gids[s]]:
                    used = True
                    break
            if used:
                sc[SC_CURSOR] += 1
                continue
            tries = 0
            for s in range(s0, s1):
                p = gids[s]
                counters[C_SEED_TRIED] += 1
                ok, b, c2 = _try_seed(p, points, normals, rho, gpoints, gids, cell_start, tkeys,
                                      tcells, geometry, dims, v_used, nb_ids, nb_d2, center)
                if ok:
                    counters[C_SEEDS] += 1
                    _add_face(p, b, c2, center[0], center[1], center[2], faces, he_from, he_to,
                              he_opp, he_next, he_state, he_center, v_head, v_used, queue, sc)
                    found = True
                    break
                tries += 1
                if tries >= SEED_TRIES_PER_CELL:
                    break
            sc[SC_CURSOR] += 1
        if not found:
            return STATUS_DONE


@nb.njit(**NUMBA_OPTS)
def reactivate(points, rho, gpoints, gids, cell_start, tkeys, tcells, geometry, dims,
               he_from, he_to, he_opp, he_state, he_center, queue, sc, counters):
    """Re-open boundary edges whose face has an empty ball of the new, larger radius ρ."""
    center = np.empty(3)
    rho2 = rho * rho
    for e in range(sc[SC_NHE]):
        if he_state[e] == INTERIOR:
            continue
        a = he_from[e]
        b = he_to[e]
        o = he_opp[e]
        if not _ball_center(points, a, b, o, rho2, center):
            he_state[e] = BOUNDARY
            continue
        if _ball_is_empty(center[0], center[1], center[2], rho, a, b, o, gpoints, gids,
                          cell_start, tkeys, tcells, geometry, dims):
            he_center[e, 0] = center[0]
            he_center[e, 1] = center[1]
            he_center[e, 2] = center[2]
            if he_state[e] != ACTIVE:
                counters[C_REACTIVATED] += 1
            he_state[e] = ACTIVE
            _push(e, queue, sc)
        else:
            he_state[e] = BOUNDARY


@nb.njit(**NUMBA_OPTS)
def count_front(he_state, n_he):
    """Half-edges that are not interior: the boundary edges of the mesh."""
    m = 0
    for e in range(n_he):
        if he_state[e] != INTERIOR:
            m += 1
    return m
