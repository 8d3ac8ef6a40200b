"""Validation at the public boundary: every fault is a ``ValueError`` naming its argument."""
from __future__ import annotations

import numpy as np


def as_points(value, name: str, *, allow_empty: bool = False) -> np.ndarray:
    """Return ``value`` as a C-contiguous (n, 3) float64 array (a copy when it had to convert)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (n, 3) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if arr.shape[0] == 0 and not allow_empty:
        raise ValueError(f"{name} is empty: at least one point is needed")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return np.ascontiguousarray(arr)


def as_normals(value, name: str, n: int) -> np.ndarray:
    """Return normals as (n, 3) float64; they must match their cloud and be non-zero and finite."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (n, 3) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} rows but its cloud has {n} points")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    if (np.einsum("ij,ij->i", arr, arr) == 0.0).any():
        raise ValueError(f"{name} contains zero-length normals")
    return np.ascontiguousarray(arr)


def positive_scalar(value, name: str) -> float:
    """Return ``value`` as a finite float > 0."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return x
