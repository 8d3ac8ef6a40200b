"""Reading and writing point clouds and meshes (PLY, XYZ text, OBJ, STL, OFF).

PLY is read and written here directly (ASCII and binary, any vertex properties), because
scanner clouds carry per-point properties (normals, per-camera provenance, per-source counts)
that generic mesh loaders drop. Other mesh formats go through trimesh.
"""
from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["PointData", "read_points", "write_points", "write_mesh", "check_output_path", "json_safe",
           "POINT_SUFFIXES", "MESH_SUFFIXES", "check_mesh_suffix"]

#: Suffixes that :func:`read_points` reads: PLY, XYZ-style text, and mesh files (vertices taken).
POINT_SUFFIXES = (".ply", ".xyz", ".txt", ".pts", ".csv", ".asc", ".obj", ".stl", ".off", ".glb")
_TEXT_SUFFIXES = (".xyz", ".txt", ".pts", ".csv", ".asc")

#: Suffixes that :func:`write_mesh` writes.
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb")

_PLY_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_NUMPY_TO_PLY = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
                 "u4": "uint", "f4": "float", "f8": "double", "i8": "int", "u8": "uint"}


@dataclass
class PointData:
    """A point cloud read from a file.

    Attributes
    ----------
    points : (n, 3) float64
    normals : (n, 3) float64 or None
        Present when the file had ``nx, ny, nz`` vertex properties.
    properties : dict of str -> (n,) ndarray
        Every other vertex property, by name, in the file's dtype.
    faces : (m, 3) int64 or None
        Faces when the file was a mesh (the points are then its vertices).
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    properties: dict = field(default_factory=dict)
    faces: np.ndarray | None = None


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


def _read_ply_header(fh, path: Path):
    """(format, elements) of the PLY header; ``fh`` is left at the first byte of the body."""
    if fh.readline().strip() != b"ply":
        raise ValueError(f"{str(path)!r} is not a PLY file (no 'ply' magic line)")
    fmt = None
    elements = []  # (name, count, [(prop, dtype) | (prop, 'list', count_t, item_t)])
    while True:
        line = fh.readline()
        if not line:
            raise ValueError(f"{str(path)!r}: PLY header has no end_header")
        words = line.decode("ascii", "replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise ValueError(f"{str(path)!r}: PLY element {' '.join(words[1:2])!r} count "
                                 f"{' '.join(words[2:])} is not a whole number >= 0")
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            if not elements:
                raise ValueError(f"{str(path)!r}: PLY property before any element")
            if words[1] == "list":
                elements[-1][2].append((words[4], "list", _PLY_TYPES[words[2]], _PLY_TYPES[words[3]]))
            else:
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
        elif words[0] == "end_header":
            break
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"{str(path)!r}: unsupported PLY format {fmt!r}")
    return fmt, elements


def _too_many_rows(path, name, count, held):
    return ValueError(f"{str(path)!r}: PLY header declares {count} {name!r} rows, holds {held}")


def _read_ply_ascii(fh, path: Path, elements) -> dict:
    """The body of an ASCII PLY by element. Blank lines are skipped; every declared row must be
    there (checked against the file's size before anything is allocated)."""
    remaining = os.fstat(fh.fileno()).st_size - fh.tell()
    for name, count, props in elements:
        # a row takes at least 2 bytes ("0\n"): a bound on the count before reading the body
        if count * 2 > remaining:
            raise _too_many_rows(path, name, count, "fewer (the file is too short)")
    lines = [ln for ln in fh.read().decode("ascii", "replace").split("\n") if ln.strip()]
    data = {}
    pos = 0
    for name, count, props in elements:
        rows = lines[pos:pos + count]
        if len(rows) < count:
            raise _too_many_rows(path, name, count, len(rows))
        pos += count
        if all(len(p) == 2 for p in props):
            arr = np.loadtxt(rows, ndmin=2) if count else np.zeros((0, len(props)))
            if arr.shape[1] != len(props):
                raise ValueError(f"{str(path)!r}: PLY {name!r} rows hold {arr.shape[1]} values, "
                                 f"the header declares {len(props)} properties")
            data[name] = {p[0]: arr[:, k].astype(p[1]) for k, p in enumerate(props)}
        else:
            data[name] = {"_rows": [np.array(ln.split(), dtype=np.float64) for ln in rows],
                          "_props": props}
    return data


def _read_ply_binary(fh, path: Path, endian: str, elements) -> dict:
    """The body of a binary PLY by element; counts are checked against the file's size."""
    data = {}
    for name, count, props in elements:
        remaining = os.fstat(fh.fileno()).st_size - fh.tell()
        if all(len(p) == 2 for p in props):
            dt = np.dtype([(p[0], endian + p[1]) for p in props])
            if dt.itemsize * count > remaining:
                raise _too_many_rows(path, name, count, remaining // max(dt.itemsize, 1))
            arr = np.frombuffer(fh.read(dt.itemsize * count), dtype=dt, count=count)
            data[name] = {p[0]: arr[p[0]].astype(p[1]) for p in props}
        elif name == "face" and len(props) == 1:
            _, _, count_t, item_t = props[0]
            ct = np.dtype(endian + count_t)
            it = np.dtype(endian + item_t)
            # Fast path: every face a triangle.
            rec = np.dtype([("n", ct), ("v", it, (3,))])
            if rec.itemsize * count > remaining:
                raise _too_many_rows(path, name, count, remaining // rec.itemsize)
            arr = np.frombuffer(fh.read(rec.itemsize * count), dtype=rec, count=count)
            if not np.all(arr["n"] == 3):
                raise ValueError(f"{str(path)!r}: only triangle faces are supported in binary PLY")
            data[name] = {"_tri": arr["v"].astype(np.int64)}
        else:
            raise ValueError(f"{str(path)!r}: unsupported PLY element {name!r} with list properties")
    return data


def _read_ply(path: Path) -> PointData:
    with open(path, "rb") as fh:
        fmt, elements = _read_ply_header(fh, path)
        if fmt == "ascii":
            data = _read_ply_ascii(fh, path, elements)
        else:
            data = _read_ply_binary(fh, path, ">" if fmt == "binary_big_endian" else "<", elements)
    if "vertex" not in data:
        raise ValueError(f"{str(path)!r}: PLY file has no vertex element")
    vert = data["vertex"]
    for axis in "xyz":
        if axis not in vert:
            raise ValueError(f"{str(path)!r}: PLY vertices have no {axis!r} property")
    points = np.column_stack([vert["x"], vert["y"], vert["z"]]).astype(np.float64)
    normals = None
    if all(k in vert for k in ("nx", "ny", "nz")):
        normals = np.column_stack([vert["nx"], vert["ny"], vert["nz"]]).astype(np.float64)
    props = {k: v for k, v in vert.items() if k not in ("x", "y", "z", "nx", "ny", "nz")}
    faces = None
    if "face" in data:
        f = data["face"]
        if "_tri" in f:
            faces = f["_tri"]
        elif "_rows" in f:
            rows = f["_rows"]
            tris = []
            for r in rows:
                n = int(r[0])
                idx = r[1:1 + n].astype(np.int64)
                for k in range(1, n - 1):  # fan-triangulate polygons
                    tris.append((idx[0], idx[k], idx[k + 1]))
            faces = np.array(tris, dtype=np.int64).reshape(-1, 3)
        if faces is not None and len(faces) and (faces.min() < 0 or faces.max() >= len(points)):
            bad = int(faces.min()) if faces.min() < 0 else int(faces.max())
            raise ValueError(f"{str(path)!r}: PLY face index {bad} is not below the {len(points)} vertices "
                             "(or is negative)")
    return PointData(points=points, normals=normals, properties=props, faces=faces)


def _read_mesh_file(trimesh, path: Path) -> PointData:
    """The vertices and faces of a mesh file through trimesh; its own failures become ValueError."""
    try:
        loaded = trimesh.load(path, process=False, force="mesh")
        return PointData(points=np.asarray(loaded.vertices, dtype=np.float64),
                         faces=np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3))
    except OSError:
        raise
    except Exception as exc:  # a damaged file fails anywhere inside the loader  # noqa: BLE001
        raise ValueError(f"cannot read points from {str(path)!r}: {type(exc).__name__}: {exc}") from exc


def read_points(path) -> PointData:
    """Read a point cloud: PLY (with or without normals), XYZ text, or any mesh trimesh reads.

    Parameters
    ----------
    path : str or Path
        ``.ply``; ``.xyz``/``.txt``/``.pts``/``.csv`` text with 3 (x y z) or 6 (x y z nx ny nz)
        columns; or a mesh file (``.obj``, ``.stl``, ``.off``, ``.glb``), whose vertices are taken.

    Returns
    -------
    PointData

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        The suffix is none of :data:`POINT_SUFFIXES`; the file cannot be parsed (a PLY header whose
        counts the body does not hold, a face index outside the vertices), or holds no points.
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
    try:
        if suffix == ".ply":
            out = _read_ply(path)
        elif suffix in _TEXT_SUFFIXES:
            delim = "," if suffix == ".csv" else None
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                arr = np.loadtxt(path, delimiter=delim, ndmin=2, comments="#")
            if arr.size == 0:
                raise ValueError(f"{str(path)!r} holds no points")
            if arr.shape[1] < 3:
                raise ValueError(f"{str(path)!r}: expected 3 or 6 columns, found {arr.shape[1]}")
            out = PointData(points=np.ascontiguousarray(arr[:, :3], dtype=np.float64),
                            normals=np.ascontiguousarray(arr[:, 3:6]) if arr.shape[1] >= 6 else None)
        else:
            import trimesh  # slow to import (0.7 s measured): only for mesh formats

            out = _read_mesh_file(trimesh, path)
    except (ValueError, KeyError, IndexError, UnicodeDecodeError, OSError) as exc:
        if isinstance(exc, ValueError) and str(path) in str(exc):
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
    if name in ("x", "y", "z", "nx", "ny", "nz"):
        raise ValueError(f"property name {name!r} clashes with the coordinates or normals")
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


def write_points(path, points, normals=None, properties=None, *, force: bool = False) -> Path:
    """Write a point cloud as binary little-endian PLY with optional normals and extra properties.

    Parameters
    ----------
    path : str or Path
        A symbolic link is written through: the file it points to is replaced, the link kept.
    points : (n, 3) float
    normals : (n, 3) float, optional
    properties : dict of str -> (n,) array, optional
        Extra vertex properties, written in their own dtype: integers of up to 32 bits and
        float32/float64 as they are, bool as uchar, float16 as float (exact), 64-bit integers as
        32-bit ones when every value fits.
    force : bool
        Overwrite an existing file. Without it an existing file raises ``FileExistsError``.

    Raises
    ------
    ValueError
        Wrong shapes, a property name that is not a PLY name (or clashes with x, y, z, nx, ny,
        nz), or 64-bit integers outside the 32-bit range.
    TypeError
        A property of any other dtype (strings, objects, complex, dates).
    """
    path = Path(path)
    points = _coords("points", points)
    n = len(points)
    cols = [("x", points[:, 0]), ("y", points[:, 1]), ("z", points[:, 2])]
    if normals is not None:
        normals = _coords("normals", normals, n)
        cols += [("nx", normals[:, 0]), ("ny", normals[:, 1]), ("nz", normals[:, 2])]
    for name, values in (properties or {}).items():
        cols.append((name, _ply_property(name, values, n)))
    path = check_output_path(path, force)
    dt = np.dtype([(name, "<" + np.asarray(v).dtype.str[1:]) for name, v in cols])
    rec = np.empty(n, dtype=dt)
    for name, v in cols:
        rec[name] = v
    header = ["ply", "format binary_little_endian 1.0", "comment written by bpa", f"element vertex {n}"]
    header += [f"property {_NUMPY_TO_PLY[dt[name].str[1:]]} {name}" for name, _ in cols]
    header.append("end_header")

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(rec.tobytes())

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


def write_mesh(path, vertices, faces, *, vertex_normals=None, force: bool = False) -> Path:
    """Write a triangle mesh; the format follows the suffix (``.ply``, ``.obj``, ``.stl``, ``.off``, ``.glb``).

    Vertices are written in the given order (no merging or reordering), so the faces still
    index the caller's points. A symbolic link is written through: the file it points to is
    replaced, the link kept.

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
    import trimesh  # slow to import (0.7 s measured): kept out of ``import bpa.io``

    path = check_output_path(path, force)
    mesh = trimesh.Trimesh(vertices, faces, vertex_normals=vertex_normals, process=False, validate=False)
    _replace_atomically(path, lambda tmp: mesh.export(tmp, file_type=suffix))
    return path
