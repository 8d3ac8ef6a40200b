"""How good a reconstruction of a scan is, measured against the true surface.

Possible on the virtual rig, where the truth is known: edge counts and holes (the core's
:func:`bpa.audit.edge_report`), Ball-Pivoting's empty-ball guarantee on sampled faces
(:func:`bpa.audit.empty_ball_check`), the area, the distances between mesh and truth both
ways, the share of the truth covered, and the acceptance check (Hausdorff distance < 1 % of
the object size, edge-manifold, consistently oriented). ``bpa demo`` writes
:func:`mesh_report` into ``report.json``; ``bpa experiment`` makes one per mesh.
:func:`color_report` measures a mesh's vertex colours against the true colours (CIEDE2000).
"""
from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from bpa import Mesh
from bpa.app._checks import positive_int
from bpa.colour import delta_e_2000, linear_to_lab, srgb_to_lab
from bpa.audit import edge_report
from bpa.audit import empty_ball_check as _check_faces

__all__ = ["mesh_report", "surface_distances", "empty_ball_check", "color_report", "ACCEPTANCE_TARGET",
           "COLOR_TARGET"]

#: The acceptance target of a scan, in words (``report.json`` carries it).
ACCEPTANCE_TARGET = ("Hausdorff distance < 1 % of the object size, no non-manifold edges, "
                     "consistently oriented")


#: The colour target of a scan, in words (``report.json`` carries it).
COLOR_TARGET = "CIEDE2000 against the true colour: mean <= 2 and p95 <= 5"
_COLOR_MEAN_MAX, _COLOR_P95_MAX = 2.0, 5.0


def _as_trimesh(mesh) -> trimesh.Trimesh:
    return mesh.to_trimesh(drop_unused=True) if isinstance(mesh, Mesh) else mesh


def _point_to_mesh(points, triangles, k=16):
    """Distance from each point to a mesh of small triangles: exact distance to the k triangles
    with the nearest centroids (an upper bound of the true distance, equal to it unless a
    triangle more than k centroids away is nearer; fine for meshes of near-even small faces)."""
    k = min(k, len(triangles))
    _, idx = cKDTree(triangles.mean(axis=1)).query(points, k=k, workers=-1)
    idx = idx.reshape(len(points), k)
    rep = np.repeat(points, k, axis=0)
    cp = trimesh.triangles.closest_point(triangles[idx.ravel()], rep)
    return np.linalg.norm(cp - rep, axis=1).reshape(-1, k).min(axis=1)


def _stats(d) -> dict:
    return {"mean": float(d.mean()), "rms": float(np.sqrt(np.mean(d * d))), "hausdorff": float(d.max()),
            "p99": float(np.quantile(d, 0.99))}


def surface_distances(mesh, truth, *, samples: int = 20_000, seed: int = 0, cover_tol=None) -> dict:
    """Distances between a reconstructed mesh and the true surface, both ways, by seeded sampling.

    Parameters
    ----------
    mesh : bpa.Mesh or trimesh.Trimesh
    truth : trimesh.Trimesh
        The true surface, in the same frame.
    samples : int
        Points drawn per direction (>= 100).
    seed : int
        Seed of the mesh samples; the truth's use ``seed + 1``.
    cover_tol : float, optional
        Distance under which a truth sample counts as covered (default 0.5 % of the object's
        size, its largest bounding-box extent).

    Returns
    -------
    dict
        ``mesh_to_truth``: ``samples`` points drawn uniformly on the reconstruction, each one's
        exact distance to the true surface (``trimesh.proximity``); None for an empty mesh.
        ``truth_to_mesh``: ``samples`` points on the true surface to the reconstruction
        (infinite for an empty mesh). Each as ``mean``, ``rms``, ``hausdorff`` (the largest
        sampled distance: a sampled estimate) and ``p99``. ``covered_fraction``: the share of the
        truth samples within ``cover_tol_mm`` of the reconstruction; ``samples``.
    """
    samples = positive_int("samples", samples, 100)
    tm = _as_trimesh(mesh)
    size = float(np.max(truth.extents))
    if cover_tol is None:
        cover_tol = 0.005 * size
    b, _ = trimesh.sample.sample_surface(truth, samples, seed=seed + 1)
    if len(tm.faces) == 0:
        return {"samples": samples, "mesh_to_truth": None,
                "truth_to_mesh": {"mean": math.inf, "rms": math.inf, "hausdorff": math.inf, "p99": math.inf},
                "covered_fraction": 0.0, "cover_tol_mm": float(cover_tol)}
    a, _ = trimesh.sample.sample_surface(tm, samples, seed=seed)
    _, da, _ = trimesh.proximity.closest_point(truth, a)
    db = _point_to_mesh(np.asarray(b), np.asarray(tm.triangles))
    return {"samples": samples, "mesh_to_truth": _stats(np.asarray(da)), "truth_to_mesh": _stats(db),
            "covered_fraction": float(np.mean(db <= cover_tol)), "cover_tol_mm": float(cover_tol)}


def empty_ball_check(mesh: Mesh, *, sample: int = 5000, seed: int = 0, tree=None) -> dict:
    """Check Ball-Pivoting's guarantee on a sample of a mesh's faces: the ball of the face's
    radius (``mesh.face_radius``) through its three vertices, on its normal side, holds no
    input point.

    Parameters
    ----------
    mesh : bpa.Mesh
    sample, seed : int
        How many faces to check, and the seed that picks them.
    tree : scipy.spatial.cKDTree, optional
        A tree over ``mesh.vertices``, reused when several meshes share one cloud.

    Returns
    -------
    dict
        ``checked`` faces, ``violations`` (faces whose ball holds a point, 1e-7 relative slack),
        ``no_ball`` (faces whose circumradius exceeds their radius: cannot be a BPA face); see
        :func:`bpa.audit.empty_ball_check`.
    """
    return _check_faces(mesh.vertices, mesh.faces, np.asarray(mesh.face_radius, dtype=np.float64),
                        sample=sample, seed=seed, tree=tree)


def mesh_report(mesh, truth, *, samples: int = 20_000, seed: int = 0, tree=None) -> dict:
    """How good a reconstruction is: edges, holes, area, distances to the true surface.

    Parameters
    ----------
    mesh : bpa.Mesh or trimesh.Trimesh
    truth : trimesh.Trimesh
        The true surface in the same frame.
    samples, seed : int
        Surface samples per direction and their seed (see :func:`surface_distances`).
    tree : scipy.spatial.cKDTree, optional
        For a bpa.Mesh: a tree over its vertices, for the empty-ball check.

    Returns
    -------
    dict
        :func:`bpa.audit.edge_report`'s keys, ``area_mm2``, ``true_area_mm2``,
        ``area_fraction``, ``object_size_mm`` (largest bounding-box extent of the truth),
        ``distance`` (both directions, see :func:`surface_distances`), ``hausdorff`` (the
        larger of the two), ``relative`` (the Hausdorff distances / object size),
        ``empty_ball`` (for a bpa.Mesh: :func:`empty_ball_check` on 5000 sampled faces) and
        ``acceptance``: :data:`ACCEPTANCE_TARGET`, checked for each direction.

    Examples
    --------
    >>> sphere = trimesh.creation.icosphere(subdivisions=3, radius=40.0)
    >>> mesh_report(sphere, sphere, samples=1000)["acceptance"]["symmetric"]
    True
    """
    tm = _as_trimesh(mesh)
    rep = edge_report(np.asarray(tm.faces))
    if isinstance(mesh, Mesh):
        rep["empty_ball"] = empty_ball_check(mesh, seed=seed, tree=tree)
    size = float(np.max(truth.extents))
    dist = surface_distances(tm, truth, samples=samples, seed=seed)
    rep.update({"area_mm2": float(tm.area) if len(tm.faces) else 0.0, "true_area_mm2": float(truth.area),
                "object_size_mm": size})
    rep["area_fraction"] = rep["area_mm2"] / rep["true_area_mm2"]
    rep["distance"] = dist
    m2t = dist["mesh_to_truth"]["hausdorff"] if dist["mesh_to_truth"] else math.inf
    t2m = dist["truth_to_mesh"]["hausdorff"]
    rep["hausdorff"] = float(max(m2t, t2m))
    rep["relative"] = {"mesh_to_truth_hausdorff": m2t / size, "truth_to_mesh_hausdorff": t2m / size,
                       "mesh_to_truth_rms": (dist["mesh_to_truth"]["rms"] / size) if dist["mesh_to_truth"] else None}
    rep["acceptance"] = _acceptance(rep, m2t, t2m, size)
    return rep


def _acceptance(rep: dict, m2t: float, t2m: float, size: float) -> dict:
    clean = rep["faces"] > 0 and rep["non_manifold_edges"] == 0 and rep["misoriented_edges"] == 0
    ball = rep.get("empty_ball", {})
    ball_ok = ball.get("violations", 0) == 0 and ball.get("no_ball", 0) == 0
    return {
        "target": ACCEPTANCE_TARGET,
        "edge_manifold_and_oriented": bool(clean),
        "empty_balls": bool(ball_ok),
        "mesh_to_truth": bool(clean and m2t < 0.01 * size),
        "truth_to_mesh": bool(clean and t2m < 0.01 * size),
        "symmetric": bool(clean and max(m2t, t2m) < 0.01 * size),
    }


def _checked_colour_rows(name: str, values, n: int, *, linear: bool) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype.kind not in "uif" or (linear and arr.dtype.kind != "f"):
        raise TypeError(f"{name} must be {'float' if linear else 'uint8 or float'} colours, "
                        f"got dtype {arr.dtype}")
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
    return arr


def color_report(colors, truth, *, color_valid=None, vertices=None) -> dict:
    """How far measured vertex colours are from the true ones: CIEDE2000 per vertex.

    Parameters
    ----------
    colors : (n, 3) uint8 or float in [0, 1]
        Measured sRGB colours (8-bit, or 8-bit / 255 as :attr:`bpa.Mesh.colors` holds them).
    truth : (n, 3) float
        The true colour of each vertex in *linear* RGB, 0..1 (for example the colour the camera
        would have recorded at the nearest true surface point, or its albedo).
    color_valid : (n,) bool, optional
        False for vertices without a measured colour: counted, left out of the statistics.
    vertices : (k,) int, optional
        The vertices to judge (for a mesh: those its faces use); default all n.

    Returns
    -------
    dict
        ``vertices`` (judged), ``with_color``, ``without_color``, ``delta_e00``: ``mean``,
        ``median``, ``p95`` and ``max`` over the vertices with colour (None when there are
        none), ``target`` (:data:`COLOR_TARGET`) and ``meets_target``.

    Raises
    ------
    TypeError, ValueError
        Arrays of the wrong dtype or shape, indices out of range, colours out of range.

    Examples
    --------
    >>> grey = np.full((4, 3), 0.2158)  # linear 0.2158 is sRGB 128
    >>> color_report(np.full((4, 3), 128, np.uint8), grey)["delta_e00"]["max"] < 0.1
    True
    """
    c = np.asarray(colors)
    if c.ndim != 2:
        raise ValueError(f"colors must have shape (n, 3), got {c.shape}")
    n = len(c)
    c = _checked_colour_rows("colors", c, n, linear=False)
    t = _checked_colour_rows("truth", truth, n, linear=True)
    valid = np.ones(n, bool)
    if color_valid is not None:
        valid = np.asarray(color_valid)
        if valid.dtype != np.bool_ or valid.shape != (n,):
            raise TypeError(f"color_valid must be ({n},) bool, got {valid.dtype} {valid.shape}")
    idx = np.arange(n)
    if vertices is not None:
        idx = np.asarray(vertices)
        if idx.dtype.kind not in "iu" or idx.ndim != 1:
            raise TypeError(f"vertices must be a 1-D integer array, got {idx.dtype} {idx.shape}")
        if len(idx) and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"vertices must index 0..{n - 1}, got {idx.min()}..{idx.max()}")
    judged = idx[valid[idx]]
    out = {"vertices": int(len(idx)), "with_color": int(len(judged)),
           "without_color": int(len(idx) - len(judged)), "delta_e00": None,
           "target": COLOR_TARGET, "meets_target": False}
    if len(judged) == 0:
        return out
    de = delta_e_2000(srgb_to_lab(c[judged]), linear_to_lab(t[judged]))
    out["delta_e00"] = {"mean": float(de.mean()), "median": float(np.median(de)),
                        "p95": float(np.quantile(de, 0.95)), "max": float(de.max())}
    out["meets_target"] = bool(out["delta_e00"]["mean"] <= _COLOR_MEAN_MAX
                               and out["delta_e00"]["p95"] <= _COLOR_P95_MAX)
    return out
