"""The scan-to-mesh pipeline: what ``bpa demo`` does, as a few composable Python calls.

Data flows one way, each step a function whose output is the next one's input::

    place_object(mesh)            -> Placement        the object in mm, standing on the platform
    virtual_scan(placement, ...)  -> VirtualScan      frames -> stripe -> points per camera
    average(scan.clouds, ...)     -> AveragedCloud    the paper's reduced cloud P'
    paper_radius(averaged, c)     -> float            r = c * d(P'), d(P') = 2 min d(P_i)
    mesh_from_cloud(points, ...)  -> bpa.Mesh         Ball-Pivoting
    audit(mesh, truth)            -> dict             edges, holes, distances to the true surface

and :func:`scan_to_mesh` runs them all and writes the demo folder. This module is part of the
front door: it imports ``averaging``, ``triangulation`` and ``hardware`` inside its functions
only, and nothing in the Ball-Pivoting core imports it.

Example
-------
>>> from bpa.app.pipeline import scan_to_mesh                     # doctest: +SKIP
>>> result = scan_to_mesh(steps=400, out="demo")              # doctest: +SKIP
>>> result.report["distance"]["mesh_to_truth"]["hausdorff"]   # doctest: +SKIP
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bpa.audit import edge_report

__all__ = [
    "Placement", "VirtualScan", "DemoResult", "place_object", "virtual_scan", "average",
    "paper_radius", "mesh_from_cloud", "audit", "edge_report", "empty_ball_check", "surface_distances", "scan_to_mesh",
    "radius_experiment", "json_safe", "PAPER_C", "DEMO_FILES", "DEFAULT_STEPS", "PLACE_TOL_MM", "FIT_SIZE_MM", "MM_RANGE",
]

#: Steps per turn of ``bpa demo``: the laser lines are 2π·40/400 ≈ 0.63 mm apart on the pencil
#: holder's wall, less than the ball's diameter 2·2.5·d(P') ≈ 1.85 mm, so the ball can pivot
#: from one line to the next (at 100 steps they are 2.5 mm apart and BPA makes almost nothing).
DEFAULT_STEPS = 400

#: A mesh "already stands on the platform" when its lowest point is within this of y = 0 and the
#: centre of its bounding box within this of the rotation axis (x = z = 0), in mm.
PLACE_TOL_MM = 0.01

#: A mesh whose largest extent lies in this range (mm) is taken to be in millimetres as it is.
MM_RANGE = (10.0, 200.0)

#: Otherwise (units unknown: metres, unit-less models) it is scaled so that its largest extent is
#: this many mm: the size of the default pencil holder, which the virtual rig's cameras frame.
FIT_SIZE_MM = 100.0

#: Files of a finished demo folder (the scan's own scan.json and frames/ are there too).
DEMO_FILES = ("camera1.ply", "camera2.ply", "averaged.ply", "mesh.ply", "report.json", "preview.png")

_SAMPLES = ("bunny", "spot", "fandisk")

#: The two views of ``preview.png`` (azimuth, elevation in degrees): front-right and back-left,
#: from a little above, so that between them every side of the object is seen.
PREVIEW_VIEWS = ((30.0, 25.0), (210.0, 25.0))


# ----------------------------------------------------------------------------------------------
# results

@dataclass
class Placement:
    """The object to scan, in mm in the turntable frame, and how it got there.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The true surface as scanned: standing on y = 0, centred on the y axis.
    source : str
        What it was made from: ``"pencil holder (built-in)"``, a sample name or a file path.
    scale : float
        Factor applied to the input's coordinates (1.0 when it was used as it is).
    offset : (3,) float64
        Translation applied after scaling (mm).
    rule : str
        Which placement rule was applied, in words.
    """

    mesh: object
    source: str
    scale: float
    offset: np.ndarray
    rule: str

    @property
    def size(self) -> float:
        """Largest extent of the object's bounding box (mm): the "object size" of the 1 % target."""
        return float(np.max(self.mesh.extents))

    def as_dict(self) -> dict:
        lo, hi = self.mesh.bounds
        return {"source": self.source, "scale": float(self.scale),
                "offset_mm": [float(x) for x in self.offset], "rule": self.rule,
                "size_mm": self.size, "bounds_mm": [[float(x) for x in lo], [float(x) for x in hi]],
                "true_area_mm2": float(self.mesh.area), "true_faces": int(len(self.mesh.faces))}


@dataclass
class VirtualScan:
    """A virtual scan: one cloud per camera, and the truth it was taken of.

    Attributes
    ----------
    clouds : list of triangulation.CameraPoints
        Object frame, mm, with provenance (camera, frame, row, col).
    normals : list of (n_i, 3) float64
        Unit normals, facing the camera that saw each point.
    placement : Placement
    paths : list of Path
        ``out/camera1.ply``, ``out/camera2.ply``.
    timings : dict of str -> float
        The scan loop's seconds (``capture_s``, ``profiling_s``, ... ``total_s``).
    settings : dict
        steps, width, height, seed.
    """

    clouds: list
    normals: list
    placement: Placement
    paths: list
    timings: dict
    settings: dict

    @property
    def truth(self):
        return self.placement.mesh


@dataclass
class DemoResult:
    """Everything :func:`scan_to_mesh` made.

    Attributes
    ----------
    clouds : list of triangulation.CameraPoints
    averaged : averaging.AveragedCloud
    mesh : bpa.Mesh
        Faces index ``averaged.points``.
    truth : trimesh.Trimesh
        The true surface, in the same frame (mm).
    radius : float
        The ball radius used.
    report : dict
        What ``report.json`` holds.
    paths : dict of str -> Path
        The files written (empty when ``out`` was None).
    """

    clouds: list
    averaged: object
    mesh: object
    truth: object
    radius: float
    report: dict
    paths: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# validation helpers

def _positive_int(name, value, minimum=1):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _positive_float(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return v


def json_safe(obj):
    """``obj`` with every non-finite float (an empty mesh's infinite distance) replaced by None,
    so that ``json.dumps(..., allow_nan=False)`` writes strict JSON."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _say(progress, text):
    if progress:
        print(text, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------------
# steps

def place_object(mesh=None, *, scale=None) -> Placement:
    """The object to scan, in mm, standing on the platform centre.

    Rules, in this order:

    1. ``mesh=None``: the built-in pencil holder (already in place).
    2. ``scale`` given: coordinates × ``scale``, then rule 4's translation (unless the scaled mesh
       already stands, rule 3).
    3. A mesh that already stands on the platform (lowest point within :data:`PLACE_TOL_MM` of
       y = 0, bounding-box centre within :data:`PLACE_TOL_MM` of the axis) and whose largest
       extent is in :data:`MM_RANGE` is scanned where it is, so outputs compare to it in its own
       frame.
    4. Otherwise it is translated so that its lowest point is at y = 0 and the centre of its
       bounding box on the y axis; and, when its largest extent is outside :data:`MM_RANGE`
       (units unknown: the bundled bunny is in metres, spot and fandisk are unit-less), scaled
       first so that the largest extent is :data:`FIT_SIZE_MM` (the pencil holder's size, which
       the virtual cameras frame). The object is never rotated: y is up.

    Parameters
    ----------
    mesh : None, str, Path or trimesh.Trimesh
        ``None`` (pencil holder), a bundled sample name (``"bunny"``, ``"spot"``, ``"fandisk"``),
        a mesh file trimesh reads, or a mesh (not modified).
    scale : float, optional
        Explicit factor (e.g. 1000 for metres); turns off the automatic unit rule.

    Returns
    -------
    Placement

    Raises
    ------
    FileNotFoundError
        A path that does not exist (and is not a sample name).
    ValueError
        ``scale`` not positive, a file without triangles, a mesh of zero size.
    """
    import trimesh

    from hardware import load_object, pencil_holder

    if scale is not None:
        scale = _positive_float("scale", scale)
    if mesh is None:
        if scale is None:
            return Placement(pencil_holder(), "pencil holder (built-in)", 1.0, np.zeros(3),
                             "built-in object, already standing on the platform")
        tm, source = pencil_holder(), "pencil holder (built-in)"
    elif isinstance(mesh, trimesh.Trimesh):
        if len(mesh.faces) == 0:
            raise ValueError("mesh holds no triangles")
        tm, source = mesh, "trimesh.Trimesh"
    elif isinstance(mesh, (str, Path)):
        path = Path(mesh)
        if not path.exists() and str(mesh) in _SAMPLES:
            from bpa.samples import mesh_path

            path, source = mesh_path(str(mesh)), f"{mesh} (bundled sample)"
        else:
            source = str(path)
        tm = load_object(path, place=False)
    else:
        raise ValueError(f"mesh must be None, a path, a sample name or a trimesh.Trimesh, "
                         f"got {type(mesh).__name__}")
    v = np.asarray(tm.vertices, dtype=np.float64)
    faces = np.asarray(tm.faces, dtype=np.int64)
    if not np.isfinite(v).all():
        raise ValueError("mesh has non-finite vertex coordinates")
    extent = float(np.max(v.max(0) - v.min(0)))
    if not extent > 0:
        raise ValueError("mesh has zero size")
    if scale is None:
        if _stands(v) and MM_RANGE[0] <= extent <= MM_RANGE[1]:
            return Placement(trimesh.Trimesh(v.copy(), faces, process=False), source, 1.0,
                             np.zeros(3), f"already stands on the platform (within "
                                          f"{PLACE_TOL_MM} mm) and is {extent:.4g} mm: scanned where it is")
        if MM_RANGE[0] <= extent <= MM_RANGE[1]:
            factor, why = 1.0, f"taken as mm ({extent:.4g} mm)"
        else:
            factor = FIT_SIZE_MM / extent
            why = (f"largest extent {extent:.4g} is outside {MM_RANGE[0]:g}..{MM_RANGE[1]:g} mm: "
                   f"scaled by {factor:.6g} to {FIT_SIZE_MM:g} mm")
    else:
        factor, why = scale, f"scaled by {scale:g} (given)"
    v = v * factor
    if _stands(v):
        return Placement(trimesh.Trimesh(v, faces, process=False), source, factor, np.zeros(3),
                         why + "; already stands on the platform: not moved")
    lo, hi = v.min(0), v.max(0)
    offset = -np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    return Placement(trimesh.Trimesh(v + offset, faces, process=False), source, factor, offset,
                     why + "; moved to stand on the platform centre (min y = 0, bbox centre on the axis)")


def _stands(v: np.ndarray) -> bool:
    lo, hi = v.min(0), v.max(0)
    return bool(abs(lo[1]) <= PLACE_TOL_MM and abs((lo[0] + hi[0]) / 2) <= PLACE_TOL_MM
                and abs((lo[2] + hi[2]) / 2) <= PLACE_TOL_MM)


def virtual_scan(mesh=None, *, steps: int = DEFAULT_STEPS, out, width: int = 1280, height: int = 960,
                 seed: int = 0, scale=None, progress: bool = False, force: bool = False,
                 resume: bool = False) -> VirtualScan:
    """Scan an object on the virtual two-camera rig (:func:`hardware.scan`).

    Parameters
    ----------
    mesh : None, str, Path, trimesh.Trimesh or Placement
        What :func:`place_object` takes, or its result.
    steps : int
        Platform steps per turn (> 0).
    out : str or Path
        Folder for the scan (``camera1.ply``, ``camera2.ply``, ``scan.json``, ``frames/``).
    width, height : int
        Image size (>= 16).
    seed : int
        Sensor-noise seed.
    scale : float, optional
        See :func:`place_object` (ignored when ``mesh`` is a Placement).
    progress, force, resume : bool
        Passed to :func:`hardware.scan`; a finished scan in ``out`` is refused without ``force``.

    Returns
    -------
    VirtualScan
    """
    from dataclasses import asdict

    from hardware import scan, virtual_rig

    steps = _positive_int("steps", steps)
    width = _positive_int("width", width, 16)
    height = _positive_int("height", height, 16)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    if out is None:
        raise ValueError("out must be a folder for the scan")
    placement = mesh if isinstance(mesh, Placement) else place_object(mesh, scale=scale)
    rig = virtual_rig(mesh=placement.mesh, width=width, height=height, seed=int(seed))
    res = scan(rig, steps=steps, out=out, progress=progress, resume=resume, force=force)
    return VirtualScan(list(res.clouds), list(res.normals), placement, list(res.paths),
                       {k: float(v) for k, v in asdict(res.timings).items()},
                       {"steps": steps, "width": width, "height": height, "seed": int(seed)})


def _points_of(cloud):
    return np.asarray(getattr(cloud, "points", cloud), dtype=np.float64)


def average(clouds, normals=None, *, method=None, region_size=None):
    """The paper's averaging routine on the cameras' clouds (:func:`averaging.average_clouds`).

    Parameters
    ----------
    clouds : sequence of (n_i, 3) arrays or triangulation.CameraPoints
        One per camera, same world frame, at least one.
    normals : sequence of (n_i, 3) arrays, optional
    method : {"match", "pairs", "grid"}, optional
        Default: the averaging package's default (``"match"``).
    region_size : float, optional
        Default: the paper's reading s = min d(P_i).

    Returns
    -------
    averaging.AveragedCloud
    """
    from averaging import average_clouds

    if clouds is None or len(clouds) == 0:
        raise ValueError("clouds must hold at least one cloud")
    kw = {} if method is None else {"method": method}
    return average_clouds([_points_of(c) for c in clouds], normals=normals, region_size=region_size, **kw)


def paper_radius(averaged, c: float = 2.5, *, d: str = "estimate") -> float:
    """Ball radius r = c · d(P') for an averaged cloud.

    Parameters
    ----------
    averaged : averaging.AveragedCloud
    c : float
        The paper's constant (2.5, its best value in set (a)).
    d : {"estimate", "measured"}
        ``"estimate"`` (default, the paper's): d(P') = 2 · min d(P_i). ``"measured"``: the mean
        nearest-neighbour distance of the averaged points (about half the estimate on our scans,
        because points along one laser line are much closer than the lines are apart).
    """
    from averaging import ball_radius

    c = _positive_float("c", c)
    if d == "estimate":
        value = averaged.d_estimate
    elif d == "measured":
        value = averaged.d_measured
    else:
        raise ValueError(f"d must be 'estimate' or 'measured', got {d!r}")
    if not value > 0:
        raise ValueError(f"d(P') ({d}) is {value}: the averaged cloud has no spacing to take r from")
    return float(ball_radius(c, value))


def mesh_from_cloud(points, *, normals=None, radius=None, c: float = 2.5, workers=None,
                    progress: bool = False):
    """Ball-Pivoting on a cloud: :func:`bpa.reconstruct` with one radius.

    Parameters
    ----------
    points : (n, 3) array_like or averaging.AveragedCloud
        An AveragedCloud brings its own normals and, without ``radius``, the paper's radius
        c · 2 · min d(P_i).
    normals : (n, 3) array_like, optional
    radius : float, optional
        Default: c · d(P') for an AveragedCloud, c · d(P) (mean nearest-neighbour distance)
        otherwise.
    c : float

    Returns
    -------
    bpa.Mesh
    """
    from bpa.pivoting import reconstruct

    c = _positive_float("c", c)
    if hasattr(points, "d_estimate"):
        if radius is None:
            radius = paper_radius(points, c)
        if normals is None:
            normals = points.normals
        points = points.points
    if radius is not None:
        radius = _positive_float("radius", radius)
        return reconstruct(points, radius, normals=normals, workers=workers, progress=progress)
    return reconstruct(points, normals=normals, radius_factor=c, workers=workers, progress=progress)


def _point_to_mesh(points, triangles, k=16):
    """Distance from each point to a mesh of small triangles: exact distance to the k triangles
    with the nearest centroids (an upper bound of the true distance, equal to it unless a
    triangle more than k centroids away is nearer; fine for meshes of near-even small faces)."""
    import trimesh
    from scipy.spatial import cKDTree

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

    ``mesh_to_truth``: ``samples`` points drawn uniformly on the reconstruction (seed ``seed``),
    each one's exact distance to the true surface (``trimesh.proximity``). ``truth_to_mesh``:
    ``samples`` points on the true surface (seed ``seed + 1``) to the reconstruction. Each as
    mean, RMS, Hausdorff (the largest sampled distance: a sampled estimate) and 99th percentile.
    ``covered_fraction``: the share of the truth samples within ``cover_tol`` (default 0.5 % of
    the object's size) of the reconstruction.
    """
    import trimesh

    samples = _positive_int("samples", samples, 100)
    tm = mesh.to_trimesh(drop_unused=True) if hasattr(mesh, "stats") else mesh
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


def empty_ball_check(mesh, *, sample: int = 5000, seed: int = 0) -> dict:
    """Check Ball-Pivoting's guarantee on a sample of faces: the ball of the face's radius
    (``mesh.face_radius``) through its three vertices, on its normal side, holds no input point.

    Returns
    -------
    dict
        ``checked`` faces, ``violations`` (faces whose ball holds a point, 1e-7 relative slack),
        ``no_ball`` (faces whose circumradius exceeds their radius: cannot be a BPA face); see
        :func:`bpa.audit.empty_ball_check`.
    """
    from bpa.audit import empty_ball_check as check

    return check(mesh.vertices, mesh.faces, np.asarray(mesh.face_radius, dtype=np.float64),
                 sample=sample, seed=seed)


def audit(mesh, truth, *, samples: int = 20_000, seed: int = 0) -> dict:
    """How good a reconstruction is: edges, holes, area, distances to the true surface.

    Parameters
    ----------
    mesh : bpa.Mesh or trimesh.Trimesh
    truth : trimesh.Trimesh
        The true surface in the same frame.
    samples, seed : int
        Surface samples per direction and their seed (see :func:`surface_distances`).

    Returns
    -------
    dict
        :func:`edge_report`'s keys, ``area_mm2``, ``true_area_mm2``, ``area_fraction``,
        ``object_size_mm`` (largest bounding-box extent of the truth), ``distance`` (both
        directions, see :func:`surface_distances`), ``hausdorff`` (the larger of the two),
        ``relative`` (the Hausdorff distances / object size), ``empty_ball`` (for a bpa.Mesh:
        :func:`empty_ball_check` on 5000 sampled faces) and ``acceptance``: the issue's
        target, Hausdorff < 1 % of the object size, no non-manifold edges, consistently oriented,
        checked for each direction.
    """
    tm = mesh.to_trimesh(drop_unused=True) if hasattr(mesh, "stats") else mesh
    rep = edge_report(np.asarray(tm.faces))
    if hasattr(mesh, "face_radius"):
        rep["empty_ball"] = empty_ball_check(mesh, seed=seed)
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
    clean = rep["faces"] > 0 and rep["non_manifold_edges"] == 0 and rep["misoriented_edges"] == 0
    ball_ok = rep.get("empty_ball", {}).get("violations", 0) == 0 and rep.get("empty_ball", {}).get("no_ball", 0) == 0
    rep["acceptance"] = {
        "target": "Hausdorff distance < 1 % of the object size, no non-manifold edges, consistently oriented",
        "edge_manifold_and_oriented": bool(clean),
        "empty_balls": bool(ball_ok),
        "mesh_to_truth": bool(clean and m2t < 0.01 * size),
        "truth_to_mesh": bool(clean and t2m < 0.01 * size),
        "symmetric": bool(clean and max(m2t, t2m) < 0.01 * size),
    }
    return rep


# ----------------------------------------------------------------------------------------------
# the paper's experiment

#: The paper's constants c of Table 1.
PAPER_C = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)


def radius_experiment(clouds, normals, truth, *, cs=PAPER_C, d: str = "estimate", method=None,
                      samples: int = 10_000, seed: int = 0, keep_meshes: bool = False,
                      progress: bool = False) -> dict:
    """The paper's experiment sets (a) and (b) on one scan (Koyuncu & Küllü, Section 6, Table 1).

    Set (a): BPA on the averaged cloud P' with r = c · d(P'); set (b): BPA on the plain union
    P = P1 ∪ P2 with r = c · d(P), for every c in ``cs``. Each mesh is audited against the truth.

    Parameters
    ----------
    clouds : sequence of (n_i, 3) arrays or triangulation.CameraPoints
    normals : sequence of (n_i, 3) arrays
        Per-point normals (the scan's, facing the camera).
    truth : trimesh.Trimesh
    cs : sequence of float
        The constants c (default the paper's 1, 1.5, ..., 4).
    d : {"estimate", "measured"}
        d(P') of set (a): the paper's 2 · min d(P_i) (default) or measured on P'.
    method : str, optional
        Averaging method.
    samples, seed : int
        Surface samples per direction for the distances.
    keep_meshes : bool
        Keep every mesh in the rows (``"mesh"``), e.g. to render them.

    Returns
    -------
    dict
        ``d`` (d(P1), d(P2), d(P), d(P') estimate and measured), ``points`` (|P1|, |P2|, |P|,
        |P'|), ``averaged`` (the AveragedCloud), ``rows``: one dict per (set, c) with ``set``,
        ``c``, ``r``, :func:`audit`'s numbers and ``seconds``.
    """
    from averaging import average_minimum_distance

    if d not in ("estimate", "measured"):
        raise ValueError(f"d must be 'estimate' or 'measured', got {d!r}")
    cs = [_positive_float("cs", x) for x in cs]
    if not cs:
        raise ValueError("cs must hold at least one constant c")
    if normals is None or len(normals) != len(clouds):
        raise ValueError("normals must hold one (n_i, 3) array per cloud")
    pts = [_points_of(x) for x in clouds]
    av = average(pts, normals, method=method)
    union = np.concatenate(pts)
    union_normals = np.concatenate([np.asarray(n, np.float64) for n in normals])
    d_union = float(average_minimum_distance(union))
    d_a = float(av.d_estimate if d == "estimate" else av.d_measured)
    rows = []
    for name, cloud, nrm, dval in (("a", av.points, av.normals, d_a), ("b", union, union_normals, d_union)):
        for c in cs:
            r = c * dval
            _say(progress, f"set ({name}) c = {c:g}: r = {r:.4g} mm on {len(cloud)} points")
            t = time.perf_counter()
            m = mesh_from_cloud(cloud, normals=nrm, radius=r)
            dt = time.perf_counter() - t
            row = {"set": name, "c": c, "r": float(r), "seconds": dt}
            row.update(audit(m, truth, samples=samples, seed=seed))
            if keep_meshes:
                row["mesh"] = m
            rows.append(row)
    return {"d": {**{f"P{i + 1}": float(x) for i, x in enumerate(av.d_clouds)}, "P": d_union,
                  "P_prime_estimate": float(av.d_estimate), "P_prime_measured": float(av.d_measured),
                  "set_a_uses": d},
            "points": {**{f"P{i + 1}": len(p) for i, p in enumerate(pts)}, "P": len(union),
                       "P_prime": int(len(av.points))},
            "region_size": float(av.region_size), "averaged": av, "rows": rows}


# ----------------------------------------------------------------------------------------------
# the whole flow

def _check_demo_out(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file, not a folder")
    if not out.exists():
        return
    if force:
        # A run that stops half-way must not leave an older report.json that looks finished.
        if (out / "report.json").exists():
            (out / "report.json").unlink()
        return
    if (out / "report.json").exists():
        raise FileExistsError(f"out {str(out)!r} already holds a finished demo (report.json); pass "
                              f"--force (force=True) to overwrite it, or choose another folder")
    present = [name for name in DEMO_FILES + ("scan.json",) if (out / name).exists()]
    if present:
        raise FileExistsError(f"out {str(out)!r} holds files of an earlier run ({', '.join(present)}); "
                              f"pass --force (force=True) to overwrite them, or choose another folder")


def scan_to_mesh(mesh=None, *, steps: int = DEFAULT_STEPS, out=None, c: float = 2.5,
                 d: str = "estimate", method=None, width: int = 1280, height: int = 960, seed: int = 0,
                 scale=None, samples: int = 20_000, preview: bool = True, progress: bool = False,
                 force: bool = False) -> DemoResult:
    """Scan an object on the virtual rig and turn it into a mesh: what ``bpa demo`` does.

    Stages: place the object (:func:`place_object`), scan it (:func:`virtual_scan`), average the
    two clouds (:func:`average`), Ball-Pivoting with r = c · d(P') (:func:`paper_radius`,
    :func:`mesh_from_cloud`), audit against the true surface (:func:`audit`), and, with ``out``,
    write ``camera1.ply``, ``camera2.ply`` (the scan's), ``averaged.ply`` (with per-camera counts
    ``count_0``, ``count_1``), ``mesh.ply``, ``report.json`` and ``preview.png``.

    Parameters
    ----------
    mesh : None, str, Path or trimesh.Trimesh
        See :func:`place_object`; default the pencil holder.
    steps : int
        Platform steps per turn (default :data:`DEFAULT_STEPS`).
    out : str or Path, optional
        Output folder. A folder that holds a finished demo (or files of an earlier run) is
        refused unless ``force``; checked before any work. ``None``: work in a temporary folder
        and write nothing.
    c : float
        Ball radius constant (2.5, the paper's best).
    d : {"estimate", "measured"}
        Which d(P') (see :func:`paper_radius`); the paper's estimate by default.
    method : str, optional
        Averaging method (default ``"match"``).
    width, height, seed, scale
        See :func:`virtual_scan`.
    samples : int
        Surface samples per direction for the distances.
    preview : bool
        Render ``preview.png``.
    progress : bool
        Print each stage and show progress bars (stderr).
    force : bool

    Returns
    -------
    DemoResult

    Raises
    ------
    ValueError
        A bad argument (named in the message).
    FileExistsError
        ``out`` holds a finished demo or an earlier run's files and ``force`` is false.
    """
    import tempfile

    steps = _positive_int("steps", steps)
    c = _positive_float("c", c)
    if d not in ("estimate", "measured"):
        raise ValueError(f"d must be 'estimate' or 'measured', got {d!r}")
    samples = _positive_int("samples", samples, 100)
    t_all = time.perf_counter()
    timings = {}
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="bpa-demo-")
        folder = Path(tmp.name)
    else:
        folder = Path(out)
        _check_demo_out(folder, force)
    try:
        t = time.perf_counter()
        placement = place_object(mesh, scale=scale)
        timings["place"] = time.perf_counter() - t
        _say(progress, f"[1/5] scan: {placement.source}, {placement.size:.1f} mm, {steps} steps, "
                       f"2 cameras {width}x{height}")
        t = time.perf_counter()
        vs = virtual_scan(placement, steps=steps, out=folder, width=width, height=height, seed=seed,
                          progress=progress, force=force)
        timings["scan"] = time.perf_counter() - t
        n = [len(cl) for cl in vs.clouds]
        if sum(n) < 3:
            raise ValueError(f"the scan found {sum(n)} points: is the object in the cameras' view? "
                             f"(placement: {placement.rule})")
        _say(progress, f"      {n[0]} + {n[1]} points in {timings['scan']:.1f} s")

        _say(progress, "[2/5] average the two clouds")
        t = time.perf_counter()
        av = average(vs.clouds, vs.normals, method=method)
        timings["average"] = time.perf_counter() - t
        from averaging import average_minimum_distance

        t = time.perf_counter()
        d_union = float(average_minimum_distance(np.concatenate([_points_of(x) for x in vs.clouds])))
        timings["d_union"] = time.perf_counter() - t
        radius = paper_radius(av, c, d=d)
        _say(progress, f"      P' = {len(av.points)} points, s = {av.region_size:.4g}, d(P') = "
                       f"{av.d_estimate:.4g} (2 min d(P_i)), measured {av.d_measured:.4g}; "
                       f"r = {c:g} * {d} = {radius:.4g} mm")

        _say(progress, "[3/5] Ball-Pivoting")
        t = time.perf_counter()
        m = mesh_from_cloud(av.points, normals=av.normals, radius=radius, progress=progress)
        timings["reconstruct"] = time.perf_counter() - t
        _say(progress, f"      {m.n_faces} faces in {timings['reconstruct']:.1f} s")

        _say(progress, "[4/5] audit against the true surface")
        t = time.perf_counter()
        aud = audit(m, placement.mesh, samples=samples, seed=seed)
        timings["audit"] = time.perf_counter() - t
        dist = aud["distance"]
        if dist["mesh_to_truth"]:
            _say(progress, f"      mesh->truth Hausdorff {dist['mesh_to_truth']['hausdorff']:.3g} mm, "
                           f"RMS {dist['mesh_to_truth']['rms']:.3g} mm; truth->mesh Hausdorff "
                           f"{dist['truth_to_mesh']['hausdorff']:.3g} mm (object {aud['object_size_mm']:.1f} mm)")

        report = {
            "format": "bpa-demo/1",
            "object": placement.as_dict(),
            "scan": dict(vs.settings, points={f"camera{i + 1}": k for i, k in enumerate(n)},
                         points_total=int(sum(n)), timings_s=vs.timings),
            "averaging": {
                "method": av.method, "region_size": float(av.region_size), "max_shift": float(av.max_shift),
                "points": int(len(av.points)), "merged_points": int(np.count_nonzero(av.merged)),
                "d": {**{f"P{i + 1}": float(x) for i, x in enumerate(av.d_clouds)}, "P": d_union,
                      "P_prime_estimate": float(av.d_estimate), "P_prime_measured": float(av.d_measured)},
            },
            "ball": {"c": c, "d": d, "d_value": float(av.d_estimate if d == "estimate" else av.d_measured),
                     "radii": [float(r) for r in m.stats.radii],
                     "rule": f"r = c * d(P'), d(P') = {'2 * min d(P_i) (the paper)' if d == 'estimate' else 'measured'}"},
            "mesh": {k: v for k, v in aud.items() if k not in ("distance",)},
            "distance": aud["distance"],
            "bpa_stats": m.stats.as_dict(),
        }
        paths = {}
        if out is not None:
            from bpa.io import write_points

            t = time.perf_counter()
            paths["camera1.ply"], paths["camera2.ply"] = vs.paths[0], vs.paths[1]
            props = {f"count_{i}": av.counts[:, i].astype(np.int32) for i in range(av.counts.shape[1])}
            paths["averaged.ply"] = write_points(folder / "averaged.ply", av.points, av.normals, props,
                                                 force=True)
            paths["mesh.ply"] = Path(m.save(folder / "mesh.ply", force=True))
            timings["write"] = time.perf_counter() - t
            if preview:
                _say(progress, "[5/5] preview.png")
                t = time.perf_counter()
                from bpa.app.preview import save_preview

                title = [f"{placement.source}: {m.n_faces} faces, r = {radius:.3g} mm",
                         f"mesh->truth Hausdorff {dist['mesh_to_truth']['hausdorff']:.3g} mm, "
                         f"RMS {dist['mesh_to_truth']['rms']:.3g} mm" if dist["mesh_to_truth"] else "empty mesh",
                         "orange: back side, seen through holes"]
                paths["preview.png"] = save_preview(m, folder / "preview.png", title=title, force=True,
                                                    views=PREVIEW_VIEWS, width=560, height=600)
                timings["preview"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - t_all
        report["timings_s"] = {k: float(v) for k, v in timings.items()}
        if out is not None:
            paths["report.json"] = folder / "report.json"
            (folder / "report.json").write_text(json.dumps(json_safe(report), indent=1, allow_nan=False) + "\n")
        return DemoResult(vs.clouds, av, m, placement.mesh, radius, report, paths)
    finally:
        if tmp is not None:
            tmp.cleanup()
