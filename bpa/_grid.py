"""A sparse, bucket-sorted grid of cubic cells (side 2ρ) for the fixed-radius queries of BPA.

Points are sorted by cell so that every cell's points are contiguous (``points`` and ``ids``
below), and a hash table maps a cell's linear key to its range. A dense 3-D array of cells would
waste memory when ρ is small against the bounding box; the hash keeps memory O(n).
"""
from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from bpa._config import NUMBA_OPTS


class Grid(NamedTuple):
    """Bucket-sorted points with a hashed cell index.

    Attributes
    ----------
    points : (n, 3) float64
        The points in cell order.
    ids : (n,) int64
        ``ids[s]`` is the caller's index of ``points[s]``.
    cell_start : (ncells + 1,) int64
        Points of cell ``c`` are ``points[cell_start[c]:cell_start[c + 1]]``.
    table_keys, table_cells : (T,) int64
        Open-addressing hash table, T a power of two, empty slots hold -1.
    geometry : (4,) float64
        origin x, y, z and the cell side.
    dims : (3,) int64
        Number of cells along each axis.
    """

    points: np.ndarray
    ids: np.ndarray
    cell_start: np.ndarray
    table_keys: np.ndarray
    table_cells: np.ndarray
    geometry: np.ndarray
    dims: np.ndarray


@nb.njit(**NUMBA_OPTS)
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
        slot = _mix(cell_keys[c]) & mask
        while table_keys[slot] != -1:
            slot = (slot + np.uint64(1)) & mask
        table_keys[slot] = cell_keys[c]
        table_cells[slot] = c


@nb.njit(**NUMBA_OPTS)
def lookup_cell(key, table_keys, table_cells):
    """Cell index of a linear cell key, or -1 when the cell holds no point."""
    mask = np.uint64(table_keys.shape[0] - 1)
    slot = _mix(key) & mask
    while True:
        k = table_keys[slot]
        if k == key:
            return table_cells[slot]
        if k == -1:
            return -1
        slot = (slot + np.uint64(1)) & mask


def build_grid(points: np.ndarray, cell: float) -> Grid:
    """Bucket-sort ``points`` (n, 3) float64 into cubic cells of side ``cell``."""
    lo = points.min(axis=0) - 0.5 * cell
    hi = points.max(axis=0) + 0.5 * cell
    dims = np.maximum(np.floor((hi - lo) / cell).astype(np.int64) + 1, 1)
    if float(dims[0]) * float(dims[1]) * float(dims[2]) > 2.0 ** 62:
        raise ValueError(
            f"radius {cell / 2:g} is too small for a cloud of extent {np.ptp(points, axis=0).max():g}: "
            "the grid would need more than 2^62 cells")
    ijk = np.floor((points - lo) / cell).astype(np.int64)
    np.clip(ijk, 0, dims - 1, out=ijk)
    keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    boundaries = np.flatnonzero(np.diff(sorted_keys)) + 1
    cell_start = np.concatenate(([0], boundaries, [len(points)])).astype(np.int64)
    cell_keys = sorted_keys[cell_start[:-1]]
    size = 1 << int(max(4, int(np.ceil(np.log2(2 * len(cell_keys) + 1)))))
    table_keys = np.full(size, -1, dtype=np.int64)
    table_cells = np.full(size, -1, dtype=np.int64)
    _fill_table(cell_keys, table_keys, table_cells)
    return Grid(
        points=np.ascontiguousarray(points[order]),
        ids=order.astype(np.int64),
        cell_start=cell_start,
        table_keys=table_keys,
        table_cells=table_cells,
        geometry=np.array([lo[0], lo[1], lo[2], cell], dtype=np.float64),
        dims=dims.astype(np.int64),
    )
