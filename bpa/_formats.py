"""Point-cloud and mesh file formats, each read through the library that keeps it.

PLY through plyfile, PCD through pypcd4, LAS/LAZ through laspy, E57 through pye57, other
meshes through trimesh; text clouds with NumPy. Every reader returns a dict with the keys of
:class:`bpa.io.PointData` (``points``, ``normals``, ``colors``, ``properties``, ``faces``) and
raises ``ValueError`` naming the file (and the element, row or line) for a file it cannot read.
The public entry point is :func:`bpa.io.read_points`.
"""
from __future__ import annotations

import io
import os
import re
import warnings
from pathlib import Path

import numpy as np
import plyfile

#: Column names that ``columns=`` accepts; ``skip`` and ``_`` drop a column.
COLUMN_NAMES = ("x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha", "intensity", "skip", "_")
_COORDS, _NORMALS, _COLORS = ("x", "y", "z"), ("nx", "ny", "nz"), ("red", "green", "blue")

#: Header names of text clouds (lower case, a leading ``//`` or ``#`` removed) and what they mean.
_HEADER_ALIASES = {
    "x": "x", "y": "y", "z": "z",
    "nx": "nx", "ny": "ny", "nz": "nz", "normal_x": "nx", "normal_y": "ny", "normal_z": "nz",
    "normalx": "nx", "normaly": "ny", "normalz": "nz",
    "red": "red", "green": "green", "blue": "blue", "r": "red", "g": "green", "b": "blue",
    "alpha": "alpha", "a": "alpha", "intensity": "intensity", "i": "intensity",
}

#: What each text suffix holds when its file has no header and no ``columns=`` is given, by
#: column count (Open3D's conventions); any other count is ambiguous.
_SUFFIX_COLUMNS = {
    ".xyz": {3: _COORDS},
    ".xyzn": {6: _COORDS + _NORMALS},
    ".xyzrgb": {6: _COORDS + _COLORS},
    ".pts": {3: _COORDS, 4: _COORDS + ("intensity",), 6: _COORDS + _COLORS,
             7: _COORDS + ("intensity",) + _COLORS},
    ".csv": {3: _COORDS}, ".txt": {3: _COORDS}, ".asc": {3: _COORDS},
}
TEXT_SUFFIXES = tuple(_SUFFIX_COLUMNS)

_PLY_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}
_PLY_HEADER_LIMIT = 1 << 20
_FACE_LISTS = ("vertex_indices", "vertex_index")


def _name(path) -> str:
    return repr(str(path))


def _result(points, normals=None, colors=None, properties=None, faces=None) -> dict:
    return {"points": points, "normals": normals, "colors": colors, "properties": properties or {},
            "faces": faces}


def _float_columns(columns) -> np.ndarray:
    return np.ascontiguousarray(np.column_stack([np.asarray(c, dtype=np.float64) for c in columns]))


def colors_to_uint8(values, where: str, full_scale: float | None = None) -> np.ndarray:
    """``(n, 3)`` colour values as uint8 0..255.

    uint8 values are taken as they are. Otherwise ``full_scale`` is the value that means full
    intensity; when None it is 1 if no value exceeds 1 (floats in 0..1, Open3D's convention),
    255 if none exceeds 255, and 65535 for 16-bit integers above 255 (LAS). Values are scaled
    and rounded to the nearest integer; negative, non-finite or larger values raise
    ``ValueError`` naming ``where``.
    """
    values = np.asarray(values)
    if values.dtype == np.uint8:
        return np.array(values, dtype=np.uint8)
    if values.dtype.kind not in "iuf":
        raise ValueError(f"{where}: colours have dtype {values.dtype}, not a number")
    v = values.astype(np.float64)
    if v.size and not np.isfinite(v).all():
        raise ValueError(f"{where}: colours hold NaN or infinite values")
    top = float(v.max()) if v.size else 0.0
    if v.size and float(v.min()) < 0:
        raise ValueError(f"{where}: colours hold negative values ({float(v.min())})")
    if full_scale is None:
        if top <= 1.0 and values.dtype.kind == "f":
            full_scale = 1.0
        elif top <= 255:
            full_scale = 255.0
        elif top <= 65535 and values.dtype.kind in "iu":
            full_scale = 65535.0
        else:
            raise ValueError(f"{where}: colour values reach {top}; expected 0..1 floats, 0..255 or "
                             "16-bit integers")
    if top > full_scale:
        raise ValueError(f"{where}: colour values reach {top}, above the full scale {full_scale:g}")
    return np.rint(v * (255.0 / full_scale)).astype(np.uint8)


# --- PLY ---------------------------------------------------------------------------------------

def _ply_header(fh, path) -> tuple[str, list, int]:
    """(format, [(element, count, [(kind, size, name)])], header bytes) of a PLY file, checked.

    Only what bounds the body is read here: the element counts and the smallest size of a row,
    so that a header declaring more rows than the file can hold fails before anything is
    allocated. plyfile parses the header again, fully.
    """
    if fh.readline(64).strip() != b"ply":
        raise ValueError(f"{_name(path)} is not a PLY file (no 'ply' magic line)")
    fmt, elements = None, []
    while True:
        line = fh.readline(_PLY_HEADER_LIMIT)
        if not line:
            raise ValueError(f"{_name(path)}: PLY header has no end_header")
        if fh.tell() > _PLY_HEADER_LIMIT:
            raise ValueError(f"{_name(path)}: PLY header runs past 1 MiB without end_header")
        words = line.decode("ascii", "replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format" and len(words) > 1:
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise ValueError(f"{_name(path)}: PLY element {' '.join(words[1:2])!r} count "
                                 f"{' '.join(words[2:])} is not a whole number >= 0")
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            kind = "list" if words[1:2] == ["list"] else "scalar"
            type_word = words[2] if kind == "list" and len(words) > 2 else words[1] if len(words) > 1 else ""
            if type_word not in _PLY_SIZES:
                raise ValueError(f"{_name(path)}: PLY property type {type_word!r} of element "
                                 f"{elements[-1][0]!r} is none of {', '.join(_PLY_SIZES)}")
            elements[-1][2].append((kind, _PLY_SIZES[type_word], words[-1]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"{_name(path)}: unsupported PLY format {fmt!r}")
    return fmt, elements, fh.tell()


def _too_many_rows(path, element, count, held):
    return ValueError(f"{_name(path)}: PLY header declares {count} {element!r} rows, holds {held}")


def _check_ply_sizes(path, fmt, elements, body_bytes: int) -> None:
    """Every declared row fits in the body: a binary row takes at least its scalar sizes plus its
    list counts, an ASCII row at least two bytes ("0\\n"; the rows are counted exactly later)."""
    remaining = body_bytes
    for element, count, props in elements:
        if count and not props:
            raise ValueError(f"{_name(path)}: PLY element {element!r} declares {count} rows "
                             "but no properties")
        row = sum(size for _, size, _ in props) if fmt != "ascii" else 2
        if count * row > remaining:
            raise _too_many_rows(path, element, count, f"at most {remaining // max(row, 1)} "
                                 "(the file is too short)")
        remaining -= count * row


def _ascii_ply_rows(fh, path, header_bytes: int, elements) -> tuple[str, list]:
    """(header text, body rows) of an ASCII PLY, blank lines dropped; the body holds exactly
    the declared rows."""
    fh.seek(0)
    header = fh.read(header_bytes).decode("ascii", "replace")
    try:
        body = fh.read().decode("ascii")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{_name(path)}: ASCII PLY body holds a non-ASCII byte at offset "
                         f"{header_bytes + exc.start}") from exc
    rows = [ln for ln in body.splitlines() if ln.strip()]
    start = 0
    for element, count, _ in elements:
        if len(rows) - start < count:
            raise _too_many_rows(path, element, count, len(rows) - start)
        start += count
    if len(rows) > start:
        raise ValueError(f"{_name(path)}: PLY body holds {len(rows) - start} more rows than the "
                         f"header declares ({start})")
    return header, rows


def _ascii_scalar_rows(path, element: plyfile.PlyElement, rows) -> np.ndarray:
    """Rows of an element without list properties, parsed by NumPy (plyfile's row-by-row
    parsing is about 3 times slower), into the element's dtype; values must fit their type."""
    names = [p.name for p in element.properties]
    try:
        table = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments=None) if rows \
            else np.zeros((0, len(names)))
    except ValueError as exc:
        raise ValueError(f"{_name(path)}: PLY element {element.name!r}: {exc}") from exc
    if table.shape[1] != len(names):
        raise ValueError(f"{_name(path)}: PLY element {element.name!r} rows hold {table.shape[1]} "
                         f"values, the header declares {len(names)} properties")
    out = np.empty(len(rows), dtype=element.dtype())
    for k, name in enumerate(names):
        kind = out.dtype[name]
        col = table[:, k]
        if kind.kind in "iu":
            info = np.iinfo(kind)
            bad = np.flatnonzero((col != np.rint(col)) | (col < info.min) | (col > info.max))
            if len(bad):
                raise ValueError(f"{_name(path)}: PLY element {element.name!r} row {int(bad[0])} "
                                 f"property {name!r}: {rows[bad[0]].split()[k]!r} is not a {kind} value")
        out[name] = col
    return out


def _read_ascii_ply(fh, path, header_bytes: int, elements) -> plyfile.PlyData:
    """An ASCII PLY: plyfile parses the header and the elements with list properties, NumPy the
    elements of scalars only."""
    header, rows = _ascii_ply_rows(fh, path, header_bytes, elements)
    empty_header = re.sub(r"(?m)^(element\s+\S+\s+)\d+", r"\g<1>0", header)
    ply = _plyfile_read(path, io.StringIO(empty_header), {})
    start = 0
    for element, (_, count, props) in zip(ply.elements, elements):
        chunk = rows[start:start + count]
        if any(kind == "list" for kind, _, _ in props):
            lines = "".join(f"{ln}\n" for ln in element.header.split("\n")[1:])
            one = _plyfile_read(path, io.StringIO(f"ply\nformat ascii 1.0\nelement {element.name} {count}\n"
                                                  f"{lines}end_header\n" + "\n".join(chunk) + "\n"), {})
            element.data = one[element.name].data
        else:
            element.data = _ascii_scalar_rows(path, element, chunk)
        start += count
    return ply


def _plyfile_read(path, source, list_lengths: dict) -> plyfile.PlyData:
    """plyfile's reading, its errors as ValueError naming the file; with ``list_lengths`` (a
    guess of every list's length, for memory mapping) its element errors are raised as they are,
    for the caller to try again without the guess."""
    try:
        return plyfile.PlyData.read(source, known_list_len=list_lengths)
    except plyfile.PlyElementParseError as exc:
        if list_lengths:
            raise
        where = f"{_name(path)}: PLY element {exc.element.name!r}" if exc.element is not None \
            else f"{_name(path)}: PLY"
        if exc.message == "early end-of-file":
            raise _too_many_rows(path, exc.element.name, exc.element.count, exc.row) from exc
        row = f" row {exc.row}" if exc.row is not None else ""
        prop = f" property {exc.prop.name!r}" if exc.prop is not None else ""
        raise ValueError(f"{where}{row}{prop}: {exc.message}") from exc
    except plyfile.PlyHeaderParseError as exc:
        raise ValueError(f"{_name(path)}: PLY header line {exc.line}: {exc.message}") from exc
    except OverflowError as exc:   # a value (e.g. a list length) too large for its declared type
        raise ValueError(f"{_name(path)}: PLY: a value out of range for its declared type "
                         f"({exc})") from exc


def _read_binary_ply(path, fh, elements, body_end: int) -> plyfile.PlyData:
    """The file through plyfile, memory-mapped where every list of an element has one length
    (triangles, then quads), row by row otherwise; no byte may follow the last element."""
    lists = {element: [name for kind, _, name in props if kind == "list"] for element, _, props in elements}
    lists = {element: names for element, names in lists.items() if names}
    for length in (3, 4, None) if lists else (None,):
        fh.seek(0)
        known = {} if length is None else {e: dict.fromkeys(names, length) for e, names in lists.items()}
        try:
            data = _plyfile_read(path, fh, known)
            break
        except plyfile.PlyElementParseError:  # lists of other lengths (or a short file): the next try
            continue
    end = fh.tell()
    if end != body_end:
        raise ValueError(f"{_name(path)}: {body_end - end} bytes follow the last PLY element "
                         "(the header declares fewer rows than the file holds)")
    return data


def _fan_triangles(lists) -> np.ndarray:
    """``(t, 3)`` int64 triangles of polygons, each split as a fan about its first vertex
    (``a b c d`` -> ``a b c``, ``a c d``); polygons of fewer than 3 vertices give none.

    ``lists`` is an ``(m, k)`` integer array (every polygon of k vertices) or a length-m
    sequence of integer arrays.
    """
    if isinstance(lists, np.ndarray) and lists.dtype != object:
        poly = np.asarray(lists).reshape(len(lists), -1)
        k = poly.shape[1]
        if k == 3:
            return np.array(poly, dtype=np.int64)
        poly = poly.astype(np.int64)
        if k < 3:
            return np.zeros((0, 3), np.int64)
        j = np.arange(1, k - 1)
        tris = np.stack([np.repeat(poly[:, :1], k - 2, axis=1), poly[:, j], poly[:, j + 1]], axis=2)
        return tris.reshape(-1, 3)
    sizes = np.fromiter((len(p) for p in lists), dtype=np.int64, count=len(lists))
    if not len(sizes):
        return np.zeros((0, 3), np.int64)
    flat = np.concatenate([np.asarray(p, dtype=np.int64).ravel() for p in lists])
    starts = np.cumsum(sizes) - sizes
    per_face = np.maximum(sizes - 2, 0)
    first = np.repeat(starts, per_face)
    step = np.arange(per_face.sum()) - np.repeat(np.cumsum(per_face) - per_face, per_face) + 1
    return np.column_stack([flat[first], flat[first + step], flat[first + step + 1]])


def _native(values) -> np.ndarray:
    """A copy in native byte order (plyfile keeps the file's, and may hand out a memory map)."""
    values = np.asarray(values)
    return np.array(values, dtype=values.dtype.newbyteorder("="))


def _ply_faces(path, ply, n_points: int):
    if "face" not in ply:
        return None
    face = ply["face"]
    names = [p.name for p in face.properties if isinstance(p, plyfile.PlyListProperty)]
    name = next((nm for nm in _FACE_LISTS if nm in names), names[0] if len(names) == 1 else None)
    if name is None:
        raise ValueError(f"{_name(path)}: PLY face element has no vertex_indices list")
    faces = _fan_triangles(face.data[name])
    if len(faces) and (faces.min() < 0 or faces.max() >= n_points):
        bad = int(faces.min()) if faces.min() < 0 else int(faces.max())
        raise ValueError(f"{_name(path)}: PLY face index {bad} is not below the {n_points} vertices "
                         "(or is negative)")
    return faces


def read_ply(path) -> dict:
    """A PLY file (ASCII, binary little or big endian) through plyfile; see :func:`bpa.io.read_points`."""
    path = Path(path)
    with open(path, "rb") as fh:
        fmt, elements, header_bytes = _ply_header(fh, path)
        size = os.fstat(fh.fileno()).st_size
        _check_ply_sizes(path, fmt, elements, size - header_bytes)
        if fmt == "ascii":
            ply = _read_ascii_ply(fh, path, header_bytes, elements)
        else:
            ply = _read_binary_ply(path, fh, elements, size)
    if "vertex" not in ply:
        raise ValueError(f"{_name(path)}: PLY file has no vertex element")
    vertex = ply["vertex"].data
    names = [p.name for p in ply["vertex"].properties if not isinstance(p, plyfile.PlyListProperty)]
    for axis in _COORDS:
        if axis not in names:
            raise ValueError(f"{_name(path)}: PLY vertices have no {axis!r} property")
    points = _float_columns([vertex[a] for a in _COORDS])
    normals = _float_columns([vertex[a] for a in _NORMALS]) if set(_NORMALS) <= set(names) else None
    colors = None
    if set(_COLORS) <= set(names):
        colors = colors_to_uint8(np.column_stack([vertex[c] for c in _COLORS]), f"{_name(path)} vertex")
    taken = set(_COORDS) | (set(_NORMALS) if normals is not None else set()) \
        | (set(_COLORS) if colors is not None else set())
    properties = {nm: _native(vertex[nm]) for nm in names if nm not in taken}
    faces = _ply_faces(path, ply, len(points))
    return _result(points, normals, colors, properties, faces)


# --- text clouds -------------------------------------------------------------------------------

def parse_columns(columns) -> tuple[str, ...]:
    """``columns=`` as a tuple of names from :data:`COLUMN_NAMES`, checked.

    ``columns`` is a comma- (or space-) separated str or a sequence of str. x, y and z are
    required; nx, ny, nz and red, green, blue come all three or none; a name (other than
    ``skip``/``_``) appears once.
    """
    if isinstance(columns, str):
        names = tuple(w.strip().lower() for w in re.split(r"[,\s]+", columns.strip()) if w.strip())
    elif isinstance(columns, (list, tuple)) and all(isinstance(c, str) for c in columns):
        names = tuple(c.strip().lower() for c in columns)
    else:
        raise TypeError(f"columns must be a comma-separated str or a sequence of str, got {columns!r}")
    unknown = [c for c in names if c not in COLUMN_NAMES]
    if unknown:
        raise ValueError(f"columns: unknown name(s) {', '.join(map(repr, unknown))}; "
                         f"use {', '.join(COLUMN_NAMES)}")
    named = [c for c in names if c not in ("skip", "_")]
    twice = sorted({c for c in named if named.count(c) > 1})
    if twice:
        raise ValueError(f"columns: {', '.join(map(repr, twice))} named more than once in {columns!r}")
    _check_groups(named, f"columns {columns!r}")
    return names


def _check_groups(named, where: str) -> None:
    if not set(_COORDS) <= set(named):
        raise ValueError(f"{where}: x, y and z are all needed")
    for group, what in ((_NORMALS, "normals"), (_COLORS, "colours")):
        present = [c for c in group if c in named]
        if present and len(present) != 3:
            raise ValueError(f"{where}: {what} need all of {', '.join(group)}, got {', '.join(present)}")


def _first_lines(path, limit: int = 64):
    """(line number, stripped text) of the first non-blank, non-comment lines."""
    out = []
    with open(path, "r", encoding="utf-8-sig", errors="replace") as fh:
        for number, line in enumerate(fh, 1):
            text = line.strip()
            if text and not text.startswith("#"):
                out.append((number, text))
                if len(out) >= 2 or number > limit:
                    break
    return out


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def _split(text: str, delimiter):
    return [w.strip() for w in (text.split(delimiter) if delimiter else text.split())]


def _header_names(path, words) -> tuple[str, ...]:
    """The meaning of each header column: our names where known, the header's own otherwise."""
    names = []
    for word in words:
        key = word.strip().strip('"').lstrip("/#").strip().lower()
        if not key:
            raise ValueError(f"{_name(path)}: header column {len(names) + 1} has no name")
        names.append(_HEADER_ALIASES.get(key, re.sub(r"[^A-Za-z0-9_.-]", "_", word.strip().strip('"'))))
    named = [n for n in names if n not in ("skip", "_")]
    twice = sorted({n for n in named if named.count(n) > 1})
    if twice:
        raise ValueError(f"{_name(path)}: header names {', '.join(map(repr, twice))} more than once")
    _check_groups(named, f"{_name(path)} header")
    return tuple(names)


def _file_line_of_row(path, skip_lines: int, row: int) -> int | None:
    """The 1-based file line of data row ``row`` (0-based, as np.loadtxt counts)."""
    seen = -1
    with open(path, "r", encoding="utf-8-sig", errors="replace") as fh:
        for number, line in enumerate(fh, 1):
            text = line.split("#", 1)[0].strip()
            if number > skip_lines and text:
                seen += 1
                if seen == row:
                    return number
    return None


def _loadtxt(path, delimiter, skip_lines: int) -> np.ndarray:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            return np.loadtxt(path, delimiter=delimiter, comments="#", skiprows=skip_lines, ndmin=2,
                              dtype=np.float64, encoding="utf-8-sig")
    except ValueError as exc:
        found = re.search(r"at row (\d+)", str(exc))
        line = _file_line_of_row(path, skip_lines, int(found.group(1))) if found else None
        where = f"line {line}: " if line else ""
        raise ValueError(f"{_name(path)}: {where}{exc}") from exc


def _text_layout(path, suffix: str, columns):
    """(delimiter, lines to skip, names or None, declared count or None) of a text cloud."""
    first = _first_lines(path)
    if not first:
        raise ValueError(f"{_name(path)} holds no points")
    number, text = first[0]
    declared = None
    skip = 0
    if suffix == ".pts" and len(text.split()) == 1 and text.isdigit():
        declared, skip = int(text), number
        first = first[1:]
        if not first:
            return None, skip, None, declared
        number, text = first[0]
    delimiter = "," if "," in text else None
    words = _split(text, delimiter)
    names = None
    if not all(_is_number(w) for w in words):
        names = _header_names(path, words)
        skip = number
    if columns is not None:
        names = parse_columns(columns)
    return delimiter, skip, names, declared


def read_text(path, suffix: str, columns=None) -> dict:
    """A text cloud by its suffix, its header names or ``columns``; see :func:`bpa.io.read_points`."""
    path = Path(path)
    delimiter, skip, names, declared = _text_layout(path, suffix, columns)
    table = _loadtxt(path, delimiter, skip)
    if declared is not None and declared != len(table):
        raise ValueError(f"{_name(path)}: the first line declares {declared} points, the file holds "
                         f"{len(table)}")
    if table.size == 0:
        raise ValueError(f"{_name(path)} holds no points")
    width = table.shape[1]
    if names is None:
        names = _SUFFIX_COLUMNS.get(suffix, {}).get(width)
        if names is None:
            raise ValueError(
                f"{_name(path)}: {width} columns in a {suffix} file without a header are ambiguous "
                f"(a {suffix} file holds {_suffix_holds(suffix)}); name them with columns= "
                "(--columns), e.g. 'x,y,z,nx,ny,nz' or 'x,y,z,red,green,blue' or 'x,y,z,skip,...'")
    elif len(names) != width:
        raise ValueError(f"{_name(path)}: {len(names)} column names ({', '.join(names)}) for "
                         f"{width} columns")
    col = {name: table[:, k] for k, name in enumerate(names) if name not in ("skip", "_")}
    points = _float_columns([col[a] for a in _COORDS])
    normals = _float_columns([col[a] for a in _NORMALS]) if "nx" in col else None
    scale = 255.0 if suffix == ".pts" else None
    colors = None
    properties = {}
    if "red" in col:
        colors = colors_to_uint8(np.column_stack([col[c] for c in _COLORS]), _name(path), scale)
    if "alpha" in col:
        properties["alpha"] = colors_to_uint8(col["alpha"][:, None], _name(path), scale)[:, 0]
    for name, values in col.items():
        if name not in _COORDS + _NORMALS + _COLORS + ("alpha",):
            properties[name] = np.ascontiguousarray(values)
    return _result(points, normals, colors, properties)


def _suffix_holds(suffix: str) -> str:
    return " or ".join(" ".join(names) for names in _SUFFIX_COLUMNS[suffix].values())


# --- optional formats --------------------------------------------------------------------------

def _optional(module: str, suffix: str, extra: str | None):
    """The library that reads ``suffix``, or ImportError naming the extra (or package) to install."""
    try:
        return __import__(module)
    except ImportError as exc:
        how = f"pip install 'bpa-scan[{extra}]' (or pip install {module})" if extra else f"pip install {module}"
        raise ImportError(f"reading {suffix} files needs the {module} package: {how}") from exc


def _library_error(path, exc, what: str = "") -> ValueError:
    detail = " ".join(str(exc).split())[:300]
    what = f" is not a readable {what} file" if what else ""
    return ValueError(f"cannot read points from {_name(path)}{what}: {type(exc).__name__}: {detail}")


def read_pcd(path) -> dict:
    """A PCD file (ASCII, binary, binary_compressed) through pypcd4."""
    pypcd4 = _optional("pypcd4", ".pcd", "pcd")
    try:
        cloud = pypcd4.PointCloud.from_path(path)
        data = cloud.pc_data
    except (OSError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged file fails anywhere inside the reader
        raise _library_error(path, exc, "PCD") from exc
    fields = list(data.dtype.names or ())
    for axis in _COORDS:
        if axis not in fields:
            raise ValueError(f"{_name(path)}: PCD fields {fields} have no {axis!r}")
    pcd_normals = ("normal_x", "normal_y", "normal_z")
    points = _float_columns([data[a] for a in _COORDS])
    normals = _float_columns([data[a] for a in pcd_normals]) if set(pcd_normals) <= set(fields) else None
    colors, taken = None, set(_COORDS) | (set(pcd_normals) if normals is not None else set())
    packed = next((f for f in ("rgb", "rgba") if f in fields), None)
    if packed is not None and data[packed].dtype.itemsize == 4:
        colors = pypcd4.PointCloud.decode_rgb(np.ascontiguousarray(data[packed]))
        taken.add(packed)
    properties = {f: _native(data[f]) for f in fields
                  if f not in taken and f != "_" and data[f].ndim == 1}
    return _result(points, normals, colors, properties)


def read_las(path) -> dict:
    """A LAS or LAZ file through laspy (LAZ through its lazrs backend)."""
    laspy = _optional("laspy", Path(path).suffix.lower(), "las")
    try:
        las = laspy.read(path)
        points = _float_columns([las.x, las.y, las.z])
        dims = list(las.point_format.dimension_names)
        colors = None
        if set(_COLORS) <= set(dims):
            raw = np.column_stack([np.asarray(las[c]) for c in _COLORS])
            # LAS colours are 16-bit; files whose values all fit 8 bits were written 8-bit
            colors = colors_to_uint8(raw, _name(path), 255.0 if raw.size and raw.max() <= 255 else 65535.0)
        skip = {"X", "Y", "Z"} | (set(_COLORS) if colors is not None else set())
        properties = {d: _native(las[d]) for d in dims if d not in skip}
    except (OSError, MemoryError, ValueError):
        raise
    except Exception as exc:  # noqa: BLE001 - laspy's own errors (no LAZ backend, a bad header)
        if isinstance(exc, ImportError) or "backend" in str(exc).lower():
            raise ImportError(f"reading {_name(path)} needs a LAZ backend: pip install 'bpa-scan[las]' "
                              "(or pip install lazrs)") from exc
        raise _library_error(path, exc) from exc
    return _result(points, None, colors, properties)


def read_e57(path) -> dict:
    """Every scan of an E57 file through pye57, in the file's common frame (poses applied)."""
    pye57 = _optional("pye57", ".e57", "e57")
    parts = []
    try:
        e57 = pye57.E57(str(path))
        try:
            for k in range(e57.scan_count):
                parts.append(e57.read_scan(k, colors=True, intensity=True, ignore_missing_fields=True,
                                           transform=True))
        finally:
            e57.close()
    except (OSError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - libE57's own errors
        raise _library_error(path, exc) from exc
    keys = ("cartesianX", "cartesianY", "cartesianZ")
    if not parts or any(not set(keys) <= set(p) for p in parts):
        raise ValueError(f"{_name(path)}: E57 file has no scan with cartesian coordinates")
    points = _float_columns([np.concatenate([p[k] for p in parts]) for k in keys])
    colors, properties = None, {}
    color_keys = ("colorRed", "colorGreen", "colorBlue")
    if all(set(color_keys) <= set(p) for p in parts):
        colors = colors_to_uint8(np.column_stack([np.concatenate([p[k] for p in parts])
                                                  for k in color_keys]), _name(path))
    if all("intensity" in p for p in parts):
        properties["intensity"] = np.concatenate([p["intensity"] for p in parts])
    return _result(points, None, colors, properties)


# --- meshes through trimesh --------------------------------------------------------------------

def _shared_vertices(vertices: np.ndarray, faces: np.ndarray):
    """Exact duplicate vertices merged, in the order of first appearance, faces re-indexed;
    also the index of each kept vertex in ``vertices``."""
    if not len(vertices):
        return vertices, faces, np.zeros(0, np.int64)
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    keep = first[order]
    return np.ascontiguousarray(vertices[keep]), rank[inverse.ravel()][faces], keep


def _held_vertex_normals(parts) -> np.ndarray | None:
    """The vertex normals that the file gave each of trimesh's meshes, stacked as
    ``trimesh.util.concatenate`` stacks their vertices; None unless every part had them.

    trimesh keeps a file's normals (OBJ ``vn``, glTF ``NORMAL``) in a mesh's cache and would
    compute others from the faces on first access, so only normals already cached count. STL's
    normals are per face, not per vertex: trimesh does not cache them as vertex normals.
    """
    held = []
    for part in parts:
        cache = getattr(part, "_cache", None)
        if cache is None or "vertex_normals" not in cache or not len(part.vertices):
            return None
        held.append(np.asarray(part.vertex_normals, dtype=np.float64))
    return np.concatenate(held) if held else None


def _obj_listed_normals(path, n: int) -> np.ndarray | None:
    """The ``vn`` lines of an OBJ without faces, paired with its ``v`` lines in order when
    there are as many of each; None otherwise."""
    rows = []
    with open(path, "rb") as fh:
        for line in fh:
            if line.startswith(b"vn ") or line.startswith(b"vn\t"):
                rows.append(line.split()[1:4])
    if len(rows) != n or not n:
        return None
    try:
        normals = np.array(rows, dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{_name(path)}: a vn line holds no three numbers ({exc})") from None
    return normals if normals.shape == (n, 3) else None


def read_mesh(path) -> dict:
    """A mesh file through trimesh, as shared vertices (exact duplicates merged) and triangles;
    a file with vertices and no faces reads as points.

    Normals: the vertex normals the file holds (OBJ ``vn`` matched to the vertices through the
    faces, glTF ``NORMAL``); where it gives one vertex several (a hard edge), the first. An
    OBJ without faces pairs its ``vn`` with its ``v`` lines in order when there are as many.
    STL holds face normals, which are not vertex normals, and OFF none: no normals."""
    trimesh = _optional("trimesh", Path(path).suffix.lower(), None)
    try:
        loaded = trimesh.load(path, process=False)
        parts = list(loaded.geometry.values()) if isinstance(loaded, trimesh.Scene) else [loaded]
        normals = _held_vertex_normals(parts)
        if isinstance(loaded, trimesh.Scene):
            loaded = trimesh.util.concatenate(parts) if len(parts) > 1 else \
                parts[0] if parts else trimesh.Trimesh()
        vertices = np.asarray(loaded.vertices, dtype=np.float64)
        if vertices.ndim != 2 or (len(vertices) and vertices.shape[1] != 3):
            raise ValueError(f"{_name(path)}: vertices of shape {vertices.shape}, not (n, 3): "
                             f"the file is damaged")
        raw_faces = getattr(loaded, "faces", None)
        faces = np.zeros((0, 3), np.int64) if raw_faces is None else \
            np.asarray(raw_faces, dtype=np.int64).reshape(-1, 3)
        held = np.zeros((0, 0))
        if isinstance(loaded, trimesh.PointCloud):
            held = np.asarray(loaded.colors)
        elif getattr(getattr(loaded, "visual", None), "kind", None) == "vertex":
            held = np.asarray(loaded.visual.vertex_colors)
        colors = held[:, :3] if held.ndim == 2 and held.shape[1] >= 3 and len(held) == len(vertices) \
            and len(held) else None
    except (OSError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged file fails anywhere inside the loader
        raise _library_error(path, exc) from exc
    if normals is not None and normals.shape != vertices.shape:
        normals = None
    if normals is None and not len(faces) and Path(path).suffix.lower() == ".obj":
        normals = _obj_listed_normals(path, len(vertices))
    vertices, faces, keep = _shared_vertices(vertices, faces)
    if colors is not None:
        colors = colors_to_uint8(colors[keep], _name(path))
    if normals is not None:
        normals = np.ascontiguousarray(normals[keep])
        if not np.isfinite(normals).all():
            raise ValueError(f"{_name(path)}: vertex normals hold NaN or infinite values")
    return _result(vertices, normals, colors, {}, faces if len(faces) else None)
