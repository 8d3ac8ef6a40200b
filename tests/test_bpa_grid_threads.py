"""The neighbour lists of the grid swept by several threads, row by row in the sweep's order
(that several threads build the grid of one is tests/test_bpa_grid.py's)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import bpa._grid
from bpa._grid import build_grid


def _naive_rows(g):
    """Each cell's neighbour row in the sweep's order: columns (di, dj), then by key."""
    key = (g.cell_ijk[:, 0] * g.dims[1] + g.cell_ijk[:, 1]) * g.dims[2] + g.cell_ijk[:, 2]
    rows = []
    for c in range(len(key)):
        row = []
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                d = g.cell_ijk - g.cell_ijk[c]
                hit = np.flatnonzero((d[:, 0] == di) & (d[:, 1] == dj) & (np.abs(d[:, 2]) <= 1))
                row += hit[np.argsort(key[hit])].tolist()
        rows.append(row)
    return rows


@pytest.mark.parametrize("threads", [1, 3])
def test_neighbour_rows_come_in_sweep_order(threads, monkeypatch):
    # the order of a row is what the pivot's scan order (and so the tie-breaks) rests on
    rng = np.random.default_rng(4)
    points = rng.uniform(0.0, 4.0, size=(400, 3))
    monkeypatch.setattr(bpa._grid, "_MIN_CELLS_PER_THREAD", 1)
    g, _ = build_grid(points, 0.5, threads=threads)
    got = [g.nbr_cells[g.nbr_start[c]:g.nbr_start[c + 1]].tolist() for c in range(len(g.cell_ijk))]
    assert got == _naive_rows(g)


def _naive_distinct(points):
    """(keep, inverse) by sorting: the first index of each distinct row, and each row's."""
    clean = points + 0.0                       # -0.0 equals 0.0
    _, first, inverse = np.unique(clean, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)                  # distinct rows by first occurrence
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return np.sort(first), rank[inverse.ravel()]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 2000), threads=st.integers(1, 4),
       copies=st.floats(0.0, 0.9), rows_per_bucket=st.sampled_from([1, 5, 64, 16_384]))
def test_distinct_rows_by_several_threads_are_those_of_one(seed, n, threads, copies,
                                                           rows_per_bucket):
    rng = np.random.default_rng(seed)
    points = rng.integers(-3, 4, size=(n, 3)).astype(np.float64) * 0.5
    points[rng.random(n) < 0.1] *= -1.0        # -0.0 among the zeros
    take = rng.random(n) < copies
    points[take] = points[rng.integers(0, n, size=int(take.sum()))]
    saved = bpa._grid._MIN_POINTS_PER_THREAD, bpa._grid._ROWS_PER_BUCKET
    bpa._grid._MIN_POINTS_PER_THREAD, bpa._grid._ROWS_PER_BUCKET = 1, rows_per_bucket
    try:
        got = bpa._grid.distinct_rows(points, threads=threads)
    finally:
        bpa._grid._MIN_POINTS_PER_THREAD, bpa._grid._ROWS_PER_BUCKET = saved
    keep, inverse = _naive_distinct(points)
    if len(keep) == n:
        assert got is None
        return
    np.testing.assert_array_equal(got.keep, keep)
    np.testing.assert_array_equal(got.inverse, inverse)
    np.testing.assert_array_equal(got.counts, np.bincount(inverse, minlength=len(keep)))


def test_rows_of_equal_hash_but_different_points_are_told_apart():
    # a 64-bit hash collision cannot be found by search: the bucket kernel is handed one
    points = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [0.0, 0.0, 1.0], [0.0, 0.0, 2.0],
                       [3.0, 0.0, 0.0]])
    by_bucket = np.arange(5, dtype=np.int32)
    bucket_hash = np.full(5, 12345, dtype=np.uint64)        # every row hashes alike
    bucket_start = np.array([0, 5], dtype=np.int64)
    rep_row, rep_first = np.full(5, -7, np.int64), np.full(5, -7, np.int64)
    k = bpa._grid._bucket_repeats(points, by_bucket, bucket_hash, bucket_start, 0, 1,
                                  np.empty(16, np.int32), rep_row, rep_first)
    assert k == 2
    assert rep_row[:2].tolist() == [2, 3] and rep_first[:2].tolist() == [0, 1]


@pytest.mark.parametrize("threads", [2, 3])
def test_bounds_and_translation_by_several_threads_are_those_of_one(threads, monkeypatch):
    rng = np.random.default_rng(5)
    points = rng.normal(size=(1000, 3))
    points[[10, 700], 0] = -7.0          # the minimum twice, -0.0 and 0.0 tied as extremes
    points[:, 1] = np.abs(points[:, 1])
    points[[3, 600], 1] = [-0.0, 0.0]
    monkeypatch.setattr(bpa._grid, "_MIN_POINTS_PER_THREAD", 1)
    lo1, hi1 = bpa._grid._bounds(points)
    lo, hi = bpa._grid.bounds(points, threads=threads)
    np.testing.assert_array_equal(lo, lo1)
    np.testing.assert_array_equal(hi, hi1)
    assert np.signbit(lo[1]) == np.signbit(lo1[1]) and np.signbit(lo1[1])   # the first row's
    origin = np.array([0.5, -2.0, 3.25])
    moved = bpa._grid.translated(points, origin, threads=threads)
    np.testing.assert_array_equal(moved, points - origin)
    assert moved.flags.c_contiguous and moved is not points


@pytest.mark.parametrize("threads", [2, 3])
def test_normals_checked_by_several_threads_name_the_first_bad_row(threads, monkeypatch):
    from bpa._validate import as_normals
    monkeypatch.setattr(bpa._grid, "_MIN_POINTS_PER_THREAD", 1)
    rng = np.random.default_rng(8)
    normals = rng.normal(size=(900, 3)) * 3.0
    np.testing.assert_array_equal(as_normals(normals, 900, threads=threads),
                                  as_normals(normals, 900))
    bad = normals.copy()
    bad[[650, 820], 1] = np.nan                  # in the later ranges
    bad[400] = 0.0                               # and an earlier, other kind of fault
    with pytest.raises(ValueError, match="row 400 has zero length"):
        as_normals(bad, 900, threads=threads)
    bad[400] = 1.0
    with pytest.raises(ValueError, match=r"NaN or infinite values \(first at row 650\)"):
        as_normals(bad, 900, threads=threads)


def test_rows_of_a_lattice_hash_apart():
    # quantised coordinates (small integers, halves) have the low 40 bits of their patterns
    # zero: a hash that does not mix each coordinate in collides there by the hundred thousand
    from bpa._grid import _hash_rows
    axis = np.arange(50.0)
    for scale in (1.0, 0.5, 1024.0):
        g = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3) * scale
        hashes = np.empty(len(g), np.uint64)
        _hash_rows(np.ascontiguousarray(g), 0, len(g), np.uint64(63), hashes, np.zeros(2, np.int64))
        assert len(np.unique(hashes)) == len(g)
        slots = 2**18                               # the low bits, which pick a table slot
        random_like = slots * (1.0 - np.exp(-len(g) / slots))
        assert len(np.unique(hashes & np.uint64(slots - 1))) > 0.97 * random_like
