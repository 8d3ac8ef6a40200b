"""One place for the hardware package's Numba flags and numerical tolerances.

No ``fastmath``: the kernels compare depths against tolerances and test for NaN.
"""
from __future__ import annotations

#: Leaf kernels: compiled once and cached on disk.
NUMBA_FLAGS = dict(cache=True, fastmath=False, nogil=True)
# No kernel here uses ``parallel=True``: measured on the 2-core CI machine, the OpenMP fork/join
# of the per-frame compose kernel cost ~8 ms per call against 3.6 ms for the whole serial kernel
# at 1280x960 (and 0.2 ms at 320x240). ``nogil`` leaves room for threading whole frames instead.

#: Stripe samples are spaced at most this many pixels apart along the projected laser curve
#: (the splatted ridge then has no ripple above 1e-6 of its height).
SAMPLE_SPACING_PX = 0.2
#: A lit point hides behind the camera's z-buffer when deeper than the buffer by more than
#: ``DEPTH_TOL_MM + min(tan(view angle), DEPTH_TAN_MAX) * footprint * DEPTH_TOL_PX``.
DEPTH_TOL_MM = 0.05
DEPTH_TAN_MAX = 4.0
DEPTH_TOL_PX = 0.75
#: Relative tolerance of the in-plane laser-occlusion test (a point does not shadow itself).
LASER_TOL_REL = 1e-7
#: Angular bins of the laser-occlusion index.
LASER_BINS = 2048
#: The splat footprint extends this many σ each side of a sample.
SPLAT_SIGMAS = 4.0
#: Length (power of two) of the seeded sensor-noise table.
NOISE_TABLE = 1 << 22
