"""The public entry points, thin wrappers over :func:`bpa.distributed._run._reconstruct`."""
from __future__ import annotations

from bpa._config import DEFAULT_RADIUS_FACTOR
from bpa._mesh import Mesh
from bpa.distributed._folder import TiledMesh
from bpa.distributed._run import _reconstruct


def reconstruct(source, radii=None, *, normals=None, viewpoints=None, colors=None, client=None,
                tile: int | None = None, halo: float | None = None, workers: int | None = None,
                radius_factor: float = DEFAULT_RADIUS_FACTOR, progress: bool = False,
                seed: int = 0) -> Mesh:
    """Ball-Pivoting on a Dask cluster, gathered into one :class:`~bpa.Mesh`.

    The same as :func:`reconstruct_to_folder` (see there for every parameter), but the faces
    come back to this process, with the input points as vertices, in input order.
    """
    return _reconstruct(source, radii, normals=normals, viewpoints=viewpoints, colors=colors,
                        client=client, tile=tile, halo=halo, gather=True, out=None,
                        workers=workers, radius_factor=radius_factor, progress=progress,
                        seed=seed)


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
        A malformed ``source``/``normals`` (shape, NaN, zero normals) or ``colors`` (shape,
        range), a folder whose chunks partly carry normals, ``viewpoints`` not one finite point, radii not positive and
        increasing, ``halo`` < 2·max(radii), ``tile`` < 1000; for
        :func:`reconstruct_to_folder`, an ``out`` that is not a new or empty folder.
"""

reconstruct.__doc__ = """Ball-Pivoting on a Dask cluster, gathered into one :class:`~bpa.Mesh`.

    Tiles with halos run on the workers, then the seams between them are stitched; the faces
    come back to this process, with the input points as vertices, in input order. For outputs
    too large for one process, see :func:`reconstruct_to_folder`.
""" + _COMMON_PARAMETERS + """    colors : (n, 3) array_like, optional
        sRGB vertex colours, 8-bit integers or floats 0..1, one per point. ``None``: the
        colours ``source`` carries, if any (a cloud object :func:`bpa.as_cloud` reads, or a
        folder whose every PLY file has ``red green blue``). Colours take no part in the
        reconstruction (the faces are the same bit for bit with or without them): as the
        vertices are the input points in input order, the mesh's colours are the input's,
        read here when the mesh is gathered.

    Returns
    -------
    Mesh
        Vertices: the input points in input order; ``colors`` (n, 3) float64 in [0, 1], or
        None when neither ``colors`` nor the source gave any. Guarantees as :func:`bpa.reconstruct`: every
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
        :func:`reconstruct`. The faces index the source's points, whose colours (like their
        coordinates) stay in the source.
""" + _RAISES + """
    Examples
    --------
    >>> tiles = bpa.distributed.reconstruct_to_folder(p, "tiles", normals=n)  # doctest: +SKIP
    """
