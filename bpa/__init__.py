"""bpa: Ball-Pivoting surface reconstruction (Bernardini et al. 1999) in Numba.

This package is the bottom floor of the project, the Ball-Pivoting core: reconstruction in
memory, in slabs and on Dask (:mod:`bpa.distributed`), normal estimation (:mod:`bpa.normals`),
the point spacing d(P) (:mod:`bpa.spacing`, the project's one implementation of it), point and
mesh I/O and the JSON sanitiser (:mod:`bpa.io`), mesh audits (:mod:`bpa.audit`), colour arithmetic
(:mod:`bpa.colour`: sRGB and linear light, CIE Lab, CIEDE2000) and the bundled sample meshes
(:mod:`bpa.samples`). The core imports nothing of ours outside itself, at module
level or inside functions: ``averaging``, ``triangulation`` and ``hardware`` stand on it.

The front door (the ``bpa`` command, the scan-to-mesh pipeline, the paper's experiment,
previews and benchmarks) is the sub-package :mod:`bpa.app`, the only place that imports every
floor; ``python -m bpa`` runs its CLI. Nothing in the core imports :mod:`bpa.app`.

Public names: :func:`reconstruct`, :func:`estimate_normals`, :func:`mean_spacing`, :class:`Mesh`,
:class:`ReconstructionStats`, :func:`as_cloud` and :class:`Cloud` (points, normals and colours of
the clouds users hold: arrays, Open3D, trimesh, pandas), :func:`close_holes` (fill the boundary loops of a mesh, in
:mod:`bpa.holes`), :class:`HoleClosing` and :func:`auto_radii` (ball radii fitted to a
scan's resolution, in :mod:`bpa.radii`). They are loaded on first use (a module ``__getattr__``), so that
``import bpa`` (and with it ``bpa --help``) does not pay about a second for Numba and SciPy
until a reconstruction is asked for.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "as_cloud": "bpa._validate",
    "Cloud": "bpa._validate",
    "reconstruct": "bpa.pivoting",
    "estimate_normals": "bpa.normals",
    "mean_spacing": "bpa.spacing",
    "auto_radii": "bpa.radii",
    "Mesh": "bpa._mesh",
    "ReconstructionStats": "bpa._mesh",
    "close_holes": "bpa.holes",
    "HoleClosing": "bpa.holes",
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
