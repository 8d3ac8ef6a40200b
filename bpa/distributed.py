"""Ball pivoting and grid averaging on Dask, for clouds that no single process needs to hold.

The cloud is cut into slabs ("tiles") along its longest axis at quantiles of a random sample, so
that every tile holds about the same number of points. Each tile travels to a worker with a halo
(default 4·max(radii), at least 2·max(radii): every point a pivot or a seed ball of an owned
point can touch) and is reconstructed there by :func:`bpa._tiles.reconstruct_tile`, which runs the
single-machine kernels and leaves the edges whose pivot crossed the cut frozen. Each cut is then
stitched on a worker by :func:`bpa._tiles.stitch` from a band of points around it (editable:
within 6·max(radii) of the cut; context: a further halo), the two tiles' faces touching the band
and their frozen edges. The result is one edge-manifold, consistently oriented mesh in the input's
own vertex order; see docs/distributed.md.
"""
from __future__ import annotations

import json
import math
import operator
import os
import re
import sys
import time
import uuid
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bpa import _kernels as K
from bpa._config import DEFAULT_RADIUS_FACTOR
from bpa._mesh import Mesh, ReconstructionStats
from bpa._validate import as_radii

__all__ = ["reconstruct", "reconstruct_to_folder", "read_tiles", "TiledMesh", "average_clouds"]

_CHUNK = 1_000_000          # rows per chunk when cutting an array source
_TILE = 2_000_000           # default points per tile (the most when tile=None)
#: Peak memory of one tile task per owned point, its inputs included: measured 336-399 B of
#: working memory above its 57 B/point pieces (bunny, 0.5 M and 1.5 M owned points,
#: VmHWM after /proc/self/clear_refs), plus the pieces' concatenated copy. The default tile
#: keeps it to _TILE_SHARE of the worker's memory limit; the rest is the interpreter, the pieces
#: waiting for other tiles (spilled beyond Dask's target) and Dask's pause margin.
_TILE_BYTES = 520
_TILE_SHARE = 0.25
_SAMPLE = 200_000           # points sampled for the cuts
_NN_QUERIES = 20_000        # sampled points whose exact nearest-neighbour distance gives d(P)
_BAND = 6.0                 # editable half-width of a seam, in units of max(radii)


class TiledMesh(NamedTuple):
    """A mesh written tile by tile (:func:`reconstruct_to_folder`): see :func:`read_tiles`.

    Attributes
    ----------
    path : Path
        The folder: ``faces_*.npy`` (int64 (m_i, 3), global vertex indices),
        ``radius_*.npy`` (float64 (m_i,)) and ``manifest.json``.
    n_points, n_faces : int
    manifest : dict
        The contents of ``manifest.json``.
    """

    path: Path
    n_points: int
    n_faces: int
    manifest: dict


# ---------------------------------------------------------------------------------------------
# sources: chunk specs that a worker can load by itself


def _ply_vertex_count(path):
    with open(path, "rb") as fh:
        head = fh.read(65536).decode("latin-1")
    m = re.search(r"element\s+vertex\s+(\d+)", head)
    if m is None or "end_header" not in head:
        raise ValueError(f"source: {str(path)!r} is not a PLY file with a vertex element")
    return int(m.group(1))


def _chunks_of(obj, name):
    """[(spec, rows)] for an array-like or folder; spec = (kind, ref, start, stop)."""
    if isinstance(obj, (str, os.PathLike)):
        folder = Path(obj)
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
                n = _ply_vertex_count(p)
                out.append((("ply", str(p), 0, n, 0), n))
        return out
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
        from bpa.io import read_points

        d = read_points(ref)
        arr = d.points if cols.start == 0 else d.normals
        if arr is None:
            raise ValueError(f"source: {ref!r} has no normals; pass normals=")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _load_chunk(pspec, nspec, pdata, ndata):
    pts = _load(pspec, pdata, slice(0, 3))
    if nspec is None:
        nrm = _load(pspec, pdata, slice(3, 6))
    else:
        nrm = _load(nspec, ndata, slice(0, 3))
    if not np.isfinite(pts).all():
        raise ValueError(f"source holds NaN or infinite coordinates (rows {pspec[2]}..{pspec[3]})")
    if nrm.shape != pts.shape or not np.isfinite(nrm).all() or \
            (np.einsum("ij,ij->i", nrm, nrm) == 0).any():
        raise ValueError(f"normals must be finite, non-zero and one per point (rows {pspec[2]}..)")
    return pts, nrm


# ---------------------------------------------------------------------------------------------
# tasks (run on workers)


def _hold(x):
    return x


def _sample_task(pspec, pdata, offset, m, seed):
    pts = _load(pspec, pdata, slice(0, 3))
    rng = np.random.default_rng([seed, offset])
    rows = np.sort(rng.choice(len(pts), size=min(m, len(pts)), replace=False))
    return pts[rows], offset + rows


def _nn_task(pspec, pdata, offset, q, qidx):
    from scipy.spatial import cKDTree

    pts = _load(pspec, pdata, slice(0, 3))
    k = min(2, len(pts))
    dist, idx = cKDTree(pts).query(q, k=[1, 2][:k])
    dist, idx = dist.reshape(len(q), k), idx.reshape(len(q), k)
    self_hit = (idx[:, 0] + offset) == qidx
    if k == 2:
        return np.where(self_hit, dist[:, 1], dist[:, 0])
    return np.where(self_hit, np.inf, dist[:, 0])


def _split_task(pspec, nspec, pdata, ndata, offset, cuts, axis, halo):
    """Cut one chunk into per-tile pieces (points, normals, global ids, owned)."""
    pts, nrm = _load_chunk(pspec, nspec, pdata, ndata)
    x = pts[:, axis]
    gid = offset + np.arange(len(pts), dtype=np.int64)
    home = np.searchsorted(cuts, x, side="right")
    lo = np.concatenate(([-np.inf], cuts)) - halo
    hi = np.concatenate((cuts, [np.inf])) + halo
    out = []
    for t in range(len(cuts) + 1):
        m = (x >= lo[t]) & (x < hi[t])
        out.append((pts[m], nrm[m], gid[m], home[m] == t))
    return out


def _band(pts, nrm, gid, faces, frozen, keep):
    """The owned points selected by ``keep`` and the faces / frozen edges among them (global)."""
    sel = gid[keep]
    inside = np.zeros(len(gid), bool)
    inside[keep] = True
    loc_ok = lambda e: inside[e].all(axis=1)  # noqa: E731
    return (pts[keep], nrm[keep], sel, gid[faces[loc_ok(faces)]], gid[frozen[loc_ok(frozen)]])


def _tile_task(t, cut_lo, cut_hi, axis, radii, reach, out, *pieces):
    from bpa._tiles import reconstruct_tile

    pts = np.concatenate([p[0] for p in pieces])
    nrm = np.concatenate([p[1] for p in pieces])
    gid = np.concatenate([p[2] for p in pieces])
    own = np.concatenate([p[3] for p in pieces])
    t0 = time.perf_counter()
    if own.any():
        r = reconstruct_tile(pts, nrm, own, radii)
        faces, frozen, frad, counters = r.faces, r.frozen, r.face_radius, r.counters
    else:
        faces, frozen = np.zeros((0, 3), np.int64), np.zeros((0, 2), np.int64)
        frad, counters = np.zeros(0), np.zeros(K.NCOUNTERS, np.int64)
    x = pts[:, axis]
    left = _band(pts, nrm, gid, faces, frozen, own & (x < cut_lo + reach)) if np.isfinite(cut_lo) else None
    right = _band(pts, nrm, gid, faces, frozen, own & (x >= cut_hi - reach)) if np.isfinite(cut_hi) else None
    gfaces = gid[faces]
    info = {"tile": t, "points": int(own.sum()), "halo_points": int((~own).sum()),
            "faces": len(faces), "frozen": len(frozen), "seconds": time.perf_counter() - t0,
            "counters": counters}
    if out is not None:
        np.save(Path(out) / f"faces_tile_{t:05d}.npy", gfaces)
        np.save(Path(out) / f"radius_tile_{t:05d}.npy", frad)
        gfaces, frad = None, None
    return {"faces": gfaces, "radius": frad, "left": left, "right": right, "info": info}


def _stitch_task(c, xc, axis, band, radii, out, a, b):
    from bpa._tiles import stitch

    t0 = time.perf_counter()
    pts = np.concatenate([a[0], b[0]])
    nrm = np.concatenate([a[1], b[1]])
    gid = np.concatenate([a[2], b[2]])
    order = np.argsort(gid, kind="stable")
    sg = gid[order]

    def loc(e):
        return order[np.searchsorted(sg, e)]

    faces = loc(np.concatenate([a[3], b[3]]).reshape(-1, 3))
    frozen = loc(np.concatenate([a[4], b[4]]).reshape(-1, 2))
    editable = np.abs(pts[:, axis] - xc) < band
    if editable.any():
        s = stitch(pts, nrm, faces, frozen, editable, radii)
        gfaces, frad, counters = gid[s.faces], s.face_radius, s.counters
    else:
        gfaces, frad, counters = np.zeros((0, 3), np.int64), np.zeros(0), np.zeros(K.NCOUNTERS, np.int64)
    info = {"seam": c, "points": len(pts), "editable": int(editable.sum()),
            "frozen": len(frozen), "faces": len(gfaces), "seconds": time.perf_counter() - t0,
            "counters": counters}
    if out is not None:
        np.save(Path(out) / f"faces_seam_{c:05d}.npy", gfaces)
        np.save(Path(out) / f"radius_seam_{c:05d}.npy", frad)
        gfaces, frad = None, None
    return {"faces": gfaces, "radius": frad, "info": info}


# ---------------------------------------------------------------------------------------------


def _client(client, workers):
    if client is not None:
        return client, None
    from distributed import Client, LocalCluster

    n = workers if workers is not None else (os.cpu_count() or 1)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    return Client(cluster), cluster


def _default_tile(workers, bytes_per_point):
    """Points per tile for ``tile=None``: ``_TILE``, or fewer where the smallest worker memory
    limit L asks for it: _TILE_SHARE · L / ``bytes_per_point`` (3 GiB: 1.5 M points)."""
    limits = [w.get("memory_limit") or 0 for w in workers]
    limits = [x for x in limits if x > 0]
    if not limits:
        return _TILE
    return int(max(10_000, min(_TILE, _TILE_SHARE * min(limits) / bytes_per_point)))


def _cuts(sample_x, ntiles, min_gap):
    """Cut positions at quantiles of the sample, dropping cuts closer than ``min_gap``."""
    qs = np.quantile(sample_x, np.arange(1, ntiles) / ntiles) if ntiles > 1 else np.zeros(0)
    lo, hi = sample_x.min(), sample_x.max()
    cuts = []
    for q in qs:
        if q - (cuts[-1] if cuts else lo) >= min_gap and hi - q >= min_gap:
            cuts.append(float(q))
    return np.asarray(cuts, dtype=np.float64)


def reconstruct(source, radii=None, *, normals=None, client=None, tile: int | None = None,
                halo: float | None = None, workers: int | None = None,
                radius_factor: float = DEFAULT_RADIUS_FACTOR, progress: bool = False,
                seed: int = 0) -> Mesh:
    """Ball-Pivoting on a Dask cluster, gathered into one :class:`~bpa.Mesh`.

    The same as :func:`reconstruct_to_folder` (see there for every parameter), but the faces
    come back to this process, with the input points as vertices, in input order.
    """
    return _reconstruct(source, radii, normals=normals, client=client, tile=tile, halo=halo,
                        gather=True, out=None, workers=workers, radius_factor=radius_factor,
                        progress=progress, seed=seed)


def reconstruct_to_folder(source, out, radii=None, *, normals=None, client=None,
                          tile: int | None = None, halo: float | None = None,
                          workers: int | None = None, radius_factor: float = DEFAULT_RADIUS_FACTOR,
                          progress: bool = False, seed: int = 0) -> TiledMesh:
    """Ball-Pivoting on a Dask cluster, written tile by tile by the workers (nothing gathered).

    For outputs too large for one process; :func:`read_tiles` reads the folder back.
    """
    return _reconstruct(source, radii, normals=normals, client=client, tile=tile, halo=halo,
                        gather=False, out=out, workers=workers, radius_factor=radius_factor,
                        progress=progress, seed=seed)


def _reconstruct(source, radii=None, *, normals=None, client=None, tile: int | None = None,
                 halo: float | None = None, gather: bool = True, out=None, workers: int | None = None,
                 radius_factor: float = DEFAULT_RADIUS_FACTOR, progress: bool = False, seed: int = 0):
    """Ball-Pivoting on a Dask cluster: tiles with halos on workers, then the seams stitched.

    Parameters
    ----------
    source : (n, 3) or (n, 6) array_like, numpy.memmap, zarr array, or str/Path of a folder
        The cloud; 6 columns carry the normals after the points. A folder holds ``.npy`` chunks
        ((n_i, 3) or (n_i, 6)) and/or ``.ply`` files, taken in sorted file-name order; vertex
        indices count through them in that order. Memmaps, zarr arrays and folders are read on
        the workers chunk by chunk: no process holds the whole cloud (unless ``gather``).
    radii : float or sequence of float, optional
        Positive, strictly increasing. ``None``: r = ``radius_factor`` · d(P), with d(P) the mean
        nearest-neighbour distance estimated from 20,000 randomly sampled points, whose exact
        nearest neighbours in the whole cloud are found chunk by chunk (standard error well
        under 1 %).
    normals : array_like, optional
        Oriented normals, one per point, in the same kinds as ``source`` (not a folder). Required
        unless ``source`` carries them (6 columns, or PLY files with normals).
    client : distributed.Client, optional
        The cluster to use. ``None`` starts a ``LocalCluster`` (``workers`` processes, one
        thread each) and closes it afterwards.
    tile : int, optional
        Target points per tile, and at least one tile per worker. ``None``: 2,000,000, or fewer
        so that a tile's peak (about 520 bytes per point, measured) stays within a quarter of
        the smallest worker ``memory_limit`` (3 GiB: 1.5 M points). Cuts closer than
        2·(6 + 4)·max(radii) are dropped, so thin clouds get fewer tiles.
    halo : float, optional
        Halo width around each tile, >= 2·max(radii) (default 4·max(radii)).
    gather : bool
        True (:func:`reconstruct`): return a :class:`~bpa.Mesh`. False
        (:func:`reconstruct_to_folder`): write the faces tile by tile to ``out``.
    out : str or Path, optional
        For :func:`reconstruct_to_folder`: an empty or new folder for ``faces_*.npy`` (global
        int64 vertex indices), ``radius_*.npy`` and ``manifest.json``; it must be reachable from
        every worker.
    workers : int, optional
        Worker processes of the LocalCluster started when ``client`` is None.
    radius_factor : float
        c in r = c·d(P) when ``radii`` is None.
    progress : bool
        Show Dask's progress bar (``distributed.progress``) while the tiles and seams run.
    seed : int
        Seed of the sample that places the cuts and estimates d(P).

    Returns
    -------
    Mesh or TiledMesh
        ``Mesh`` when ``gather`` (vertices: the input points in input order), else ``TiledMesh``.
        Guarantees as :func:`bpa.reconstruct`: every face has an empty ball of its radius
        (``face_radius``), agrees with its vertex normals; edge-manifold and consistently
        oriented across the seams; no face appears twice. The faces are those of the tiles in
        cut order, then the seams'; the result does not depend on which worker ran what, nor
        on workers failing and tasks being retried.

    Raises
    ------
    ValueError
        A malformed ``source``/``normals`` (shape, NaN, zero normals), radii not positive and
        increasing, ``halo`` < 2·max(radii), ``tile`` < 1000, ``gather=False`` without ``out``
        or with a non-empty ``out``.

    Examples
    --------
    >>> import bpa.distributed, bpa.samples
    >>> p, n = bpa.samples.sample_cloud("bunny", 200_000, seed=0)
    >>> mesh = bpa.distributed.reconstruct(p, normals=n, workers=2)  # doctest: +SKIP
    >>> tiles = bpa.distributed.reconstruct_to_folder(p, "tiles", normals=n)  # doctest: +SKIP
    """
    t_start = time.perf_counter()
    if tile is not None and (not isinstance(tile, (int, np.integer)) or tile < 1000):
        raise ValueError(f"tile must be an integer >= 1000 (points per tile), got {tile!r}")
    if not (np.isfinite(radius_factor) and radius_factor > 0):
        raise ValueError(f"radius_factor must be a positive number, got {radius_factor!r}")
    if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if radii is not None:
        radii = as_radii(radii)
    if not gather:
        if out is None:
            raise ValueError("out must be given: the folder to write the tiles to")
        out = Path(out)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ValueError(f"out {str(out)!r} must be a new or empty folder")
        out.mkdir(parents=True, exist_ok=True)
        out = out.resolve()
    elif out is not None:
        raise ValueError("out is only used with gather=False")
    pchunks = _chunks_of(source, "source")
    n = sum(r for _, r in pchunks)
    if n < 3:
        raise ValueError(f"source must hold at least 3 points, got {n}")
    if normals is None:
        if any(s[4] == 3 for s, _ in pchunks):
            raise ValueError("normals are required: pass normals= or a source with 6 columns "
                             "(or PLY chunks with normals); the distributed BPA does not estimate them")
        nchunks = [None] * len(pchunks)
    else:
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
    pspecs = [s for s, _ in pchunks]
    offsets = np.concatenate(([0], np.cumsum([r for _, r in pchunks]))).astype(np.int64)

    client, cluster = _client(client, workers)
    uid = uuid.uuid4().hex[:8]
    try:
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
        timings = {}
        t = time.perf_counter()
        m_each = [max(1, math.ceil(_SAMPLE * (offsets[i + 1] - offsets[i]) / n)) for i in range(len(pspecs))]
        samples = client.gather(client.map(_sample_task, pspecs, pdata, list(offsets[:-1]), m_each,
                                           [seed] * len(pspecs), pure=False))
        sp = np.concatenate([s[0] for s in samples])
        sid = np.concatenate([s[1] for s in samples])
        rule = "given"
        if radii is None:
            rng = np.random.default_rng(seed)
            pick = rng.choice(len(sp), size=min(_NN_QUERIES, len(sp)), replace=False)
            q, qid = client.scatter(sp[pick], broadcast=True, hash=False), client.scatter(sid[pick], broadcast=True, hash=False)
            parts = client.gather(client.map(_nn_task, pspecs, pdata, list(offsets[:-1]),
                                             [q] * len(pspecs), [qid] * len(pspecs), pure=False))
            d = float(np.mean(np.min(np.stack(parts), axis=0)))
            if not d > 0:
                raise ValueError("source: the sampled points all coincide with others (d(P) = 0); pass radii")
            radii = (radius_factor * d,)
            rule = (f"r = {radius_factor:g} * d(P), d(P) = {d:.6g} (mean nearest-neighbour distance "
                    f"of {len(pick)} sampled points)")
        rmax = radii[-1]
        if halo is None:
            halo = 4.0 * rmax
        if not (np.isfinite(halo) and halo >= 2.0 * rmax):
            raise ValueError(f"halo must be at least 2 * max(radii) = {2 * rmax:g}, got {halo!r}")
        band = _BAND * rmax
        reach = band + halo
        winfo = client.scheduler_info()["workers"]
        nw = max(1, len(winfo))
        if tile is None:
            tile = _default_tile(winfo.values(), _TILE_BYTES)
        ntiles = max(nw, math.ceil(n / tile))
        axis = int(np.argmax(np.ptp(sp, axis=0)))
        cuts = _cuts(sp[:, axis], ntiles, 2.0 * reach)
        timings["sample"] = time.perf_counter() - t

        t = time.perf_counter()
        splits = [client.submit(_split_task, pspecs[i], nchunks[i], pdata[i], ndata[i], int(offsets[i]),
                                cuts, axis, halo, key=f"bpa-split-{i}-{uid}") for i in range(len(pspecs))]
        lo = np.concatenate(([-np.inf], cuts))
        hi = np.concatenate((cuts, [np.inf]))
        tiles = []
        for ti in range(len(cuts) + 1):
            pieces = [client.submit(operator.getitem, s, ti, key=f"bpa-piece-{i}-{ti}-{uid}")
                      for i, s in enumerate(splits)]
            tiles.append(client.submit(_tile_task, ti, lo[ti], hi[ti], axis, radii, reach,
                                       None if gather else str(out), *pieces,
                                       key=f"bpa-tile-{ti}-{uid}", retries=2))
        seams = []
        for c, xc in enumerate(cuts):
            a = client.submit(operator.getitem, tiles[c], "right", key=f"bpa-band-r-{c}-{uid}")
            b = client.submit(operator.getitem, tiles[c + 1], "left", key=f"bpa-band-l-{c}-{uid}")
            seams.append(client.submit(_stitch_task, c, float(xc), axis, band, radii,
                                       None if gather else str(out), a, b,
                                       key=f"bpa-seam-{c}-{uid}", retries=2))
        del splits
        if progress and sys.stderr.isatty():
            from distributed import progress as dask_progress

            dask_progress(tiles + seams)
        results = client.gather(tiles + seams)
        timings["tiles_and_seams"] = time.perf_counter() - t
    finally:
        if cluster is not None:
            client.close()
            cluster.close()

    tile_res, seam_res = results[: len(cuts) + 1], results[len(cuts) + 1:]
    counters = np.sum([r["info"]["counters"] for r in results], axis=0)
    infos = [{k: v for k, v in r["info"].items() if k != "counters"} for r in results]
    timings["total"] = time.perf_counter() - t_start
    stats_kw = dict(radii=tuple(radii), radius_rule=rule, seeds=int(counters[K.C_SEEDS]),
                    pivots=int(counters[K.C_PIVOTS]), seed_candidates=int(counters[K.C_SEED_TRIED]),
                    reactivated=int(counters[K.C_REACTIVATED]),
                    rejections={"no_hit": int(counters[K.C_NO_HIT]), "normal": int(counters[K.C_NORMAL]),
                                "interior_vertex": int(counters[K.C_INTERIOR]),
                                "non_manifold": int(counters[K.C_NONMANIFOLD]),
                                "degenerate": int(counters[K.C_DEGENERATE])},
                    timings=timings, workers=len(cuts) + 1,
                    seam_pivots=int(sum(i.get("frozen", 0) for i in infos[: len(cuts) + 1])))
    if not gather:
        files = [f"faces_tile_{r['info']['tile']:05d}.npy" for r in tile_res] + \
                [f"faces_seam_{r['info']['seam']:05d}.npy" for r in seam_res]
        manifest = {"format": "bpa-tiles-1", "n_points": int(n), "n_faces": int(sum(i["faces"] for i in infos)),
                    "radii": [float(r) for r in radii], "axis": axis, "cuts": [float(c) for c in cuts],
                    "halo": float(halo), "band": float(band), "faces_files": files,
                    "radius_files": [f.replace("faces_", "radius_") for f in files],
                    "tasks": infos, "stats": ReconstructionStats(**stats_kw).as_dict()}
        (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
        return TiledMesh(out, int(n), manifest["n_faces"], manifest)

    faces = np.concatenate([r["faces"] for r in results]).astype(np.int64)
    face_radius = np.concatenate([r["radius"] for r in results]).astype(np.float64)
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e[:, 0] * np.int64(n) + e[:, 1], return_counts=True)
    stats = ReconstructionStats(boundary_edges=int((cnt == 1).sum()),
                                faces_per_radius=tuple(int((face_radius == r).sum()) for r in radii),
                                **stats_kw)
    vertices, vnormals = _gather_points(source, normals, pspecs, nchunks, pdata)
    return Mesh(vertices, faces, vnormals, stats, face_radius)


def _gather_points(source, normals, pspecs, nchunks, pdata):
    if isinstance(source, np.ndarray) and not isinstance(source, (str, os.PathLike)) and \
            source.shape[1] == 3:
        pts = source
    else:
        pts = np.concatenate([_load(s, np.asarray(source[s[2]:s[3]]) if s[0] == "mem" else None,
                                    slice(0, 3)) for s in pspecs])
    if normals is None:
        nrm = np.concatenate([_load(s, np.asarray(source[s[2]:s[3]]) if s[0] == "mem" else None,
                                    slice(3, 6)) for s in pspecs])
    else:
        nrm = np.asarray(normals, dtype=np.float64)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return pts, nrm


def read_tiles(path):
    """Read a folder written with ``gather=False``: faces (m, 3) int64 and face_radius (m,).

    Raises
    ------
    ValueError
        ``path`` holds no ``manifest.json`` of this format.
    """
    path = Path(path)
    mf = path / "manifest.json"
    if not mf.is_file():
        raise ValueError(f"path {str(path)!r} holds no manifest.json")
    manifest = json.loads(mf.read_text())
    if manifest.get("format") != "bpa-tiles-1":
        raise ValueError(f"path {str(path)!r}: unknown manifest format {manifest.get('format')!r}")
    faces = np.concatenate([np.load(path / f) for f in manifest["faces_files"]]).reshape(-1, 3)
    radius = np.concatenate([np.load(path / f) for f in manifest["radius_files"]])
    return faces.astype(np.int64), radius.astype(np.float64)


# ---------------------------------------------------------------------------------------------
# averaging
#
# average_clouds (grid, match, pairs) lives in bpa._distributed_averaging; it imports _client from
# here lazily, so this import comes last.

from bpa._distributed_averaging import average_clouds  # noqa: E402
