"""The public Ball-Pivoting entry point: validation, neighbour grid, slabs, radius passes.

The work itself happens in :mod:`bpa._kernels`, driven through the growable fronts of
:mod:`bpa._front`; this module validates the input once, chooses the radii, sorts the points once
into a spatially coherent internal order, builds the bucket-sorted grid once per radius, runs the
slab threads of each pass and the serial stitch that continues their fronts across the
seams (or hands a cloud too large for memory to the slab sweep of :mod:`bpa._sweep`), and turns
the kernels' counters into :class:`~bpa._mesh.ReconstructionStats`.
"""
from __future__ import annotations

import os
import threading
import time
import warnings
from typing import NamedTuple

import numpy as np

from bpa import _kernels as K
from bpa import _seam_kernels as S
from bpa._config import DEFAULT_RADIUS_FACTOR, NORMAL_NEIGHBOURS
from bpa._front import grown, new_front, run
from bpa._grid import (bounds, build_grid, distinct_rows, extent_warning, grid_dims,
                       in_cell_order, local_origin, side_by_side)
from bpa._mesh import Mesh, ReconstructionStats, counter_fields
from bpa._pages import in_small_pages
from bpa._sweep import IN_MEMORY_BYTES_PER_POINT, SWEEP_BYTES_PER_POINT, available_memory, sweep
from bpa._validate import as_normals, as_positive_number, as_radii, as_sigma, checked_cloud
from bpa.audit import boundary_edge_count
from bpa.normals import _estimated, _viewer_directions
from bpa.radii import auto_radii
from bpa.spacing import distinct_spacing

__all__ = ["reconstruct"]

# Below this many points per thread, a thread's start-up and the seam cost more than they save.
_MIN_POINTS_PER_WORKER = 50_000

# Faces room per point of each thread's region of the shared front arrays: a surface has about
# two faces per vertex; a thread that needs more grows into a private array (then copied).
_REGION_FACES_PER_POINT = 2.2

# A later radius pass runs its slab threads in the room left in the front's arrays when that is
# at least this many faces per point; a thread whose room runs out leaves its edges to the stitch.
_LATER_FACES_PER_POINT = 0.25

# Half-edge rows that a pass over the row ranges of a front (_on_ranges) hands a kernel at once.
_RANGE_PIECE = 1 << 20

# The smallest slab of the out-of-core sweep: below it, the halo and the seams dominate.
_MIN_SLAB_POINTS = 100_000


class _Rows:
    """Where the rows of a front live when slab threads write into regions of its arrays.

    ``he`` and ``faces``: the live (first, end) row ranges, in the order the passes made them
    (the order a closed-up front would have them in, so that every pass over the rows takes
    them in the same order as before the regions stayed in place); the rows between them were
    never written and are never read. Each half-edge range also names its maker, (first, end,
    maker): the slab whose thread made it (its edges have both ends in that slab), or -1 for
    the stitch or a front made in one piece. ``room``: per slab, the (first, end) half-edge and
    (first, end) face rows its thread appends to in a later pass; the last slab's room reaches
    the end of the arrays, and the serial stitch appends there too.
    """

    __slots__ = ("he", "faces", "room")

    def __init__(self, he, faces, room):
        self.he, self.faces, self.room = he, faces, room

    @classmethod
    def whole(cls, f, slabs=1):
        """One range: the rows of a front made in one piece; all room at its end, the last
        slab's."""
        n_he, n_faces = int(f.sc[K.SC_NHE]), int(f.sc[K.SC_NFACES])
        empty = (n_he, n_he, n_faces, n_faces)
        return cls([(0, n_he, -1)], [(0, n_faces)],
                   [empty] * (slabs - 1) + [(n_he, f.he.shape[0], n_faces, f.faces.shape[0])])

    def he_pairs(self, makers=None):
        """The (first, end) half-edge ranges, in order; with ``makers``, of those makers only."""
        return [(lo, hi) for lo, hi, m in self.he if makers is None or m in makers]

    def bounds(self, which):
        """(first rows (r,) int64, end rows (r,) int64) of the ``"he"`` or ``"faces"`` ranges."""
        pairs = self.he_pairs() if which == "he" else self.faces
        ranges = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        return np.ascontiguousarray(ranges[:, 0]), np.ascontiguousarray(ranges[:, 1])

    def faces_made(self):
        """The number of live faces."""
        return sum(hi - lo for lo, hi in self.faces)

    def append(self, w, f, maker):
        """Take the rows slab ``w``'s thread (``maker`` w) or the stitch (in the last slab's
        room, ``maker`` -1) appended to the slab's room up to ``f``'s counts as the next
        ranges; the room then starts after them."""
        he_lo, he_hi, face_lo, face_hi = self.room[w]
        n_he, n_faces = int(f.sc[K.SC_NHE]), int(f.sc[K.SC_NFACES])
        _extend(self.he, he_lo, n_he, maker)
        _extend(self.faces, face_lo, n_faces)
        if w == len(self.room) - 1:   # the arrays may have grown (the stitch)
            he_hi, face_hi = f.he.shape[0], f.faces.shape[0]
        self.room[w] = (n_he, he_hi, n_faces, face_hi)


def _extend(ranges, lo, hi, *tag):
    """Add rows ``lo`` to ``hi`` (and ``tag``) after the last of ``ranges``, into it when they
    continue it (with the same tag)."""
    if hi <= lo:
        return
    if ranges and ranges[-1][1] == lo and tuple(ranges[-1][2:]) == tag:
        ranges[-1] = (ranges[-1][0], hi) + tag
    else:
        ranges.append((lo, hi) + tag)


def _on_ranges(f, ranges, kernel, he=None):
    """Call ``kernel(sub)`` on the front ``sub`` of each range (first, end) of the half-edge
    rows ``he`` (default ``f.he``; a slab thread's ``f.he`` ends at its room, the rows of the
    earlier passes may lie beyond it), in order: ``sub.he`` is that range (in pieces of at most
    :data:`_RANGE_PIECE` rows, so that its scratch queue stays small), with a scratch queue;
    what it queued then goes to the end of ``f``'s queue, renumbered, as if ``kernel`` had gone
    through the ranges as one array. For :func:`bpa._kernels.reactivate` and
    :func:`bpa._kernels.thaw`, which visit every row up to ``sc[SC_NHE]``. Returns ``f`` (a
    grown copy when its queue was full)."""
    he = f.he if he is None else he
    longest = max([hi - lo for lo, hi in ranges], default=0)
    scratch = np.empty(min(longest, _RANGE_PIECE) + 1, np.int32)
    for first, end in ranges:
        for lo in range(first, end, _RANGE_PIECE):
            hi = min(end, lo + _RANGE_PIECE)
            sc = np.zeros(K.NSC, np.int64)
            sc[K.SC_NHE] = hi - lo
            sub = f._replace(he=he[lo:hi], queue=scratch, sc=sc)
            kernel(sub)
            count = int(sc[K.SC_QCOUNT])
            if count == 0:
                continue
            f = grown(f, queue_room=count + 3)
            q, head, n = f.queue, int(f.sc[K.SC_QHEAD]), int(f.sc[K.SC_QCOUNT])
            q[(head + n + np.arange(count)) % q.shape[0]] = scratch[:count] + lo
            f.sc[K.SC_QCOUNT] = n + count
    return f


def _front_edges(f, rows):
    """Half-edges of ``f`` that are not interior (the boundary of the mesh so far): its rows
    less the two that each glue turned interior (``C_GLUED``, summed over every front that
    made them; no interior row ever leaves that state). The same number as counting the
    rows whose state is not INTERIOR, which read 115 MB of half-edges at 1 M points (8-10 ms
    on two threads, 12 ms on one; 2026-12-16, commit cc6adc2)."""
    return sum(hi - lo for lo, hi in rows.he_pairs()) - 2 * int(f.counters[K.C_GLUED])


def _split(ranges, parts):
    """``ranges`` [(first, end)] cut into at most ``parts`` lists of ranges with about equal
    rows, in order (a part of 100,000 rows at least)."""
    total = sum(hi - lo for lo, hi in ranges)
    parts = max(1, min(parts, total // 100_000))
    bounds = [total * w // parts for w in range(parts + 1)]
    out = [[] for _ in range(parts)]
    w = done = 0
    for lo, hi in ranges:
        while lo < hi:
            while done >= bounds[w + 1]:
                w += 1
            take = min(hi, lo + bounds[w + 1] - done)
            out[w].append((lo, take))
            done += take - lo
            lo = take
    return out


def _caller_faces(f, rows, order, threads):
    """(m, 3) int64: the faces of ``f`` in the caller's numbering ``order``, in pass order,
    gathered by ``threads`` threads side by side."""
    parts = _split(rows.faces, threads)
    offsets = np.cumsum([0] + [sum(hi - lo for lo, hi in p) for p in parts])
    out = np.empty((int(offsets[-1]), 3), dtype=np.int64)

    def gather(w):
        lo, hi = (np.array([r[i] for r in parts[w]], dtype=np.int64) for i in (0, 1))
        S.caller_faces(f.faces, lo, hi, order, out[offsets[w]:offsets[w + 1]])

    side_by_side(gather, len(parts))
    return out


def _merge(fronts, bases, slab_points):
    """One front, copied together, from slab threads' fronts of which at least one outgrew
    its region (the others' rows are still in their regions of the shared arrays).

    Thread w's rows are the first of its ``he`` and ``faces``; its chain links and its
    vertices' chain heads number them from ``bases[w]`` (0 for a private array, its region's
    first row in the shared array for a thread whose rows stayed in place).
    """
    n_he = [int(f.sc[K.SC_NHE]) for f in fronts]
    n_faces = [int(f.sc[K.SC_NFACES]) for f in fronts]
    total_he, total_faces = sum(n_he), sum(n_faces)
    spare = max(1024, total_faces // 20)
    faces = np.empty((total_faces + spare, 3), np.int32)
    he = np.empty((total_he + 3 * spare, 5), np.int32)
    v_head = fronts[0].v_head
    pos_he = pos_f = 0
    for w, f in enumerate(fronts):
        b = bases[w]
        part = he[pos_he:pos_he + n_he[w]]
        part[:] = f.he[:n_he[w]]
        nxt = part[:, K.HE_NEXT]
        nxt[nxt >= 0] += pos_he - b
        faces[pos_f:pos_f + n_faces[w]] = f.faces[:n_faces[w]]
        lo, hi = slab_points[w]
        heads = v_head[lo:hi]
        heads[heads >= 0] += pos_he - b
        pos_he += n_he[w]
        pos_f += n_faces[w]
    frozen = int((he[:total_he, K.HE_STATE] == K.FROZEN).sum())
    sc = np.zeros(K.NSC, np.int64)
    sc[K.SC_NHE] = total_he
    sc[K.SC_NFACES] = total_faces
    first = fronts[0]
    f = K.Front(faces=faces, queue=np.empty(frozen + 4096, np.int32),
                v_head=v_head, v_used=first.v_used, sc=sc,
                counters=np.sum([f.counters for f in fronts], axis=0),
                nb_ids=first.nb_ids, nb_d2=first.nb_d2, he=he)
    K.thaw(f)
    return f, _Rows.whole(f, len(fronts))


def _in_place(fronts, frozen, regions):
    """One front over the shared arrays from slab threads whose rows all stayed in their
    regions (numbered as rows of the whole arrays), nothing moved; their FROZEN rows
    ``frozen`` (a (k,) int64 array per thread) queued, thread by thread."""
    faces_all, he_all, face_off = regions
    he_ranges, face_ranges, room = [], [], []
    for w, f in enumerate(fronts):
        a, b = int(face_off[w]), int(face_off[w + 1])
        n_he, n_faces = int(f.sc[K.SC_NHE]), int(f.sc[K.SC_NFACES])
        he_ranges.append((3 * a, 3 * a + n_he, w))
        face_ranges.append((a, a + n_faces))
        room.append((3 * a + n_he, 3 * b, a + n_faces, b))
    frozen = np.concatenate(frozen)
    sc = np.zeros(K.NSC, np.int64)
    sc[K.SC_NHE], sc[K.SC_NFACES] = room[-1][0], room[-1][2]
    first = fronts[0]
    f = K.Front(faces=faces_all, he=he_all, queue=np.empty(len(frozen) + 4096, np.int32),
                v_head=first.v_head, v_used=first.v_used, sc=sc,
                counters=np.sum([f.counters for f in fronts], axis=0),
                nb_ids=first.nb_ids, nb_d2=first.nb_d2)
    S.queue_rows(f, frozen)
    return f, _Rows(he_ranges, face_ranges, room)


def _slab_owners(grid, slabs):
    """(owner (n,) int8: the slab of each point, [(first, end) point of each slab]) for
    ``slabs`` [(first, end) cell] of ``grid`` (the first pass's, in cell order)."""
    owner = np.empty(len(grid.ids), np.int8)
    slab_points = []
    for w, (c0, c1) in enumerate(slabs):
        p0, p1 = int(grid.cell_start[c0]), int(grid.cell_start[c1])
        owner[p0:p1] = w
        slab_points.append((p0, p1))
    return owner, slab_points


def _first_pass(pts, nrm, rho, grid, slab_cells, progress, clock):
    """The first radius: slabs in threads side by side, then the stitch across their seams
    (laps ``clock`` for ``pivot_and_seed`` and ``seams``). Returns the front, where its rows
    lie (:class:`_Rows`), the slab of each point and the [(first, end)] point range of each
    slab."""
    n = len(pts)
    v_head = np.full(n, -1, np.int32)
    v_used = np.zeros(n, np.bool_)
    slabs = [(int(slab_cells[i]), int(slab_cells[i + 1])) for i in range(len(slab_cells) - 1)]
    owner, slab_points = _slab_owners(grid, slabs)
    if len(slabs) == 1:
        f = new_front(v_head, v_used, n)
        f = run(f, pts, nrm, rho, grid, owner, -1, 0, slabs[0][1], progress)
        clock.lap("pivot_and_seed")
        return f, _Rows.whole(f), owner, slab_points
    # one faces and one half-edge array, a region per thread (untouched capacity costs no
    # memory; bpa._pages: in ordinary pages, as all of a reconstruction's memory); the
    # regions stay where they are, so that no row is moved onto fresh memory
    caps = [int(_REGION_FACES_PER_POINT * (p1 - p0)) + 1024 for p0, p1 in slab_points]
    face_off = np.concatenate(([0], np.cumsum(caps))).astype(np.int64)
    faces_all = np.empty((int(face_off[-1]), 3), np.int32)
    he_all = np.empty((3 * int(face_off[-1]), 5), np.int32)
    # the cells whose seed search failed in a slab thread for a reason that lasts, so that
    # the stitch does not search them again (each thread writes only its own cells)
    settled = np.zeros(len(grid.cell_start) - 1, np.bool_)

    def front(w):
        f = new_front(v_head, v_used, slab_points[w][1] - slab_points[w][0])
        a, b = int(face_off[w]), int(face_off[w + 1])
        f = f._replace(faces=faces_all[a:b], he=he_all[3 * a:3 * b], settled=settled)
        f = run(f, pts, nrm, rho, grid, owner, w, slabs[w][0], slabs[w][1], tick)
        if f.he.base is not he_all or f.faces.base is not faces_all:
            return f, 0, None   # it outgrew its region into private arrays
        # in its thread, not after the join: number the rows as rows of the whole arrays
        return f, 3 * a, S.to_absolute(f.he, int(f.sc[K.SC_NHE]), 3 * a, v_head,
                                       slab_points[w][0], slab_points[w][1],
                                       int(f.counters[K.C_FROZEN]))

    tick = _locked(progress)
    done = side_by_side(front, len(slabs))
    clock.lap("pivot_and_seed")
    fronts = [d[0] for d in done]
    if all(d[2] is not None for d in done):
        f, rows = _in_place(fronts, [d[2] for d in done], (faces_all, he_all, face_off))
    else:
        f, rows = _merge(fronts, [d[1] for d in done], slab_points)
    del faces_all, he_all
    f = _stitch(f, pts, nrm, rho, grid, owner, len(slabs), progress, settled)
    rows.append(len(slabs) - 1, f, -1)
    clock.lap("seams")
    return f, rows, owner, slab_points


def _stitch(f, pts, nrm, rho, grid, owner, threads, progress, settled=K.NO_SETTLED):
    """The serial stitch after the slab threads: the queued edges, then a seed search anywhere;
    the same front as ``run(f, ..., -1, 0, ncells, progress)``, but the cells where a seed can
    still be found are picked out first by ``threads`` threads side by side
    (:func:`bpa._seam_kernels.seed_cells`), and only those are searched, in order. (The
    threads searched every cell of their slabs; on five merged scans at 1 M points the serial
    search tried again the 780 points whose seeds had failed there: 0.05 s of one core;
    2026-12-16, ef140e4.) ``settled`` (the first pass's ``Front.settled``, or none): cells
    the slab threads found to fail for good, left out of that picking."""
    f = run(f, pts, nrm, rho, grid, owner, -1, 0, 0, progress)   # the queued edges first
    ncells = len(grid.cell_start) - 1
    cuts = [ncells * w // threads for w in range(threads + 1)]
    cells = np.concatenate(side_by_side(
        lambda w: S.seed_cells(pts, nrm, rho, grid, owner, f.v_used, cuts[w], cuts[w + 1],
                               f.nb_ids, settled), threads))
    for c in cells:
        f = run(f, pts, nrm, rho, grid, owner, -1, int(c), int(c) + 1, progress)
    return f


def _locked(progress):
    """``progress`` (or None) made safe to call from several threads."""
    if progress is None:
        return None
    lock = threading.Lock()

    def tick(new_faces):
        with lock:
            progress(new_faces)

    return tick


def _with_room(f, rows, slab_points):
    """A front whose every slab has room for :data:`_LATER_FACES_PER_POINT` faces a point of
    its own: ``f`` itself (the untouched capacity of the first pass's regions), or, when a
    slab's room is short, ``f`` with its live rows compacted into new arrays with regions of
    :data:`_REGION_FACES_PER_POINT` a point beyond them (fresh memory is slow to touch here,
    so the copy is the exception); ``rows`` is updated to match."""
    points = [p1 - p0 for p0, p1 in slab_points]
    if all(min(r[3] - r[2], (r[1] - r[0]) // 3) >= _LATER_FACES_PER_POINT * p + 1024
           for r, p in zip(rows.room, points)):
        return f
    n_he = sum(hi - lo for lo, hi in rows.he_pairs())
    n_faces = rows.faces_made()
    caps = [int(_REGION_FACES_PER_POINT * p) + 1024 for p in points]
    faces = np.empty((n_faces + sum(caps), 3), np.int32)
    he = np.empty((n_he + 3 * sum(caps), 5), np.int32)
    S.compact(f.he, f.faces, f.v_head, *rows.bounds("he"), *rows.bounds("faces"), he, faces)
    face_off = n_faces + np.concatenate(([0], np.cumsum(caps))).astype(np.int64)
    he_off = n_he + 3 * (face_off - n_faces)
    room = [(int(he_off[w]), int(he_off[w + 1]), int(face_off[w]), int(face_off[w + 1]))
            for w in range(len(caps))]
    sc = f.sc.copy()
    sc[K.SC_NHE], sc[K.SC_NFACES] = n_he, n_faces
    rows.he, rows.faces, rows.room = [(0, n_he, -1)], [(0, n_faces)], room
    return f._replace(faces=faces, he=he, sc=sc)


def _later_pass(f, rows, pts, nrm, rho, grid, owner, slab_points, progress):
    """A larger radius ρ in the slab threads side by side, then the serial stitch, as in the
    first pass; ``rows`` (:class:`_Rows`) says where ``f``'s rows lie and is updated.

    Each thread re-opens the boundary edges with both ends in its slab
    (:func:`bpa._kernels.reactivate`, into its own queue), pivots them and appends its faces
    and half-edges to its slab's room. It sees the whole arrays, since its chain links may point
    into rows of the earlier passes anywhere (the stitch's rows lie in the last slab's room),
    and ``SC_HE_END``/``SC_FACES_END`` end its appends at its room. Edges a thread leaves when
    its room is full are frozen.
    Then the edges between two slabs are re-opened, and the stitch continues them and every
    frozen edge, and looks for seeds anywhere. Deterministic for a given number of slabs.
    """
    f = _with_room(f, rows, slab_points)
    earlier = list(rows.he)
    front_edges = _front_edges(f, rows) + 4096
    ncells = len(grid.cell_start) - 1

    def front(w):
        he_lo, he_hi, face_lo, face_hi = rows.room[w]
        queue = np.empty(front_edges + (slab_points[w][1] - slab_points[w][0]) // 8, np.int32)
        sc = np.zeros(K.NSC, np.int64)
        sc[K.SC_NHE], sc[K.SC_NFACES] = he_lo, face_lo
        sc[K.SC_HE_END], sc[K.SC_FACES_END] = he_hi, face_hi
        fw = K.Front(faces=f.faces, he=f.he, queue=queue,
                     v_head=f.v_head, v_used=f.v_used, sc=sc,
                     counters=np.zeros(K.NCOUNTERS, np.int64),
                     nb_ids=np.empty_like(f.nb_ids), nb_d2=np.empty_like(f.nb_d2))
        # the rows another thread made hold none of this slab's edges
        mine = [(lo, hi) for lo, hi, m in earlier if m in (w, -1)]
        fw = _on_ranges(fw, mine, lambda sub: K.reactivate(pts, rho, grid, sub, owner, w),
                        he=f.he)
        fw = run(fw, pts, nrm, rho, grid, owner, w, 0, ncells, tick, grow=False)
        left = fw.queue[(int(fw.sc[K.SC_QHEAD]) + np.arange(int(fw.sc[K.SC_QCOUNT])))
                        % len(fw.queue)]
        left = left[f.he[left, K.HE_STATE] == K.ACTIVE]
        f.he[left, K.HE_STATE] = K.FROZEN   # a full room: the stitch continues them
        return fw

    tick = _locked(progress)
    fronts = side_by_side(front, len(slab_points))
    for w, fw in enumerate(fronts):
        rows.append(w, fw, w)
    sc = np.zeros(K.NSC, np.int64)
    sc[K.SC_NHE], sc[K.SC_NFACES] = fronts[-1].sc[K.SC_NHE], fronts[-1].sc[K.SC_NFACES]
    counters = f.counters + np.sum([fw.counters for fw in fronts], axis=0)
    f = f._replace(queue=np.empty(front_edges, np.int32), sc=sc, counters=counters)
    # edges between two slabs lie only in rows that no slab's thread made
    f = _on_ranges(f, rows.he_pairs(makers=(-1,)),
                   lambda sub: K.reactivate(pts, rho, grid, sub, owner, K.BETWEEN_SLABS))
    f = _on_ranges(f, rows.he_pairs(), K.thaw)
    f = _stitch(f, pts, nrm, rho, grid, owner, len(slab_points), progress)
    rows.append(len(slab_points) - 1, f, -1)
    return f


@in_small_pages
def reconstruct(points, radii=None, *, normals=None, viewpoints=None,
                radius_factor: float = DEFAULT_RADIUS_FACTOR, workers: int | None = None,
                max_memory: float | None = None, progress: bool = False, sigma=None,
                max_sigma: float | None = None) -> Mesh:
    """Reconstruct a triangle mesh from a point cloud with the Ball-Pivoting Algorithm.

    Bernardini, Mittleman, Rushmeier, Silva, Taubin (1999): a ball of radius ρ that touches
    three points and holds no other point makes a triangle; the ball pivots about the edges of
    the growing mesh until it touches a new point; when no edge can pivot, a new seed triangle
    is searched; then the next, larger radius re-opens the boundary edges and seeds again.

    Parameters
    ----------
    points : (n, 3) array_like of float, or any cloud :func:`bpa.as_cloud` reads
        The cloud, n >= 3 (an Open3D or trimesh cloud or mesh, a pandas DataFrame or a
        :class:`bpa.io.PointData` gives its points, normals and colours). Never modified or reordered: faces index it as given. Exact
        duplicates (rows equal in all three coordinates; 0.0 equals -0.0) are one point: they
        are merged into their first occurrence before the spacing d(P), the normal estimation
        and the pivoting, so a cloud stacked on itself gives the mesh of the cloud. Faces
        index the first occurrence of a duplicated point; its later copies stay unused, and
        their own given normals (and viewpoints) do not take part. ``stats.duplicates``
        counts the merged copies. A cloud without duplicates is not touched by this (one
        hash pass, about 30 ms per million points, finds that there are none).
    radii : float or sequence of float or "auto", optional
        Ball radii, positive and strictly increasing, one pass each. ``None`` takes the paper's
        rule r = c·d(P), with d(P) the average minimum (nearest-neighbour) distance and
        c = ``radius_factor`` (2.5, the best value of Koyuncu & Küllü's set (a)). ``"auto"``
        takes c·d(P) first, then the larger radii that the gaps measured on the cloud need
        (:func:`bpa.auto_radii`; docs/resolution.md says when to use which).
    normals : (n, 3) array_like of float, optional
        Oriented vertex normals (normalised here; zero length is an error). ``None``: the
        normals ``points`` carries, if it is a cloud object that has them; otherwise estimated
        (PCA over 16 neighbours), oriented toward ``viewpoints`` if given, otherwise by
        propagation over a minimum spanning tree.
    viewpoints : (3,) or (n, 3) array_like of float, optional
        Where each point was seen from; only used when ``normals`` is None.
    radius_factor : float
        c in r = c·d(P) when ``radii`` is None.
    workers : int, optional
        Threads of the radius passes (default: all cores). The cloud is cut into that many
        slabs along its longest axis, reconstructed side by side, and the fronts are then
        continued across the seams, so the result is one mesh with the same guarantees; each
        larger radius re-opens and pivots each slab's edges in its thread, then the edges
        between slabs. The result is deterministic for a given number of workers; clouds under
        50,000 points per worker use fewer threads.
    max_memory : float, optional
        Bytes the reconstruction may use beyond the cloud and its normals (default: 80 % of
        the memory the system has available at the call). When the in-memory path would need
        more (about 500 bytes per point), the cloud is swept in slabs along its longest axis
        instead (Bernardini et al. §4.5): ``workers`` slabs at a time, each with its own grid
        and front, the seams stitched afterwards, so that only about 120 bytes per point of
        the whole cloud stay in memory besides the slabs being worked on. The guarantees are
        the same; ``stats.slabs`` says how many slabs ran (0: in memory). ``points`` may be
        a read-only memmap.
    progress : bool
        Show a progress bar (tqdm) while pivoting.
    sigma : (n,) array_like of float, optional
        A confidence per point: the predicted standard deviation of its position, in the units
        of ``points`` (millimetres for a scan: ``triangulation.CameraPoints.sigma``, the
        ``sigma`` property of the camera and averaged PLYs), finite and > 0. On its own it
        changes nothing: the faces are bit for bit those without it.
    max_sigma : float, optional
        With ``sigma``: points whose sigma exceeds it are left out before anything else (the
        duplicates, the normal estimation, the spacing d(P) and the pivoting all see only the
        kept points), so the mesh equals that of the kept points alone, with its faces indexing
        the caller's points; the left-out points belong to no face, their rows of
        ``Mesh.normals`` are the given normals or, for estimated normals, NaN (none was
        estimated), and ``stats.low_confidence`` counts them. The empty-ball guarantee holds
        among the kept points. ``None`` (the default, the paper's method): nothing is left out.

    Returns
    -------
    Mesh
        ``faces`` (m, 3) int64 counter-clockwise seen from the normal side. Guarantees: every
        face's ρ-ball on its normal side touches its three vertices and holds no input point
        (ρ the radius of the pass that made it, ``Mesh.face_radius``; on co-spherical ties,
        points on the sphere do not count as inside); every face agrees with its three vertex
        normals (positive dot product); every undirected edge is used by at most two faces, in
        opposite directions (edge-manifold, consistently oriented). ``stats`` says what
        happened and, for an empty mesh, why; ``stats.timings`` gives the seconds of every
        phase (``validate``, ``duplicates``, ``normals``, ``spacing`` when d(P) is computed,
        ``local_origin``, ``grid``, ``pivot_and_seed``, ``seams``, ``later_radii``, or the
        ``sweep_*`` phases of the out-of-core sweep, and ``finish``), which sum to ``total``.
        ``normals`` has one row per input point: the given normals, or the estimated ones
        (copies of a point share its fit).

    Raises
    ------
    ValueError
        ``points`` not of shape (n, 3), fewer than 3 points, NaN or infinite coordinates;
        ``radii`` not positive, not finite or not increasing; ``normals`` of another shape,
        non-finite or of zero length; ``radius_factor`` not positive; ``workers`` < 1;
        ``max_memory`` not a positive number; ``sigma`` not of shape (n,), not finite or not
        > 0; ``max_sigma`` not a positive finite number, or given without ``sigma``.
    TypeError
        Non-numeric input.

    Warns
    -----
    RuntimeWarning
        The cloud is more than 10^7 radii across along some axis (parts far apart, or a stray
        point): there, float64 can no longer guarantee the empty balls (see Notes).

    Notes
    -----
    The guarantees hold wherever the cloud lies, at any ratio of its offset from the origin to
    its spacing (checked exactly with :mod:`bpa.audit` up to 10^12 times the spacing, at
    +1e8 and +1e13), and at any scale (checked from 1e-9 to 1e9). The kernels measure every
    coordinate from a local origin: per axis, when all coordinates have one sign and the one
    farthest from zero is at most twice the one nearest to it, that nearest coordinate, so
    that every difference is exact (Sterbenz's lemma) and the translated cloud is the same
    geometry; other axes straddle or touch zero and are left as they are. What remains is
    the cloud's extent: the guarantee holds up to 10^7 radii across along each axis, beyond
    which a ``RuntimeWarning`` says so. The points are the float64 values given: where
    rounding had already merged a cloud (a 1 mm sphere at 1e14), it is meshed as the points
    it holds, and an empty result says so in ``stats.reason``.

    Examples
    --------
    >>> import numpy as np, bpa
    >>> g = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0), [0.0]), -1).reshape(-1, 3)
    >>> mesh = bpa.reconstruct(g, 0.8, normals=np.tile([0.0, 0.0, 1.0], (100, 1)))
    >>> mesh.faces.shape
    (162, 3)
    """
    clock = PhaseClock()
    arg = _checked(points, radii, normals, radius_factor, workers, max_memory, sigma, max_sigma)
    clock.lap("validate")
    # the kept points (all of them unless max_sigma leaves some out) are the cloud from here on
    kept = arg.points if arg.keep is None else arg.points[arg.keep]
    dup = distinct_rows(kept, threads=arg.workers)
    clock.lap("duplicates")
    estimated = arg.normals is None
    if estimated:
        # the checked points and their duplicate map go in as they are: checking and hashing
        # them again (estimate_normals) would cost one more pass each over the cloud
        toward = _viewer_directions(arg.points, viewpoints, None)
        if toward is not None and arg.keep is not None:
            toward = toward[arg.keep]
        nrm = _estimated(kept, NORMAL_NEIGHBOURS, toward, dup)
    else:
        nrm = arg.normals if arg.keep is None else arg.normals[arg.keep]
    clock.lap("normals")
    if dup is None:
        pts, work_nrm, n_dup = kept, nrm, 0
    else:   # exact duplicates: the distinct points, each where it first occurs
        pts, work_nrm, n_dup = kept[dup.keep], nrm[dup.keep], len(kept) - len(dup.keep)
        arg = arg._replace(workers=min(arg.workers, max(1, len(pts) // _MIN_POINTS_PER_WORKER)))
    clock.lap("duplicates")

    given = isinstance(arg.radii, tuple)
    reason = _too_few(len(pts), arg.radii if given else None)
    if reason:
        radii = arg.radii if given else ()
        rule = "given" if given else f"r = {radius_factor:g} * d(P), not applied"
    else:
        radii, rule, spacing = _radii(pts, arg.radii, radius_factor)
        if not given:
            clock.lap("spacing")
        if radii is None:
            reason = "the points all but coincide: d(P) = 0, no ball radius can be chosen"
    if reason:
        stats = ReconstructionStats(radii=tuple(radii or ()), radius_rule=rule,
                                    normals_estimated=estimated, reason=reason,
                                    timings=clock.timings)
        faces, face_radius = np.zeros((0, 3), np.int64), np.zeros(0)
    else:
        faces, face_radius, stats = _reconstruct_distinct(pts, work_nrm, radii, rule, arg,
                                                          spacing, clock, progress)
        stats.normals_estimated = estimated
        if dup is not None:
            faces = dup.keep[faces]
    stats.duplicates = n_dup
    if n_dup and stats.reason:
        stats.reason += f" ({n_dup} exact duplicate points merged)"
    if stats.reason and len(faces) == 0 and len(pts):
        stats.reason += _resolution_note(pts)
    if arg.keep is not None:
        faces, nrm = arg.keep[faces], _all_normals(arg, nrm)
        stats.low_confidence = len(arg.points) - len(arg.keep)
        if stats.reason:
            stats.reason += (f" ({stats.low_confidence} points with sigma above max_sigma = "
                             f"{max_sigma:g} left out)")
    mesh = Mesh(arg.caller_points, faces, nrm, stats, face_radius, arg.colors)
    clock.lap("finish")
    stats.timings["total"] = clock.total()
    return mesh


def _all_normals(arg, kept_normals):
    """(n, 3) normals of every caller point when ``arg.keep`` left some out: the given normals,
    or the estimated ones of the kept points and NaN for the others (none was estimated)."""
    if arg.normals is not None:
        return arg.normals
    out = np.full((len(arg.points), 3), np.nan)
    out[arg.keep] = kept_normals
    return out


class PhaseClock:
    """Seconds per phase of one reconstruction, lap by lap: every moment from the start to the
    last lap is counted in exactly one phase, so the phases sum to the total."""

    def __init__(self):
        self.timings = {}
        self._start = self._last = time.perf_counter()

    def lap(self, phase: str) -> None:
        """Add the seconds since the previous lap (or the start) to ``phase``."""
        now = time.perf_counter()
        self.timings[phase] = self.timings.get(phase, 0.0) + (now - self._last)
        self._last = now

    def total(self) -> float:
        """Seconds from the start to the last lap."""
        return self._last - self._start


def _resolution_note(pts) -> str:
    """For an empty result: a note when float64 resolves the coordinates of ``pts`` (distinct,
    (n, 3) float64) too coarsely for their extent (fewer than 10^4 steps across), so that
    rounding may have merged or moved the points before they were given; else ""."""
    lo, hi = bounds(pts)
    far = float(max(np.abs(lo).max(), np.abs(hi).max()))
    step = float(np.spacing(far))
    extent = float(np.max(hi - lo))
    if far == 0.0 or extent >= 1e4 * step:
        return ""
    return (f"; float64 resolves coordinates {far:.3g} from the origin only to {step:.3g}, and "
            f"the distinct points span {extent / step:.0f} such steps: if the cloud was finer "
            "than that, rounding merged or moved its points before they were given (move it "
            "near the origin before converting it to float64)")


def _too_few(n_distinct, radii):
    """Why ``n_distinct`` distinct points make no triangle, or "" when they may."""
    if n_distinct == 0:
        return "no point is left: no triangle can be formed"
    if n_distinct == 1:
        return ("all points coincide: no triangle can be formed" if radii else
                "all points coincide: d(P) = 0, no ball radius can be chosen")
    if n_distinct == 2:
        return "only 2 distinct points: no triangle can be formed"
    return ""


def _reconstruct_distinct(pts, nrm, radii, rule, arg, spacing, clock, progress):
    """Every radius pass over points without exact duplicates: (faces (m, 3) int64 into
    ``pts``, face radius (m,), stats), in memory or (beyond the memory budget) in slabs."""
    n = len(pts)
    # the checked cloud's box is that of its distinct points (duplicates are exact copies)
    lo, hi = arg.box if arg.box is not None and arg.keep is None else bounds(pts, arg.workers)
    message = extent_warning(lo, hi, min(radii))
    if message:
        warnings.warn(message, RuntimeWarning, stacklevel=3)
    budget = 0.8 * available_memory() if arg.max_memory is None else float(arg.max_memory)
    if n * IN_MEMORY_BYTES_PER_POINT > budget and n >= 2 * _MIN_SLAB_POINTS:
        return _reconstruct_in_slabs(pts, nrm, radii, rule, budget, arg.threads, clock,
                                     progress)

    bar, update = _progress_bar(progress, n)
    try:
        f, rows, order, faces_after_pass, used_workers = _in_memory(pts, (lo, hi), nrm, radii,
                                                                    arg.workers, update, clock)
    finally:
        if bar is not None:
            bar.close()

    faces = _caller_faces(f, rows, order, used_workers)
    nf = len(faces)
    per_radius = np.diff(np.concatenate(([0], faces_after_pass)))
    face_radius = np.repeat(np.asarray(radii, dtype=np.float64), per_radius)
    stats = ReconstructionStats(
        radii=radii, radius_rule=rule, boundary_edge_count=_front_edges(f, rows),
        timings=clock.timings, faces_per_radius=tuple(int(x) for x in per_radius),
        workers=used_workers, seam_pivots=int(f.counters[K.C_FROZEN]),
        **counter_fields(f.counters),
    )
    if nf == 0:
        stats.reason = _why_empty(pts, radii, spacing)
    return faces, face_radius, stats


class _Checked(NamedTuple):
    """The arguments of :func:`reconstruct`, checked once at the entry."""

    caller_points: np.ndarray   # what Mesh.vertices holds: the caller's array, unchanged
    points: np.ndarray          # (n, 3) float64, C-contiguous
    normals: np.ndarray | None  # (n, 3) float64 unit normals, None: to be estimated
    radii: tuple | None         # increasing radii, None: from the radius rule
    workers: int                # slab threads of the in-memory first pass
    threads: int                # slab threads of the out-of-core sweep
    max_memory: float | None    # bytes the reconstruction may use, None: 80 % of what is free
    colors: np.ndarray | None   # (n, 3) RGB in [0, 1] that the cloud object carried, or None
    keep: np.ndarray | None     # (k,) int64 rows with sigma <= max_sigma, None: every row
    box: tuple | None           # bounds(points) where the check needed them, else None


def _checked(points, radii, normals, radius_factor, workers, max_memory, sigma=None,
             max_sigma=None) -> _Checked:
    """Validate every argument of :func:`reconstruct` before any expensive work."""
    cloud = checked_cloud(points)  # an array, or a cloud object users hold (bpa.as_cloud)
    pts = cloud.points
    caller_points = points if isinstance(points, np.ndarray) else pts
    keep = _confident_rows(sigma, max_sigma, len(pts))
    n = len(pts) if keep is None else len(keep)   # the points the passes will see
    if not (np.isfinite(radius_factor) and radius_factor > 0):
        raise ValueError(f"radius_factor must be a positive number, got {radius_factor!r}")
    if workers is None:
        workers = os.cpu_count() or 1
    if not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    threads = int(min(workers, 127))
    workers = int(min(workers, max(1, n // _MIN_POINTS_PER_WORKER), 127))
    if max_memory is not None and not (isinstance(max_memory, (int, float, np.integer, np.floating))
                                       and not isinstance(max_memory, bool) and max_memory > 0):
        raise ValueError(f"max_memory must be a positive number of bytes, got {max_memory!r}")
    box = None
    if isinstance(radii, str):
        if radii != "auto":
            raise TypeError(f"radii must be a positive number or a sequence of them (or 'auto'), "
                            f"got {radii!r}")
        # resolved on the distinct points, after the duplicates are merged (see _radii)
    elif radii is not None:
        radii = as_radii(radii)
        # the grid of the smallest ball, as build_grid will lay it: refused now, not after
        # the normals and the spacing were paid for
        box = bounds(pts, threads=workers)
        grid_dims(box[0] - radii[0], box[1] + radii[0], 2.0 * radii[0])
    if normals is None:
        normals = cloud.normals  # the normals the object carried, if any
    nrm = as_normals(normals, len(pts), threads=workers) if normals is not None else None
    return _Checked(caller_points, pts, nrm, radii, workers, threads, max_memory, cloud.colors,
                    keep, box)


def _confident_rows(sigma, max_sigma, n):
    """(k,) int64 rows whose ``sigma`` is at most ``max_sigma``, or None when every row is kept
    (or no threshold is given); checks both arguments."""
    sigma = None if sigma is None else as_sigma(sigma, n)
    if max_sigma is None:
        return None
    if sigma is None:
        raise ValueError("max_sigma needs sigma (the per-point standard deviations it is "
                         "compared with); give both or neither")
    limit = as_positive_number(max_sigma, "max_sigma")
    keep = np.flatnonzero(sigma <= limit)
    return None if len(keep) == len(sigma) else keep


def _radii(pts, radii, radius_factor):
    """(radii, rule, d(P) or None): the given radii, the paper's r = c·d(P), or "auto".

    ``radii`` is None when d(P) = 0 (all points coincide): no radius can be chosen.
    """
    if isinstance(radii, tuple):
        return radii, "given", None
    spacing = distinct_spacing(pts)
    rule = f"r = {radius_factor:g} * d(P), d(P) = {spacing:.6g} (mean nearest-neighbour distance)"
    if spacing <= 0:
        return None, rule, spacing
    if radii == "auto":
        # the paper's r = c·d(P) first, then the larger radii the cloud's measured gaps need
        radii = auto_radii(pts, c=radius_factor, d=spacing)
        return radii, (f"auto: {rule}, then up to {radii[-1]:.6g} for the gaps between scan "
                       f"lines (bpa.auto_radii)"), spacing
    return (radius_factor * spacing,), rule, spacing


def _in_memory(pts, box, nrm, radii, workers, update, clock):
    """All radius passes on the whole cloud ``pts``, whose ``bounds`` are ``box``: (front,
    where its rows lie (:class:`_Rows`), internal order, faces after each pass, threads of
    the first pass). Laps ``clock`` for the phases ``local_origin``, ``grid``,
    ``pivot_and_seed`` (the slab threads of the first radius), ``seams`` (their fronts
    continued across the seams) and ``later_radii``.
    """
    # The kernels work in coordinates relative to the cloud's local origin: the same geometry
    # exactly (see local_origin), but a far-off cloud no longer pays its offset in rounding.
    # The grid's gather subtracts it as it sorts the points: no translated copy is made.
    origin = local_origin(*box)
    # x - origin rounds monotonically in x: the translated box is the box translated, exactly
    work_box = (box[0] - origin, box[1] - origin)
    clock.lap("local_origin")
    # One internal order for all passes: sorted by the first grid's cells (slab-major), so that
    # neighbours are neighbours in memory and each slab is a contiguous range of vertices.
    first = in_cell_order(pts, nrm, 2.0 * radii[0], slabs=workers, threads=workers,
                          box=work_box, origin=origin)
    grid, P, N, order, slab_cells = first.grid, first.points, first.rows, first.order, \
        first.slab_cells
    clock.lap("grid")

    faces_after_pass = []
    f, rows, owner, slab_points = _first_pass(P, N, radii[0], grid, slab_cells, update, clock)
    faces_after_pass.append(rows.faces_made())
    for rho in radii[1:]:
        grid, _ = build_grid(P, 2.0 * rho, perm=first.perm, threads=workers, box=work_box)
        clock.lap("grid")
        if len(slab_points) > 1:
            f = _later_pass(f, rows, P, N, rho, grid, owner, slab_points, update)
        else:
            f = grown(f, queue_room=int(f.sc[K.SC_NHE]) + 3)
            K.reactivate(P, rho, grid, f, owner, -1)
            f = run(f, P, N, rho, grid, owner, -1, 0, len(grid.cell_start) - 1, update)
            rows = _Rows.whole(f)
        faces_after_pass.append(rows.faces_made())
        clock.lap("later_radii")
    return f, rows, order, faces_after_pass, len(slab_points)


def _why_empty(pts, radii, spacing):
    """``stats.reason`` of an empty in-memory result; ``spacing`` is d(P) if known."""
    spacing = distinct_spacing(pts) if spacing is None else spacing
    if spacing <= 0:
        return "all points coincide: no triangle can be formed"
    if max(radii) < 0.5 * spacing:
        return (f"no seed triangle found: the largest radius {max(radii):.6g} is smaller than "
                f"half the mean point spacing d(P) = {spacing:.6g}, so no ball touches three points")
    return (f"no seed triangle found with radii {[round(r, 9) for r in radii]} "
            f"(d(P) = {spacing:.6g}): the points may be collinear, their normals may "
            "disagree with every candidate triangle, or the radius is too small")


def _reconstruct_in_slabs(pts, nrm, radii, rule, budget, threads, clock, progress):
    """The out-of-core sweep (:mod:`bpa._sweep`), with slabs sized to the memory budget."""
    n = len(pts)
    spare = budget - n * SWEEP_BYTES_PER_POINT
    slab_points = int(spare / (max(1, threads) * IN_MEMORY_BYTES_PER_POINT))
    slab_points = min(max(slab_points, _MIN_SLAB_POINTS), n)
    bar, update = _progress_bar(progress, n)
    try:
        faces, face_radius, c, slabs, frozen = sweep(pts, nrm, radii, slab_points=slab_points,
                                                     workers=threads, progress=update,
                                                     lap=clock.lap)
    finally:
        if bar is not None:
            bar.close()
    stats = ReconstructionStats(
        radii=radii, radius_rule=rule, boundary_edge_count=boundary_edge_count(faces, n),
        timings=clock.timings, faces_per_radius=tuple(int((face_radius == r).sum()) for r in radii),
        workers=min(threads, slabs), seam_pivots=frozen, slabs=slabs, **counter_fields(c),
    )
    if len(faces) == 0:
        stats.reason = (f"no seed triangle found in any of the {slabs} slabs with radii "
                        f"{[round(r, 9) for r in radii]}")
    return faces, face_radius, stats


def _progress_bar(enabled, n):
    if not enabled:
        return None, None
    from tqdm.auto import tqdm  # only when a bar is asked for: tqdm.auto probes for Jupyter

    # a closed surface of n points has 2n - 4 faces: the total is an estimate, raised if passed
    bar = tqdm(total=2 * n, unit="face", unit_scale=True, desc="ball pivoting", leave=False)

    def update(new_faces):
        if bar.n + new_faces > bar.total:
            bar.total = bar.n + new_faces
        bar.update(new_faces)

    return bar, update
