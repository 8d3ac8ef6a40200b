"""A sparse, bucket-sorted grid of cubic cells (side 2ρ) for the fixed-radius queries of BPA.

Points are sorted by cell so that every cell's points are contiguous, and a hash table maps a
cell's linear key to its index. A dense 3-D array of cells would waste memory when ρ is small
against the bounding box; the hash keeps memory O(n). Each cell also lists its non-empty
neighbour cells (CSR), so that the hot loops rarely touch the hash table at all.

Memory order: cells are sorted by slab (cuts along the cloud's longest axis, ``perm[0]``, at
rows of cells, one slab per thread), then along a Morton (Z-order) curve, so that the 27 cells
around any query lie close together in memory and consecutive pivots find their points in cache.
The Morton order alone made the pivot scan 2-3x faster than the plain linear key order on a 1 M
point cloud.
"""
from __future__ import annotations

import math
import threading
from typing import NamedTuple

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import cgutils
from numba.extending import intrinsic

from bpa._config import NUMBA_LEAF_OPTS, NUMBA_OPTS

#: Below this many points a grid is built on one thread: a thread's start costs more than the
#: half of the passes over the points it would take.
_MIN_POINTS_PER_THREAD = 100_000

#: Likewise for the sweeps over the cells of the neighbour lists (a cell costs about 0.4 µs,
#: the 1 M-point bunny, 2026-12-16, commit cc3c570).
_MIN_CELLS_PER_THREAD = 20_000


#: Positions ahead that the gather asks the memory for the point it will read (_prefetch_row).
_PREFETCH_AHEAD = 16


@intrinsic
def _prefetch_row(typingctx, array, row):
    """Ask the cache for row ``row`` of a C-contiguous 2-D ``array`` (LLVM's prefetch: a hint,
    for reading, into every cache level; it never faults). Numba has no prefetch of its own,
    and a load whose value is unused is removed by the compiler."""
    if not (isinstance(array, nb.types.Array) and array.ndim == 2
            and isinstance(row, nb.types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        zero = context.get_constant(nb.types.intp, 0)
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], arr,
                                       [args[1], zero], wraparound=False, boundscheck=False)
        byte_ptr = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_ptr, i32, i32, i32]),
            "llvm.prefetch.p0i8")
        builder.call(fn, [builder.bitcast(ptr, byte_ptr), ir.Constant(i32, 0),
                          ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return nb.types.void(array, row), codegen


class Grid(NamedTuple):
    """Bucket-sorted points with a hashed cell index (passed to the kernels as one tuple).

    Attributes
    ----------
    points : (n, 3) float64
        The points in cell order.
    ids : (n,) int64
        ``ids[s]`` is the index (in the array the grid was built from) of ``points[s]``.
    cell_start : (ncells + 1,) int64
        Points of cell ``c`` are ``points[cell_start[c]:cell_start[c + 1]]``.
    cell_ijk : (ncells, 3) int64
        Integer cell coordinates, in key order (``perm``).
    table_keys, table_cells : (T,) int64
        Open-addressing hash table, T a power of two, empty slots hold -1.
    nbr_start : (ncells + 1,) int64
    nbr_cells : (total,) int32
        Non-empty cells among the 27 around each cell (itself included).
    point_cell : (n,) int32
        Cell of each point, indexed like the array the grid was built from (not cell order).
    geometry : (4,) float64
        Origin x, y, z and the cell side.
    dims : (3,) int64
        Cells along each key axis.
    perm : (3,) int64
        Coordinate axis of each key axis; ``perm[0]`` is the longest extent.
    """

    points: np.ndarray
    ids: np.ndarray
    cell_start: np.ndarray
    cell_ijk: np.ndarray
    table_keys: np.ndarray
    table_cells: np.ndarray
    nbr_start: np.ndarray
    nbr_cells: np.ndarray
    point_cell: np.ndarray
    geometry: np.ndarray
    dims: np.ndarray
    perm: np.ndarray


@nb.njit(**NUMBA_LEAF_OPTS)
def _mix(key):
    # murmur3 finaliser: spreads consecutive cell keys over the table
    h = np.uint64(key)
    h ^= h >> np.uint64(33)
    h *= np.uint64(0xFF51AFD7ED558CCD)
    h ^= h >> np.uint64(33)
    h *= np.uint64(0xC4CEB9FE1A85EC53)
    h ^= h >> np.uint64(33)
    return h


@nb.njit(**NUMBA_OPTS)
def _fill_table(cell_keys, table_keys, table_cells):
    mask = np.uint64(table_keys.shape[0] - 1)
    for c in range(cell_keys.shape[0]):
        slot = _mix(np.uint64(cell_keys[c])) & mask   # one specialisation of _mix: uint64
        while table_keys[slot] != -1:
            slot = (slot + np.uint64(1)) & mask
        table_keys[slot] = cell_keys[c]
        table_cells[slot] = c


@nb.njit(**NUMBA_LEAF_OPTS)
def lookup_cell(key, table_keys, table_cells):
    """Cell index of a linear cell key, or -1 when the cell holds no point."""
    mask = np.uint64(table_keys.shape[0] - 1)
    slot = _mix(np.uint64(key)) & mask
    while True:
        k = table_keys[slot]
        if k == key:
            return table_cells[slot]
        if k == -1:
            return -1
        slot = (slot + np.uint64(1)) & mask


@nb.njit(**NUMBA_LEAF_OPTS)
def _row_hash(x, y, z):
    # + 0.0 turns -0.0 into 0.0: rows that compare equal hash equal. Each coordinate is mixed
    # in before the next: the bit patterns of small integers and halves have their low 40 or
    # more bits zero, and a sum of their products by odd constants, mixed once, gave 750,000
    # equal hashes among the 1,000,000 rows of a 100^3 lattice (2026-12-16; this chain: none)
    h = _mix(np.float64(x + 0.0).view(np.uint64))
    h = _mix(h ^ np.float64(y + 0.0).view(np.uint64))
    return _mix(h ^ np.float64(z + 0.0).view(np.uint64))


#: Rows per bucket of :func:`distinct_rows`, about: its table (two int32 slots a row) then fits
#: a core's L2 cache, where one table for the whole cloud (8 MB at 1 M rows) missed it at every
#: row.
_ROWS_PER_BUCKET = 16_384


@nb.njit(**NUMBA_OPTS)
def _hash_rows(points, s0, s1, shift, hashes, counts):
    """Rows ``s0`` to ``s1``: their hash into ``hashes`` (n,) uint64, and how many fall in each
    bucket (its top bits, ``h >> shift``) into ``counts`` (buckets,) int64."""
    for p in range(s0, s1):
        h = _row_hash(points[p, 0], points[p, 1], points[p, 2])
        hashes[p] = h
        counts[h >> shift] += 1


@nb.njit(**NUMBA_OPTS)
def _scatter_rows(hashes, s0, s1, shift, at, by_bucket, bucket_hash):
    """Rows ``s0`` to ``s1`` in bucket order: row ``p`` (and its hash) to ``at[bucket]``, which
    moves on (``at``: this range's first position in each bucket); rows keep their order within
    a bucket."""
    for p in range(s0, s1):
        h = hashes[p]
        b = h >> shift
        by_bucket[at[b]] = p
        bucket_hash[at[b]] = h
        at[b] += 1


@nb.njit(**NUMBA_OPTS)
def _bucket_repeats(points, by_bucket, bucket_hash, bucket_start, b0, b1, table, rep_row,
                    rep_first):
    """The rows of buckets ``b0`` to ``b1`` that repeat an earlier row: ``rep_row[k]`` and the
    lowest index of a row equal to it, ``rep_first[k]``, for k from 0 (returns how many).

    Equal rows hash alike, so they meet in one bucket, in index order. Each bucket goes through
    ``table`` (a power of two at least twice its rows, int32 positions in the bucket), which
    holds the first row of each distinct value; a slot's hash is compared before its point, so
    that the points are read only for equal hashes.
    """
    repeats = 0
    for b in range(b0, b1):
        lo, hi = bucket_start[b], bucket_start[b + 1]
        size = 16
        while size < 2 * (hi - lo):
            size *= 2
        mask = np.uint64(size - 1)
        table[:size] = -1
        for j in range(lo, hi):
            h = bucket_hash[j]
            p = by_bucket[j]
            slot = h & mask
            while True:
                k = table[slot]
                if k < 0:
                    table[slot] = j - lo
                    break
                i = lo + k
                if bucket_hash[i] == h:
                    q = by_bucket[i]
                    if points[q, 0] == points[p, 0] and points[q, 1] == points[p, 1] and \
                            points[q, 2] == points[p, 2]:
                        rep_row[repeats] = p
                        rep_first[repeats] = q
                        repeats += 1
                        break
                slot = (slot + np.uint64(1)) & mask
    return repeats


def _bucket_ranges(bucket_start, parts):
    """[(first, end)] bucket of ``parts`` ranges with about equal rows."""
    buckets = bucket_start.shape[0] - 1
    targets = int(bucket_start[-1]) * np.arange(1, parts, dtype=np.int64) // parts
    # ascending targets give ascending cuts; a target past the last start gives `buckets`
    inner = np.minimum(np.searchsorted(bucket_start, targets, side="left"), buckets)
    cuts = [0] + inner.tolist() + [buckets]
    return list(zip(cuts[:-1], cuts[1:]))


class Distinct(NamedTuple):
    """The distinct rows of a cloud with exact duplicates (see :func:`distinct_rows`).

    Attributes
    ----------
    keep : (u,) int64
        Ascending indices of the first occurrence of each distinct row.
    inverse : (n,) int64
        ``points[keep[inverse[i]]] == points[i]``: the distinct row of each input row.
    counts : (u,) int64
        How many input rows each distinct row stands for.
    """

    keep: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray


def distinct_rows(points: np.ndarray, threads: int = 1) -> Distinct | None:
    """The exact duplicates of ``points`` ((n, 3) float64, finite): None when there are none.

    Rows are duplicates when all three coordinates compare equal (0.0 equals -0.0). O(n)
    whatever the number of copies of a point, so that the callers can skip everything when the
    cloud has no duplicate and work on the distinct rows when it has. Each row's hash puts it
    in one of about n / :data:`_ROWS_PER_BUCKET` buckets (its top bits), rows are scattered
    into bucket order (keeping their order), and each bucket goes through a hash table small
    enough for a core's L2 cache. ``threads`` (clouds of 100,000 points a thread at least)
    share the hashing and the scattering by ranges of rows and the tables by ranges of
    buckets: the same result for any number. (One table for the whole cloud, 8 MB at 1 M rows,
    took 0.04-0.05 s on one or two threads; 2026-12-16, commit 8092b6c.)
    """
    n = len(points)
    ranges = _ranges(n, threads)
    parts = len(ranges)
    buckets = 1
    while buckets * _ROWS_PER_BUCKET < n:
        buckets *= 2
    shift = np.uint64(64 - (buckets.bit_length() - 1))   # h >> 64 is undefined: one bucket
    if buckets == 1:
        shift = np.uint64(63)
        buckets = 2
    hashes = np.empty(n, dtype=np.uint64)
    counts = np.zeros((parts, buckets), dtype=np.int64)
    side_by_side(lambda w: _hash_rows(points, *ranges[w], shift, hashes, counts[w]), parts)
    # range w's rows of bucket b go after those of the ranges before it: rows stay in order
    bucket_start = np.zeros(buckets + 1, dtype=np.int64)
    np.cumsum(counts.sum(axis=0), out=bucket_start[1:])
    at = bucket_start[:-1] + np.cumsum(counts, axis=0) - counts
    by_bucket = np.empty(n, dtype=np.int32 if n < 2 ** 31 else np.int64)
    bucket_hash = np.empty(n, dtype=np.uint64)
    side_by_side(lambda w: _scatter_rows(hashes, *ranges[w], shift, at[w], by_bucket,
                                         bucket_hash), parts)
    del hashes
    # the repeats of a range of buckets go to its own rows of these (untouched pages of
    # np.empty cost nothing, and repeats are rare)
    rep_row = np.empty(n, dtype=np.int64)
    rep_first = np.empty(n, dtype=np.int64)
    brs = _bucket_ranges(bucket_start, parts)
    room = 1 << max(4, (2 * int(np.diff(bucket_start).max(initial=0)) - 1).bit_length())
    found = side_by_side(lambda w: _bucket_repeats(
        points, by_bucket, bucket_hash, bucket_start, *brs[w], np.empty(room, dtype=np.int32),
        rep_row[bucket_start[brs[w][0]]:], rep_first[bucket_start[brs[w][0]]:]), len(brs))
    if sum(found) == 0:
        return None
    first = np.arange(n, dtype=np.int64)
    for w, k in enumerate(found):
        at0 = int(bucket_start[brs[w][0]])
        first[rep_row[at0:at0 + k]] = rep_first[at0:at0 + k]
    is_first = first == np.arange(n)
    keep = np.flatnonzero(is_first)
    position = np.cumsum(is_first) - 1
    inverse = position[first]
    return Distinct(keep, inverse, np.bincount(inverse, minlength=len(keep)))


def _neighbour_lists(cell_keys, lin, cell_ijk, dims, threads=1):
    """Non-empty cells among the 27 around each cell, as CSR (start (c + 1,) int64, cells
    (total,) int32).

    No hashing: in linear-key order, the cells (i + di, j + dj, k - 1 .. k + 1) are one
    contiguous run, and its start only moves forward as the cell's key grows. One sweep through
    the cells in that order keeps nine cursors, one per (di, dj) column, and writes each cell's
    row at once. (27 hash lookups a cell were random memory accesses: 6 s of the grid's 6.6 s
    at 5 M points; nine separate sweeps revisited every row nine times.) ``threads`` sweep
    ranges of the cells side by side, each writing its rows one after the other, then
    copying them to their places (the same lists for any number: a range's cursors start by
    binary search at or before where the sweep from the first cell would have them).
    """
    nc = cell_keys.shape[0]
    keys = np.ascontiguousarray(cell_keys[lin])     # ``lin``: the cells in linear-key order
    ranges = _ranges(nc, threads, _MIN_CELLS_PER_THREAD)
    counts = np.empty(nc, dtype=np.int64)
    # each range's rows in sweep order (27 a cell at most; pages never written cost nothing),
    # then copied to their places once the counts give them
    buffers = [np.empty(27 * (r1 - r0), dtype=np.int32) for r0, r1 in ranges]
    side_by_side(lambda w: _neighbour_sweep(keys, lin, cell_ijk, dims, *ranges[w], counts,
                                            buffers[w]), len(ranges))
    start = np.zeros(nc + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    out = np.empty(int(start[nc]), dtype=np.int32)
    side_by_side(lambda w: _neighbour_rows_placed(lin, *ranges[w], counts, buffers[w], start,
                                                  out), len(ranges))
    return start, out


@nb.njit(**NUMBA_OPTS)
def _neighbour_rows_placed(lin, r0, r1, counts, rows, start, out):
    """The rows of the cells ``lin[r0:r1]``, in sweep order in ``rows``, to their places in
    ``out`` (from ``start``)."""
    pos = 0
    for r in range(r0, r1):
        c = lin[r]
        s0 = start[c]
        for q in range(counts[c]):
            out[s0 + q] = rows[pos + q]
        pos += counts[c]


@nb.njit(**NUMBA_OPTS)
def _neighbour_sweep(keys, lin, cell_ijk, dims, r0, r1, counts, rows):
    """The cells ``lin[r0:r1]`` of one sweep of :func:`_neighbour_lists`: each row's length
    into ``counts`` and the rows one after the other into ``rows``. (A second sweep that wrote
    them in place, once the counts were known, cost as much as the first: 0.067 s of one core
    for both at 1 M points, 2026-12-16, commit 2bc0f1c.)"""
    nc = keys.shape[0]
    d12 = dims[1] * dims[2]
    cursor = np.zeros(9, dtype=np.int64)
    if r0 < r1:
        first = keys[r0]
        col = 0
        for di in range(-1, 2):
            for dj in range(-1, 2):
                # no later cell of the range asks column (di, dj) for a smaller key than this
                cursor[col] = np.searchsorted(keys, first + di * d12 + dj * dims[2] - 1)
                col += 1
    pos = 0
    for r in range(r0, r1):
        c = lin[r]
        ci, cj, ck = cell_ijk[c, 0], cell_ijk[c, 1], cell_ijk[c, 2]
        m = 0
        col = 0
        for di in range(-1, 2):
            for dj in range(-1, 2):
                i = ci + di
                j = cj + dj
                if i >= 0 and i < dims[0] and j >= 0 and j < dims[1]:
                    lo = i * d12 + j * dims[2] + max(ck - 1, 0)
                    hi = i * d12 + j * dims[2] + min(ck + 1, dims[2] - 1)
                    p = cursor[col]
                    while p < nc and keys[p] < lo:
                        p += 1
                    cursor[col] = p
                    while p < nc and keys[p] <= hi:
                        rows[pos + m] = lin[p]
                        m += 1
                        p += 1
                col += 1
        counts[c] = m
        pos += m


@nb.njit(**NUMBA_LEAF_OPTS)
def _spread21(v):
    """Insert two zero bits between each of the low 21 bits of v, for Morton codes."""
    x = np.uint64(v) & np.uint64(0x1FFFFF)
    x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
    return x


@nb.njit(**NUMBA_OPTS)
def _cell_coordinates(points, origin, lo, inv_cell, perm, dims, ijk, layer_counts):
    """Integer cell coordinates of ``points - origin``, in key-axis order and clipped to the
    grid, into ``ijk`` (n, 3), and the points of each layer of cells along the major axis
    added to ``layer_counts`` ((dims[0],) int64, or (0,) for none: the slab cuts' histogram,
    in the same pass).

    ``ijk`` is int32 when every axis has fewer than 2^31 cells (half the memory of int64 for
    the largest temporary of the build), int64 otherwise (a long thin cloud: a stray point
    5e8 away from a patch with ρ = 0.1 is 2.5e9 cells along one axis).
    """
    n = points.shape[0]
    count = layer_counts.shape[0] > 0
    for p in range(n):
        for axis in range(3):
            c = perm[axis]
            v = int(math.floor((points[p, c] - origin[c] - lo[c]) * inv_cell))
            ijk[p, axis] = min(max(v, 0), dims[axis] - 1)
        if count:
            layer_counts[ijk[p, 0]] += 1


@nb.njit(**NUMBA_OPTS)
def _rows_in_layers(ijk, layers, p0, p1, counts):
    """Add the points ``p0`` to ``p1`` of each major-axis layer ``layers[m]`` (ascending) to
    ``counts[m, j]``, j their second coordinate: the rows of cells of the layers a slab
    cut falls in."""
    for p in range(p0, p1):
        i = ijk[p, 0]
        for m in range(layers.shape[0]):
            if layers[m] == i:
                counts[m, ijk[p, 1]] += 1
                break


def _sort_keys(ijk, dims, cuts, axis_bits, index_bits):
    """Linear cell key (n,) int64, and the memory-order key (n,) uint64 of each point.

    The order key is (slab, Morton code of the cell) in its high bits and, when ``index_bits``
    > 0, the point's own index in the low ``index_bits`` bits, so that sorting the keys alone
    yields the permutation (see :func:`_packed_order`). ``axis_bits`` = 0 (too many cells per
    axis for a Morton code in 64 bits) leaves the slab alone; the caller then orders by
    (slab, linear key).
    """
    n = ijk.shape[0]
    keys = np.empty(n, dtype=np.int64)
    order_key = np.empty(n, dtype=np.uint64)
    _sort_keys_of(ijk, dims, cuts, axis_bits, index_bits, 0, n, keys, order_key)
    return keys, order_key


@nb.njit(**NUMBA_OPTS)
def _sort_keys_of(ijk, dims, cuts, axis_bits, index_bits, p0, p1, keys, order_key):
    """The keys of :func:`_sort_keys` for the points ``p0`` to ``p1``, into ``keys`` and
    ``order_key`` (n,) (each point's own entries only: ranges can be filled side by side)."""
    morton_bits = np.uint64(3 * axis_bits)
    shift = np.uint64(index_bits)
    for p in range(p0, p1):
        i = ijk[p, 0]
        row = i * dims[1] + ijk[p, 1]
        keys[p] = row * dims[2] + ijk[p, 2]
        slab = 0
        while slab < cuts.shape[0] and row >= cuts[slab]:
            slab += 1
        if axis_bits > 0:
            code = (np.uint64(slab) << morton_bits) | (_spread21(i) << np.uint64(2)) | \
                (_spread21(ijk[p, 1]) << np.uint64(1)) | _spread21(ijk[p, 2])
        else:
            code = np.uint64(slab)
        order_key[p] = (code << shift) | np.uint64(p) if index_bits > 0 else code


def _packed_order(packed: np.ndarray, index_bits: int) -> np.ndarray:
    """The permutation (n,) int64 that sorts keys stably, from ``packed`` (n,) uint64 values
    ``key << index_bits | index``, sorted in place (its contents are lost).

    The values are distinct (each carries its own index), so NumPy's unstable sort of the whole
    values gives the stable order of the keys. Measured against the LSD radix sort this
    replaced, on the keys of the bunny's grid (``benchmarks/sort_keys.py``): 0.035 against
    0.080 s at 1 M points, 0.30 against 0.61 s at 5 M, 0.31 against 0.76 s at 20 M.
    """
    packed.sort()
    packed &= np.uint64((1 << index_bits) - 1)
    return packed.view(np.int64)


def _gather(points, origin, ijk, keys, order, packed, index_bits, rows, by_position, threads=1):
    """Everything indexed by sorted position, in one pass over ``order`` that ``threads``
    threads share by ranges of positions (the result does not depend on their number).
    With ``index_bits`` > 0, ``order`` is the int64 view of ``packed`` (n,) uint64, the sorted
    ``code << index_bits | index`` values: each position's cell is told by its code, and its
    index is left in its place (``order`` then holds the permutation).

    Returns points in order (less ``origin``, (3,) float64), ``rows`` ((n, 3) float64, or
    (0, 3) for none) in order, cell_start, cell keys, cell ijk, and the cell of each point
    (indexed like ``points``, or by sorted position when ``by_position``: then written in
    order, not scattered).
    """
    n = order.shape[0]
    gpoints, point_cell, starts = _gather_buffers(n, threads)
    grows = np.empty((n if rows.shape[0] else 0, 3), dtype=np.float64)
    ranges = _ranges(n, threads)
    shift = np.uint64(index_bits)
    # a cell that straddles two ranges is counted by both: the later range continues it
    # (told before the gather, which overwrites the codes)
    goes_on = [w > 0 and (packed[s0] >> shift == packed[s0 - 1] >> shift if index_bits else
                          keys[order[s0]] == keys[order[s0 - 1]])
               for w, (s0, _) in enumerate(ranges)]
    counts = side_by_side(lambda w: _gather_range(points, origin, keys, order, packed, shift,
                                                  *ranges[w], gpoints, point_cell,
                                                  starts[ranges[w][0] + w:], rows, grows,
                                                  by_position),
                          len(ranges))
    parts, offsets, total = [], [], 0
    for w, (s0, _) in enumerate(ranges):
        goes_on_w = goes_on[w]
        offsets.append(total - int(goes_on_w))
        parts.append(starts[s0 + w + int(goes_on_w):s0 + w + counts[w]])
        total += counts[w] - int(goes_on_w)
    cell_start = np.concatenate(parts + [np.array([n], dtype=np.int64)])
    side_by_side(lambda w: _shift_cells(order, *ranges[w], point_cell, offsets[w], by_position),
                 len(ranges))
    cell_keys, cell_ijk = _cell_rows(keys, ijk, order, cell_start, threads)
    return gpoints, grows, cell_start, cell_keys, cell_ijk, point_cell


@nb.njit(**NUMBA_OPTS)
def _gather_buffers(n, parts):
    """The outputs of :func:`_gather`, allocated by Numba (NumPy's allocations of them, touched
    first in the kernels, measured slower on the first call of a process): points (n, 3),
    the cell of each point (n,) int32, and room for every range's cell starts."""
    return (np.empty((n, 3), dtype=np.float64), np.empty(n, dtype=np.int32),
            np.empty(n + parts, dtype=np.int64))


@nb.njit(**NUMBA_OPTS)
def _gather_range(points, origin, keys, order, packed, shift, s0, s1, gpoints, point_cell,
                  starts, rows, grows, by_position):
    """Positions ``s0`` to ``s1`` in one pass: the point of ``order[s]`` less ``origin`` into
    ``gpoints`` (and its row of ``rows`` into ``grows``, when rows are given), the positions
    where a new key starts into ``starts``, and each point's cell counted from the first cell
    of the range into ``point_cell``. Returns the number of cells started. (The rows' own
    gather, a pass of its own, took 0.025-0.033 s at 1 M points; here their reads overlap the
    points' misses.)
    ``shift`` > 0: a new cell starts where the code ``packed[s] >> shift`` changes, and
    ``order[s]`` (the same memory) is set to the index, ``packed[s]``'s low bits; else where
    ``keys[order[s]]`` changes."""
    ncells = 0
    prev = -1
    carry = grows.shape[0] > 0
    mask = (np.uint64(1) << shift) - np.uint64(1)
    for s in range(s0, s1):
        # the reads of points and rows are at random (the cloud's own order): their misses
        # are asked for ahead, so that several are under way at once
        if s + _PREFETCH_AHEAD < s1:
            ahead = np.int64(packed[s + _PREFETCH_AHEAD] & mask) if shift > 0 else \
                order[s + _PREFETCH_AHEAD]
            _prefetch_row(points, ahead)
            if carry:
                _prefetch_row(rows, ahead)
        if shift > 0:
            value = packed[s]
            key = np.int64(value >> shift)
            p = np.int64(value & mask)
            order[s] = p
        else:
            p = order[s]
            key = keys[p]
        gpoints[s, 0] = points[p, 0] - origin[0]
        gpoints[s, 1] = points[p, 1] - origin[1]
        gpoints[s, 2] = points[p, 2] - origin[2]
        if carry:
            grows[s, 0] = rows[p, 0]
            grows[s, 1] = rows[p, 1]
            grows[s, 2] = rows[p, 2]
        if s == s0 or key != prev:
            starts[ncells] = s
            ncells += 1
            prev = key
        point_cell[s if by_position else p] = ncells - 1
    return ncells


@nb.njit(**NUMBA_OPTS)
def _shift_cells(order, s0, s1, point_cell, offset, by_position):
    """Add ``offset`` to the cell of the points at positions ``s0`` to ``s1`` (nothing for 0)."""
    if offset != 0:
        for s in range(s0, s1):
            point_cell[s if by_position else order[s]] += offset


def _cell_rows(keys, ijk, order, cell_start, threads=1):
    """(cell keys (c,) int64, cell ijk (c, 3) int64) read off the first point of each cell, by
    ``threads`` threads side by side on ranges of the cells."""
    ncells = cell_start.shape[0] - 1
    cell_keys = np.empty(ncells, dtype=np.int64)
    cell_ijk = np.empty((ncells, 3), dtype=np.int64)
    ranges = _ranges(ncells, threads, _MIN_CELLS_PER_THREAD)
    side_by_side(lambda w: _cell_rows_of(keys, ijk, order, cell_start, *ranges[w], cell_keys,
                                         cell_ijk), len(ranges))
    return cell_keys, cell_ijk


@nb.njit(**NUMBA_OPTS)
def _cell_rows_of(keys, ijk, order, cell_start, c0, c1, cell_keys, cell_ijk):
    """Cells ``c0`` to ``c1`` of :func:`_cell_rows`."""
    for c in range(c0, c1):
        p = order[cell_start[c]]
        cell_keys[c] = keys[p]
        cell_ijk[c, 0] = ijk[p, 0]
        cell_ijk[c, 1] = ijk[p, 1]
        cell_ijk[c, 2] = ijk[p, 2]


def _ranges(n, parts, least=None):
    """[(first, end)] of ``parts`` about equal ranges of 0 .. n (fewer, of ``least`` items
    each at least, for small n; default :data:`_MIN_POINTS_PER_THREAD`, read at each call so
    that tests can lower it)."""
    least = _MIN_POINTS_PER_THREAD if least is None else least
    parts = max(1, min(int(parts), n // least))
    cuts = [n * w // parts for w in range(parts + 1)]
    return list(zip(cuts[:-1], cuts[1:]))


def side_by_side(work, count):
    """[work(0), ..., work(count - 1)], each in its own thread (one call: in this thread); the
    first error is re-raised in the caller's thread."""
    if count == 1:
        return [work(0)]
    results = [None] * count
    errors = []

    def call(w):
        try:
            results[w] = work(w)
        except BaseException as exc:  # re-raised in the caller's thread
            errors.append(exc)

    threads = [threading.Thread(target=call, args=(w,), daemon=True) for w in range(count)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return results


@nb.njit(**NUMBA_OPTS)
def _bounds(points):
    lo = points[0].copy()
    hi = points[0].copy()
    for p in range(1, points.shape[0]):
        for a in range(3):
            v = points[p, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


def bounds(points, threads=1):
    """Corners (3,), (3,) of the bounding box of ``points`` (n >= 1, 3) float64, in one pass
    (``threads`` threads on ranges of the rows, 100,000 rows a thread at least).

    ``points.min(axis=0)`` and ``max`` reduce an (n, 3) array column by column with a stride:
    1.0 s for both at 20 M points, against 0.05 s here. The ranges' corners are combined in
    order by the same strict comparisons, so that among equal values (0.0 and -0.0) the first
    row's is kept, as in one pass.
    """
    ranges = _ranges(len(points), threads)
    if len(ranges) == 1:
        return _bounds(points)
    parts = side_by_side(lambda w: _bounds(points[ranges[w][0]:ranges[w][1]]), len(ranges))
    lo, hi = parts[0]
    for part_lo, part_hi in parts[1:]:
        lo = np.where(part_lo < lo, part_lo, lo)
        hi = np.where(part_hi > hi, part_hi, hi)
    return lo, hi


def local_origin(lo, hi) -> np.ndarray:
    """The point (3,) float64 that the kernels measure coordinates from, for the box lo..hi.

    Per axis: when every coordinate has one sign and the one farthest from zero is at most
    twice the one nearest to it (0 < lo <= x <= hi <= 2 lo, or the mirror image), the
    coordinate nearest to zero; otherwise 0. By Sterbenz's lemma every difference x - origin
    is then exact in float64, so the translated cloud is the same geometry, bit for bit in
    exact arithmetic, and every coordinate the kernels see is at most twice the extent along
    its axis, wherever the cloud lies. A cloud that straddles or touches zero on an axis
    already has coordinates no larger than its extent there: that axis is left alone (0), so
    that such clouds, the ordinary ones, are not touched at all.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    origin = np.zeros(3)
    positive = (lo > 0.0) & (hi <= 2.0 * lo)
    negative = (hi < 0.0) & (lo >= 2.0 * hi)
    origin[positive] = lo[positive]
    origin[negative] = hi[negative]
    return origin


#: The empty-ball guarantee holds in float64 for clouds up to this many radii across (along
#: each axis, measured from the local origin). The kernels' coordinates are then below twice
#: that, so rounding moves a ball centre by at most about 4e-9 of its radius: a tenth of the
#: margin between the kernels' empty-ball test and the exact one of :mod:`bpa.audit`.
GUARANTEED_EXTENT_RADII = 1e7


def extent_warning(lo, hi, radius: float) -> str:
    """A message when the box lo..hi is wider than :data:`GUARANTEED_EXTENT_RADII` balls of
    ``radius`` along some axis (its parts lie too far apart for the guarantee), else ""."""
    extent = float(np.max(np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)))
    if extent <= GUARANTEED_EXTENT_RADII * radius:
        return ""
    return (f"the cloud spans {extent:.6g}, {extent / radius:.3g} times the ball radius "
            f"{radius:.6g}: beyond {GUARANTEED_EXTENT_RADII:.0e} radii float64 cannot guarantee "
            "that every face's ball is empty; reconstruct far-apart parts separately")


def translated(points: np.ndarray, origin: np.ndarray, threads=1) -> np.ndarray:
    """``points`` (n, 3) float64 minus ``origin`` (3,) (exact, see :func:`local_origin`): a new
    C-contiguous array (``threads`` threads on ranges of the rows), or ``points`` itself when
    the origin is 0 on every axis."""
    if not np.any(origin):
        return points
    out = np.empty(points.shape, dtype=np.float64)
    ranges = _ranges(len(points), threads)
    side_by_side(lambda w: np.subtract(points[ranges[w][0]:ranges[w][1]], origin,
                                       out=out[ranges[w][0]:ranges[w][1]]), len(ranges))
    return out


def _linear_order(cell_keys):
    """Cells in order of their linear key: one sort of packed keys when key and index fit 64
    bits."""
    nc = len(cell_keys)
    key_bits = int(cell_keys.max(initial=0)).bit_length()
    index_bits = max(1, (nc - 1).bit_length())
    if key_bits + index_bits > 64:
        return np.argsort(cell_keys, kind="stable")
    packed = (cell_keys.astype(np.uint64) << np.uint64(index_bits)) | np.arange(nc, dtype=np.uint64)
    return _packed_order(packed, index_bits)


_INT32_MAX = 2 ** 31 - 1


def _slab_cuts(ijk, dims, slabs, layer_counts=None, threads=1):
    """The first row of cells of slabs 1 .. s-1, a row ``i * dims[1] + j`` being the cells of
    major-axis layer i and second coordinate j: slab w starts at the row of the point of rank
    floor(n w / ``slabs``) in the order of rows. (s - 1,) int64, empty slabs dropped.

    A slab is the rows from its cut to the next: the layers between two cuts whole, and part
    of the layer a cut falls in. Whole layers alone left the two slabs of five merged scans
    (118 layers) 2.8 % apart in points, and each point is about two faces of pivots; a row
    holds some tens of points.

    ``layer_counts`` ((dims[0],) int64, the points of each layer, or None): the cut's layer is
    found on it and its row by one pass of ``threads`` threads over the points of those layers;
    without it (a long thin cloud, more layers than points), by selection on every point's
    row (``np.partition``), so that 2.5e9 layers need no histogram of 20 GB.
    """
    if slabs <= 1:
        return np.zeros(0, dtype=np.int64)
    n = len(ijk)
    d1 = int(dims[1])
    # the first row r with count(rows <= r) > t is the row of the point of rank floor(t)
    rank = np.floor(n * np.arange(1, slabs) / slabs).astype(np.int64)
    if layer_counts is None:
        rows = ijk[:, 0].astype(np.int64) * d1 + ijk[:, 1]
        cuts = np.partition(rows, rank)[rank].astype(np.int64)
    else:
        before = np.cumsum(layer_counts)
        layer = np.searchsorted(before, rank, side="right")
        layers = np.unique(layer)
        counts = np.zeros((max(1, threads), len(layers), d1), dtype=np.int64)
        ranges = _ranges(n, threads)
        side_by_side(lambda w: _rows_in_layers(ijk, layers, *ranges[w], counts[w]), len(ranges))
        in_layer = np.cumsum(counts.sum(axis=0), axis=1)
        m = np.searchsorted(layers, layer)
        j = np.array([np.searchsorted(in_layer[m[c]], rank[c] - (before[layer[c]] -
                                                                  layer_counts[layer[c]]),
                                      side="right") for c in range(len(rank))], dtype=np.int64)
        cuts = layer.astype(np.int64) * d1 + j
    cuts = np.unique(cuts)
    return cuts[(cuts > 0) & (cuts < int(dims[0]) * d1)]


def grid_dims(lo, hi, cell: float) -> np.ndarray:
    """Cells (3,) int64 along x, y, z of a grid of side ``cell`` over the box ``lo``..``hi``.

    Raises a ValueError naming the extent when the grid cannot be addressed: more than 2^62
    cells in all (the linear cell key is an int64). Counted in float64 first, so that an
    extent of more than 2^63 cells along one axis cannot wrap either.
    """
    span = (np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)) / cell
    cells = np.maximum(np.floor(span) + 1.0, 1.0)
    if not (np.isfinite(cells).all() and float(np.prod(cells)) <= 2.0 ** 62):
        raise ValueError(
            f"the cloud spans {cells[0]:.3g} cells along x, {cells[1]:.3g} along y and "
            f"{cells[2]:.3g} along z (cells of side 2 * radius = {cell:g}; at most 2^62 in "
            f"all): the radius {cell / 2:g} is too small for an extent of "
            f"{float(np.max(hi - lo)):g}; use a larger radius, or reconstruct far-apart parts "
            "separately")
    return np.maximum(np.floor(span).astype(np.int64) + 1, 1)


def build_grid(points: np.ndarray, cell: float, perm=None, slabs: int = 1, threads: int = 1,
               box=None):
    """Bucket-sort ``points`` (n, 3) float64 into cubic cells of side ``cell``.

    ``perm`` fixes the key order of the axes (default: longest extent first). ``slabs`` cuts
    the cells into that many slabs along ``perm[0]`` with about equal numbers of points (at
    rows of cells: a slab may end part way through a layer, see :func:`_slab_cuts`).
    ``threads`` share the passes over the points by ranges (clouds of at least 100,000 points
    a thread); the grid is the same for any number. ``box``: ``bounds(points)`` when the
    caller has it (exactly those values: the grid is laid from them), so that it is not
    computed again.

    Returns
    -------
    grid : Grid
    slab_cells : (s + 1,) int64
        Slab ``w`` holds cells ``slab_cells[w]`` to ``slab_cells[w + 1]`` (s <= ``slabs``:
        empty slabs are dropped).
    """
    grid, slab_cells, _ = _build(points, cell, perm, slabs, threads, _NO_ROWS, False, box,
                                 _NO_ORIGIN)
    return grid, slab_cells


_NO_ROWS = np.zeros((0, 3), dtype=np.float64)

#: The origin of a grid over the points as they are (x - 0.0 is x, bit for bit).
_NO_ORIGIN = np.zeros(3, dtype=np.float64)


def _build(points, cell, perm, slabs, threads, rows, by_position, box, origin):
    """:func:`build_grid` of ``points - origin`` ((3,) float64; ``box`` their bounds, or None),
    with ``rows`` ((n, 3) float64, or (0, 3)) gathered into the grid's order in the same pass
    as the points, and ``point_cell`` by sorted position when ``by_position``: (grid,
    slab_cells, rows in order)."""
    if box is None:
        # x - origin rounds monotonically in x: the translated box is the box translated
        lo, hi = bounds(points, threads)
        lo, hi = lo - origin, hi - origin
    else:
        lo, hi = box
    lo, hi = lo - 0.5 * cell, hi + 0.5 * cell
    if perm is None:
        perm = np.argsort(-(hi - lo), kind="stable")
    perm = np.asarray(perm, dtype=np.int64)
    dims = grid_dims(lo, hi, cell)[perm]
    wide = int(dims.max()) > _INT32_MAX
    ijk = np.empty((len(points), 3), dtype=np.int64 if wide else np.int32)
    ranges = _ranges(len(points), threads)
    # each range's histogram of the major axis for the slab cuts, when it is small (at most a
    # layer a point); else the cuts select among the points' rows
    dense = slabs > 1 and int(dims[0]) <= len(points) + 1024
    layer_counts = np.zeros((len(ranges), int(dims[0]) if dense else 0), dtype=np.int64)
    side_by_side(lambda w: _cell_coordinates(points[ranges[w][0]:ranges[w][1]], origin, lo,
                                             1.0 / cell, perm, dims,
                                             ijk[ranges[w][0]:ranges[w][1]], layer_counts[w]),
                 len(ranges))
    cuts = _slab_cuts(ijk, dims, slabs, layer_counts.sum(axis=0) if dense else None, threads)
    # Memory order: slab, then Morton code, then input index (a stable sort). The index rides
    # in the low bits of the key when everything fits in 64 bits, so one sort of the keys
    # gives the permutation; otherwise an argsort does.
    n = len(points)
    axis_bits = max(1, int(dims.max() - 1).bit_length())
    slab_bits = max(0, len(cuts)).bit_length()
    index_bits = max(1, (n - 1).bit_length())
    morton = axis_bits <= 19
    if not morton:
        axis_bits = 0
    code_bits = 3 * axis_bits + slab_bits
    packed = morton and code_bits + index_bits <= 64
    keys = np.empty(n, dtype=np.int64)
    order_key = np.empty(n, dtype=np.uint64)
    side_by_side(lambda w: _sort_keys_of(ijk, dims, cuts, axis_bits, index_bits if packed else 0,
                                         *ranges[w], keys, order_key), len(ranges))
    if packed:
        # sorted, not yet masked: the gather reads each position's cell code off its high bits
        # (sequentially) and leaves the index in its place, instead of reading keys[p] at random
        order_key.sort()
        order = order_key.view(np.int64)
    elif morton:
        order = np.argsort(order_key, kind="stable")
    else:  # plain key order within slabs
        order = np.lexsort((keys, order_key))
    gpoints, grows, cell_start, cell_keys, cell_ijk, point_cell = _gather(
        points, origin, ijk, keys, order, order_key, index_bits if packed else 0, rows,
        by_position, threads)
    del order_key
    del ijk, keys
    if len(cuts):
        cell_slab = np.searchsorted(cuts, cell_ijk[:, 0] * dims[1] + cell_ijk[:, 1],
                                    side="right")
        slab_cells = np.concatenate(([0], np.flatnonzero(np.diff(cell_slab)) + 1,
                                     [len(cell_keys)])).astype(np.int64)
    else:
        slab_cells = np.array([0, len(cell_keys)], dtype=np.int64)

    def table():
        size = 1 << int(max(4, int(np.ceil(np.log2(2 * len(cell_keys) + 1)))))
        table_keys = np.full(size, -1, dtype=np.int64)
        table_cells = np.full(size, -1, dtype=np.int64)
        _fill_table(cell_keys, table_keys, table_cells)
        return table_keys, table_cells

    # the hash table (serial, read only by the pivots) beside the linear order's sort that the
    # neighbour lists need (serial too): 7 ms of one core each on the 1 M bunny's 193,000 cells
    (table_keys, table_cells), lin = side_by_side(
        lambda w: table() if w == 0 else _linear_order(cell_keys), 2) \
        if threads > 1 else (table(), _linear_order(cell_keys))
    nbr_start, nbr_cells = _neighbour_lists(cell_keys, lin, cell_ijk, dims, threads)
    grid = Grid(
        points=gpoints,
        ids=order.astype(np.int64, copy=False),
        cell_start=cell_start,
        cell_ijk=cell_ijk,
        table_keys=table_keys,
        table_cells=table_cells,
        nbr_start=nbr_start,
        nbr_cells=nbr_cells,
        point_cell=point_cell,
        geometry=np.array([lo[0], lo[1], lo[2], cell], dtype=np.float64),
        dims=dims.astype(np.int64),
        perm=perm,
    )
    return grid, slab_cells, grows


class CellOrder(NamedTuple):
    """A cloud and its rows (the normals) sorted into the cells of its first grid
    (:func:`in_cell_order`), numbered from here on by sorted position.

    Attributes
    ----------
    grid : Grid
        The grid of the sorted points: ``ids = arange(n)``, ``point_cell`` by position.
    points : (n, 3) float64
        The points in cell order (``grid.points``).
    rows : (n, 3) float64
        The rows in the same order.
    order : (n,) int64
        ``order[s]``: the index, in the arrays given, of sorted position s.
    perm : (3,) int64
        The key order of the axes (for the later grids over ``points``).
    slab_cells : (s + 1,) int64
        As :func:`build_grid` returns it.
    """

    grid: Grid
    points: np.ndarray
    rows: np.ndarray
    order: np.ndarray
    perm: np.ndarray
    slab_cells: np.ndarray


def in_cell_order(points: np.ndarray, rows: np.ndarray, cell: float, slabs: int = 1,
                  threads: int = 1, box=None, origin=None) -> CellOrder:
    """``points`` (n, 3) float64 and ``rows`` (n, 3) sorted into the grid of side ``cell``
    (:func:`build_grid`, cut into ``slabs``), renumbered by sorted position.

    The kernels work on the points in cell order: there, ``ids`` is the identity and the cell
    of position s is found from ``cell_start`` sequentially. ``rows`` ride along in the
    grid's gather of the points (one pass, their reads overlapping the points' misses), by
    ``threads`` threads side by side on ranges of positions. ``origin`` ((3,) float64, or
    None for 0): the points are sorted as ``translated(points, origin)``, and that is what
    ``points`` of the result hold, bit for bit, without the translated copy (the gather
    subtracts it; 24 MB fewer first touches at 1 M points); ``box``: the bounds of those
    translated points, when known.
    """
    src = np.ascontiguousarray(rows, dtype=np.float64)
    if src.shape != points.shape:
        raise ValueError(f"rows must have shape {points.shape}, got {src.shape}")
    shift = _NO_ORIGIN if origin is None else np.ascontiguousarray(origin, dtype=np.float64)
    grid, slab_cells, sorted_rows = _build(points, cell, None, slabs, threads, src, True,
                                           box, shift)
    ordered = grid._replace(ids=np.arange(len(grid.ids), dtype=np.int64))
    return CellOrder(ordered, grid.points, sorted_rows, grid.ids, grid.perm, slab_cells)
