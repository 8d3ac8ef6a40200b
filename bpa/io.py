"""Reading and writing point clouds and meshes, through the libraries that keep each format.

PLY through plyfile, PCD through pypcd4, LAS/LAZ through laspy, E57 through pye57 (the last
three optional extras), other meshes through trimesh, text clouds by Open3D's suffix
conventions. :func:`read_points` keeps every per-point property a file carries (normals,
colours, per-camera provenance, per-source counts); the formats and their conventions are
listed in ``docs/io.md``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import plyfile

from bpa import _formats

__all__ = ["PointData", "read_points", "write_points", "write_mesh", "check_output_path", "json_safe",
           "POINT_SUFFIXES", "MESH_SUFFIXES", "check_mesh_suffix"]

#: Suffixes that :func:`read_points` reads: PLY, text clouds, PCD, LAS/LAZ, E57 and mesh files.
POINT_SUFFIXES = (".ply", ".xyz", ".xyzn", ".xyzrgb", ".pts", ".csv", ".txt", ".asc", ".pcd", ".las",
                  ".laz", ".e57", ".obj", ".stl", ".off", ".glb")

#: Suffixes that :func:`write_mesh` writes.
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb")

_PLY_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")
_RESERVED = ("x", "y", "z", "nx", "ny", "nz", "red", "green", "blue")


@dataclass
class PointData:
    """A point cloud (or a mesh's vertices and triangles) read from a file.

    Attributes
    ----------
    points : (n, 3) float64
    normals : (n, 3) float64 or None
        Present when the file had normals (``nx ny nz`` in PLY and text, ``normal_x ...`` in PCD).
    properties : dict of str -> (n,) ndarray
        Every other per-point value, by name, in the file's dtype (native byte order); an
        ``alpha`` beside the colours is kept here.
    faces : (m, 3) int64 or None
        Triangles when the file was a mesh (the points are then its vertices).
    colors : (n, 3) uint8 or None
        Per-point colours (``red green blue`` and their spellings in each format), 0..255.
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    properties: dict = field(default_factory=dict)
    faces: np.ndarray | None = None
    colors: np.ndarray | None = None


def json_safe(obj):
    """``obj`` made of JSON's own types, so that ``json.dumps(..., allow_nan=False)`` writes it.

    Dicts, lists and tuples are rebuilt recursively (tuples become lists); NumPy arrays become
    (nested) lists; NumPy scalars become Python ones; every non-finite float (an empty mesh's
    infinite distance, a NaN) becomes None; bools stay bools. Dict keys that JSON spells itself
    (str, int, float, bool, None) are kept, NumPy scalar keys become their Python value and any
    other key its ``str``. Everything else is returned unchanged.

    Parameters
    ----------
    obj : object

    Returns
    -------
    object
        A new structure; ``obj`` is not modified.

    Examples
    --------
    >>> import numpy as np
    >>> from bpa.io import json_safe
    >>> json_safe({"d": np.float64("inf"), 1: np.array([0.5, np.nan]), "ok": np.bool_(True)})
    {'d': None, 1: [0.5, None], 'ok': True}
    """
    if isinstance(obj, dict):
        return {_json_key(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    return obj


def _json_key(k):
    if isinstance(k, np.generic):
        k = k.item()
    if k is None or isinstance(k, (str, int, float, bool)):
        return k
    return str(k)


def check_output_path(path, force: bool = False) -> Path:
    """Refuse to overwrite an existing file unless ``force``; make sure the folder exists."""
    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"output {str(path)!r} exists; pass --force (force=True) to overwrite it")
    if path.exists() and path.is_dir():
        raise ValueError(f"output {str(path)!r} is a directory, not a file")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _read_by_suffix(path: Path, suffix: str, columns) -> dict:
    if columns is not None and suffix not in _formats.TEXT_SUFFIXES:
        raise ValueError(f"columns= names the columns of text clouds ({', '.join(_formats.TEXT_SUFFIXES)}); "
                         f"{str(path)!r} is a {suffix} file, whose fields are named in the file")
    if suffix == ".ply":
        return _formats.read_ply(path)
    if suffix in _formats.TEXT_SUFFIXES:
        return _formats.read_text(path, suffix, columns)
    if suffix == ".pcd":
        return _formats.read_pcd(path)
    if suffix in (".las", ".laz"):
        return _formats.read_las(path)
    if suffix == ".e57":
        return _formats.read_e57(path)
    return _formats.read_mesh(path)


def read_points(path, *, columns=None) -> PointData:
    """Read a point cloud, or the vertices and triangles of a mesh, by the file's suffix.

    ========================  ===================================================================
    suffix                    read through, and what it gives
    ========================  ===================================================================
    ``.ply``                  plyfile: ASCII or binary (either byte order), every vertex property;
                              normals from ``nx ny nz``, colours from ``red green blue``; faces of
                              any size, split into triangles as fans; other elements ignored
    ``.xyz`` ``.xyzn``        text, Open3D's conventions: ``x y z``; ``x y z nx ny nz``;
    ``.xyzrgb``               ``x y z r g b`` (colours 0..1, or 0..255 when a value exceeds 1)
    ``.pts``                  text: a first line with the count, then ``x y z [i] [r g b]`` (0..255)
    ``.csv`` ``.txt`` ``.asc``  text with a header of column names, or three columns ``x y z``
    ``.pcd``                  pypcd4 (extra ``pcd``): ``x y z``, ``normal_x ...``, packed ``rgb``
    ``.las`` ``.laz``         laspy (extra ``las``): scaled coordinates, colours, every dimension
    ``.e57``                  pye57 (extra ``e57``): every scan in the file's frame, colours, intensity
    ``.obj`` ``.stl``         trimesh: shared vertices (exact duplicates merged, in first-appearance
    ``.off`` ``.glb``         order) and triangles; a file without faces reads as points; the
                              vertex normals the file holds (OBJ ``vn`` through the faces, or in
                              order in a file without faces; glTF ``NORMAL``); STL's are face
                              normals, not vertex normals, and are not returned
    ========================  ===================================================================

    Text values are separated by commas or whitespace; ``#`` starts a comment. A text file whose
    columns its suffix does not fix (six columns in a ``.xyz``: normals or colours?) raises
    instead of guessing: name them with ``columns``.

    Parameters
    ----------
    path : str or Path
    columns : str or sequence of str, optional
        The meaning of each column of a text cloud, e.g. ``"x,y,z,red,green,blue"``, from
        ``x y z nx ny nz red green blue alpha intensity`` and ``skip`` (or ``_``) for a column
        to drop. It overrides a header line and the suffix's convention; other formats name
        their fields themselves and refuse it.

    Returns
    -------
    PointData
        ``points`` (n, 3) float64; ``normals`` (n, 3) float64 or None; ``colors`` (n, 3) uint8
        or None; ``properties`` every other per-point value by name; ``faces`` (m, 3) int64 or
        None.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ImportError
        The optional library of the format is not installed (the message names the extra).
    ValueError
        The suffix is none of :data:`POINT_SUFFIXES`; ``columns`` is wrong or given for a
        non-text file; the file cannot be parsed (a PLY whose counts the body does not hold,
        a face index outside the vertices, a bad text line: the message names the file and the
        element, row or line), is ambiguous, or holds no points.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from bpa.io import read_points
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "scan.txt"
    >>> _ = path.write_text("0 0 0 255 0 0\\n1 0 0 0 255 0\\n0 1 0 0 0 255\\n")
    >>> read_points(path, columns="x,y,z,red,green,blue").colors.tolist()
    [[255, 0, 0], [0, 255, 0], [0, 0, 255]]
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"input file {str(path)!r} does not exist")
    if path.is_dir():
        raise ValueError(f"input {str(path)!r} is a directory, not a point file")
    suffix = path.suffix.lower()
    if suffix not in POINT_SUFFIXES:
        raise ValueError(f"input {str(path)!r}: unsupported point file suffix {suffix or '(none)'!r}; "
                         f"use one of {', '.join(POINT_SUFFIXES)}")
    if columns is not None:
        _formats.parse_columns(columns)
    try:
        out = PointData(**_read_by_suffix(path, suffix, columns))
    except (ValueError, KeyError, IndexError, UnicodeDecodeError, OSError) as exc:
        if isinstance(exc, ValueError) and str(path) in str(exc) or isinstance(exc, FileNotFoundError):
            raise
        raise ValueError(f"cannot read points from {str(path)!r}: {exc}") from exc
    if out.points.shape[0] == 0:
        raise ValueError(f"{str(path)!r} holds no points")
    return out


def _write_target(path: Path) -> Path:
    """The file that writing ``path`` replaces: a symbolic link is written through, not replaced."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _replace_atomically(path: Path, write) -> None:
    """Call ``write(tmp)`` for a temporary file beside the target, then move it over the target."""
    target = _write_target(path)
    tmp = target.with_name(target.name + ".part")
    try:
        write(tmp)
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def _coords(name: str, values, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and len(arr) != n):
        want = "(n, 3)" if n is None else f"({n}, 3)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


def _ply_property(name, values, n: int) -> np.ndarray:
    """``values`` in a dtype that PLY spells exactly, or a clear error."""
    if not isinstance(name, str) or not name or not set(name) <= _PLY_NAME_CHARS:
        raise ValueError(f"property name {name!r} is not a PLY name (letters, digits, '_', '-', '.')")
    if name in _RESERVED:
        raise ValueError(f"property name {name!r} clashes with the coordinates, normals or colours "
                         "(pass normals= or colors=)")
    values = np.asarray(values)
    if values.shape != (n,):
        raise ValueError(f"property {name!r} has shape {values.shape}, expected ({n},)")
    kind, size = values.dtype.kind, values.dtype.itemsize
    if kind == "b":
        return values.astype(np.uint8)
    if kind == "f" and size == 2:
        return values.astype(np.float32)  # exact: PLY has no half floats
    if kind in "iu" and size == 8:  # PLY has no 64-bit integers: 32 bits when the values fit
        small = np.int32 if kind == "i" else np.uint32
        info = np.iinfo(small)
        if n and (values.min() < info.min or values.max() > info.max):
            raise ValueError(f"property {name!r} holds values outside the {info.dtype} range "
                             f"[{info.min}, {info.max}] and PLY has no 64-bit integer type: "
                             "convert it (e.g. to float64, exact up to 2**53) before writing")
        return values.astype(small)
    if kind in "iu" or (kind == "f" and size in (4, 8)):
        return values
    raise TypeError(f"property {name!r} has dtype {values.dtype}; PLY properties are integers "
                    "of up to 32 bits or floats (bool and float16 are widened)")


def _colors_arg(name: str, colors, n: int) -> np.ndarray:
    """``colors`` as (n, 3) uint8: integers 0..255 as they are, floats 0..1 scaled by 255 and rounded."""
    arr = np.asarray(colors)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
    if arr.dtype == np.uint8:
        return arr
    if arr.dtype.kind == "f":
        if n and (not np.isfinite(arr).all() or arr.min() < 0 or arr.max() > 1):
            raise ValueError(f"{name}: float colours must be finite and in 0..1")
        return np.rint(arr * 255.0).astype(np.uint8)
    if n and (arr.min() < 0 or arr.max() > 255):
        raise ValueError(f"{name}: integer colours must be in 0..255, got {arr.min()}..{arr.max()}")
    return arr.astype(np.uint8)


def write_points(path, points, normals=None, properties=None, *, colors=None, force: bool = False) -> Path:
    """Write a point cloud as binary little-endian PLY (through plyfile).

    Columns are ``x y z`` (double), then ``nx ny nz`` (double), ``red green blue`` (uchar) and the
    extra properties, each when given.

    Parameters
    ----------
    path : str or Path
        A symbolic link is written through: the file it points to is replaced, the link kept.
        The file is written beside the target and moved over it, so a failed write leaves the
        old file whole.
    points : (n, 3) float
    normals : (n, 3) float, optional
    properties : dict of str -> (n,) array, optional
        Extra vertex properties, written in their own dtype: integers of up to 32 bits and
        float32/float64 as they are, bool as uchar, float16 as float (exact), 64-bit integers as
        32-bit ones when every value fits.
    colors : (n, 3) array, optional
        Integers 0..255 (uint8 as they are), or floats 0..1 (scaled by 255 and rounded).
    force : bool
        Overwrite an existing file. Without it an existing file raises ``FileExistsError``.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        Wrong shapes, colours out of range, a property name that is not a PLY name (or clashes
        with x, y, z, nx, ny, nz, red, green, blue), or 64-bit integers outside the 32-bit range.
    TypeError
        A property of any other dtype (strings, objects, complex, dates).
    FileExistsError
        ``path`` exists and ``force`` is False. Everything is checked before anything is written.
    """
    path = Path(path)
    points = _coords("points", points)
    n = len(points)
    cols = [("x", points[:, 0]), ("y", points[:, 1]), ("z", points[:, 2])]
    if normals is not None:
        normals = _coords("normals", normals, n)
        cols += [("nx", normals[:, 0]), ("ny", normals[:, 1]), ("nz", normals[:, 2])]
    if colors is not None:
        colors = _colors_arg("colors", colors, n)
        cols += [("red", colors[:, 0]), ("green", colors[:, 1]), ("blue", colors[:, 2])]
    for name, values in (properties or {}).items():
        cols.append((name, _ply_property(name, values, n)))
    path = check_output_path(path, force)
    rec = np.empty(n, dtype=[(name, "<" + np.asarray(v).dtype.str[1:]) for name, v in cols])
    for name, v in cols:
        rec[name] = v
    ply = plyfile.PlyData([plyfile.PlyElement.describe(rec, "vertex")], text=False, byte_order="<",
                          comments=["written by bpa"])

    def write(tmp):
        with open(tmp, "wb") as fh:
            ply.write(fh)

    _replace_atomically(path, write)
    return path


def check_mesh_suffix(path) -> str:
    """The mesh format of ``path`` from its suffix (``'ply'``, ...), or ``ValueError`` naming
    :data:`MESH_SUFFIXES`."""
    suffix = Path(path).suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(f"output {str(path)!r}: unknown mesh format {suffix.lstrip('.') or '(none)'!r} "
                         f"(use {', '.join(MESH_SUFFIXES)})")
    return suffix.lstrip(".")


def write_mesh(path, vertices, faces, *, vertex_normals=None, vertex_colors=None,
               force: bool = False) -> Path:
    """Write a triangle mesh (through trimesh); the format follows the suffix (``.ply``, ``.obj``,
    ``.stl``, ``.off``, ``.glb``).

    Vertices are written in the given order (no merging or reordering), so the faces still
    index the caller's points. A symbolic link is written through: the file it points to is
    replaced, the link kept.

    Parameters
    ----------
    path : str or Path
    vertices : (n, 3) float
    faces : (m, 3) int
    vertex_normals : (n, 3) float, optional
    vertex_colors : (n, 3) array, optional
        Integers 0..255 or floats 0..1, as in :func:`write_points` (formats without vertex
        colours, such as STL, drop them).
    force : bool
        Overwrite an existing file.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        An unknown suffix, wrong shapes, or a face index outside ``0 .. len(vertices) - 1``;
        all checked before anything is written.
    FileExistsError
        ``path`` exists and ``force`` is False.
    """
    suffix = check_mesh_suffix(path)
    vertices = _coords("vertices", vertices)
    faces = np.asarray(faces)
    if faces.size == 0:
        faces = faces.reshape(0, 3)
    if faces.dtype.kind not in "iu" or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must be an (m, 3) integer array, got shape {faces.shape} "
                         f"and dtype {faces.dtype}")
    faces = faces.astype(np.int64, copy=False)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        bad = int(faces.min()) if faces.min() < 0 else int(faces.max())
        raise ValueError(f"faces hold vertex index {bad}, not in 0..{len(vertices) - 1}")
    if vertex_normals is not None:
        vertex_normals = _coords("vertex_normals", vertex_normals, len(vertices))
    if vertex_colors is not None:
        vertex_colors = _colors_arg("vertex_colors", vertex_colors, len(vertices))
    import trimesh  # slow to import (0.7 s measured): kept out of ``import bpa.io``

    path = check_output_path(path, force)
    mesh = trimesh.Trimesh(vertices, faces, vertex_normals=vertex_normals, vertex_colors=vertex_colors,
                           process=False, validate=False)
    if suffix == "obj" and vertex_colors is not None:
        text = _obj_colours_for_every_reader(mesh.export(file_type="obj"), vertex_colors)
        _replace_atomically(path, lambda tmp: Path(tmp).write_text(text))
    else:
        _replace_atomically(path, lambda tmp: mesh.export(tmp, file_type=suffix))
    return path


#: Added to ``code / 255`` in the colour columns of OBJ ``v`` lines: readers that truncate the
#: float times 255 to 8 bits (MeshLab) would otherwise read half of the codes one lower (the
#: float nearest to 20 / 255 times 255 is 19.9999...); readers that round are unaffected.
_OBJ_COLOUR_BIAS = 1e-6


def _obj_colours_for_every_reader(text: str, colors: np.ndarray) -> str:
    """trimesh's OBJ text with the colours of its ``v x y z r g b`` lines rewritten as
    ``code / 255 + 1e-6`` (1 for 255), so that truncating and rounding readers read the codes."""
    values = np.where(colors == 255, 1.0, colors / 255.0 + _OBJ_COLOUR_BIAS)
    lines = text.split("\n")
    rows = iter(values.tolist())
    for i, line in enumerate(lines):
        if line.startswith("v "):
            x, y, z = line.split()[1:4]
            r, g, b = next(rows)
            lines[i] = f"v {x} {y} {z} {r:.8f} {g:.8f} {b:.8f}"
    if next(rows, None) is not None:  # pragma: no cover - trimesh wrote fewer vertices
        raise RuntimeError("write_mesh: the OBJ text holds fewer vertices than the mesh (a bug)")
    return "\n".join(lines)
