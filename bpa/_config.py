"""One place for the Numba flags and the geometric tolerances of the Ball-Pivoting core.

No ``fastmath``: the empty-ball predicate, the ordering of contacts along the pivot circle and
the NaN checks all depend on IEEE semantics.
"""

#: Flags for every jitted kernel of ``bpa``. ``cache=True`` so that a second process does not
#: pay the compile time; ``nogil=True`` so that kernels can run in threads side by side.
NUMBA_OPTS = dict(cache=True, nogil=True)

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
