"""Ball pivoting and averaging on Dask, for clouds that no single process needs to hold.

The cloud is cut into slabs ("tiles") along its longest axis at quantiles of a random sample, so
that every tile holds about the same number of points. Each tile travels to a worker with a halo
(default 4·max(radii), at least 2·max(radii): every point a pivot or a seed ball of an owned
point can touch) and is reconstructed there by :func:`bpa._tiles.reconstruct_tile`, which runs the
single-machine kernels and leaves the edges whose pivot crossed the cut frozen. Each cut is then
stitched on a worker by :func:`bpa._tiles.stitch` from a band of points around it (editable:
within 6·max(radii) of the cut; context: a further halo), the two tiles' faces touching the band
and their frozen edges. The result is one edge-manifold, consistently oriented mesh in the input's
own vertex order; see docs/distributed.md.

A cloud without normals first goes through :func:`_normals_phase`: PCA normals per tile
(:func:`bpa._tiles.tile_normals`, with a halo checked to hold every owned point's neighbours),
oriented within each tile, then made to agree across tiles (:func:`bpa._tiles.join_components`).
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
from bpa._config import DEFAULT_RADIUS_FACTOR, NORMAL_NEIGHBOURS
from bpa._mesh import Mesh, ReconstructionStats
from bpa._tiles import BAND_FACTOR, HALO_FACTOR, quantile_cuts, stitch_task, tile_task
from bpa._validate import as_radii

__all__ = ["reconstruct", "reconstruct_to_folder", "read_tiles", "TiledMesh", "average_clouds", "get_client"]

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
#: First halo for estimating normals, in units of the largest k-th neighbour distance among the
#: sampled points; a tile whose owned points need more is redone with a wider one.
_NORMALS_HALO = 2.0
#: Peak memory of one normals task per owned point: measured 1,671-1,703 B (bunny, 0.5 M and
#: 1.5 M owned points, as for _TILE_BYTES); most of it is the MST of the neighbour graph
#: (scipy's sparse matrices, 15 edges per point, symmetrised).
_NORMALS_BYTES = 1700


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
    """(vertices, whether they carry nx ny nz) from a PLY header."""
    with open(path, "rb") as fh:
        head = fh.read(65536).decode("latin-1")
    m = re.search(r"element\s+vertex\s+(\d+)", head)
    if m is None or "end_header" not in head:
        raise ValueError(f"source: {str(path)!r} is not a PLY file with a vertex element")
    vertex = head[m.end():].split("element", 1)[0].split("end_header", 1)[0]
    return int(m.group(1)), re.search(r"property\s+\w+\s+nx\b", vertex) is not None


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
                n, has_normals = _ply_vertex_count(p)
                out.append((("ply", str(p), 0, n, 6 if has_normals else 3), n))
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
    if not np.isfinite(pts).all():
        raise ValueError(f"source holds NaN or infinite coordinates (rows {pspec[2]}..{pspec[3]})")
    rng = np.random.default_rng([seed, offset])
    rows = np.sort(rng.choice(len(pts), size=min(m, len(pts)), replace=False))
    return pts[rows], offset + rows


def _nn_task(pspec, pdata, offset, q, qidx, k):
    """(q, k) sorted distances from each query to its k nearest points of this chunk other
    than itself (inf where the chunk has fewer)."""
    from scipy.spatial import cKDTree

    pts = _load(pspec, pdata, slice(0, 3))
    kk = min(k + 1, len(pts))
    dist, idx = cKDTree(pts).query(q, k=kk)
    dist, idx = dist.reshape(len(q), kk), idx.reshape(len(q), kk)
    dist = np.sort(np.where(idx + offset == qidx[:, None], np.inf, dist), axis=1)[:, :k]
    return np.pad(dist, ((0, 0), (0, k - dist.shape[1])), constant_values=np.inf)


def _merge_nn(a, b):
    """The k smallest of two (q, k) sorted distance lists."""
    return np.sort(np.concatenate([a, b], axis=1), axis=1)[:, : a.shape[1]]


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


def _split_points_task(pspec, pdata, offset, axis, cuts, tiles, lo, hi):
    """The points of one chunk in the slab [lo[i], hi[i]) of each tile ``tiles[i]``:
    [(points, global ids, owned)]."""
    pts = _load(pspec, pdata, slice(0, 3))
    if not np.isfinite(pts).all():
        raise ValueError(f"source holds NaN or infinite coordinates (rows {pspec[2]}..{pspec[3]})")
    x = pts[:, axis]
    gid = offset + np.arange(len(pts), dtype=np.int64)
    home = np.searchsorted(cuts, x, side="right")
    out = []
    for t, a, b in zip(tiles, lo, hi):
        m = (x >= a) & (x < b)
        out.append((pts[m], gid[m], home[m] == t))
    return out


def _normals_task(t, n, k, axis, lo, hi, cut_lo, cut_hi, halo, viewpoint, *pieces):
    """PCA normals of one tile's owned points, oriented per component of the tile's graph.

    Returns {"summary": small dict for the driver, "data": (points, normals, ids, labels) of the
    owned points, "left"/"right": (ids, labels, normals) of the exact points within ``halo``
    of each cut, for the votes}; "data" is None when the halo was too narrow.
    """
    from bpa._tiles import tile_normals

    t0 = time.perf_counter()
    pts = np.concatenate([p[0] for p in pieces])
    gid = np.concatenate([p[1] for p in pieces])
    own = np.concatenate([p[2] for p in pieces])
    info = {"normals_tile": t, "halo": float(halo), "points": int(own.sum()),
            "halo_points": int((~own).sum())}
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, 3)))
    if not own.any():
        info["seconds"] = time.perf_counter() - t0
        return {"summary": {"ok": True, "grow": 0.0, "ncomp": 0, "count": np.zeros(0),
                            "sums": np.zeros((0, 3)), "info": info},
                "data": (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64),
                         np.zeros(0, np.int32)), "left": empty, "right": empty}
    r = tile_normals(pts, own, axis, lo, hi, k=k, viewpoint=viewpoint, whole=len(pts) == n)
    info["seconds"] = time.perf_counter() - t0
    if r.grow > 0:
        return {"summary": {"ok": False, "grow": r.grow, "info": info}, "data": None,
                "left": empty, "right": empty}
    lab = r.labels[own]
    count = np.bincount(lab, minlength=r.ncomp).astype(np.float64)
    sums = np.stack([np.bincount(lab, pts[own, a], r.ncomp) for a in range(3)], axis=1)
    x = pts[:, axis]

    def strip(m):
        m = m & r.exact
        return gid[m], r.labels[m], r.normals[m]

    info["components"] = r.ncomp
    return {"summary": {"ok": True, "grow": 0.0, "ncomp": r.ncomp, "count": count, "sums": sums,
                        "info": info},
            "data": (pts[own], r.normals[own], gid[own], lab),
            "left": strip(x < cut_lo + halo) if np.isfinite(cut_lo) else empty,
            "right": strip(x >= cut_hi - halo) if np.isfinite(cut_hi) else empty}


def _vote_task(a, b):
    """Over the exact points two neighbouring tiles share: for each pair of their components,
    (comp_a, comp_b, agree, disagree) counts of equal and opposite normals."""
    ga, la, na = a
    gb, lb, nb = b
    _, ia, ib = np.intersect1d(ga, gb, assume_unique=True, return_indices=True)
    same = np.einsum("ij,ij->i", na[ia], nb[ib]) > 0
    width = int(lb.max()) + 1 if len(lb) else 1
    pair, inv = np.unique(la[ia].astype(np.int64) * width + lb[ib], return_inverse=True)
    agree = np.bincount(inv, weights=same, minlength=len(pair)).astype(np.int64)
    total = np.bincount(inv, minlength=len(pair))
    return [(int(p // width), int(p % width), int(g), int(c - g))
            for p, g, c in zip(pair, agree, total)]


def _extreme_task(res, centroids):
    """Per component of a tile: its owned point farthest from the component group's centroid
    (ties: the lowest index), as (component, distance, index, normal · outward)."""
    pts, nrm, gid, lab = res["data"]
    cen = centroids[lab]
    ok = np.isfinite(cen[:, 0])
    pts, nrm, gid, lab, cen = pts[ok], nrm[ok], gid[ok], lab[ok], cen[ok]
    out_dir = pts - cen
    dist = np.linalg.norm(out_dir, axis=1)
    order = np.lexsort((gid, -dist, lab))
    first = order[np.flatnonzero(np.diff(np.concatenate(([-1], lab[order]))) != 0)]
    dots = np.einsum("ij,ij->i", nrm[first], out_dir[first])
    return lab[first], dist[first], gid[first], dots


def _oriented_piece(res, signs, axis, lo, hi, owned):
    """A tile's owned points within [lo, hi) with their final normals, as a BPA tile piece."""
    pts, nrm, gid, lab = res["data"]
    x = pts[:, axis]
    m = (x >= lo) & (x < hi)
    return pts[m], nrm[m] * signs[lab[m]][:, None], gid[m], np.full(int(m.sum()), owned)


def _piece_normals(piece):
    return piece[2], piece[1]


# ---------------------------------------------------------------------------------------------


def get_client(client=None, workers: int | None = None):
    """The Dask client to run on, and the LocalCluster made for it (None when one was given).

    With ``client=None`` a LocalCluster of ``workers`` processes (default: one per core), one
    thread each, is started; the caller closes both when done. Shared by every Dask entry point
    of the project (Ball-Pivoting here, averaging in ``averaging.distributed``).
    """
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


def _normals_phase(client, uid, pspecs, pdata, offsets, n, cuts, axis, halo0, k, viewpoint,
                   infos, max_rounds=40):
    """Estimate and orient the normals tile by tile (see docs/distributed.md, "Normals").

    Returns one future per tile (the ``_normals_task`` result with its final halo) and one
    array of signs per tile, indexed by the tile's component label.
    """
    from bpa._tiles import join_components

    ntiles = len(cuts) + 1
    cut_lo = np.concatenate(([-np.inf], cuts))
    cut_hi = np.concatenate((cuts, [np.inf]))
    halos = np.full(ntiles, float(halo0))
    res, summary = [None] * ntiles, [None] * ntiles
    pending = list(range(ntiles))
    rounds = 0
    while pending:
        if rounds == max_rounds:
            raise RuntimeError(f"normals: tiles {pending} still lack their points' neighbours "
                               f"after {rounds} wider halos")
        lo = [cut_lo[t] - halos[t] for t in pending]
        hi = [cut_hi[t] + halos[t] for t in pending]
        splits = [client.submit(_split_points_task, pspecs[i], pdata[i], int(offsets[i]), axis,
                                cuts, pending, lo, hi, key=f"bpa-nsplit-{i}-{rounds}-{uid}")
                  for i in range(len(pspecs))]
        for j, t in enumerate(pending):
            pieces = [client.submit(operator.getitem, sp, j, key=f"bpa-npiece-{i}-{t}-{rounds}-{uid}")
                      for i, sp in enumerate(splits)]
            res[t] = client.submit(_normals_task, t, n, k, axis, lo[j], hi[j], cut_lo[t], cut_hi[t],
                                   halos[t], viewpoint, *pieces, key=f"bpa-pca-{t}-{rounds}-{uid}",
                                   retries=2)
        del splits, pieces
        got = client.gather([client.submit(operator.getitem, res[t], "summary",
                                           key=f"bpa-pca-summary-{t}-{rounds}-{uid}")
                             for t in pending])
        retry = []
        for t, sm in zip(pending, got):
            sm["info"]["round"] = rounds
            if sm["ok"]:
                summary[t] = sm
                infos.append(sm["info"])
            else:
                # widen by what the farthest k-th neighbour needs (enough: with more points the
                # k-th neighbour can only come closer), or double when the tile had < k points
                halos[t] = halos[t] + sm["grow"] if np.isfinite(sm["grow"]) else 2.0 * halos[t]
                retry.append(t)
        pending = retry
        rounds += 1
    if viewpoint is not None:
        return res, [np.ones(1)] * ntiles, rounds
    votes = []
    for c in range(ntiles - 1):
        a = client.submit(operator.getitem, res[c], "right", key=f"bpa-strip-r-{c}-{uid}")
        b = client.submit(operator.getitem, res[c + 1], "left", key=f"bpa-strip-l-{c}-{uid}")
        votes.append(client.submit(_vote_task, a, b, key=f"bpa-vote-{c}-{uid}"))
    votes = [(c, ca, c + 1, cb, ag, dis) for c, v in enumerate(client.gather(votes))
             for ca, cb, ag, dis in v]
    offs, parity, group = join_components([sm["ncomp"] for sm in summary], votes)
    nodes = len(parity)
    # the single-machine rule per group of components: the point farthest from the group's
    # centroid gets the normal that points away from it
    count = np.concatenate([sm["count"] for sm in summary])
    sums = np.concatenate([sm["sums"] for sm in summary]).reshape(-1, 3)
    gcount = np.bincount(group, count, nodes)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.stack([np.bincount(group, sums[:, a], nodes) for a in range(3)], 1) / gcount[:, None]
    ext = client.gather([client.submit(_extreme_task, res[t], centroid[group[offs[t]:offs[t + 1]]],
                                       key=f"bpa-extreme-{t}-{uid}") for t in range(ntiles)])
    best = {}
    for t, (lab, dist, gid, dots) in enumerate(ext):
        for c, d, g, v in zip(lab, dist, gid, dots):
            node = offs[t] + c
            key = (-d, g)
            grp = group[node]
            if grp not in best or key < best[grp][0]:
                best[grp] = (key, v * parity[node])
    gsign = np.ones(nodes)
    for grp, (_, v) in best.items():
        gsign[grp] = -1.0 if v < 0 else 1.0
    signs = parity * gsign[group]
    return res, [signs[offs[t]:offs[t + 1]] for t in range(ntiles)], rounds


def reconstruct(source, radii=None, *, normals=None, viewpoints=None, client=None,
                tile: int | None = None, halo: float | None = None, workers: int | None = None,
                radius_factor: float = DEFAULT_RADIUS_FACTOR, progress: bool = False,
                seed: int = 0) -> Mesh:
    """Ball-Pivoting on a Dask cluster, gathered into one :class:`~bpa.Mesh`.

    The same as :func:`reconstruct_to_folder` (see there for every parameter), but the faces
    come back to this process, with the input points as vertices, in input order.
    """
    return _reconstruct(source, radii, normals=normals, viewpoints=viewpoints, client=client,
                        tile=tile, halo=halo, gather=True, out=None, workers=workers,
                        radius_factor=radius_factor, progress=progress, seed=seed)


def reconstruct_to_folder(source, out, radii=None, *, normals=None, viewpoints=None, client=None,
                          tile: int | None = None, halo: float | None = None,
                          workers: int | None = None, radius_factor: float = DEFAULT_RADIUS_FACTOR,
                          progress: bool = False, seed: int = 0) -> TiledMesh:
    """Ball-Pivoting on a Dask cluster, written tile by tile by the workers (nothing gathered).

    For outputs too large for one process; :func:`read_tiles` reads the folder back.
    """
    return _reconstruct(source, radii, normals=normals, viewpoints=viewpoints, client=client,
                        tile=tile, halo=halo, gather=False, out=out, workers=workers,
                        radius_factor=radius_factor, progress=progress, seed=seed)


# The two public entry points share their parameters: one text, so that help() shows them all.
_COMMON_PARAMETERS = """
    Parameters
    ----------
    source : (n, 3) or (n, 6) array_like, numpy.memmap, zarr array, or str/Path of a folder
        The cloud; 6 columns carry the normals after the points. A folder holds ``.npy`` chunks
        ((n_i, 3) or (n_i, 6)) and/or ``.ply`` files, taken in sorted file-name order; vertex
        indices count through them in that order. Memmaps, zarr arrays and folders are read on
        the workers chunk by chunk: no process holds the whole cloud (unless
        :func:`reconstruct` gathers the mesh).
    radii : float or sequence of float, optional
        Positive, strictly increasing. ``None``: r = ``radius_factor`` · d(P), with d(P) the mean
        nearest-neighbour distance estimated from 20,000 randomly sampled points, whose exact
        nearest neighbours in the whole cloud are found chunk by chunk (standard error well
        under 1 %).
    normals : array_like, optional
        Oriented normals, one per point, in the same kinds as ``source`` (not a folder). ``None``
        with a source that carries none (3 columns, PLY files without ``nx ny nz``): estimated
        tile by tile as :func:`bpa.estimate_normals` does (PCA over 16 neighbours, the same
        normals up to sign), oriented toward ``viewpoints`` or, without it, by propagation over
        minimum spanning trees within the tiles, joined across tiles by the points they share,
        each joined component pointing away from its centroid at its farthest point (see
        docs/distributed.md, "Normals").
    viewpoints : (3,) array_like of float, optional
        The scanner's position: estimated normals are turned toward it (used only when normals
        are estimated).
    client : distributed.Client, optional
        The cluster to use. ``None`` starts a ``LocalCluster`` (``workers`` processes, one
        thread each) and closes it afterwards.
    tile : int, optional
        Target points per tile, and at least one tile per worker. ``None``: 2,000,000, or fewer
        so that a task's peak stays within a quarter of the smallest worker ``memory_limit``:
        about 520 bytes per point for the ball pivoting (3 GiB: 1.5 M points), 1,700 when
        normals are estimated (3 GiB: 0.47 M points). Cuts closer than 2·(6 + 4)·max(radii)
        are dropped, so thin clouds get fewer tiles.
    halo : float, optional
        Halo width around each tile, >= 2·max(radii) (default 4·max(radii)).
    workers : int, optional
        Worker processes of the LocalCluster started when ``client`` is None.
    radius_factor : float
        c in r = c·d(P) when ``radii`` is None.
    progress : bool
        Show Dask's progress bar (``distributed.progress``) while the tiles and seams run.
    seed : int
        Seed of the sample that places the cuts and estimates d(P).
"""
_RAISES = """
    Raises
    ------
    ValueError
        A malformed ``source``/``normals`` (shape, NaN, zero normals), a folder whose chunks
        partly carry normals, ``viewpoints`` not one finite point, radii not positive and
        increasing, ``halo`` < 2·max(radii), ``tile`` < 1000; for
        :func:`reconstruct_to_folder`, an ``out`` that is not a new or empty folder.
"""

reconstruct.__doc__ = """Ball-Pivoting on a Dask cluster, gathered into one :class:`~bpa.Mesh`.

    Tiles with halos run on the workers, then the seams between them are stitched; the faces
    come back to this process, with the input points as vertices, in input order. For outputs
    too large for one process, see :func:`reconstruct_to_folder`.
""" + _COMMON_PARAMETERS + """
    Returns
    -------
    Mesh
        Vertices: the input points in input order. Guarantees as :func:`bpa.reconstruct`: every
        face has an empty ball of its radius (``face_radius``) and agrees with its vertex
        normals; edge-manifold and consistently oriented across the seams; no face appears
        twice. The faces are those of the tiles in cut order, then the seams'; the result does
        not depend on which worker ran what, nor on workers failing and tasks being retried.
""" + _RAISES + """
    Examples
    --------
    >>> import bpa.distributed, bpa.samples
    >>> p, n = bpa.samples.sample_cloud("bunny", 200_000, seed=0)
    >>> mesh = bpa.distributed.reconstruct(p, normals=n, workers=2)  # doctest: +SKIP
    """

reconstruct_to_folder.__doc__ = """Ball-Pivoting on a Dask cluster, written tile by tile by the workers.

    As :func:`reconstruct`, but nothing is gathered: each worker writes its tiles' and seams'
    faces, so the output can be larger than any one process. :func:`read_tiles` reads the
    folder back.
""" + _COMMON_PARAMETERS.replace(
    "    radii : float or sequence of float, optional\n",
    """    out : str or Path
        A new or empty folder for ``faces_*.npy`` (global int64 vertex indices),
        ``radius_*.npy`` and ``manifest.json``; every worker must be able to reach it.
    radii : float or sequence of float, optional\n""", 1) + """
    Returns
    -------
    TiledMesh
        The folder, point and face counts and the manifest; the faces have the guarantees of
        :func:`reconstruct`.
""" + _RAISES + """
    Examples
    --------
    >>> tiles = bpa.distributed.reconstruct_to_folder(p, "tiles", normals=n)  # doctest: +SKIP
    """


def _reconstruct(source, radii=None, *, normals=None, viewpoints=None, client=None,
                 tile: int | None = None, halo: float | None = None, gather: bool = True, out=None,
                 workers: int | None = None, radius_factor: float = DEFAULT_RADIUS_FACTOR,
                 progress: bool = False, seed: int = 0, _normals_halo: float | None = None):
    """The body of :func:`reconstruct` and :func:`reconstruct_to_folder` (``gather`` picks which;
    ``_normals_halo``: the first halo of the normals tasks instead of the sampled estimate, so
    that tests can force the per-tile widening with a narrow one)."""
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
    estimate = normals is None and any(s[4] == 3 for s, _ in pchunks)
    if estimate and any(s[4] == 6 for s, _ in pchunks):
        raise ValueError("source: some chunks carry normals and some do not; give all of them "
                         "normals, or none (to estimate them)")
    viewpoint = None
    if viewpoints is not None:
        try:
            viewpoint = np.asarray(viewpoints, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"viewpoints must be one (3,) point, got {viewpoints!r}") from None
        if viewpoint.shape != (3,) or not np.isfinite(viewpoint).all():
            raise ValueError("viewpoints must be one finite (3,) point (the scanner's position) "
                             f"for the distributed reconstruction, got shape {viewpoint.shape}")
    if normals is None:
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

    client, cluster = get_client(client, workers)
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
        knn = int(min(NORMAL_NEIGHBOURS, n))
        if radii is None or estimate:
            # exact distances of sampled points to their nearest neighbours (the k - 1 nearest
            # other points when estimating normals: the halo), one KD-tree per chunk
            rng = np.random.default_rng(seed)
            pick = rng.choice(len(sp), size=min(_NN_QUERIES, len(sp)), replace=False)
            q, qid = client.scatter(sp[pick], broadcast=True, hash=False), client.scatter(sid[pick], broadcast=True, hash=False)
            kq = max(1, knn - 1) if estimate else 1
            parts = client.map(_nn_task, pspecs, pdata, list(offsets[:-1]), [q] * len(pspecs),
                               [qid] * len(pspecs), [kq] * len(pspecs), pure=False)
            while len(parts) > 1:
                parts = [client.submit(_merge_nn, parts[i], parts[i + 1], pure=False)
                         if i + 1 < len(parts) else parts[i] for i in range(0, len(parts), 2)]
            nnd = parts[0].result()
            del parts
            dk = nnd[:, kq - 1]
            dk_max = float(dk[np.isfinite(dk)].max()) if np.isfinite(dk).any() else np.inf
        if radii is None:
            d = float(np.mean(nnd[:, 0]))
            if not d > 0:
                raise ValueError("source: the sampled points all coincide with others (d(P) = 0); pass radii")
            radii = (radius_factor * d,)
            rule = (f"r = {radius_factor:g} * d(P), d(P) = {d:.6g} (mean nearest-neighbour distance "
                    f"of {len(pick)} sampled points)")
        rmax = radii[-1]
        if halo is None:
            halo = HALO_FACTOR * rmax
        if not (np.isfinite(halo) and halo >= 2.0 * rmax):
            raise ValueError(f"halo must be at least 2 * max(radii) = {2 * rmax:g}, got {halo!r}")
        band = BAND_FACTOR * rmax
        reach = band + halo
        winfo = client.scheduler_info()["workers"]
        nw = max(1, len(winfo))
        if tile is None:
            tile = _default_tile(winfo.values(), max(_TILE_BYTES, _NORMALS_BYTES if estimate else 0))
        ntiles = max(nw, math.ceil(n / tile))
        axis = int(np.argmax(np.ptp(sp, axis=0)))
        cuts = quantile_cuts(sp[:, axis], ntiles, 2.0 * reach)
        timings["sample"] = time.perf_counter() - t
        lo = np.concatenate(([-np.inf], cuts))
        hi = np.concatenate((cuts, [np.inf]))
        ninfos = []

        if estimate:
            t = time.perf_counter()
            h0 = _normals_halo if _normals_halo is not None else \
                max(_NORMALS_HALO * dk_max if np.isfinite(dk_max) else np.ptp(sp[:, axis]), rmax)
            nres, signs, nrounds = _normals_phase(client, uid, pspecs, pdata, offsets, n, cuts,
                                                  axis, h0, knn, viewpoint, ninfos)
            timings["normals"] = time.perf_counter() - t
            tile_pieces = []
            for ti in range(len(cuts) + 1):
                own = client.submit(_oriented_piece, nres[ti], signs[ti], axis, -np.inf, np.inf,
                                    True, key=f"bpa-opiece-{ti}-{ti}-{uid}")
                pcs = [own]
                if ti > 0:
                    pcs.append(client.submit(_oriented_piece, nres[ti - 1], signs[ti - 1], axis,
                                             lo[ti] - halo, np.inf, False,
                                             key=f"bpa-opiece-{ti - 1}-{ti}-{uid}"))
                if ti < len(cuts):
                    pcs.append(client.submit(_oriented_piece, nres[ti + 1], signs[ti + 1], axis,
                                             -np.inf, hi[ti] + halo, False,
                                             key=f"bpa-opiece-{ti + 1}-{ti}-{uid}"))
                tile_pieces.append(pcs)
            if gather:
                own_normals = [client.submit(_piece_normals, pcs[0], key=f"bpa-onormals-{ti}-{uid}")
                               for ti, pcs in enumerate(tile_pieces)]
            del nres
        t = time.perf_counter()
        if not estimate:
            splits = [client.submit(_split_task, pspecs[i], nchunks[i], pdata[i], ndata[i],
                                    int(offsets[i]), cuts, axis, halo, key=f"bpa-split-{i}-{uid}")
                      for i in range(len(pspecs))]
            tile_pieces = [[client.submit(operator.getitem, s, ti, key=f"bpa-piece-{i}-{ti}-{uid}")
                            for i, s in enumerate(splits)] for ti in range(len(cuts) + 1)]
            del splits
        tiles = []
        for ti in range(len(cuts) + 1):
            tiles.append(client.submit(tile_task, ti, lo[ti], hi[ti], axis, radii, reach,
                                       None if gather else str(out), estimate, *tile_pieces[ti],
                                       key=f"bpa-tile-{ti}-{uid}", retries=2))
        del tile_pieces
        seams = []
        for c, xc in enumerate(cuts):
            a = client.submit(operator.getitem, tiles[c], "right", key=f"bpa-band-r-{c}-{uid}")
            b = client.submit(operator.getitem, tiles[c + 1], "left", key=f"bpa-band-l-{c}-{uid}")
            seams.append(client.submit(stitch_task, c, float(xc), axis, band, radii,
                                       None if gather else str(out), a, b,
                                       key=f"bpa-seam-{c}-{uid}", retries=2))
        if progress and sys.stderr.isatty():
            from distributed import progress as dask_progress

            dask_progress(tiles + seams)
        results = client.gather(tiles + seams)
        timings["tiles_and_seams"] = time.perf_counter() - t
        if estimate and gather:
            est_normals = np.empty((n, 3))
            for gid, nrm in client.gather(own_normals):
                est_normals[gid] = nrm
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
                    timings=timings, workers=len(cuts) + 1, normals_estimated=estimate,
                    seam_pivots=int(sum(i.get("frozen", 0) for i in infos[: len(cuts) + 1])))
    if not gather:
        files = [f"faces_tile_{r['info']['tile']:05d}.npy" for r in tile_res] + \
                [f"faces_seam_{r['info']['seam']:05d}.npy" for r in seam_res]
        manifest = {"format": "bpa-tiles-1", "n_points": int(n), "n_faces": int(sum(i["faces"] for i in infos)),
                    "radii": [float(r) for r in radii], "axis": axis, "cuts": [float(c) for c in cuts],
                    "halo": float(halo), "band": float(band), "faces_files": files,
                    "radius_files": [f.replace("faces_", "radius_") for f in files],
                    "tasks": infos + ninfos, "stats": ReconstructionStats(**stats_kw).as_dict()}
        if estimate:
            # the estimated normals of each tile's owned points, and which points they are
            manifest["normals_files"] = [f"normals_tile_{r['info']['tile']:05d}.npy" for r in tile_res]
            manifest["vertex_ids_files"] = [f"vertex_ids_tile_{r['info']['tile']:05d}.npy"
                                            for r in tile_res]
            manifest["normals_rounds"] = nrounds
        (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
        return TiledMesh(out, int(n), manifest["n_faces"], manifest)

    faces = np.concatenate([r["faces"] for r in results]).astype(np.int64)
    face_radius = np.concatenate([r["radius"] for r in results]).astype(np.float64)
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e[:, 0] * np.int64(n) + e[:, 1], return_counts=True)
    stats = ReconstructionStats(boundary_edges=int((cnt == 1).sum()),
                                faces_per_radius=tuple(int((face_radius == r).sum()) for r in radii),
                                **stats_kw)
    if estimate:
        # unit already, as bpa.estimate_normals returns them (normalising twice moves ulps)
        vertices = _gather_points(source, None, pspecs, nchunks, pdata, points_only=True)[0]
        vnormals = est_normals
    else:
        vertices, vnormals = _gather_points(source, normals, pspecs, nchunks, pdata)
    return Mesh(vertices, faces, vnormals, stats, face_radius)


def _gather_points(source, normals, pspecs, nchunks, pdata, points_only=False):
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
