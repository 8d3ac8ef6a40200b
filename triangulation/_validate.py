"""Input validation shared by the public functions (raise ValueError/TypeError naming the argument)."""
from __future__ import annotations

import numbers

import numpy as np

from ._config import ROTATION_TOL


def as_points(a, name, dim=3, *, allow_empty=True):
    """A C-contiguous float64 (n, dim) copy-or-view of ``a``; never the caller's writable array."""
    try:
        arr = np.asarray(a)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise TypeError(f"{name} must be array-like, got {type(a).__name__}") from exc
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise TypeError(f"{name} must be numeric, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise TypeError(f"{name} must be real, got dtype {arr.dtype}")
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (n, {dim}), got {arr.shape}")
    if not allow_empty and arr.shape[0] == 0:
        raise ValueError(f"{name} must not be empty")
    out = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return out


def as_vector(a, name, n):
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a length-{n} numeric vector") from exc
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    out = arr.copy()
    out.setflags(write=False)
    return out


def as_scalar(a, name, *, positive=False, finite=True):
    if isinstance(a, (bool, np.bool_)) or not isinstance(a, (numbers.Real, np.number)):
        raise TypeError(f"{name} must be a real number, got {type(a).__name__}")
    v = float(a)
    if finite and not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if positive and not v > 0:
        raise ValueError(f"{name} must be > 0, got {v}")
    return v


def as_int(a, name, *, minimum=None):
    if isinstance(a, (bool, np.bool_)) or not isinstance(a, (numbers.Integral, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(a).__name__}")
    v = int(a)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


def as_rotation(a, name):
    try:
        r = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a (3, 3) numeric matrix") from exc
    if r.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3), got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if np.abs(r @ r.T - np.eye(3)).max() > ROTATION_TOL or np.linalg.det(r) <= 0:
        raise ValueError(f"{name} must be a proper rotation matrix (orthonormal, det +1)")
    out = r.copy()
    out.setflags(write=False)
    return out


def unit(v, name):
    v = as_vector(v, name, 3)
    n = float(np.linalg.norm(v))
    if not n > 1e-300:
        raise ValueError(f"{name} must be non-zero")
    out = v.copy() if abs(n - 1.0) <= 2e-16 else v / n  # keep already-unit input bit-exact
    out.setflags(write=False)
    return out


def rows_at(p, m):
    """``p @ m`` for (..., 3) points and a (3, 3) matrix, without BLAS.

    OpenBLAS spreads an (n, 3) × (3, 3) product over its threads; on a busy 2-core machine that
    was measured 50× slower than this single-threaded einsum (1.6 s vs 0.03 s for 2 M points).
    """
    return np.einsum("...j,jk->...k", p, m)
