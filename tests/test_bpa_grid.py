"""The bucket-sorted grid behind BPA's queries, against brute force."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from bpa._grid import build_grid, lookup_cell


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 400), cell=st.floats(0.05, 2.0),
       slabs=st.integers(1, 3))
def test_grid_cells_hash_and_neighbour_lists_match_brute_force(seed, n, cell, slabs):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)) * rng.uniform(0.1, 3.0, size=3)
    g, slab_cells = build_grid(points, cell, slabs=slabs)
    # every point sits in the cell whose box holds it, and ids is a permutation
    assert sorted(g.ids.tolist()) == list(range(n))
    np.testing.assert_array_equal(g.points, points[g.ids])
    ijk = np.floor((points - g.geometry[:3]) / cell).astype(np.int64)[:, g.perm]
    for c in range(len(g.cell_start) - 1):
        members = g.ids[g.cell_start[c]:g.cell_start[c + 1]]
        assert (ijk[members] == g.cell_ijk[c]).all()
        assert (g.point_cell[members] == c).all()
        key = (g.cell_ijk[c, 0] * g.dims[1] + g.cell_ijk[c, 1]) * g.dims[2] + g.cell_ijk[c, 2]
        assert lookup_cell(key, g.table_keys, g.table_cells) == c
        # neighbour list = all non-empty cells within one step in each axis
        near = np.flatnonzero(np.abs(g.cell_ijk - g.cell_ijk[c]).max(axis=1) <= 1)
        got = np.sort(g.nbr_cells[g.nbr_start[c]:g.nbr_start[c + 1]])
        np.testing.assert_array_equal(got, near)
    # slabs are contiguous, ordered by rows of cells (major, then second axis), cover every
    # cell, and hold equal points but for the points of one row
    assert slab_cells[0] == 0 and slab_cells[-1] == len(g.cell_start) - 1
    rows = g.cell_ijk[:, 0] * g.dims[1] + g.cell_ijk[:, 1]
    for w in range(len(slab_cells) - 2):
        assert rows[slab_cells[w]:slab_cells[w + 1]].max() < \
            rows[slab_cells[w + 1]:slab_cells[w + 2]].min()
    if len(slab_cells) - 1 == slabs:
        row_points = np.bincount(ijk[:, 0] * g.dims[1] + ijk[:, 1])
        held = np.diff(g.cell_start[slab_cells])
        assert np.abs(held - n / slabs).max() <= row_points.max()
    assert lookup_cell(-5, g.table_keys, g.table_cells) == -1


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])   # the same value each time
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), slabs=st.integers(2, 5),
       threads=st.integers(1, 3), layers=st.integers(1, 40), across=st.integers(1, 30))
def test_slab_cuts_by_layer_histogram_equal_those_by_selection(seed, n, slabs, threads,
                                                                 layers, across, monkeypatch):
    from bpa import _grid

    monkeypatch.setattr(_grid, "_MIN_POINTS_PER_THREAD", 10)
    rng = np.random.default_rng(seed)
    dims = np.array([layers, across, 7], np.int64)
    ijk = np.column_stack([rng.integers(0, layers, n), rng.integers(0, across, n),
                           rng.integers(0, 7, n)]).astype(np.int32)
    counts = np.bincount(ijk[:, 0], minlength=layers).astype(np.int64)
    dense = _grid._slab_cuts(ijk, dims, slabs, counts, threads)
    np.testing.assert_array_equal(dense, _grid._slab_cuts(ijk, dims, slabs))
    # against sorting every point's row: slab w starts at the row of rank floor(n w / slabs)
    rows = np.sort(ijk[:, 0].astype(np.int64) * across + ijk[:, 1])
    naive = np.unique(rows[np.floor(n * np.arange(1, slabs) / slabs).astype(np.int64)])
    np.testing.assert_array_equal(dense, naive[(naive > 0) & (naive < layers * across)])


def test_grid_with_too_many_cells_for_morton_codes_keeps_slabs_in_key_order():
    # 2^19 or more cells along the long axis: plain key order within each slab
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0, 1, 5000), rng.uniform(0, 1e-6, 5000),
                              rng.uniform(0, 1e-6, 5000)])
    g, slab_cells = build_grid(points, 1.5e-6, slabs=3)
    assert g.dims[0] >= 1 << 19 and len(slab_cells) == 4
    keys = (g.cell_ijk[:, 0] * g.dims[1] + g.cell_ijk[:, 1]) * g.dims[2] + g.cell_ijk[:, 2]
    for w in range(3):
        assert (np.diff(keys[slab_cells[w]:slab_cells[w + 1]]) > 0).all()
    for c in range(0, len(g.cell_start) - 1, 97):
        members = g.ids[g.cell_start[c]:g.cell_start[c + 1]]
        assert (g.point_cell[members] == c).all()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 3000), key_bits=st.integers(0, 39))
def test_packed_order_is_a_stable_argsort(seed, n, key_bits):
    from bpa._grid import _packed_order

    rng = np.random.default_rng(seed)
    # few distinct keys as well as many: duplicates must keep their input order
    keys = rng.integers(0, 2 ** key_bits, n, dtype=np.uint64) if key_bits else np.zeros(n, np.uint64)
    if n and rng.random() < 0.5:
        keys = keys[rng.integers(0, max(1, n // 10), n)]
    index_bits = max(1, (n - 1).bit_length())
    packed = (keys << np.uint64(index_bits)) | np.arange(n, dtype=np.uint64)
    got = _packed_order(packed, index_bits)
    np.testing.assert_array_equal(got, np.argsort(keys, kind="stable"))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 400), k=st.integers(1, 120),
       levels=st.integers(1, 50))
def test_nearest_first_is_the_head_of_a_stable_argsort(seed, m, k, levels):
    from bpa._kernels import _nearest_first

    rng = np.random.default_rng(seed)
    # few distinct distances as well as many: equal ones must keep their index order
    d2 = rng.integers(0, levels, m).astype(np.float64) * rng.uniform(0.1, 2.0)
    k = min(k, m)
    order = np.full(k, -7, np.int64)
    assert _nearest_first(np.concatenate([d2, [-1.0, -2.0]]), m, k, order) == k  # only d2[:m]
    np.testing.assert_array_equal(order, np.argsort(d2, kind="stable")[:k])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 200), reach=st.floats(0.0, 3.0))
def test_within_reach_keeps_exactly_the_points_within_reach_in_order(seed, n, reach):
    from bpa._kernels import _within_reach

    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n + 5, 3))
    m = rng.normal(size=3)
    s0 = int(rng.integers(0, 5))
    out = np.empty(max(n, 1), np.int64)
    kept = _within_reach(points, s0, s0 + n, m[0], m[1], m[2], reach * reach, out)
    d = points[s0:s0 + n] - m
    naive = s0 + np.flatnonzero(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2] <= reach * reach)
    np.testing.assert_array_equal(out[:kept], naive)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), threads=st.integers(2, 5),
       slabs=st.integers(1, 3))
def test_a_grid_built_by_several_threads_is_the_grid_of_one(seed, n, threads, slabs):
    import bpa._grid

    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)) * rng.uniform(0.1, 3.0, size=3)
    rows = rng.normal(size=(n, 3))
    cell = float(rng.uniform(0.05, 1.0))
    one, slabs_one = build_grid(points, cell, slabs=slabs)
    saved = bpa._grid._MIN_POINTS_PER_THREAD, bpa._grid._MIN_CELLS_PER_THREAD
    # threads for any size (100,000 points and 20,000 cells each by default): the passes over
    # the points and the sweeps over the cells (neighbour lists, cell rows) both split
    bpa._grid._MIN_POINTS_PER_THREAD = bpa._grid._MIN_CELLS_PER_THREAD = 1
    try:
        several, slabs_several = build_grid(points, cell, slabs=slabs, threads=threads)
        sorted_several = bpa._grid.in_cell_order(points, rows, cell, slabs=slabs,
                                                 threads=threads)
    finally:
        bpa._grid._MIN_POINTS_PER_THREAD, bpa._grid._MIN_CELLS_PER_THREAD = saved
    np.testing.assert_array_equal(slabs_one, slabs_several)
    for name in one._fields:   # the neighbour lists, the cells' rows: every field
        a, b = getattr(one, name), getattr(several, name)
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    # the rows sorted with the points, by one thread and by several: the grid's own order
    sorted_one = bpa._grid.in_cell_order(points, rows, cell, slabs=slabs)
    for s in (sorted_one, sorted_several):
        np.testing.assert_array_equal(s.order, one.ids)
        np.testing.assert_array_equal(s.points, one.points)
        np.testing.assert_array_equal(s.rows, rows[one.ids])
        np.testing.assert_array_equal(s.slab_cells, slabs_one)
        np.testing.assert_array_equal(s.grid.ids, np.arange(n))
        np.testing.assert_array_equal(s.grid.point_cell, one.point_cell[one.ids])
        for name in ("cell_start", "cell_ijk", "nbr_start", "nbr_cells", "table_keys"):
            np.testing.assert_array_equal(getattr(s.grid, name), getattr(one, name), err_msg=name)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 300), cell=st.floats(0.05, 2.0))
def test_box_distance_is_a_lower_bound_of_the_distance_to_every_point_of_the_cell(seed, n, cell):
    from bpa._kernels import _box_distance2

    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)) * rng.uniform(0.1, 3.0, size=3)
    g, _ = build_grid(points, cell)
    lo = g.geometry[:3]
    for c in range(0, len(g.cell_start) - 1, 7):
        members = g.points[g.cell_start[c]:g.cell_start[c + 1]]
        box_lo = np.empty(3)
        box_lo[g.perm] = lo[g.perm] + g.cell_ijk[c] * cell
        for q in rng.normal(size=(5, 3)) * 3.0:
            got = _box_distance2(q[0], q[1], q[2], c, g)
            nearest = np.clip(q, box_lo, box_lo + cell)   # the naive distance to the box
            assert got <= float(((q - nearest) ** 2).sum()) + 1e-12
            assert got <= float(((members - q) ** 2).sum(axis=1).min())
            # the margin (1e-6 of the side on each face) is all it gives away
            assert np.sqrt(got) >= np.sqrt(float(((q - nearest) ** 2).sum())) - 2e-6 * cell
