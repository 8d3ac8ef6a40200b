"""One distributed reconstruction, step by step: check, ship, plan, normals, tiles and seams,
then the mesh gathered here or the manifest of the folder the workers wrote."""
from __future__ import annotations

import sys
import uuid
from typing import NamedTuple

import numpy as np

from bpa._config import DEFAULT_RADIUS_FACTOR
from bpa._mesh import Mesh, ReconstructionStats, counter_fields
from bpa._validate import _colors, as_cloud, as_radii, cloud_kind
from bpa.audit import boundary_edge_count
from bpa.pivoting import PhaseClock
from bpa.distributed._client import get_client
from bpa.distributed._folder import prepare_folder, write_manifest
from bpa.distributed._normals import first_halo, normals_phase, oriented_tile_pieces, owned_normals
from bpa.distributed._sources import gather_colors, gather_points, open_source, ship
from bpa.distributed._tiling import Plan, make_plan, split_pieces, submit_tiles_and_seams


class _Ran(NamedTuple):
    """What the cluster sent back: task results, the plan and the bookkeeping."""

    results: list         # TileTaskResults in cut order, then SeamTaskResults
    plan: Plan
    pspecs: list          # the points' chunk specs, as shipped
    timings: dict
    ninfos: list          # the normals tasks' infos
    nrounds: int | None   # rounds of the normals phase (None: normals given)
    normals: np.ndarray | None  # (n, 3) estimated normals, when estimated and gathered


def _check_options(tile, radius_factor, workers, radii, gather, out):
    """The checked scalar options: (radii or None, the output folder or None)."""
    if tile is not None and (not isinstance(tile, (int, np.integer)) or tile < 1000):
        raise ValueError(f"tile must be an integer >= 1000 (points per tile), got {tile!r}")
    if not (np.isfinite(radius_factor) and radius_factor > 0):
        raise ValueError(f"radius_factor must be a positive number, got {radius_factor!r}")
    if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if radii is not None:
        radii = as_radii(radii)
    if not gather:
        out = prepare_folder(out)
    elif out is not None:
        raise ValueError("out is only used with gather=False")
    return radii, out


def _on_cluster(client, src, radii, *, tile, halo, out, gather, radius_factor, progress, seed,
                normals_halo, clock) -> _Ran:
    """Sample, estimate normals if needed, and run the tile and seam tasks on ``client``
    (lapping ``clock`` for ``ship``, ``sample``, ``normals``, ``tiles_and_seams`` and
    ``gather_normals``)."""
    uid = uuid.uuid4().hex[:8]
    pspecs, nspecs, pdata, ndata = ship(client, uid, src)
    clock.lap("ship")
    plan = make_plan(client, src, pspecs, pdata, radii, radius_factor=radius_factor, halo=halo,
                     tile=tile, seed=seed)
    clock.lap("sample")
    ninfos, nrounds, own_normals = [], None, None
    if src.estimate:
        nres, signs, nrounds = normals_phase(client, uid, pspecs, pdata, src.offsets, src.n,
                                             plan.cuts, plan.axis, first_halo(plan, normals_halo),
                                             plan.knn, src.viewpoint, ninfos)
        clock.lap("normals")
        tile_pieces = oriented_tile_pieces(client, uid, plan, nres, signs)
        if gather:
            own_normals = owned_normals(client, uid, tile_pieces)
        del nres
    if not src.estimate:
        tile_pieces = split_pieces(client, uid, plan, pspecs, nspecs, pdata, ndata, src.offsets)
    tiles, seams = submit_tiles_and_seams(client, uid, plan, tile_pieces,
                                          None if gather else str(out), src.estimate)
    del tile_pieces
    if progress and sys.stderr.isatty():
        # why: distributed is an optional extra; import bpa.distributed must work without it
        from distributed import progress as dask_progress

        dask_progress(tiles + seams)
    results = client.gather(tiles + seams)
    clock.lap("tiles_and_seams")
    est_normals = None
    if own_normals is not None:
        est_normals = np.empty((src.n, 3))
        for gid, nrm in client.gather(own_normals):
            est_normals[gid] = nrm
        clock.lap("gather_normals")
    return _Ran(results, plan, pspecs, clock.timings, ninfos, nrounds, est_normals)


def _stats_fields(ran, infos, estimate):
    """The ReconstructionStats fields common to the gathered and the written mesh."""
    plan, ntiles = ran.plan, len(ran.plan.cuts) + 1
    counters = np.sum([r.info["counters"] for r in ran.results], axis=0)
    reason = ""
    if sum(i["faces"] for i in infos) == 0:
        reason = (f"no seed triangle found in any of the {ntiles} tiles with radii "
                  f"{[round(r, 9) for r in plan.radii]} ({plan.rule}): the points may be "
                  "collinear, their normals may disagree with every candidate triangle, or the "
                  "radius is too small")
    return dict(radii=tuple(plan.radii), radius_rule=plan.rule, **counter_fields(counters),
                timings=ran.timings, workers=ntiles, normals_estimated=estimate,
                seam_pivots=int(sum(i.get("frozen", 0) for i in infos[:ntiles])),
                duplicates=int(sum(i.get("duplicates", 0) for i in infos[:ntiles])),
                reason=reason)


def _gathered_mesh(ran, stats_kw, source, src, colors) -> Mesh:
    """The tiles' and seams' faces as one Mesh over the input points, in input order, with
    ``colors`` ((n, 3) float64 in [0, 1]) or, without them, the colours of a PLY folder."""
    faces = np.concatenate([r.faces for r in ran.results]).astype(np.int64)
    face_radius = np.concatenate([r.face_radius for r in ran.results]).astype(np.float64)
    radii = ran.plan.radii
    stats = ReconstructionStats(boundary_edge_count=boundary_edge_count(faces, src.n),
                                faces_per_radius=tuple(int((face_radius == r).sum()) for r in radii),
                                **stats_kw)
    if src.estimate:
        # unit already, as bpa.estimate_normals returns them (normalising twice moves ulps)
        vertices = gather_points(source, None, ran.pspecs, points_only=True)[0]
        vnormals = ran.normals
    else:
        vertices, vnormals = gather_points(source, src.normals, ran.pspecs)
    if colors is None:
        colors = gather_colors(ran.pspecs)
    return Mesh(vertices, faces, vnormals, stats, face_radius, colors)


def _reconstruct(source, radii=None, *, normals=None, viewpoints=None, colors=None, client=None,
                 tile: int | None = None, halo: float | None = None, gather: bool = True, out=None,
                 workers: int | None = None, radius_factor: float = DEFAULT_RADIUS_FACTOR,
                 progress: bool = False, seed: int = 0, _normals_halo: float | None = None):
    """The body of :func:`reconstruct` and :func:`reconstruct_to_folder` (``gather`` picks which;
    ``_normals_halo``: the first halo of the normals tasks instead of the sampled estimate, so
    that tests can force the per-tile widening with a narrow one)."""
    clock = PhaseClock()
    radii, out = _check_options(tile, radius_factor, workers, radii, gather, out)
    if cloud_kind(source) != "array":  # an Open3D or trimesh cloud, a DataFrame: its arrays
        cloud = as_cloud(source, name="source")
        source = cloud.points if cloud.normals is None else np.hstack([cloud.points, cloud.normals])
        if colors is None:
            colors = cloud.colors
    src = open_source(source, normals, viewpoints)
    if colors is not None:
        colors = _colors(colors, src.n, "colors")
    clock.lap("validate")
    client, cluster = get_client(client, workers)
    clock.lap("cluster")
    try:
        ran = _on_cluster(client, src, radii, tile=tile, halo=halo, out=out, gather=gather,
                          radius_factor=radius_factor, progress=progress, seed=seed,
                          normals_halo=_normals_halo, clock=clock)
    finally:
        if cluster is not None:
            client.close()
            cluster.close()
    clock.lap("cluster")
    ntiles = len(ran.plan.cuts) + 1
    infos = [{k: v for k, v in r.info.items() if k != "counters"} for r in ran.results]
    stats_kw = _stats_fields(ran, infos, src.estimate)
    if not gather:
        stats = ReconstructionStats(**stats_kw)
        clock.lap("finish")
        stats.timings["total"] = clock.total()
        return write_manifest(out, src.n, ran.plan, ran.results[:ntiles], ran.results[ntiles:],
                              infos, ran.ninfos, stats, ran.nrounds)
    mesh = _gathered_mesh(ran, stats_kw, source, src, colors)
    clock.lap("finish")
    mesh.stats.timings["total"] = clock.total()
    return mesh
