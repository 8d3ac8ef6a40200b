"""The grid's sorts: our LSD radix sort against NumPy's on the same packed uint64 keys.

    python benchmarks/sort_keys.py 1000000 5000000 20000000 --repeat 3

For each size, samples the bundled bunny (seeded), builds the keys exactly as
:func:`bpa._grid.build_grid` does for the first radius r = 2.5·d(P) on two slabs (slab, Morton
code of the cell, and the point's index in the low bits, so that the sorted keys are the
permutation), and times, interleaved and ``--repeat`` times each:

* ``radix``: the LSD radix sort on the code bits (:func:`radix_sort`, below), which
  ``build_grid`` ran before;
* ``ndarray.sort``: ``keys.sort()`` in place, what ``build_grid`` runs now
  (:func:`bpa._grid._packed_order`): the keys are distinct (the index rides in the low bits),
  so an unstable full sort gives the same order as the stable sort on the code;
* ``argsort``: ``np.argsort(code, kind="stable")`` on the code alone, for the case where the
  index does not fit beside it and a permutation must be sorted out instead.

Each sort gets a fresh copy of the keys (both sorts work in place); the copy is not timed. The
orders are checked equal. Prints one line per size: the median seconds of each.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, error_model="numpy")
def radix_sort(values, lo_bit, nbits):
    """``values`` (n,) uint64 sorted by bits ``lo_bit .. lo_bit + nbits - 1``, stably (the
    sort :func:`bpa._grid.build_grid` ran until NumPy's sort of the same keys was measured
    faster; kept here as the reference it is measured against).

    Least-significant digit first, 8 to 12 bits a digit: O(n) where ``np.argsort`` is
    O(n log n) (measured on 20 M points: 4.3 s for the argsort of the grid order). ``values``
    serves as one of the two buffers, so its contents are lost; the sorted values are returned
    (in ``values`` itself or in the second buffer). Digits equal for every value are skipped.
    """
    n = values.shape[0]
    src = values
    if n < 2 or nbits <= 0:
        return src
    passes = (nbits + 11) // 12
    digit = (nbits + passes - 1) // passes
    buckets = 1 << digit
    mask = np.uint64(buckets - 1)
    hist = np.zeros((passes, buckets), dtype=np.int64)
    for p in range(n):
        v = src[p] >> np.uint64(lo_bit)
        for d in range(passes):
            hist[d, (v >> np.uint64(d * digit)) & mask] += 1
    dst = np.empty_like(src)
    for d in range(passes):
        if hist[d].max() == n:      # one bucket: this digit orders nothing
            continue
        pos = np.empty(buckets, dtype=np.int64)
        total = 0
        for b in range(buckets):
            pos[b] = total
            total += hist[d, b]
        shift = np.uint64(lo_bit + d * digit)
        for p in range(n):
            b = (src[p] >> shift) & mask
            dst[pos[b]] = src[p]
            pos[b] += 1
        src, dst = dst, src
    return src


def packed_keys(points, radius):
    """The packed (code << index_bits | index) uint64 keys of ``build_grid`` on two slabs:
    (keys (n,) uint64, index_bits, code_bits)."""
    from bpa._grid import _NO_ORIGIN, _cell_coordinates, _slab_cuts, _sort_keys, bounds, grid_dims

    cell = 2.0 * radius
    lo, hi = bounds(points)
    lo, hi = lo - 0.5 * cell, hi + 0.5 * cell
    perm = np.argsort(-(hi - lo), kind="stable")
    dims = grid_dims(lo, hi, cell)[perm]
    ijk = np.empty((len(points), 3), dtype=np.int32)
    _cell_coordinates(points, _NO_ORIGIN, lo, 1.0 / cell, perm, dims, ijk,
                      np.zeros(0, dtype=np.int64))
    cuts = _slab_cuts(ijk, dims, 2)
    axis_bits = max(1, int(dims.max() - 1).bit_length())
    slab_bits = max(0, len(cuts)).bit_length()
    index_bits = max(1, (len(points) - 1).bit_length())
    code_bits = 3 * axis_bits + slab_bits
    assert axis_bits <= 19 and code_bits + index_bits <= 64, "keys do not pack at this size"
    _, keys = _sort_keys(ijk, dims, cuts, axis_bits, index_bits)
    return keys, index_bits, code_bits


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sizes", type=int, nargs="+")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    from bpa import mean_spacing
    from bpa.samples import sample_cloud

    print(f"numpy {np.__version__}")
    for n in args.sizes:
        points, _ = sample_cloud("bunny", n, seed=0)
        keys, index_bits, code_bits = packed_keys(points, 2.5 * mean_spacing(points))
        del points
        mask = np.uint64((1 << index_bits) - 1)
        code = keys >> np.uint64(index_bits)
        radix_sort(keys[:1000].copy(), index_bits, code_bits)          # compiled before timing
        sorts = {
            "radix": lambda k: radix_sort(k, index_bits, code_bits) & mask,
            "ndarray.sort": lambda k: (k.sort(), k & mask)[1],
            "argsort": lambda k: np.argsort(code, kind="stable").view(np.uint64),
        }
        seconds = {name: [] for name in sorts}
        orders = {}
        for _ in range(args.repeat):
            for name, fn in sorts.items():                             # interleaved
                k = keys.copy()
                t = time.perf_counter()
                orders[name] = fn(k)
                seconds[name].append(time.perf_counter() - t)
        for name in sorts:
            assert np.array_equal(orders[name], orders["radix"]), f"{name} orders differently"
        print(f"n={n} code_bits={code_bits} index_bits={index_bits} " + " ".join(
            f"{name}={statistics.median(s):.3f}s" for name, s in seconds.items()), flush=True)


if __name__ == "__main__":
    main()
