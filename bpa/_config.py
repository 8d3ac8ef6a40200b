"""One place for the Numba flags and the geometric tolerances of the Ball-Pivoting core.

No ``fastmath``: the empty-ball predicate, the ordering of contacts along the pivot circle and
the NaN checks all depend on IEEE semantics.
"""

#: Flags for every jitted kernel of ``bpa``. ``cache=True`` so that a second process does not
#: pay the compile time; ``nogil=True`` so that kernels can run in threads side by side;
#: ``error_model="numpy"``: a float division by zero gives inf instead of raising, which spares
#: the hot loops a check per division (the kernels guard their divisors themselves).
NUMBA_OPTS = dict(cache=True, nogil=True, error_model="numpy")

#: Flags for the small helpers of the hot loops, which allocate nothing: without Numba's
#: reference counting (``_nrt=False``). Incrementing and decrementing the counts of every array
#: in a grid or front tuple on each call cost more than the pivot's arithmetic (measured: 1.1 s
#: against 0.3 s for 5.7 M neighbour-cell lookups on the 1 M point bunny).
NUMBA_LEAF_OPTS = dict(cache=True, nogil=True, error_model="numpy", _nrt=False)

#: A point lies strictly inside a ρ-ball when |q - c|² < ρ² · (1 - EMPTY_BALL_RTOL). Points on
#: the sphere (co-spherical lattices) do not count as inside, so that Delaunay ties stay valid.
EMPTY_BALL_RTOL = 1e-9

#: Two contacts along the pivot circle closer than this (radians) are a tie; ties are broken
#: deterministically (a contact that glues to the front first, then the lowest point index).
ANGLE_TIE = 1e-9

#: |cross|² below this fraction of (|u|·|v|)² is treated as collinear.
COLLINEAR_RTOL = 1e-14

#: The paper's best constant c in r = c·d (Koyuncu & Küllü, set (a), c = 2.5).
DEFAULT_RADIUS_FACTOR = 2.5

#: Seed candidates tried per grid cell before moving on (Bernardini et al.: one point per cell;
#: a few more avoid losing a cell to a single outlier at negligible cost).
SEED_TRIES_PER_CELL = 3

#: Seed pairs are taken among at most this many nearest neighbours of the candidate
#: (Bernardini et al. and later implementations: bounding it does not change the output).
SEED_MAX_NEIGHBOURS = 100

#: Neighbours used for PCA normal estimation when normals are not given.
NORMAL_NEIGHBOURS = 16
