"""Argument checks of the front door's public functions (each raises ValueError naming the
argument)."""
from __future__ import annotations

import math

import numpy as np

D_CHOICES = ("estimate", "measured")


def positive_int(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def positive_float(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return v


def integer(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return int(value)


def d_choice(d: str) -> str:
    """Which d(P') the radius is taken from: the paper's estimate or the measured one."""
    if d not in D_CHOICES:
        raise ValueError(f"d must be 'estimate' or 'measured', got {d!r}")
    return d
