"""Ball pivoting on Dask, for clouds that no single process needs to hold.

The cloud is cut into slabs ("tiles") along its longest axis at quantiles of a random sample, so
that every tile holds about the same number of points. Each tile travels to a worker with a halo
(default 4·max(radii), at least 2·max(radii): every point a pivot or a seed ball of an owned
point can touch) and is reconstructed there by :func:`bpa._tiles.reconstruct_tile`, which runs the
single-machine kernels and leaves the edges whose pivot crossed the cut frozen. Each cut is then
stitched on a worker by :func:`bpa._tiles.stitch` from a band of points around it (editable:
within 6·max(radii) of the cut; context: a further halo), the two tiles' faces touching the band
and their frozen edges. The result is one edge-manifold, consistently oriented mesh in the input's
own vertex order; see docs/distributed.md.

A cloud without normals first goes through the normals phase (``_normals``): PCA normals per
tile (:func:`bpa._tiles.tile_normals`, with a halo checked to hold every owned point's
neighbours), oriented within each tile, then made to agree across tiles
(:func:`bpa._tiles.join_components`).

Dask is an optional extra: importing this package does not import it; a call does.

Modules: ``_sources`` (chunk specs of arrays, memmaps, zarr arrays, ``.npy``/``.ply`` folders,
read by the workers), ``_tiling`` (sample, radii, cuts; the tile and seam tasks),
``_normals`` (the normals phase), ``_run`` (one run, step by step), ``_folder`` (the output
folder of :func:`reconstruct_to_folder`), ``_client`` (:func:`get_client`).
"""
from __future__ import annotations

from bpa.distributed._api import reconstruct, reconstruct_to_folder
from bpa.distributed._client import get_client
from bpa.distributed._folder import TiledMesh, read_tiles

__all__ = ["reconstruct", "reconstruct_to_folder", "read_tiles", "TiledMesh", "get_client"]
