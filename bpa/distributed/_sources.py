"""Sources: the cloud as chunk specs that a worker can load by itself.

A spec is ``(kind, ref, start, stop, width)``: rows ``start..stop`` of an in-memory array
(``"mem"``, shipped in the task graph), a whole-file memmap (``"memmap"``), a ``.npy`` file
(``"npy"``), a zarr array (``"zarr"``) or one PLY file (``"ply"``); ``width`` is 3 (points) or
6 (points, then normals). Files are read with ``os.pread`` rather than mapped (see
:func:`_read_rows`).
"""
from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bpa.io import read_points

_CHUNK = 1_000_000          # rows per chunk when cutting an array source


class Source(NamedTuple):
    """A checked source and its normals, as chunk specs (see the module docstring).

    Attributes
    ----------
    pspecs : list of tuple
        The points' chunks, in vertex order.
    nspecs : list of tuple or None
        One per points chunk, over the same rows: the normals' chunk, or None where the
        normals are the points chunk's columns 3:6 (or are to be estimated).
    normals : array_like or None
        The ``normals`` argument (as an array where it was re-cut at the source's rows).
    offsets : (chunks + 1,) int64
        The first vertex index of each chunk, then n.
    n : int
        Points in the cloud.
    estimate : bool
        Whether the normals are to be estimated.
    viewpoint : (3,) float64 or None
        The scanner's position, to turn estimated normals toward.
    """

    pspecs: list
    nspecs: list
    normals: object
    offsets: np.ndarray
    n: int
    estimate: bool
    viewpoint: np.ndarray | None


def _ply_vertex_count(path):
    """(vertices, whether they carry nx ny nz) from a PLY header."""
    with open(path, "rb") as fh:
        head = fh.read(65536).decode("latin-1")
    m = re.search(r"element\s+vertex\s+(\d+)", head)
    if m is None or "end_header" not in head:
        raise ValueError(f"source: {str(path)!r} is not a PLY file with a vertex element")
    vertex = head[m.end():].split("element", 1)[0].split("end_header", 1)[0]
    return int(m.group(1)), re.search(r"property\s+\w+\s+nx\b", vertex) is not None


def _folder_chunks(folder, name):
    """[(spec, rows)] for a folder of .npy/.ply chunks, in sorted file-name order."""
    if not folder.is_dir():
        raise ValueError(f"{name} must be an (n, 3) array, a memmap, a zarr array or a folder "
                         f"of .npy/.ply chunks; {str(folder)!r} is not a folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".npy", ".ply"))
    if not files:
        raise ValueError(f"{name}: folder {str(folder)!r} holds no .npy or .ply files")
    out = []
    for p in files:
        if p.suffix.lower() == ".npy":
            arr = np.load(p, mmap_mode="r")
            if arr.ndim != 2 or arr.shape[1] not in (3, 6):
                raise ValueError(f"{name}: {str(p)!r} has shape {arr.shape}, expected (n, 3) "
                                 "or (n, 6) (points, then normals)")
            for a in range(0, arr.shape[0], _CHUNK):
                b = min(a + _CHUNK, arr.shape[0])
                out.append((("npy", str(p), a, b, arr.shape[1]), b - a))
        else:
            n, has_normals = _ply_vertex_count(p)
            out.append((("ply", str(p), 0, n, 6 if has_normals else 3), n))
    return out


def _chunks_of(obj, name):
    """[(spec, rows)] for an array-like or folder; spec = (kind, ref, start, stop, width)."""
    if isinstance(obj, (str, os.PathLike)):
        return _folder_chunks(Path(obj), name)
    if type(obj).__module__.split(".")[0] == "zarr":
        shape = tuple(obj.shape)
        kind = "zarr"
    elif isinstance(obj, np.memmap) and getattr(obj, "filename", None) and obj.flags.c_contiguous \
            and os.path.isfile(obj.filename) \
            and obj.offset + obj.nbytes == os.path.getsize(obj.filename):
        # a whole-file memmap (a slice of one keeps its parent's offset: read as an array)
        shape = obj.shape
        kind = "memmap"
    else:
        obj = np.asarray(obj)
        shape = obj.shape
        kind = "mem"
    if len(shape) != 2 or shape[1] not in (3, 6):
        raise ValueError(f"{name} must be of shape (n, 3) (or (n, 6) with normals), got {shape}")
    if kind != "zarr" and np.asarray(obj[:0]).dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold numbers, got dtype {obj.dtype}")
    out = []
    for a in range(0, shape[0], _CHUNK):
        b = min(a + _CHUNK, shape[0])
        if kind == "memmap":
            ref = (obj.filename, obj.dtype.str, shape, obj.offset)
        else:
            ref = obj
        out.append(((kind, ref, a, b, shape[1]), b - a))
    return out


def _read_rows(fn, dtype, width, offset, a, b):
    """Rows a..b of a C-ordered (n, width) array stored at byte ``offset`` of file ``fn``.

    Read with ``os.pread`` into a fresh array rather than through a mapping: the pages of a
    memmap count in the reading process's RSS while mapped, and a worker's memory limit is
    enforced on RSS, so a mapping would be charged to the worker for every chunk it read.
    """
    dtype = np.dtype(dtype)
    arr = np.empty((b - a, width), dtype=dtype)
    buf = memoryview(arr.reshape(-1).view(np.uint8))
    pos = offset + a * width * dtype.itemsize
    with open(fn, "rb", buffering=0) as fh:
        done = 0
        while done < len(buf):
            got = os.preadv(fh.fileno(), [buf[done:]], pos + done)
            if got <= 0:
                raise ValueError(f"source: {fn!r} ends before row {b}")
            done += got
    return arr


def _npy_layout(path):
    """(dtype, shape, data offset) of a C-ordered .npy file, or None (Fortran order)."""
    with open(path, "rb") as fh:
        fmt = np.lib.format
        version = fmt.read_magic(fh)
        read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, fortran, dtype = read(fh)
        return None if fortran and len(shape) > 1 else (dtype, shape, fh.tell())


def _load(spec, data, cols):
    """Rows of one chunk, columns ``cols`` (slice), as C-contiguous float64."""
    kind, ref, a, b, width = spec
    if kind == "mem":
        arr = data[:, cols]
    elif kind == "memmap":
        fn, dt, shape, off = ref
        arr = _read_rows(fn, dt, shape[1], off, a, b)[:, cols]
    elif kind == "npy":
        layout = _npy_layout(ref)
        if layout is None:
            arr = np.load(ref, mmap_mode="r")[a:b, cols]
        else:
            arr = _read_rows(ref, layout[0], layout[1][1], layout[2], a, b)[:, cols]
    elif kind == "zarr":
        arr = np.asarray(ref[a:b])[:, cols]
    else:  # ply
        d = read_points(ref)
        arr = d.points if cols.start == 0 else d.normals
        if arr is None:
            raise ValueError(f"source: {ref!r} has no normals; pass normals=")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _load_points(pspec, pdata):
    """The points of one chunk, (rows, 3) float64, checked finite."""
    pts = _load(pspec, pdata, slice(0, 3))
    if not np.isfinite(pts).all():
        raise ValueError(f"source holds NaN or infinite coordinates (rows {pspec[2]}..{pspec[3]})")
    return pts


def _load_chunk(pspec, nspec, pdata, ndata):
    """The points and normals of one chunk, checked: two (rows, 3) float64 arrays."""
    pts = _load_points(pspec, pdata)
    if nspec is None:
        nrm = _load(pspec, pdata, slice(3, 6))
    else:
        nrm = _load(nspec, ndata, slice(0, 3))
    if nrm.shape != pts.shape or not np.isfinite(nrm).all() or \
            (np.einsum("ij,ij->i", nrm, nrm) == 0).any():
        raise ValueError(f"normals must be finite, non-zero and one per point (rows {pspec[2]}..)")
    return pts, nrm


def _as_viewpoint(viewpoints):
    """``viewpoints`` as one finite (3,) float64 point, or None."""
    if viewpoints is None:
        return None
    try:
        viewpoint = np.asarray(viewpoints, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"viewpoints must be one (3,) point, got {viewpoints!r}") from None
    if viewpoint.shape != (3,) or not np.isfinite(viewpoint).all():
        raise ValueError("viewpoints must be one finite (3,) point (the scanner's position) "
                         f"for the distributed reconstruction, got shape {viewpoint.shape}")
    return viewpoint


def _normals_chunks(normals, pchunks, n):
    """(normals, specs): the normals' chunk specs over the rows of the points' chunks."""
    if normals is None:
        return None, [None] * len(pchunks)
    if isinstance(normals, (str, os.PathLike)):
        raise ValueError("normals must be an array, memmap or zarr array, not a folder")
    nlist = _chunks_of(normals, "normals")
    if sum(r for _, r in nlist) != n or nlist[0][0][4] != 3:
        raise ValueError(f"normals must be of shape ({n}, 3)")
    nchunks = [s for s, _ in nlist]
    if len(nchunks) != len(pchunks) or any(a[0][2:4] != b[2:4] for a, b in zip(pchunks, nchunks)):
        # a folder source: re-cut the normals at the source's row ranges
        offs = np.cumsum([0] + [r for _, r in pchunks])
        arr = normals
        nchunks = [(nlist[0][0][0], nlist[0][0][1], int(offs[i]), int(offs[i + 1]), 3)
                   for i in range(len(pchunks))]
        if nlist[0][0][0] == "mem":
            arr = np.asarray(normals)
        normals = arr
    return normals, nchunks


def open_source(source, normals, viewpoints) -> Source:
    """Check ``source``, ``normals`` and ``viewpoints`` (see :func:`bpa.distributed.reconstruct`)
    and cut them into chunk specs; reads headers and shapes only."""
    pchunks = _chunks_of(source, "source")
    n = sum(r for _, r in pchunks)
    if n < 3:
        raise ValueError(f"source must hold at least 3 points, got {n}")
    estimate = normals is None and any(s[4] == 3 for s, _ in pchunks)
    if estimate and any(s[4] == 6 for s, _ in pchunks):
        raise ValueError("source: some chunks carry normals and some do not; give all of them "
                         "normals, or none (to estimate them)")
    viewpoint = _as_viewpoint(viewpoints)
    normals, nchunks = _normals_chunks(normals, pchunks, n)
    pspecs = [s for s, _ in pchunks]
    offsets = np.concatenate(([0], np.cumsum([r for _, r in pchunks]))).astype(np.int64)
    return Source(pspecs, nchunks, normals, offsets, n, estimate, viewpoint)


def _hold(x):
    return x


def ship(client, uid, src):
    """Put the in-memory chunks on the cluster: (pspecs, nspecs, pdata, ndata).

    ``pdata``/``ndata`` hold one future per ``"mem"`` chunk (None for the others), and the
    returned specs no longer carry the arrays themselves.
    """
    pspecs, nchunks = src.pspecs, src.nspecs
    # in-memory chunks travel inside the task graph rather than by scatter, so that the
    # scheduler can recompute them when the worker holding them dies
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sending large graph")
        pdata = [client.submit(_hold, np.array(s[1][s[2]:s[3]]), key=f"bpa-points-{i}-{uid}")
                 if s[0] == "mem" else None for i, s in enumerate(pspecs)]
        ndata = [client.submit(_hold, np.array(s[1][s[2]:s[3]]), key=f"bpa-normals-{i}-{uid}")
                 if s is not None and s[0] == "mem" else None for i, s in enumerate(nchunks)]
    pspecs = [(s[0], None, s[2], s[3], s[4]) if s[0] == "mem" else s for s in pspecs]
    nchunks = [(s[0], None, s[2], s[3], s[4]) if s is not None and s[0] == "mem" else s
               for s in nchunks]
    return pspecs, nchunks, pdata, ndata


def gather_points(source, normals, pspecs, points_only=False):
    """The whole cloud in this process: points (n, 3) float64 and unit normals (n, 3) float64
    (None with ``points_only``). ``pspecs`` as returned by :func:`ship`."""
    if isinstance(source, np.ndarray) and not isinstance(source, (str, os.PathLike)) and \
            source.shape[1] == 3:
        pts = source
    else:
        pts = np.concatenate([_load(s, np.asarray(source[s[2]:s[3]]) if s[0] == "mem" else None,
                                    slice(0, 3)) for s in pspecs])
    if points_only:
        return pts, None
    if normals is None:
        nrm = np.concatenate([_load(s, np.asarray(source[s[2]:s[3]]) if s[0] == "mem" else None,
                                    slice(3, 6)) for s in pspecs])
    else:
        nrm = np.asarray(normals, dtype=np.float64)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return pts, nrm


def gather_colors(pspecs):
    """The colours of a folder whose every chunk is a PLY file with ``red green blue``, as
    (n, 3) float64 in [0, 1] in vertex order; None for any other source."""
    if not pspecs or any(s[0] != "ply" for s in pspecs):
        return None
    parts = []
    for spec in pspecs:
        colors = read_points(spec[1]).colors
        if colors is None:
            return None
        parts.append(colors)
    return np.concatenate(parts).astype(np.float64) / 255.0
