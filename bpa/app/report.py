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
           "COLOR_TARGET", "distances_to_truth", "confidence_report", "vertex_report", "FAR_MM"]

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


def distances_to_truth(points, truth) -> np.ndarray:
    """The exact distance of each point to the true surface (``trimesh.proximity``).

    Parameters
    ----------
    points : (n, 3) array_like of float
    truth : trimesh.Trimesh

    Returns
    -------
    (n,) float64
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0)
    _, dist, _ = trimesh.proximity.closest_point(truth, pts)
    return np.asarray(dist, dtype=np.float64)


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
    da = distances_to_truth(a, truth)
    db = _point_to_mesh(np.asarray(b), np.asarray(tm.triangles))
    return {"samples": samples, "mesh_to_truth": _stats(da), "truth_to_mesh": _stats(db),
            "covered_fraction": float(np.mean(db <= cover_tol)), "cover_tol_mm": float(cover_tol)}


def empty_ball_check(mesh: Mesh, *, sample: int = 5000, seed: int = 0, tree=None, keep=None) -> dict:
    """Check Ball-Pivoting's guarantee on a sample of a mesh's faces: the ball of the face's
    radius (``mesh.face_radius``) through its three vertices, on its normal side, holds no
    input point.

    Parameters
    ----------
    mesh : bpa.Mesh
    sample, seed : int
        How many faces to check, and the seed that picks them.
    tree : scipy.spatial.cKDTree, optional
        A tree over ``mesh.vertices`` (over the kept ones, with ``keep``), reused when several
        meshes share one cloud.
    keep : (n,) bool, optional
        The points the reconstruction kept (``bpa.reconstruct``'s ``max_sigma`` leaves the
        others out, and its guarantee holds among the kept points): the balls are checked
        against these only. Default every vertex.

    Returns
    -------
    dict
        ``checked`` faces, ``violations`` (faces whose ball holds a point, 1e-7 relative slack),
        ``no_ball`` (faces whose circumradius exceeds their radius: cannot be a BPA face); see
        :func:`bpa.audit.empty_ball_check`.
    """
    points, faces = mesh.vertices, mesh.faces
    if keep is not None:
        keep = np.asarray(keep)
        if keep.dtype != np.bool_ or keep.shape != (len(points),):
            raise TypeError(f"keep must be ({len(points)},) bool, got {keep.dtype} {keep.shape}")
        if not keep[faces].all():
            raise ValueError("keep leaves out a vertex that a face uses")
        renumber = np.cumsum(keep) - 1   # a kept vertex's index among the kept points
        points, faces = points[keep], renumber[faces]
    return _check_faces(points, faces, np.asarray(mesh.face_radius, dtype=np.float64),
                        sample=sample, seed=seed, tree=tree)


def mesh_report(mesh, truth, *, samples: int = 20_000, seed: int = 0, tree=None, keep=None) -> dict:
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
    keep : (n,) bool, optional
        For a bpa.Mesh made with ``max_sigma``: the points it kept (see :func:`empty_ball_check`).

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
        rep["empty_ball"] = empty_ball_check(mesh, seed=seed, tree=tree, keep=keep)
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


#: The distance to the truth beyond which a point or mesh vertex counts as far (mm): ten times
#: the demo's mean error, the spikes that the Hausdorff distance sees.
FAR_MM = 0.2


def _checked_distances(distances, n: int) -> np.ndarray:
    d = np.asarray(distances)
    if d.dtype.kind not in "iuf":
        raise TypeError(f"distances must hold real numbers, got dtype {d.dtype}")
    if d.shape != (n,):
        raise ValueError(f"distances must have shape ({n},), one per point, got {d.shape}")
    if not (np.isfinite(d).all() and (d >= 0).all()):
        raise ValueError("distances must be finite and >= 0")
    return d.astype(np.float64)


def _far_mm(far_mm) -> float:
    if isinstance(far_mm, bool) or not isinstance(far_mm, (int, float, np.integer, np.floating)) \
            or not math.isfinite(far_mm) or far_mm <= 0:
        raise ValueError(f"far_mm must be a finite number > 0, got {far_mm!r}")
    return float(far_mm)


def confidence_report(points, sigma, truth=None, *, distances=None, bins: int = 10,
                      far_mm: float = FAR_MM) -> dict:
    """Does sigma predict the error? The points sorted by sigma into bins (deciles by default),
    each bin's measured distance to the true surface against its predicted sigma.

    Parameters
    ----------
    points : (n, 3) array_like of float
        For example an averaged cloud's points (mm).
    sigma : (n,) array_like of float
        Each point's predicted standard deviation (mm), finite and > 0.
    truth : trimesh.Trimesh, optional
        The true surface; not needed when ``distances`` is given.
    distances : (n,) array_like of float, optional
        Each point's distance to the true surface, when already measured
        (:func:`distances_to_truth`).
    bins : int
        How many bins of (near) equal count, 1 ... n; the best (smallest sigma) first.
    far_mm : float
        A point farther than this from the truth counts as far (default :data:`FAR_MM`).

    Returns
    -------
    dict
        ``points``, ``bins``, ``far_mm`` and ``rows``: per bin ``points``, ``sigma_min``,
        ``sigma_max``, ``sigma_rms`` (the RMS predicted sigma), ``error_rms``, ``error_p95``,
        ``error_max`` (distances to the truth, mm), ``ratio`` (``sigma_rms / error_rms``: 1
        where sigma is right, above 1 where it is pessimistic; None for an error of 0) and
        ``far_fraction`` (share farther than ``far_mm``). ``worst_to_best``: the last bin's
        ``error_rms`` over the first's (None when the first is 0).

    Raises
    ------
    TypeError, ValueError
        Arrays of the wrong dtype or shape, sigma not finite or <= 0, bins outside 1 ... n,
        neither ``truth`` nor ``distances``.

    Examples
    --------
    >>> flat = trimesh.creation.box(extents=(100.0, 100.0, 1.0))
    >>> pts = np.zeros((4, 3)); pts[:, 2] = [0.5, 0.5, 0.6, 0.9]   # 0, 0, 0.1, 0.4 mm off
    >>> rows = confidence_report(pts, [0.01, 0.02, 0.1, 0.3], flat, bins=2)["rows"]
    >>> [round(r["error_rms"], 3) for r in rows], [r["far_fraction"] for r in rows]
    ([0.0, 0.292], [0.0, 0.5])
    """
    pts = np.asarray(points)
    if pts.dtype.kind not in "iuf" or pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be an (n, 3) array of real numbers, got {pts.dtype} {pts.shape}")
    n = len(pts)
    sig = np.asarray(sigma)
    if sig.dtype.kind not in "iuf":
        raise TypeError(f"sigma must hold real numbers, got dtype {sig.dtype}")
    if sig.shape != (n,):
        raise ValueError(f"sigma must have shape ({n},), one per point, got {sig.shape}")
    if not (np.isfinite(sig).all() and (sig > 0).all()):
        raise ValueError("sigma must be finite and > 0")
    bins = positive_int("bins", bins, 1, max(n, 1))
    far_mm = _far_mm(far_mm)
    if distances is None:
        if truth is None:
            raise ValueError("give the truth or the points' distances to it")
        distances = distances_to_truth(pts, truth)
    dist = _checked_distances(distances, n)
    order = np.argsort(sig, kind="stable")
    rows = [_bin_row(sig[idx].astype(np.float64), dist[idx], far_mm)
            for idx in np.array_split(order, bins)]
    first, last = rows[0]["error_rms"], rows[-1]["error_rms"]
    return {"points": int(n), "bins": int(bins), "far_mm": far_mm, "rows": rows,
            "worst_to_best": (last / first) if first > 0 else None}


def _bin_row(sig: np.ndarray, dist: np.ndarray, far_mm: float) -> dict:
    """One row of :func:`confidence_report`: a bin's predicted sigma against its measured error."""
    error_rms = float(np.sqrt(np.mean(dist * dist)))
    sigma_rms = float(np.sqrt(np.mean(sig * sig)))
    return {"points": int(len(sig)), "sigma_min": float(sig.min()), "sigma_max": float(sig.max()),
            "sigma_rms": sigma_rms, "error_rms": error_rms,
            "error_p95": float(np.quantile(dist, 0.95)), "error_max": float(dist.max()),
            "ratio": (sigma_rms / error_rms) if error_rms > 0 else None,
            "far_fraction": float(np.mean(dist > far_mm))}


def vertex_report(distances, *, used=None, far_mm: float = FAR_MM) -> dict:
    """How far a mesh's vertices lie from the truth: the spikes that the Hausdorff distance sees.

    Parameters
    ----------
    distances : (k,) array_like of float
        The distance to the true surface of each judged vertex (:func:`distances_to_truth`):
        every vertex the faces use, or a seeded sample of them.
    used : int, optional
        How many vertices the faces use (default k: every one judged).
    far_mm : float
        A vertex farther than this counts as far (default :data:`FAR_MM`).

    Returns
    -------
    dict
        ``used``, ``judged`` (k), ``far`` (judged vertices farther than ``far_mm``),
        ``far_fraction`` (of the judged; 0 when none is judged), ``far_mm`` and ``max_mm`` (the
        farthest judged vertex; 0 when none is).

    Raises
    ------
    TypeError, ValueError
        ``distances`` not real numbers >= 0; ``used`` below k; a bad ``far_mm``.

    Examples
    --------
    >>> vertex_report([0.01, 0.05, 0.3, 0.02])["far_fraction"]
    0.25
    """
    d = np.asarray(distances)
    if d.ndim != 1:
        raise ValueError(f"distances must be one-dimensional, got shape {d.shape}")
    d = _checked_distances(d, len(d))
    used = len(d) if used is None else positive_int("used", used, len(d))
    far_mm = _far_mm(far_mm)
    far = int(np.count_nonzero(d > far_mm))
    return {"used": int(used), "judged": int(len(d)), "far": far,
            "far_fraction": far / len(d) if len(d) else 0.0, "far_mm": far_mm,
            "max_mm": float(d.max()) if len(d) else 0.0}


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
