"""Settings of the front door: the Numba flags of its kernels (the preview rasteriser), defaults.

The same flags as the Ball-Pivoting core's kernels, kept here because each package owns its
configuration. No ``fastmath``: the rasteriser's inside tests compare barycentric weights with 0.
"""

#: ``cache=True`` so that a second process does not pay the compile time; ``nogil=True`` so that
#: a render can run beside other threads; ``error_model="numpy"``: a division by zero gives inf
#: instead of raising (degenerate triangles are skipped before any division).
NUMBA_OPTS = dict(cache=True, nogil=True, error_model="numpy")

#: Steps per turn of ``bpa demo``, ``bpa experiment`` and ``scan_to_mesh``: the laser lines are
#: 2π·40/400 ≈ 0.63 mm apart on the pencil holder's wall, less than the ball's diameter
#: 2·2.5·d(P') ≈ 1.85 mm, so the ball can pivot from one line to the next (at 100 steps they are
#: 2.5 mm apart and BPA makes almost nothing).
DEFAULT_STEPS = 400

#: Most steps per turn a scan takes: 0.0036° a step, finer than any turntable's microstepping
#: (Ciclop: 3,200 steps a turn); each step keeps a frame pair on disk and a slot in scan.json,
#: so a count such as 10^9 would fill the memory before the first frame.
MAX_STEPS = 100_000

#: Largest image side of the virtual rig, in pixels (an 8K camera); the renderer needs about
#: 100 bytes a pixel, so 8192 x 8192 is some 7 GB, and 100000 would ask for tens of GB.
MAX_IMAGE_SIDE = 8192
