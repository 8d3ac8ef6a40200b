"""bpa: Ball-Pivoting surface reconstruction (Bernardini et al. 1999) in Numba.

This package is the bottom floor of the project: it imports nothing from ``averaging``,
``triangulation`` or ``hardware``. The front door, :mod:`bpa.app` (the ``bpa`` command, the
scan-to-mesh pipeline), stands on all of them; nothing of the core imports it.

Public names: :func:`reconstruct`, :func:`estimate_normals`, :func:`mean_spacing`, :class:`Mesh`,
:class:`ReconstructionStats`. They are imported on first use so that ``import bpa`` (and
``bpa --help``) do not pay for Numba and SciPy until a reconstruction is asked for.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "reconstruct": "bpa.pivoting",
    "estimate_normals": "bpa.normals",
    "mean_spacing": "bpa.spacing",
    "Mesh": "bpa._mesh",
    "ReconstructionStats": "bpa._mesh",
}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'bpa' has no attribute {name!r}")


def __dir__():
    return __all__
