"""Numba flags of the front door's kernels (the preview rasteriser).

The same flags as the Ball-Pivoting core's kernels, kept here because each package owns its
configuration. No ``fastmath``: the rasteriser's inside tests compare barycentric weights with 0.
"""

#: ``cache=True`` so that a second process does not pay the compile time; ``nogil=True`` so that
#: a render can run beside other threads; ``error_model="numpy"``: a division by zero gives inf
#: instead of raising (degenerate triangles are skipped before any division).
NUMBA_OPTS = dict(cache=True, nogil=True, error_model="numpy")
