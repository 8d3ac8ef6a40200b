"""One place for the package's tolerances, defaults and Numba flags.

No ``fastmath``: the kernels compare distances and test for zero-length normals, and
fast-math reassociation would make the output depend on the compiler's whims.
"""
from __future__ import annotations

import math

#: Flags for every kernel: cache compiled code on disk, release the GIL.
NUMBA_FLAGS = {"cache": True, "nogil": True}

#: Flags for the small helpers called once per edge (``_rejects``, ``_join``, ``_same_row``):
#: they allocate nothing, so they run without Numba's reference counting (``_nrt=False``),
#: which spares an increment and a decrement per array argument and call.
NUMBA_LEAF_FLAGS = {**NUMBA_FLAGS, "_nrt": False}

#: Averaging methods, the default first.
METHODS = ("match", "pairs", "grid")
DEFAULT_METHOD = "match"

#: ``method="match"``: default matching radius as a multiple of the region size s. The
#: diagonal of a cube of side s, i.e. the farthest apart two points sharing one region can be.
MATCH_RADIUS_FACTOR = math.sqrt(3.0)

#: ``method="pairs"``: default matching radius as a multiple of s (the issue's "within s").
PAIRS_RADIUS_FACTOR = 1.0

#: Candidate partners considered per point and per other cloud in ``method="match"``.
#: On the two-camera test (docs/averaging.md) 6 gives the same matching as 8 or 12, 4 nearly so.
MATCH_CANDIDATES = 6

#: A summed normal shorter than this is treated as zero (opposite normals cancelled).
NORMAL_EPS = 1e-12

#: Largest cell index magnitude for the grid (cells are packed into int64 keys).
MAX_CELL_INDEX = 2.0 ** 52
