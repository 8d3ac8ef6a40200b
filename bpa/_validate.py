"""Input validation shared by the public functions of ``bpa``: fail early, name the argument.

:func:`as_cloud` is the one converter from the objects users hold (arrays, Open3D and trimesh
clouds and meshes, pandas DataFrames, :class:`bpa.io.PointData`) to arrays; every public
function that takes points reaches it through :func:`as_points` or calls it directly.
"""
from __future__ import annotations

import numbers
from typing import NamedTuple

import numba as nb
import numpy as np

from bpa._config import NUMBA_OPTS
from bpa._grid import _ranges, side_by_side

#: Largest coordinate magnitude the public functions accept. The kernels multiply up to the
#: sixth power of lengths (circumcentres, ball centres, empty-ball tests): at 1e65 a cloud that
#: meshes at 1 gives a tenth of its faces, at 1e100 none, and its squared distances overflow near
#: 1e154. 1e50 keeps a margin of 1e10 below the first loss; a cloud this large is refused with a
#: ValueError naming the first row, rather than meshed wrongly.
MAX_COORDINATE = 1e50


class Cloud(NamedTuple):
    """A point cloud as arrays: what :func:`as_cloud` makes of the objects users hold.

    Attributes
    ----------
    points : (n, 3) float64
        C-contiguous; a view of the caller's array where no conversion was needed, else a copy.
    normals : (n, 3) float64 or None
        The normals the object carried, as carried (not re-normalised); None when it had none.
    colors : (n, 3) float64 or None
        RGB in [0, 1] (8-bit colours divided by 255, alpha dropped); None when it had none.
    """

    points: np.ndarray
    normals: np.ndarray | None
    colors: np.ndarray | None


def as_cloud(obj, *, name: str = "points") -> Cloud:
    """Points, normals and colours of any cloud a user holds, as float64 arrays.

    Accepted, recognised by duck typing and the module of their type (none of these libraries
    is imported here):

    * an ``(n, 3)`` array_like of real numbers (no normals, no colours);
    * an Open3D ``geometry.PointCloud`` (``points``, ``normals``, ``colors``), an Open3D
      ``geometry.TriangleMesh`` (``vertices``, ``vertex_normals``, ``vertex_colors``) and an
      Open3D tensor ``t.geometry.PointCloud`` (``positions``, ``normals``, ``colors``);
    * a trimesh ``PointCloud`` (``vertices``, ``colors``) and ``Trimesh`` (``vertices``,
      ``vertex_normals`` when the mesh has faces, vertex colours when its visual holds them);
    * a pandas ``DataFrame`` with columns ``x y z``, optionally ``nx ny nz`` and ``red green
      blue`` (or ``r g b``), matched case-insensitively;
    * any object with a ``points`` attribute (such as :class:`bpa.io.PointData`), whose
      ``normals`` and ``colors`` attributes are taken when present.

    Normals are dropped (None) where an object's are all zero or any row is zero, as Open3D and
    trimesh leave them for points without faces: the caller then estimates them.

    Parameters
    ----------
    obj : array_like or one of the objects above
        Not modified.
    name : str
        The argument's name, for the error messages.

    Returns
    -------
    Cloud
        ``(points, normals, colors)``. Content is not judged here (NaN, too few points): the
        function that uses the points checks what it needs.

    Raises
    ------
    TypeError
        ``obj`` is None or a string, or its points, normals or colours hold no real numbers
        (a dtype other than integer or float: strings, booleans, complex, objects).
    ValueError
        A shape other than (n, 3); normals or colours that do not match the points; a
        DataFrame without ``x y z`` columns or with only some of ``nx ny nz``; colours out of
        range (integers above 255, floats outside [0, 1]).

    Examples
    --------
    >>> import numpy as np, bpa
    >>> cloud = bpa.as_cloud([[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> cloud.points.dtype, cloud.points.shape, cloud.normals is None
    (dtype('float64'), (3, 3), True)
    """
    found = _carried(obj, name)
    if found is None:
        return Cloud(_coordinates(obj, name), None, None)
    points, normals, colors = found
    pts = _coordinates(points, name)
    return Cloud(pts, _carried_normals(normals, len(pts), name), _colors(colors, len(pts), name))


def _coordinates(points, name: str) -> np.ndarray:
    """``points`` as a C-contiguous float64 (n, 3) array: type and shape checked, not content."""
    if isinstance(points, (str, bytes)) or points is None:
        raise TypeError(f"{name} must be an (n, 3) array of numbers, got {type(points).__name__}")
    try:
        arr = np.asarray(points)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name} must be an (n, 3) array of numbers: {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _module_of(obj) -> str:
    return type(obj).__module__.split(".")[0]


def cloud_kind(obj) -> str:
    """Which reader of :func:`as_cloud` takes ``obj``: ``"open3d"``, ``"trimesh"``, ``"pandas"``,
    ``"attributes"`` (an object with a ``points`` attribute) or ``"array"`` (anything else,
    read as an array_like). Looks at the type only; converts nothing."""
    if isinstance(obj, tuple) and "points" in getattr(obj, "_fields", ()):
        return "attributes"     # a named tuple of arrays (bpa.Cloud itself), not an array_like
    if isinstance(obj, (np.ndarray, list, tuple, str, bytes)) or obj is None:
        return "array"
    module = _module_of(obj)
    if module == "open3d":
        return "open3d"
    if module == "trimesh" and hasattr(obj, "vertices"):
        return "trimesh"
    if module == "pandas" and hasattr(obj, "columns"):
        return "pandas"
    if hasattr(obj, "points") and not hasattr(obj, "__array__"):
        return "attributes"
    return "array"


def _carried(obj, name: str):
    """(points, normals or None, colours or None) of a recognised object, or None for an
    array_like (anything else)."""
    kind = cloud_kind(obj)
    if kind == "open3d":
        return _from_open3d(obj, name)
    if kind == "trimesh":
        return _from_trimesh(obj)
    if kind == "pandas":
        return _from_frame(obj, name)
    if kind == "attributes":
        return obj.points, getattr(obj, "normals", None), getattr(obj, "colors", None)
    return None


def _from_open3d(obj, name: str):
    if hasattr(obj, "point"):  # open3d.t.geometry.PointCloud: a map of tensors
        attrs = obj.point
        if "positions" not in attrs:
            raise ValueError(f"{name}: the Open3D tensor point cloud has no positions")

        def tensor(key):
            return attrs[key].numpy() if key in attrs else None
        return tensor("positions"), tensor("normals"), tensor("colors")
    if hasattr(obj, "vertices") and hasattr(obj, "has_vertex_normals"):  # TriangleMesh
        return (np.asarray(obj.vertices),
                np.asarray(obj.vertex_normals) if obj.has_vertex_normals() else None,
                np.asarray(obj.vertex_colors) if obj.has_vertex_colors() else None)
    if hasattr(obj, "points") and hasattr(obj, "has_normals"):  # geometry.PointCloud
        return (np.asarray(obj.points),
                np.asarray(obj.normals) if obj.has_normals() else None,
                np.asarray(obj.colors) if obj.has_colors() else None)
    raise TypeError(f"{name} must be an (n, 3) array or a point cloud, got an Open3D "
                    f"{type(obj).__name__}")


def _from_trimesh(obj):
    colors = None
    visual = getattr(obj, "visual", None)
    if getattr(visual, "kind", None) == "vertex":
        colors = visual.vertex_colors
    faces = getattr(obj, "faces", None)
    normals = obj.vertex_normals if faces is not None and len(faces) else None
    return obj.vertices, normals, colors


_FRAME_COLOURS = (("red", "green", "blue"), ("r", "g", "b"))


def _from_frame(frame, name: str):
    by_lower = {}
    for column in frame.columns:
        by_lower.setdefault(str(column).strip().lower(), column)

    def columns(names):
        present = [n in by_lower for n in names]
        if not any(present):
            return None
        if not all(present):
            missing = [n for n, p in zip(names, present) if not p]
            raise ValueError(f"{name}: the DataFrame has some of the columns {' '.join(names)} "
                             f"but not {' '.join(missing)}")
        return frame[[by_lower[n] for n in names]].to_numpy()

    points = columns(("x", "y", "z"))
    if points is None:
        raise ValueError(f"{name}: a DataFrame needs columns x y z (optionally nx ny nz, red "
                         f"green blue), got {[str(c) for c in frame.columns]}")
    colors = None
    for names in _FRAME_COLOURS:
        colors = columns(names)
        if colors is not None:
            break
    return points, columns(("nx", "ny", "nz")), colors


def _carried_normals(normals, n: int, name: str):
    """Carried normals as (n, 3) float64, or None when absent or with a zero-length row."""
    if normals is None:
        return None
    arr = np.asarray(normals)
    if arr.size == 0 and n:
        return None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name}: its normals must hold real numbers, got dtype {arr.dtype}")
    if arr.shape != (n, 3):
        raise ValueError(f"{name}: its normals must have shape ({n}, 3), got {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if (np.einsum("ij,ij->i", arr, arr) == 0.0).any():
        return None
    return arr


def _colors(colors, n: int, name: str):
    """Carried colours as (n, 3) float64 RGB in [0, 1], or None."""
    if colors is None:
        return None
    arr = np.asarray(colors)
    if arr.size == 0 and n:
        return None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name}: its colours must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] not in (3, 4):
        raise ValueError(f"{name}: its colours must have shape ({n}, 3) or ({n}, 4), got {arr.shape}")
    rgb = arr[:, :3]
    if arr.dtype.kind in "iu":
        if rgb.size and (rgb.min() < 0 or rgb.max() > 255):
            raise ValueError(f"{name}: its integer colours must lie in 0..255")
        return np.ascontiguousarray(rgb, dtype=np.float64) / 255.0
    rgb = np.ascontiguousarray(rgb, dtype=np.float64)
    if not (np.isfinite(rgb).all() and (rgb >= 0).all() and (rgb <= 1).all()):
        raise ValueError(f"{name}: its colours must lie in [0, 1] (or be 8-bit integers)")
    return rgb


def checked_cloud(points, name: str = "points", min_points: int = 3) -> Cloud:
    """:func:`as_cloud` of ``points`` with the points checked as :func:`as_points` does."""
    cloud = as_cloud(points, name=name)
    return cloud._replace(points=_checked_points(cloud.points, name, min_points))


def as_points(points, name: str = "points", min_points: int = 3) -> np.ndarray:
    """A C-contiguous float64 (n, 3) copy-or-view of ``points``, after checking it.

    ``points`` may be any object :func:`as_cloud` accepts (its normals and colours are not
    returned here: :func:`checked_cloud` returns them). Refused: strings, non-real dtypes
    (``TypeError``); a wrong shape, fewer than ``min_points`` rows, NaN, infinity and any
    coordinate of magnitude above :data:`MAX_COORDINATE` (``ValueError`` naming the first bad
    row)."""
    if isinstance(points, np.ndarray):  # the common case, without building a Cloud
        return _checked_points(_coordinates(points, name), name, min_points)
    return checked_cloud(points, name, min_points).points


def _checked_points(arr: np.ndarray, name: str, min_points: int) -> np.ndarray:
    """``arr`` ((n, 3) float64, C-contiguous) after the count, finiteness and size checks."""
    if arr.shape[0] < min_points:
        raise ValueError(f"{name} must hold at least {min_points} points, got {arr.shape[0]}")
    bad = _first_bad_row(arr, MAX_COORDINATE)
    if bad >= 0:
        row = arr[bad]
        if not np.isfinite(row).all():
            raise ValueError(f"{name} contain NaN or infinite coordinates (first at row {bad})")
        raise ValueError(f"{name} have a coordinate of magnitude {np.abs(row).max():.3g}, above "
                         f"{MAX_COORDINATE:.0e} (first at row {bad}): the kernels' products of "
                         f"lengths would overflow; rescale the cloud")
    return arr


@nb.njit(**NUMBA_OPTS)
def _first_bad_row(arr, limit):
    """The first row of (n, 3) ``arr`` with a NaN, an infinity or a magnitude above ``limit``,
    or -1 (one comparison a coordinate, false for NaN; no temporary arrays)."""
    for i in range(arr.shape[0]):
        if not (abs(arr[i, 0]) <= limit and abs(arr[i, 1]) <= limit and abs(arr[i, 2]) <= limit):
            return i
    return -1


def as_normals(normals, n: int, name: str = "normals", threads: int = 1) -> np.ndarray:
    """Unit-length float64 (n, 3) normals (a new array), after checking them (``threads``
    threads side by side on ranges of the rows, 100,000 rows a thread at least; the first bad
    row is named whatever their number)."""
    arr = np.asarray(normals)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) to match points, got {arr.shape}")
    out = np.empty((n, 3), dtype=np.float64)
    src = np.ascontiguousarray(arr, dtype=np.float64)
    ranges = _ranges(n, threads)
    found = side_by_side(lambda w: _unit_rows(src[ranges[w][0]:ranges[w][1]],
                                              out[ranges[w][0]:ranges[w][1]]), len(ranges))
    bad_kind, bad_row = 0, -1
    for (lo, _), (kind, row) in zip(ranges, found):
        if kind:   # the first range with a bad row holds the first bad row
            bad_kind, bad_row = kind, lo + row
            break
    if bad_kind == 1:
        raise ValueError(f"{name} contain NaN or infinite values (first at row {bad_row})")
    if bad_kind == 2:
        raise ValueError(f"{name} must be non-zero; row {bad_row} has zero length")
    return out


@nb.njit(**NUMBA_OPTS)
def _unit_rows(arr, out):
    """out = arr / |arr| row by row, in one pass and no temporaries (NumPy's version made three
    arrays the size of the input: 1.4 GB of fresh memory at 20 M points). Returns (0, -1), or
    (1, row) for the first non-finite row, or (2, row) for the first of length <= 1e-12. A row
    whose squared length overflows is divided by its largest component first (only then, so that
    every other row gives the same bits as before)."""
    for i in range(arr.shape[0]):
        x, y, z = arr[i, 0], arr[i, 1], arr[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            return 1, i
        length = np.sqrt(x * x + y * y + z * z)
        if length == np.inf:  # the squares overflowed (|n| above ~1.3e154): scale first
            big = max(abs(x), abs(y), abs(z))
            x, y, z = x / big, y / big, z / big
            length = np.sqrt(x * x + y * y + z * z)
        if length <= 1e-12:
            return 2, i
        out[i, 0] = x / length
        out[i, 1] = y / length
        out[i, 2] = z / length
    return 0, -1


def as_radii(radii, name: str = "radii") -> tuple:
    """A tuple of strictly increasing, positive, finite floats.

    Only real numbers are radii: ``True``, ``"0.1"`` and arrays of booleans, strings or complex
    numbers raise ``TypeError`` (NumPy would read them as 1.0 and 0.1)."""
    wrong = TypeError(f"{name} must be a positive number or a sequence of them, got {radii!r}")
    if isinstance(radii, (bool, np.bool_, str, bytes)):
        raise wrong
    if isinstance(radii, numbers.Real):
        radii = [radii]
    elif isinstance(radii, (list, tuple)) and any(isinstance(r, (bool, np.bool_, str, bytes))
                                                  for r in radii):
        raise wrong
    try:
        kind = np.asarray(radii).dtype.kind
    except (TypeError, ValueError):
        raise wrong from None
    if kind not in "iuf":
        raise wrong
    try:
        arr = np.asarray(radii, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise wrong from None
    if arr.size == 0:
        raise ValueError(f"{name} must hold at least one radius")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if (arr <= 0).any():
        raise ValueError(f"{name} must be > 0, got {arr.tolist()}")
    if (np.diff(arr) <= 0).any():
        raise ValueError(f"{name} must be strictly increasing (each pass uses a larger ball), got {arr.tolist()}")
    return tuple(float(r) for r in arr)


def as_sigma(sigma, n: int, name: str = "sigma") -> np.ndarray:
    """Per-point standard deviations: a C-contiguous float64 (n,) view or copy of ``sigma``,
    after checking that it holds ``n`` finite real numbers, each > 0."""
    if isinstance(sigma, (str, bytes)):
        raise TypeError(f"{name} must be an array of real numbers, got {type(sigma).__name__}")
    arr = np.asarray(sigma)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), one value per point, got {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        raise ValueError(f"{name} contains NaN or infinite values (first at index "
                         f"{int(np.argmin(finite))})")
    positive = arr > 0
    if not positive.all():
        first = int(np.argmin(positive))
        raise ValueError(f"{name} must be > 0 everywhere, got {arr[first]!r} at index {first}")
    return arr


def as_positive_number(value, name: str) -> float:
    """``value`` as a float after checking that it is a finite real number > 0 (not a bool)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a positive number, got {value!r}")
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value
