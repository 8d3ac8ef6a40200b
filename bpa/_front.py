"""The growable front of one reconstruction: allocation, doubling, and the budgeted kernel loop.

Shared by the in-memory path (:mod:`bpa.pivoting`) and the tile and seam tasks
(:mod:`bpa._tiles`), so that both grow their state arrays and drive :func:`bpa._kernels.advance`
the same way.
"""
from __future__ import annotations

import math
import mmap
import sys

import numpy as np

from bpa import _kernels as K

__all__ = ["BUDGET", "new_front", "grown", "run", "empty_small_pages"]

#: Arrays of at least this many bytes get their own mapping in :func:`empty_small_pages`: NumPy
#: gives its huge-page advice from 4 MiB on, and below that a mapping per array is not worth it.
SMALL_PAGES_FROM = 4 << 20

# Pivots and seed steps per kernel call: large enough that call overhead is invisible, small
# enough that a progress bar moves and Ctrl-C is honoured within a fraction of a second.
BUDGET = 200_000


def empty_small_pages(shape, dtype) -> np.ndarray:
    """``np.empty(shape, dtype)``, C order, in memory of ordinary (4 KiB) pages.

    On Linux, NumPy advises the kernel to back every array of 4 MiB or more with transparent
    huge pages (``madvise(MADV_HUGEPAGE)``). Where the first touch of a huge page is slow (a
    virtual machine whose host supplies the 2 MiB at once, direct compaction of fragmented
    memory), that first touch costs more than the work done in the memory. Measured
    2026-12-16 on the project's 2-core VM (NumPy 2.4.6, commit de549a0):
    ``a = np.empty((7_000_000, 5), np.int32); a[:, 0] = 1`` (140 MB) in a fresh process took 0.36-1.68 s with the advice and
    0.06-0.12 s without it (four alternating pairs); ``bpa.reconstruct`` of the 1 M-point
    bunny on one thread, in a fresh process, spent 0.06, 1.08 and 1.20 s of system time (of
    2.5-3.9 s of CPU), and 0.30-0.48 s with the front allocated here (docs/bpa.md). A
    private anonymous mapping gets no advice (the kernel's "madvise" mode then uses small
    pages); it is unmapped when the array is freed.
    Other systems and small arrays get ``np.empty``.

    Parameters
    ----------
    shape : tuple of int
        The array's shape.
    dtype : numpy dtype
        Its element type.

    Returns
    -------
    numpy.ndarray
        Uninitialised, writable, C-contiguous; ``arr[a:b].base is arr``, as for ``np.empty``.
    """
    dtype = np.dtype(dtype)
    nbytes = math.prod(shape) * dtype.itemsize
    if nbytes < SMALL_PAGES_FROM or not sys.platform.startswith("linux"):
        return np.empty(shape, dtype)
    buf = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    return np.ndarray(shape, dtype=dtype, buffer=buf)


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
        faces=empty_small_pages((faces, 3), np.int32),
        he=empty_small_pages((3 * faces, 5), np.int32),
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
        faces = empty_small_pages((2 * f.faces.shape[0], 3), np.int32)
        faces[: f.faces.shape[0]] = f.faces
        changes["faces"] = faces
    if sc[K.SC_NHE] + 3 > f.he.shape[0]:
        m = int(sc[K.SC_NHE])
        he = empty_small_pages((2 * f.he.shape[0], 5), np.int32)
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
