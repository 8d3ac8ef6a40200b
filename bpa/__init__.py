"""bpa: Ball-Pivoting surface reconstruction (Bernardini et al. 1999) in Numba.

This package is the bottom floor of the project: it imports nothing from ``averaging``,
``triangulation`` or ``hardware``. The scan-to-mesh pipeline (:mod:`bpa.pipeline`) and the CLI
(:mod:`bpa.cli`) import those lazily.
"""
from __future__ import annotations

__version__ = "0.1.0"

from bpa._mesh import Mesh, ReconstructionStats  # noqa: E402
from bpa.reconstruct import reconstruct, estimate_normals  # noqa: E402

__all__ = ["Mesh", "ReconstructionStats", "reconstruct", "estimate_normals",
           "__version__"]
