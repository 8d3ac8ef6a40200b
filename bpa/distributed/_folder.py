"""A mesh written tile by tile: the folder's format, its manifest, and reading it back."""
from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

_FORMAT = "bpa-tiles-1"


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


def prepare_folder(out):
    """``out`` as an absolute Path to a new or empty folder, created if missing."""
    if out is None:
        raise ValueError("out must be given: the folder to write the tiles to")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"out {str(out)!r} must be a new or empty folder")
    out.mkdir(parents=True, exist_ok=True)
    return out.resolve()


def write_manifest(out, n, plan, tile_res, seam_res, infos, ninfos, stats, nrounds) -> TiledMesh:
    """Write ``manifest.json`` for the files the tile and seam tasks wrote to ``out``.

    ``infos``: the tile and seam tasks' infos; ``ninfos``: the normals tasks'; ``nrounds``:
    rounds of the normals phase, or None when the normals were given.
    """
    files = [f"faces_tile_{r.info['tile']:05d}.npy" for r in tile_res] + \
            [f"faces_seam_{r.info['seam']:05d}.npy" for r in seam_res]
    manifest = {"format": _FORMAT, "n_points": int(n),
                "n_faces": int(sum(i["faces"] for i in infos)),
                "radii": [float(r) for r in plan.radii], "axis": plan.axis,
                "cuts": [float(c) for c in plan.cuts],
                "halo": float(plan.halo), "band": float(plan.band), "faces_files": files,
                "radius_files": [f.replace("faces_", "radius_") for f in files],
                "tasks": infos + ninfos, "stats": stats.as_dict()}
    if nrounds is not None:
        # the estimated normals of each tile's owned points, and which points they are
        manifest["normals_files"] = [f"normals_tile_{r.info['tile']:05d}.npy" for r in tile_res]
        manifest["vertex_ids_files"] = [f"vertex_ids_tile_{r.info['tile']:05d}.npy"
                                        for r in tile_res]
        manifest["normals_rounds"] = nrounds
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return TiledMesh(out, int(n), manifest["n_faces"], manifest)


def read_tiles(path):
    """Read a folder written by :func:`reconstruct_to_folder`.

    Parameters
    ----------
    path : str or Path
        The folder (``TiledMesh.path``).

    Returns
    -------
    faces : (m, 3) int64
        Global vertex indices, the tiles' faces in cut order, then the seams'.
    face_radius : (m,) float64
        The ball radius that made each face.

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
    if manifest.get("format") != _FORMAT:
        raise ValueError(f"path {str(path)!r}: unknown manifest format {manifest.get('format')!r}")
    faces = np.concatenate([np.load(path / f) for f in manifest["faces_files"]]).reshape(-1, 3)
    radius = np.concatenate([np.load(path / f) for f in manifest["radius_files"]])
    return faces.astype(np.int64), radius.astype(np.float64)
