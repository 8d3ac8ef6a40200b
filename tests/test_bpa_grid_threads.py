"""The neighbour lists of the grid swept by several threads: the lists of one sweep."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import bpa._grid
from bpa._grid import build_grid


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), threads=st.integers(2, 5),
       cell=st.floats(0.05, 1.0))
def test_neighbour_lists_of_several_sweeps_are_those_of_one(seed, n, threads, cell):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)) * rng.uniform(0.1, 3.0, size=3)
    one, _ = build_grid(points, cell)
    saved = bpa._grid._MIN_CELLS_PER_THREAD
    bpa._grid._MIN_CELLS_PER_THREAD = 1   # threads for any number of cells
    try:
        several, _ = build_grid(points, cell, threads=threads)
    finally:
        bpa._grid._MIN_CELLS_PER_THREAD = saved
    np.testing.assert_array_equal(several.nbr_start, one.nbr_start)
    np.testing.assert_array_equal(several.nbr_cells, one.nbr_cells)
    assert several.nbr_cells.dtype == np.int32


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
