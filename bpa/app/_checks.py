"""Argument checks of the front door's public functions (each raises ValueError naming the
argument)."""
from __future__ import annotations

import math

import numpy as np

from bpa.app._config import MAX_IMAGE_SIDE, MAX_STEPS

D_CHOICES = ("estimate", "measured")


def positive_int(name: str, value, minimum: int = 1, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be an integer <= {maximum}, got {value!r}")
    return int(value)


def cli_scan_sizes(steps: int, width: int, height: int) -> None:
    """The CLI's --steps, --width and --height against their limits (ValueError naming them)."""
    if steps <= 0:
        raise ValueError(f"--steps must be > 0, got {steps}")
    if steps > MAX_STEPS:
        raise ValueError(f"--steps must be <= {MAX_STEPS} (0.0036 degrees a step), got {steps}")
    if width < 16 or height < 16:
        raise ValueError(f"--width and --height must be >= 16, got {width}x{height}")
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE:
        raise ValueError(f"--width and --height must be <= {MAX_IMAGE_SIDE} pixels, "
                         f"got {width}x{height}")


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
