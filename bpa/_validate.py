"""Input validation shared by the public functions of ``bpa``: fail early, name the argument."""
from __future__ import annotations

import numbers

import numba as nb
import numpy as np

from bpa._config import NUMBA_OPTS

#: Largest coordinate magnitude the public functions accept. The kernels multiply up to the
#: sixth power of lengths (circumcentres, ball centres, empty-ball tests): at 1e65 a cloud that
#: meshes at 1 gives a tenth of its faces, at 1e100 none, and its squared distances overflow near
#: 1e154. 1e50 keeps a margin of 1e10 below the first loss; a cloud this large is refused with a
#: ValueError naming the first row, rather than meshed wrongly.
MAX_COORDINATE = 1e50


def as_points(points, name: str = "points", min_points: int = 3) -> np.ndarray:
    """A C-contiguous float64 (n, 3) copy-or-view of ``points``, after checking it.

    Refused: strings, non-real dtypes (``TypeError``); a wrong shape, fewer than ``min_points``
    rows, NaN, infinity and any coordinate of magnitude above :data:`MAX_COORDINATE`
    (``ValueError`` naming the first bad row)."""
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
    bad = _first_bad_row(arr, MAX_COORDINATE)
    if bad >= 0:
        row = arr[bad]
        if not np.isfinite(row).all():
            raise ValueError(f"{name} contain NaN or infinite coordinates (first at row {bad})")
        raise ValueError(f"{name} have a coordinate of magnitude {np.abs(row).max():.3g}, above "
                         f"{MAX_COORDINATE:.0e} (first at row {bad}): the kernels' products of "
                         f"lengths would overflow; rescale the cloud")
    return arr


@nb.njit(**NUMBA_OPTS)
def _first_bad_row(arr, limit):
    """The first row of (n, 3) ``arr`` with a NaN, an infinity or a magnitude above ``limit``,
    or -1 (one comparison a coordinate, false for NaN; no temporary arrays)."""
    for i in range(arr.shape[0]):
        if not (abs(arr[i, 0]) <= limit and abs(arr[i, 1]) <= limit and abs(arr[i, 2]) <= limit):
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
    (1, row) for the first non-finite row, or (2, row) for the first of length <= 1e-12. A row
    whose squared length overflows is divided by its largest component first (only then, so that
    every other row gives the same bits as before)."""
    for i in range(arr.shape[0]):
        x, y, z = arr[i, 0], arr[i, 1], arr[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            return 1, i
        length = np.sqrt(x * x + y * y + z * z)
        if length == np.inf:  # the squares overflowed (|n| above ~1.3e154): scale first
            big = max(abs(x), abs(y), abs(z))
            x, y, z = x / big, y / big, z / big
            length = np.sqrt(x * x + y * y + z * z)
        if length <= 1e-12:
            return 2, i
        out[i, 0] = x / length
        out[i, 1] = y / length
        out[i, 2] = z / length
    return 0, -1


def as_radii(radii, name: str = "radii") -> tuple:
    """A tuple of strictly increasing, positive, finite floats.

    Only real numbers are radii: ``True``, ``"0.1"`` and arrays of booleans, strings or complex
    numbers raise ``TypeError`` (NumPy would read them as 1.0 and 0.1)."""
    wrong = TypeError(f"{name} must be a positive number or a sequence of them, got {radii!r}")
    if isinstance(radii, (bool, np.bool_, str, bytes)):
        raise wrong
    if isinstance(radii, numbers.Real):
        radii = [radii]
    elif isinstance(radii, (list, tuple)) and any(isinstance(r, (bool, np.bool_, str, bytes))
                                                  for r in radii):
        raise wrong
    try:
        kind = np.asarray(radii).dtype.kind
    except (TypeError, ValueError):
        raise wrong from None
    if kind not in "iuf":
        raise wrong
    try:
        arr = np.asarray(radii, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise wrong from None
    if arr.size == 0:
        raise ValueError(f"{name} must hold at least one radius")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if (arr <= 0).any():
        raise ValueError(f"{name} must be > 0, got {arr.tolist()}")
    if (np.diff(arr) <= 0).any():
        raise ValueError(f"{name} must be strictly increasing (each pass uses a larger ball), got {arr.tolist()}")
    return tuple(float(r) for r in arr)
