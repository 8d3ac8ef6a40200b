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

__all__ = ["PointData", "read_points", "write_points", "write_mesh", "check_output_path", "json_safe"]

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


def _read_ply(path: Path) -> PointData:
    with open(path, "rb") as fh:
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
        endian = ">" if fmt == "binary_big_endian" else "<"
        data = {}
        if fmt == "ascii":
            rest = fh.read().decode("ascii", "replace").split("\n")
            pos = 0
            for name, count, props in elements:
                lines = [ln for ln in rest[pos:pos + count]]
                pos += count
                if all(len(p) == 2 for p in props):
                    arr = np.loadtxt(lines, ndmin=2) if count else np.zeros((0, len(props)))
                    data[name] = {p[0]: arr[:, k].astype(p[1]) for k, p in enumerate(props)}
                else:
                    rows = [np.array(ln.split(), dtype=np.float64) for ln in lines]
                    data[name] = {"_rows": rows, "_props": props}
        else:
            for name, count, props in elements:
                if all(len(p) == 2 for p in props):
                    dt = np.dtype([(p[0], endian + p[1]) for p in props])
                    arr = np.frombuffer(fh.read(dt.itemsize * count), dtype=dt, count=count)
                    data[name] = {p[0]: arr[p[0]].astype(p[1]) for p in props}
                elif name == "face" and len(props) == 1:
                    _, _, count_t, item_t = props[0]
                    buf = fh.read()
                    ct = np.dtype(endian + count_t)
                    it = np.dtype(endian + item_t)
                    # Fast path: every face a triangle.
                    rec = np.dtype([("n", ct), ("v", it, (3,))])
                    if len(buf) >= rec.itemsize * count:
                        arr = np.frombuffer(buf[:rec.itemsize * count], dtype=rec, count=count)
                        if np.all(arr["n"] == 3):
                            data[name] = {"_tri": arr["v"].astype(np.int64)}
                            continue
                    raise ValueError(f"{str(path)!r}: only triangle faces are supported in binary PLY")
                else:
                    raise ValueError(f"{str(path)!r}: unsupported PLY element {name!r} with list properties")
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
    return PointData(points=points, normals=normals, properties=props, faces=faces)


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
        The file cannot be parsed, or holds no points.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"input file {str(path)!r} does not exist")
    if path.is_dir():
        raise ValueError(f"input {str(path)!r} is a directory, not a point file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".ply":
            out = _read_ply(path)
        elif suffix in (".xyz", ".txt", ".pts", ".csv", ".asc"):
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

            loaded = trimesh.load(path, process=False, force="mesh")
            out = PointData(points=np.asarray(loaded.vertices, dtype=np.float64),
                            faces=np.asarray(loaded.faces, dtype=np.int64))
    except (ValueError, KeyError, IndexError, UnicodeDecodeError, OSError) as exc:
        if isinstance(exc, ValueError) and str(path) in str(exc):
            raise
        raise ValueError(f"cannot read points from {str(path)!r}: {exc}") from exc
    if out.points.shape[0] == 0:
        raise ValueError(f"{str(path)!r} holds no points")
    return out


def write_points(path, points, normals=None, properties=None, *, force: bool = False) -> Path:
    """Write a point cloud as binary little-endian PLY with optional normals and extra properties.

    Parameters
    ----------
    path : str or Path
    points : (n, 3) float
    normals : (n, 3) float, optional
    properties : dict of str -> (n,) array, optional
        Extra vertex properties (int or float), written in their own dtype.
    force : bool
        Overwrite an existing file. Without it an existing file raises ``FileExistsError``.
    """
    path = check_output_path(path, force)
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    cols = [("x", points[:, 0]), ("y", points[:, 1]), ("z", points[:, 2])]
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        cols += [("nx", normals[:, 0]), ("ny", normals[:, 1]), ("nz", normals[:, 2])]
    for name, values in (properties or {}).items():
        values = np.asarray(values)
        if values.shape != (n,):
            raise ValueError(f"property {name!r} has shape {values.shape}, expected ({n},)")
        if values.dtype.kind == "b":
            values = values.astype(np.uint8)
        elif values.dtype.kind in "iu" and values.dtype.itemsize == 8:
            values = values.astype(np.int32 if values.dtype.kind == "i" else np.uint32)
        cols.append((name, values))
    dt = np.dtype([(name, "<" + np.asarray(v).dtype.str[1:]) for name, v in cols])
    rec = np.empty(n, dtype=dt)
    for name, v in cols:
        rec[name] = v
    header = ["ply", "format binary_little_endian 1.0", "comment written by bpa", f"element vertex {n}"]
    header += [f"property {_NUMPY_TO_PLY[dt[name].str[1:]]} {name}" for name, _ in cols]
    header.append("end_header")
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(rec.tobytes())
    os.replace(tmp, path)
    return path


def write_mesh(path, vertices, faces, *, vertex_normals=None, force: bool = False) -> Path:
    """Write a triangle mesh; the format follows the suffix (``.ply``, ``.obj``, ``.stl``, ``.off``).

    Vertices are written in the given order (no merging or reordering), so the faces still
    index the caller's points.
    """
    import trimesh  # slow to import (0.7 s measured): kept out of ``import bpa.io``

    path = check_output_path(path, force)
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in ("ply", "obj", "stl", "off", "glb"):
        raise ValueError(f"output {str(path)!r}: unknown mesh format {suffix!r} (use .ply, .obj, .stl or .off)")
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64),
                           vertex_normals=vertex_normals, process=False, validate=False)
    tmp = path.with_name(path.name + ".part")
    mesh.export(tmp, file_type=suffix)
    os.replace(tmp, path)
    return path
