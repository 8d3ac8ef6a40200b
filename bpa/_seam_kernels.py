"""Numba kernels for a front whose rows lie in several ranges of its arrays (the slab threads).

The slab threads of :mod:`bpa.pivoting` write their faces and half-edges into their own
regions of one shared faces and one shared half-edge array, and leave them there: closing the
regions up moved the second thread's rows (2.1 M half-edges of five merged scans at 1 M points)
onto the first region's untouched capacity, whose first touches made it the largest serial
cost of two threads (0.1-0.45 s of CPU against 2.2 s per thread; 2026-12-16, ef140e4). A
front then lives in a list of live row ranges, taken in the order the passes made them (the
order the closed-up front had), with unused, never-touched rows between them that nothing
reads. These kernels are the passes that need that list: they take the ranges as two (r,)
int64 arrays of first and end rows.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from bpa import _kernels as K
from bpa._config import NUMBA_OPTS, SEED_MAX_NEIGHBOURS, SEED_TRIES_PER_CELL

__all__ = ["to_absolute", "queue_rows", "caller_faces", "compact", "seed_cells"]


@nb.njit(**NUMBA_OPTS)
def to_absolute(he, count, offset, v_head, v_lo, v_hi, frozen_bound):
    """Number the first ``count`` rows of ``he`` ((E, 5) int32, a thread's region, which
    numbered them from its own first row) as rows of the whole array, which starts ``offset``
    rows before it: ``offset`` is added to their chain links and to the chain heads of the
    thread's vertices ``v_lo`` to ``v_hi``. Returns the rows among them that are FROZEN
    ((k,) int64, ascending, numbered in the whole array), found in the same pass; the thread
    froze ``frozen_bound`` edges (``C_FROZEN``), at least k.

    One pass over the rows, not two: the second thread's links and the frozen rows of a slab
    were two reads of its 57 MB of half-edges (1 M bunny), 11 and 16 ms after its pivots.
    """
    out = np.empty(frozen_bound, dtype=np.int64)
    m = 0
    for e in range(count):
        if offset != 0 and he[e, K.HE_NEXT] >= 0:
            he[e, K.HE_NEXT] += offset
        if he[e, K.HE_STATE] == K.FROZEN:
            if m < frozen_bound:
                out[m] = e + offset
            m += 1
    if m > frozen_bound:   # a bound that was short (never): the rows again, all of them
        out = np.empty(m, dtype=np.int64)
        m = 0
        for e in range(count):
            if he[e, K.HE_STATE] == K.FROZEN:
                out[m] = e + offset
                m += 1
    if offset != 0:
        for v in range(v_lo, v_hi):
            if v_head[v] >= 0:
                v_head[v] += offset
    return out[:m]


@nb.njit(**NUMBA_OPTS)
def queue_rows(f, rows):
    """Turn the half-edges ``rows`` ((k,) int64) of front ``f`` ACTIVE and queue them in that
    order (the caller gives the queue room for k more)."""
    for t in range(rows.shape[0]):
        e = rows[t]
        f.he[e, K.HE_STATE] = K.ACTIVE
        K._push(e, f)


@nb.njit(**NUMBA_OPTS)
def caller_faces(faces, lo, hi, order, out):
    """The faces of the ranges ``lo[i]`` to ``hi[i]`` of ``faces`` ((F, 3) int32, internal
    numbering), one range after the other, into ``out`` ((m, 3) int64, m their total), each
    vertex ``v`` as ``order[v]`` (the caller's numbering). ``order[faces]`` in NumPy would
    first widen the int32 indices to an int64 copy: at 20 M points 0.9 GB of fresh memory
    more."""
    t = 0
    for r in range(lo.shape[0]):
        for i in range(lo[r], hi[r]):
            for k in range(3):
                out[t, k] = order[faces[i, k]]
            t += 1


@nb.njit(**NUMBA_OPTS)
def _renumbered(e, lo, hi, start):
    """The new row of row ``e``: ``start[r] + e - lo[r]`` for the range r that holds it (the
    ranges do not overlap; ``lo`` need not be sorted, there are few of them)."""
    for r in range(lo.shape[0]):
        if lo[r] <= e and e < hi[r]:
            return start[r] + e - lo[r]
    return np.int64(-1)   # not reached: links only point into live rows


@nb.njit(**NUMBA_OPTS)
def compact(he, faces, v_head, he_lo, he_hi, face_lo, face_hi, he_out, faces_out):
    """Copy the live ranges of ``he`` and ``faces`` one after the other to the start of
    ``he_out`` and ``faces_out`` (new arrays), renumbering the chain links and the chain heads
    ``v_head`` (in place) for the new rows."""
    start = np.empty(he_lo.shape[0], dtype=np.int64)
    t = 0
    for r in range(he_lo.shape[0]):
        start[r] = t
        t += he_hi[r] - he_lo[r]
    for r in range(he_lo.shape[0]):
        for e in range(he_lo[r], he_hi[r]):
            d = start[r] + e - he_lo[r]
            for j in range(5):
                he_out[d, j] = he[e, j]
            nxt = he[e, K.HE_NEXT]
            if nxt >= 0:
                he_out[d, K.HE_NEXT] = _renumbered(nxt, he_lo, he_hi, start)
    for v in range(v_head.shape[0]):
        if v_head[v] >= 0:
            v_head[v] = _renumbered(v_head[v], he_lo, he_hi, start)
    t = 0
    for r in range(face_lo.shape[0]):
        for i in range(face_lo[r], face_hi[r]):
            for k in range(3):
                faces_out[t, k] = faces[i, k]
            t += 1


@nb.njit(**NUMBA_OPTS)
def seed_cells(points, normals, rho, g, owner, v_used, c_lo, c_hi, scratch, settled):
    """(k,) int64: the cells ``c_lo`` to ``c_hi`` where the stitch's seed search may still
    find a seed, in order; ``g`` numbers the points by position (``ids`` the identity).

    The stitch searches every cell after the slab threads did (each its own cells) and
    found nothing more in nearly all of them. A cell is left out when it fails now for
    a reason that can only last: a point of it is used (points never become unused), or
    each of the points the search would try (up to :data:`SEED_TRIES_PER_CELL`) has at most
    :data:`SEED_MAX_NEIGHBOURS` unused neighbours within 2ρ and no seed among them. Later,
    after more faces, its candidates are a subset of these, every pair of them failed now, and
    the test of a pair (normals, ball, empty ball) depends on no state, so it fails again.
    ``scratch``: ``nb_ids`` of the front the stitch will use (its length bounds the
    candidates kept there). ``settled`` ((cells,) bool, or (0,)): cells that a slab thread
    already found to fail so, with every point around them its own (``Front.settled``); they
    are left out without a search. (On five merged scans at 1 M points the search tried again
    the 780 points whose seeds had failed in the slab threads: 0.03-0.045 s of each of two
    threads; 2026-12-16, commit ef37223.)
    """
    center = np.empty(3)
    cells = np.empty(27, dtype=np.int64)
    nearest = np.empty(SEED_MAX_NEIGHBOURS, dtype=np.int64)
    nb_ids = np.empty_like(scratch)
    nb_d2 = np.empty(scratch.shape[0], dtype=np.float64)
    keep = np.zeros(c_hi - c_lo, dtype=np.bool_)
    for c in range(c_lo, c_hi):
        if settled.shape[0] > 0 and settled[c]:
            continue
        s0, s1 = g.cell_start[c], g.cell_start[c + 1]
        used = False
        for s in range(s0, s1):
            if v_used[g.ids[s]]:
                used = True
                break
        if used:
            continue
        tries = 0
        for s in range(s0, s1):
            p = g.ids[s]
            m = K._seed_neighbours(p, points, rho, g, owner, np.int64(-1), v_used, nb_ids,
                                   nb_d2, cells)
            if m > SEED_MAX_NEIGHBOURS:
                keep[c - c_lo] = True   # the nearest 100 may change as points get used
                break
            ok, _, _ = K._seed_among(p, m, points, normals, rho, g, nb_ids, nb_d2, nearest,
                                     center, cells)
            if ok:
                keep[c - c_lo] = True
                break
            tries += 1
            if tries >= SEED_TRIES_PER_CELL:
                break
    return c_lo + np.flatnonzero(keep)
