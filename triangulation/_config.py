"""One place for the package's Numba flags and numerical tolerances.

No ``fastmath``: the kernels compare against thresholds, test for NaN and divide by
differences that may vanish, all of which fast-math reassociation breaks.
"""
from __future__ import annotations

#: Flags for leaf kernels (cached on disk so the first call of a session is cheap).
NUMBA_FLAGS = dict(cache=True, fastmath=False)

#: Rotation matrices must satisfy |R Rᵀ - I| < ROTATION_TOL and det R > 0.
ROTATION_TOL = 1e-6
#: Newton iterations of the lens-distortion inverse stop below this residual (normalised units).
UNDISTORT_TOL = 1e-15
#: At most this many Newton iterations per point.
UNDISTORT_MAX_ITER = 50
#: A ray is parallel to the laser plane when |n·d| is below this.
PARALLEL_TOL = 1e-12
