"""Input validation shared by the public functions of ``bpa``: fail early, name the argument."""
from __future__ import annotations

import numbers

import numpy as np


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
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ValueError(f"{name} contain NaN or infinite coordinates (first at row {bad})")
    return arr


def as_normals(normals, n: int, name: str = "normals") -> np.ndarray:
    """Unit-length float64 (n, 3) normals (a new array), after checking them."""
    arr = np.asarray(normals)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) to match points, got {arr.shape}")
    arr = np.array(arr, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contain NaN or infinite values")
    length = np.linalg.norm(arr, axis=1)
    if (length <= 1e-12).any():
        bad = int(np.flatnonzero(length <= 1e-12)[0])
        raise ValueError(f"{name} must be non-zero; row {bad} has zero length")
    return arr / length[:, None]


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
