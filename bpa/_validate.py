"""Input validation shared by the public functions of ``bpa``: fail early, name the argument."""
from __future__ import annotations

import numbers

import numba as nb
import numpy as np

from bpa._config import NUMBA_OPTS


def as_points(points, name: str = "points", min_points: int = 3) -> np.ndarray:
    """A C-contiguous float64 (n, 3) copy-or-view of ``points``, after checking it."""
    if isinstance(points, (str, bytes)) or points is None:
        raise TypeError(f"{name} must be an (n, 3) array of numbers, got {type(points).__name__}")
    try:
        arr = np.asarray(points)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name} must be an (n, 3) array of numbers: {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{name} must hold at least {min_points} points, got {arr.shape[0]}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = _first_non_finite_row(arr)
    if bad >= 0:
        raise ValueError(f"{name} contain NaN or infinite coordinates (first at row {bad})")
    return arr


@nb.njit(**NUMBA_OPTS)
def _first_non_finite_row(arr):
    """The first row of (n, 3) ``arr`` with a NaN or infinity, or -1 (no temporary arrays)."""
    for i in range(arr.shape[0]):
        if not (np.isfinite(arr[i, 0]) and np.isfinite(arr[i, 1]) and np.isfinite(arr[i, 2])):
            return i
    return -1


def as_normals(normals, n: int, name: str = "normals") -> np.ndarray:
    """Unit-length float64 (n, 3) normals (a new array), after checking them."""
    arr = np.asarray(normals)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) to match points, got {arr.shape}")
    out = np.empty((n, 3), dtype=np.float64)
    bad_kind, bad_row = _unit_rows(np.ascontiguousarray(arr, dtype=np.float64), out)
    if bad_kind == 1:
        raise ValueError(f"{name} contain NaN or infinite values (first at row {bad_row})")
    if bad_kind == 2:
        raise ValueError(f"{name} must be non-zero; row {bad_row} has zero length")
    return out


@nb.njit(**NUMBA_OPTS)
def _unit_rows(arr, out):
    """out = arr / |arr| row by row, in one pass and no temporaries (NumPy's version made three
    arrays the size of the input: 1.4 GB of fresh memory at 20 M points). Returns (0, -1), or
    (1, row) for the first non-finite row, or (2, row) for the first of length <= 1e-12."""
    for i in range(arr.shape[0]):
        x, y, z = arr[i, 0], arr[i, 1], arr[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            return 1, i
        length = np.sqrt(x * x + y * y + z * z)
        if length <= 1e-12:
            return 2, i
        out[i, 0] = x / length
        out[i, 1] = y / length
        out[i, 2] = z / length
    return 0, -1


def as_radii(radii, name: str = "radii") -> tuple:
    """A tuple of strictly increasing, positive, finite floats."""
    if isinstance(radii, numbers.Real):
        radii = [radii]
    try:
        arr = np.asarray(radii, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a positive number or a sequence of them, got {radii!r}") from None
    if arr.size == 0:
        raise ValueError(f"{name} must hold at least one radius")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if (arr <= 0).any():
        raise ValueError(f"{name} must be > 0, got {arr.tolist()}")
    if (np.diff(arr) <= 0).any():
        raise ValueError(f"{name} must be strictly increasing (each pass uses a larger ball), got {arr.tolist()}")
    return tuple(float(r) for r in arr)
