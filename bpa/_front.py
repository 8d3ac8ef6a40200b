"""The growable front of one reconstruction: allocation, doubling, and the budgeted kernel loop.

Shared by the in-memory path (:mod:`bpa.pivoting`) and the tile and seam tasks
(:mod:`bpa._tiles`), so that both grow their state arrays and drive :func:`bpa._kernels.advance`
the same way.
"""
from __future__ import annotations

import numpy as np

from bpa import _kernels as K

__all__ = ["BUDGET", "new_front", "grown", "run"]

# Pivots and seed steps per kernel call: large enough that call overhead is invisible, small
# enough that a progress bar moves and Ctrl-C is honoured within a fraction of a second.
BUDGET = 200_000


def new_front(v_head, v_used, n_points) -> K.Front:
    """An empty front sized for about ``n_points`` points (it grows when full).

    Parameters
    ----------
    v_head : (n,) int32
        Head of each vertex's half-edge chain, -1 for none (shared by slab threads).
    v_used : (n,) bool
        Vertices used by a face (shared likewise).
    n_points : int
        Points this front is expected to cover: a surface has about two faces per vertex.
    """
    faces = int(2.1 * n_points) + 1024
    return K.Front(
        faces=np.empty((faces, 3), np.int32),
        he=np.empty((3 * faces, 5), np.int32),
        queue=np.empty(4096 + n_points // 8, np.int32),
        v_head=v_head, v_used=v_used,
        sc=np.zeros(K.NSC, np.int64), counters=np.zeros(K.NCOUNTERS, np.int64),
        nb_ids=np.empty(8192, np.int64), nb_d2=np.empty(8192, np.float64),
    )


def grown(f: K.Front, queue_room: int = 3) -> K.Front:
    """A copy of ``f`` with room for at least one more face and ``queue_room`` queued edges."""
    sc = f.sc
    changes = {}
    if sc[K.SC_NFACES] + 1 > f.faces.shape[0]:
        faces = np.empty((2 * f.faces.shape[0], 3), np.int32)
        faces[: f.faces.shape[0]] = f.faces
        changes["faces"] = faces
    if sc[K.SC_NHE] + 3 > f.he.shape[0]:
        m = int(sc[K.SC_NHE])
        he = np.empty((2 * f.he.shape[0], 5), np.int32)
        he[:m] = f.he[:m]
        changes["he"] = he
    if sc[K.SC_QCOUNT] + queue_room > f.queue.shape[0]:
        head, count, q = int(sc[K.SC_QHEAD]), int(sc[K.SC_QCOUNT]), f.queue
        new = np.empty(max(2 * q.shape[0], count + queue_room + 1024), np.int32)
        new[:count] = q[(head + np.arange(count)) % q.shape[0]]  # unroll the ring buffer
        sc[K.SC_QHEAD] = 0
        changes["queue"] = new
    return f._replace(**changes) if changes else f


def run(f, pts, nrm, rho, grid, owner, me, cell_lo, cell_hi, progress, grow=True) -> K.Front:
    """Call :func:`bpa._kernels.advance` until it is done, growing ``f`` when it is full.

    Seeds are looked for from grid cell ``cell_lo`` on; ``progress`` (optional) is called with
    the number of new faces after each kernel call. Returns the front, possibly a grown copy.
    With ``grow=False`` a full front is returned as it is, not grown: the edges still in its
    queue and the cells not yet searched for seeds are then left to the caller.
    """
    f.sc[K.SC_CURSOR] = cell_lo
    reported = int(f.sc[K.SC_NFACES])
    while True:
        status = K.advance(pts, nrm, rho, grid, owner, me, cell_lo, cell_hi, f, BUDGET)
        if progress is not None:
            now = int(f.sc[K.SC_NFACES])
            progress(now - reported)
            reported = now
        if status == K.STATUS_DONE:
            return f
        if status == K.STATUS_FULL:
            if not grow:
                return f
            f = grown(f)
