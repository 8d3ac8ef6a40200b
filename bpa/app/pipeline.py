"""The scan-to-mesh pipeline: what ``bpa demo`` does, as a few composable Python calls.

Data flows one way, each step a function whose output is the next one's input::

    hardware.place_object(mesh)   -> hardware.Placement   the object in mm, on the platform
    virtual_scan(placement, ...)  -> VirtualScan          frames -> stripe -> points per camera
    average(scan.clouds, ...)     -> AveragedCloud        the paper's reduced cloud P'
    paper_radius(averaged, c)     -> float                r = c * d(P'), d(P') = 2 min d(P_i)
    crease_radius(res, d, c)      -> float or None        the smaller ball first, for sharp creases
    resolution_check(scan, r)     -> dict                 does the ball bridge the laser lines?
    mesh_from_cloud(points, ...)  -> bpa.Mesh             Ball-Pivoting
    report.mesh_report(mesh, truth) -> dict               edges, holes, distances to the truth

and :func:`scan_to_mesh` runs them all and writes the demo folder. Each public function checks
its arguments once; :func:`scan_to_mesh` checks all of its own up front and hands the stages
typed objects (``triangulation.CameraPoints``, ``averaging.AveragedCloud``) that they do not
check again.

Example
-------
>>> from bpa.app.pipeline import scan_to_mesh                 # doctest: +SKIP
>>> result = scan_to_mesh(steps=400, out="demo")              # doctest: +SKIP
>>> result.report["distance"]["mesh_to_truth"]["hausdorff"]   # doctest: +SKIP
"""
from __future__ import annotations

import json
import math
import sys
import tempfile
import time
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from averaging import AveragedCloud, average_clouds, ball_radius
from bpa import Mesh, estimate_normals, reconstruct
from bpa.app._checks import d_choice, integer, positive_float, positive_int
from bpa.app._config import DEFAULT_STEPS
from bpa.app.preview import save_preview
from bpa.app.report import (COLOR_TARGET, color_report, confidence_report, distances_to_truth, mesh_report,
                            vertex_report)
from bpa.colour import linear_to_srgb, srgb_to_linear
from bpa.io import PointData, json_safe, read_points, write_points
from bpa.radii import ResolutionWarning, auto_radii, bridged_gap, bridging_radius, normal_neighbours
from bpa.spacing import mean_spacing
from hardware import Placement, load_scan, place_object, scan, virtual_rig
from hardware.scan_loop import ScanResolution
from hardware.limits import MAX_IMAGE_SIDE, MAX_STEPS
from triangulation import CameraPoints


__all__ = [
    "VirtualScan", "ScanClouds", "ScanColors", "DemoResult", "virtual_scan", "read_scan_clouds",
    "read_scan_colors", "point_colors", "average", "paper_radius", "resolution_check", "mesh_from_cloud",
    "scan_to_mesh", "say", "DEMO_FILES", "DEFAULT_STEPS", "PREVIEW_VIEWS", "AUTO", "NO_COLOR",
    "mesh_colors", "write_averaged", "color_audit", "read_scan_sigma", "sigma_property", "WEIGHTS",
    "SIGMA_PROPERTY", "SIGMA_FACTOR", "PAPER", "CREASE_FACTOR", "crease_radius", "weighting_shift",
]

#: The ``radius`` that asks for radii fitted to the scan's resolution (:func:`bpa.radii.auto_radii`).
AUTO = "auto"

#: The ``radius`` of :func:`scan_to_mesh` that asks for the paper's one ball, r = c · d(P'), alone.
PAPER = "paper"

#: The demo's first, smaller ball: r = CREASE_FACTOR · d(P'), before the paper's c · d(P'), where
#: it bridges the scan's laser lines (:func:`crease_radius`). Across a sharp crease a face's chord
#: cuts below the surface by about its edge length times the crease's turn; the smaller ball makes
#: shorter edges there, and the paper's ball after it fills what the smaller one left
#: (Bernardini et al. 1999, section 5). docs/accuracy.md, "Sharp creases", measures the choice.
CREASE_FACTOR = 1.5

#: Files of a finished demo folder (the scan's own scan.json and frames/ are there too).
DEMO_FILES = ("camera1.ply", "camera2.ply", "averaged.ply", "mesh.ply", "report.json", "preview.png")

#: The two views of ``preview.png`` (azimuth, elevation in degrees): front-right and back-left,
#: from a little above, so that between them every side of the object is seen.
PREVIEW_VIEWS = ((30.0, 25.0), (210.0, 25.0))

#: The sRGB colour a mesh file gives a vertex that has no colour (no camera sampled one): a
#: neutral mid grey, never a colour taken from elsewhere. The report counts these vertices.
NO_COLOR = (128, 128, 128)

#: The per-point property of a point PLY that marks which colours are valid (uchar 0/1).
COLOR_VALID_PROPERTY = "color_valid"

#: The per-point property of a point PLY that holds each point's predicted standard deviation
#: (mm, float): the scan's camera clouds and ``averaged.ply`` carry it (docs/confidence.md).
SIGMA_PROPERTY = "sigma"

#: How the averaging weighs the members of a merged point: ``"sigma"`` (the default) by inverse
#: variance, 1/sigma², where every camera cloud carries its points' sigma (a cloud without sigma
#: is averaged with equal weights, exactly as before); ``"equal"`` all alike, the paper's method.
WEIGHTS = ("sigma", "equal")

#: ``max_sigma="auto"`` of :func:`scan_to_mesh`: points whose merged sigma exceeds this many
#: times the averaged cloud's median sigma are left out of the meshing (docs/accuracy.md).
SIGMA_FACTOR = 16.0


# ----------------------------------------------------------------------------------------------
# results

@dataclass
class VirtualScan:
    """A virtual scan: one cloud per camera, and the truth it was taken of.

    Attributes
    ----------
    clouds : list of triangulation.CameraPoints
        Object frame, mm, with provenance (camera, frame, row, col).
    normals : list of (n_i, 3) float64
        Unit normals, facing the camera that saw each point.
    placement : hardware.Placement
    paths : list of Path
        ``out/camera1.ply``, ``out/camera2.ply``.
    timings : dict of str -> float
        The scan loop's seconds (``capture_s``, ``profiling_s``, ... ``total_s``).
    settings : dict
        steps, width, height, seed.
    resolution : hardware.scan_loop.ScanResolution or None
        The scan's line gap against its in-line spacing.
    scene : hardware.virtual.VirtualScene or None
        The renderer that took the frames: it knows the true colours (the colour audit).
    angles_deg : (steps,) float64 or None
        The platform angle of every step (the frame index of a point picks its angle).
    """

    clouds: list
    normals: list
    placement: Placement
    paths: list
    timings: dict
    settings: dict
    resolution: ScanResolution | None = None
    scene: object = None
    angles_deg: np.ndarray | None = None

    @property
    def truth(self):
        return self.placement.mesh


class ScanClouds(NamedTuple):
    """The camera clouds of a finished scan folder (:func:`read_scan_clouds`).

    Attributes
    ----------
    clouds : list of (n_i, 3) float64
    normals : list of (n_i, 3) float64
    settings : dict
        ``scan`` (the folder) and, when its ``scan.json`` says, ``steps``, ``width``, ``height``
        and ``resolution`` (:meth:`hardware.scan_loop.ScanResolution.as_dict`).
    """

    clouds: list
    normals: list
    settings: dict


class ScanColors(NamedTuple):
    """The camera clouds' colours of a finished scan folder (:func:`read_scan_colors`).

    Attributes
    ----------
    colors : list of (n_i, 3) uint8, or None
        sRGB per point, one array per camera; None when no camera cloud has colour.
    color_valid : list of (n_i,) bool, or None
        False where a point has no colour (a camera cloud without colour: all False); None
        exactly when ``colors`` is.
    """

    colors: list | None
    color_valid: list | None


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
        The ball radius used (the first, the smallest, where several were).
    report : dict
        What ``report.json`` holds.
    paths : dict of str -> Path
        The files written (empty when ``out`` was None).
    radii : tuple of float
        Every ball radius used, increasing.
    """

    clouds: list
    averaged: AveragedCloud
    mesh: Mesh
    truth: object
    radius: float
    report: dict
    paths: dict = field(default_factory=dict)
    radii: tuple = ()


def say(progress: bool, text: str) -> None:
    """Print a progress line on stderr when ``progress``."""
    if progress:
        print(text, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------------
# steps

def _scan_settings(steps, width, height, seed, color_pass=False) -> dict:
    if not isinstance(color_pass, (bool, np.bool_)):
        raise ValueError(f"color_pass must be True or False, got {color_pass!r}")
    settings = {"steps": positive_int("steps", steps, 1, MAX_STEPS),
                "width": positive_int("width", width, 16, MAX_IMAGE_SIDE),
                "height": positive_int("height", height, 16, MAX_IMAGE_SIDE),
                "seed": integer("seed", seed)}
    if color_pass:   # recorded only when on: the report of a scan without it is as before
        settings["color_pass"] = True
    return settings


def _virtual_scan(placement: Placement, settings: dict, out, *, progress: bool, force: bool,
                  resume: bool = False) -> VirtualScan:
    """The scan of checked settings (see :func:`virtual_scan`)."""
    # the Placement itself, not its mesh: it brings the object's colours (a file's vertex colours
    # or texture, the pattern laid on it before any pose), which the colour audit compares with
    rig = virtual_rig(mesh=placement, width=settings["width"], height=settings["height"],
                      seed=settings["seed"])
    res = scan(rig, steps=settings["steps"], out=out, progress=progress, resume=resume, force=force,
               color_pass=settings.get("color_pass", False))
    return VirtualScan(list(res.clouds), list(res.normals), placement, list(res.paths),
                       {k: float(v) for k, v in asdict(res.timings).items()}, dict(settings),
                       res.resolution, rig.scene, np.asarray(res.angles_deg, dtype=np.float64))


def virtual_scan(mesh=None, *, steps: int = DEFAULT_STEPS, out, width: int = 1280, height: int = 960,
                 seed: int = 0, scale=None, progress: bool = False, force: bool = False,
                 resume: bool = False, color_pass: bool = False) -> VirtualScan:
    """Scan an object on the virtual two-camera rig (:func:`hardware.scan`).

    Parameters
    ----------
    mesh : None, str, Path, trimesh.Trimesh or hardware.Placement
        What :func:`hardware.place_object` takes, or its result.
    steps : int
        Platform steps per turn (1 ... 100000).
    out : str or Path
        Folder for the scan (``camera1.ply``, ``camera2.ply``, ``scan.json``, ``frames/``).
    width, height : int
        Image size (16 ... 8192).
    seed : int
        Sensor-noise seed.
    scale : float, optional
        See :func:`hardware.place_object` (ignored when ``mesh`` is a Placement).
    progress, force, resume : bool
        Passed to :func:`hardware.scan`; a finished scan in ``out`` is refused without ``force``.
    color_pass : bool
        Take each step's colour from a frame lit by the rig's light (``hardware.scan``'s lit
        colour pass) instead of the laser-off frame under the dim room light.

    Returns
    -------
    VirtualScan
    """
    settings = _scan_settings(steps, width, height, seed, color_pass)
    if out is None:
        raise ValueError("out must be a folder for the scan")
    placement = mesh if isinstance(mesh, Placement) else place_object(mesh, scale=scale)
    return _virtual_scan(placement, settings, out, progress=progress, force=force, resume=resume)


def read_scan_clouds(folder, *, cameras: int = 2) -> ScanClouds:
    """The camera clouds of a finished scan (``bpa scan`` or ``bpa demo`` folder), with normals.

    Parameters
    ----------
    folder : str or Path
        Holds ``camera1.ply`` ... ``camera<cameras>.ply`` and, optionally, ``scan.json``.
    cameras : int
        How many camera clouds to read.

    Returns
    -------
    ScanClouds

    Raises
    ------
    ValueError
        A camera cloud is missing or carries no normals.
    """
    folder = Path(folder)
    data = _read_camera_files(folder, cameras)
    if any(x.normals is None for x in data):
        raise ValueError(f"scan {str(folder)!r}: the camera clouds carry no normals")
    settings = {"scan": str(folder)}
    try:
        meta = load_scan(folder)
        settings.update(steps=meta["settings"]["steps"])
        geo = meta.get("rig_info", {}).get("geometry", {})
        settings.update(width=geo.get("width"), height=geo.get("height"))
        if meta.get("resolution") is not None:
            settings["resolution"] = meta["resolution"]
    except (OSError, ValueError, KeyError):
        pass  # a folder without a readable scan.json: the page then names no step count
    return ScanClouds([x.points for x in data], [x.normals for x in data], settings)


def _read_camera_files(folder: Path, cameras) -> list:
    """``bpa.io.PointData`` of ``camera1.ply`` ... ``camera<cameras>.ply`` in ``folder``."""
    files = [folder / f"camera{i + 1}.ply" for i in range(positive_int("cameras", cameras))]
    missing = [str(f) for f in files if not f.exists()]
    if missing:
        raise ValueError(f"scan {str(folder)!r} is not a finished scan: {', '.join(missing)} missing")
    return [read_points(f) for f in files]


def point_colors(data) -> tuple:
    """``(colors, color_valid)`` of a point file read by :func:`bpa.io.read_points`.

    Parameters
    ----------
    data : bpa.io.PointData

    Returns
    -------
    colors : (n, 3) uint8 or None
    color_valid : (n,) bool or None
        From the file's ``color_valid`` property when it has one (written by ``bpa demo`` and
        ``bpa average``), else all true; None exactly when ``colors`` is.
    """
    if data.colors is None:
        return None, None
    colors = np.ascontiguousarray(data.colors, dtype=np.uint8)
    flag = data.properties.get(COLOR_VALID_PROPERTY)
    valid = np.ones(len(colors), bool) if flag is None else np.asarray(flag) != 0
    return colors, valid


def sigma_property(data):
    """The ``sigma`` property of a point file read by :func:`bpa.io.read_points`.

    Parameters
    ----------
    data : bpa.io.PointData

    Returns
    -------
    (n,) float64 or None
        Each point's predicted standard deviation (a new array; a float32 file's values
        widened exactly); None when the file has no ``sigma`` property.

    Raises
    ------
    TypeError
        A ``sigma`` property that is not of real numbers.
    """
    values = data.properties.get(SIGMA_PROPERTY)
    if values is None:
        return None
    values = np.asarray(values)
    if values.dtype.kind not in "iuf":
        raise TypeError(f"the point file's {SIGMA_PROPERTY!r} property must hold real numbers, "
                        f"got dtype {values.dtype}")
    return values.astype(np.float64)


def read_scan_sigma(folder, *, cameras: int = 2) -> list | None:
    """Each camera cloud's per-point sigma of a finished scan, in the order of
    :func:`read_scan_clouds`.

    Parameters
    ----------
    folder : str or Path
        Holds ``camera1.ply`` ... ``camera<cameras>.ply``.
    cameras : int

    Returns
    -------
    list of (n_i,) float64, or None
        The ``sigma`` property of every camera cloud (mm; NaN where a resumed scan joined parts
        without it); None when any camera cloud lacks it (a scan made before the clouds carried
        sigma): such a scan is averaged with equal weights, exactly as before.

    Raises
    ------
    ValueError
        A camera cloud is missing.
    """
    sigma = [sigma_property(x) for x in _read_camera_files(Path(folder), cameras)]
    return None if any(s is None for s in sigma) else sigma


def read_scan_colors(folder, *, cameras: int = 2) -> ScanColors:
    """The camera clouds' colours of a finished scan, in the order of :func:`read_scan_clouds`.

    Parameters
    ----------
    folder : str or Path
        Holds ``camera1.ply`` ... ``camera<cameras>.ply``.
    cameras : int

    Returns
    -------
    ScanColors
        ``(None, None)`` when no camera cloud carries ``red green blue``; a camera cloud
        without colour beside one with colour gives all-invalid entries.

    Raises
    ------
    ValueError
        A camera cloud is missing.
    """
    data = _read_camera_files(Path(folder), cameras)
    pairs = [point_colors(x) for x in data]
    if all(c is None for c, _ in pairs):
        return ScanColors(None, None)
    sizes = [len(x.points) for x in data]
    colors = [c if c is not None else np.zeros((k, 3), np.uint8) for (c, _), k in zip(pairs, sizes)]
    valid = [v if v is not None else np.zeros(k, bool) for (_, v), k in zip(pairs, sizes)]
    return ScanColors(colors, valid)


def _color_options(clouds, colors, color_valid, view_dirs) -> dict:
    """The colour keywords of :func:`averaging.average_clouds`: the given ones, else those the
    ``CameraPoints`` carry (their colours and view directions); empty without any colour, so
    that a cloud without colour is averaged exactly as before."""
    if colors is None:
        if color_valid is not None:
            raise ValueError("color_valid given without colors")
        carried = [c.colors if isinstance(c, CameraPoints) else None for c in clouds]
        if all(c is None for c in carried):
            return {}
        colors = carried
        color_valid = [c.color_valid if isinstance(c, CameraPoints) else None for c in clouds]
    if all(c is None for c in colors):
        return {}
    if view_dirs is None and all(isinstance(c, CameraPoints) for c in clouds):
        view_dirs = [c.view_dirs for c in clouds]
    kw = {"colors": list(colors)}
    if color_valid is not None:
        kw["color_valid"] = list(color_valid)
    if view_dirs is not None:
        kw["view_dirs"] = list(view_dirs)
    return kw


def _weights_choice(weights) -> str:
    if not isinstance(weights, str) or weights not in WEIGHTS:
        raise ValueError(f"weights must be one of {', '.join(map(repr, WEIGHTS))}, got {weights!r}")
    return weights


def _carried_sigma(clouds) -> list | None:
    """The sigma the ``CameraPoints`` carry, when every cloud carries a usable one (finite and
    > 0 everywhere: a resumed scan that joined parts without sigma has NaN there); else None."""
    carried = [c.sigma if isinstance(c, CameraPoints) else None for c in clouds]
    if any(s is None for s in carried):
        return None
    if not all(np.isfinite(s).all() and (s > 0).all() for s in carried):
        return None
    return carried


def _sigma_options(clouds, sigma, weights) -> dict:
    """The ``sigma`` keyword of :func:`averaging.average_clouds`: the given ``sigma`` (checked
    there), else the ``CameraPoints``' own (:func:`_carried_sigma`); empty for ``weights="equal"``
    and for clouds without sigma, so that they are averaged exactly as before."""
    if _weights_choice(weights) == "equal":
        if sigma is not None:
            raise ValueError("sigma given with weights='equal': give weights='sigma' to use it")
        return {}
    if sigma is None:
        sigma = _carried_sigma(clouds)
    if sigma is None or all(s is None for s in sigma):
        return {}
    return {"sigma": list(sigma)}


def average(clouds, normals=None, *, method=None, region_size=None, colors=None, color_valid=None,
            view_dirs=None, sigma=None, weights: str = "sigma") -> AveragedCloud:
    """The paper's averaging routine on the cameras' clouds (:func:`averaging.average_clouds`).

    Parameters
    ----------
    clouds : sequence of (n_i, 3) float64 or triangulation.CameraPoints
        One per camera, same world frame, at least one.
    normals : sequence of (n_i, 3) float64, optional
    method : {"match", "pairs", "grid"}, optional
        Default: the averaging package's default (``"match"``).
    region_size : float, optional
        Default: the paper's reading s = min d(P_i).
    colors : sequence of (n_i, 3) uint8 or None, optional
        sRGB per point, one entry per cloud (None for a cloud without colour). Default: the
        colours the ``CameraPoints`` carry.
    color_valid : sequence of (n_i,) bool or None, optional
        False where a point has no colour. Default: the ``CameraPoints``' own.
    view_dirs : sequence of (n_i, 3) float64, optional
        Unit vectors toward the camera that saw each point: with ``normals`` they weight the
        colours of merged points by how squarely each camera saw the surface. Default: the
        ``CameraPoints``' own.
    sigma : sequence of (n_i,) float64, optional
        Each point's predicted standard deviation (mm, finite, > 0), one entry per cloud.
        Default: the sigma the ``CameraPoints`` carry, when every cloud carries a finite one.
    weights : {"sigma", "equal"}
        ``"sigma"`` (default): merged points are inverse-variance means (1/sigma²) where sigma
        is known (given or carried), plain means otherwise. ``"equal"``: always plain means,
        the paper's method (``sigma`` must then be None).

    Returns
    -------
    averaging.AveragedCloud
        With ``colors`` and ``color_valid`` when any cloud has colour (averaged in linear
        light); its points, normals and counts do not depend on the colours. ``sigma`` (m,)
        float64 when the merging was weighted by it, else None.

    Raises
    ------
    ValueError
        No clouds, an unknown ``weights``, ``sigma`` with ``weights="equal"``, and what
        :func:`averaging.average_clouds` refuses.
    """
    if clouds is None or len(clouds) == 0:
        raise ValueError("clouds must hold at least one cloud")
    kw = {} if method is None else {"method": method}
    kw.update(_sigma_options(clouds, sigma, weights))
    kw.update(_color_options(clouds, colors, color_valid, view_dirs))
    points = [c.points if isinstance(c, CameraPoints) else c for c in clouds]
    return average_clouds(points, normals=normals, region_size=region_size, **kw)


def write_averaged(path, averaged: AveragedCloud, *, force: bool = False) -> Path:
    """Write an averaged cloud as PLY: points, normals (when it has them), the per-cloud counts
    ``count_0``, ``count_1`` ... (int32), ``sigma`` (float32, mm) when the merging was
    weighted by it (:func:`sigma_property` reads it back) and, when it has colour, ``red green
    blue`` (uchar) with the ``color_valid`` flags (uchar 0/1) that :func:`point_colors` reads back.

    Parameters
    ----------
    path : str or Path
    averaged : averaging.AveragedCloud
    force : bool
        Overwrite an existing file.

    Returns
    -------
    Path
    """
    props = {f"count_{i}": averaged.counts[:, i].astype(np.int32) for i in range(averaged.counts.shape[1])}
    if averaged.sigma is not None:   # float32, as the camera clouds carry it
        props[SIGMA_PROPERTY] = averaged.sigma.astype(np.float32)
    if averaged.colors is not None:
        props[COLOR_VALID_PROPERTY] = np.asarray(averaged.color_valid, dtype=np.uint8)
    return write_points(path, averaged.points, averaged.normals, props, colors=averaged.colors, force=force)


def _radius(averaged: AveragedCloud, c: float, d: str) -> float:
    """r = c · d(P') of checked ``c`` and ``d``."""
    value = averaged.d_estimate if d == "estimate" else averaged.d_measured
    if not value > 0:
        raise ValueError(f"d(P') ({d}) is {value}: the averaged cloud has no spacing to take r from")
    return float(ball_radius(c, value))


def paper_radius(averaged: AveragedCloud, c: float = 2.5, *, d: str = "estimate") -> float:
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

    Returns
    -------
    float
    """
    return _radius(averaged, positive_float("c", c), d_choice(d))


def _auto_check(radius) -> bool:
    """Whether ``radius`` asks for auto radii; any other string is refused."""
    if isinstance(radius, str):
        if radius != AUTO:
            raise ValueError(f"radius must be a positive number or {AUTO!r}, got {radius!r}")
        return True
    return False


def mesh_colors(colors, color_valid=None) -> np.ndarray:
    """The vertex colours a mesh file gets: ``colors`` where valid, :data:`NO_COLOR` elsewhere.

    Parameters
    ----------
    colors : (n, 3) uint8
        sRGB.
    color_valid : (n,) bool, optional
        Default: all valid.

    Returns
    -------
    (n, 3) uint8
        A new array.

    Raises
    ------
    TypeError
        ``colors`` not uint8 or ``color_valid`` not bool.
    ValueError
        Shapes that do not match.
    """
    c = np.asarray(colors)
    if c.dtype != np.uint8:
        raise TypeError(f"colors must be uint8 sRGB, got dtype {c.dtype}")
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"colors must have shape (n, 3), got {c.shape}")
    out = c.copy()
    if color_valid is not None:
        valid = np.asarray(color_valid)
        if valid.dtype != np.bool_:
            raise TypeError(f"color_valid must be bool, got dtype {valid.dtype}")
        if valid.shape != (len(c),):
            raise ValueError(f"color_valid must have shape ({len(c)},), got {valid.shape}")
        out[~valid] = NO_COLOR
    return out


def _cloud(points, colors, color_valid):
    """``points`` as :func:`bpa.reconstruct` takes them: the array itself without colours, else a
    cloud object carrying the vertex colours (:func:`mesh_colors`) into ``Mesh.colors``."""
    if colors is None:
        if color_valid is not None:
            raise ValueError("color_valid given without colors")
        return points
    return PointData(np.asarray(points), colors=mesh_colors(colors, color_valid))


def mesh_from_cloud(points, *, normals=None, radius=None, c: float = 2.5, workers=None,
                    progress: bool = False, colors=None, color_valid=None) -> Mesh:
    """Ball-Pivoting on a cloud: :func:`bpa.reconstruct` with one radius, or ``"auto"`` radii.

    Parameters
    ----------
    points : (n, 3) array_like or averaging.AveragedCloud
        An AveragedCloud brings its own normals and, without ``radius``, the paper's radius
        c · 2 · min d(P_i).
    normals : (n, 3) array_like, optional
    radius : float or "auto", optional
        Default: c · d(P') for an AveragedCloud, c · d(P) (mean nearest-neighbour distance)
        otherwise. ``"auto"``: that radius first, then the larger radii that the gaps measured
        on the cloud need (:func:`bpa.radii.auto_radii`).
    c : float
    colors : (n, 3) uint8, optional
        sRGB per point (an AveragedCloud brings its own): the mesh's vertex colours.
    color_valid : (n,) bool, optional
        False where a point has no colour: its vertex gets :data:`NO_COLOR`.

    Returns
    -------
    bpa.Mesh
        ``colors`` (n, 3) float64 in [0, 1] when the cloud had colour; the same faces as
        without colour.
    """
    c = positive_float("c", c)
    auto = _auto_check(radius)
    d = None
    if isinstance(points, AveragedCloud):
        if radius is None:
            radius = _radius(points, c, "estimate")
        if normals is None:
            normals = points.normals
        if colors is None:
            colors, color_valid = points.colors, points.color_valid
        d = points.d_estimate if points.d_estimate > 0 else None
        points = points.points
    cloud = _cloud(points, colors, color_valid)
    if auto:
        radii = auto_radii(points, c=c, d=d)
        return reconstruct(cloud, radii, normals=normals, workers=workers, progress=progress)
    if radius is not None:
        radius = positive_float("radius", radius)
        return reconstruct(cloud, radius, normals=normals, workers=workers, progress=progress)
    return reconstruct(cloud, normals=normals, radius_factor=c, workers=workers, progress=progress)


def _steps_advice(res: ScanResolution, radius: float, normals_k: int) -> str:
    needed = res.steps_for(radius, normals_k)
    if needed is None:
        return (f"no step count helps: the ball is smaller than half the spacing along a line; "
                f"use a larger c or radius={AUTO!r} (--radius auto)")
    return (f"scan with steps >= {needed} (--steps {needed}) or use radius={AUTO!r} "
            f"(--radius auto: larger balls and normals fitted across the lines)")


def resolution_check(resolution: ScanResolution, radius: float, *, normals_k: int | None = None) -> dict:
    """Whether a ball of ``radius`` and the scan's normals bridge the scan's laser lines.

    A ball of radius r resting on two neighbouring points of one line (``s`` apart) reaches the
    next line, ``g`` away, when r >= ½·sqrt(g² + s²) (:func:`bpa.radii.bridging_radius`), and a
    PCA normal over k neighbours sees the next line when (k − 1)/2 · s >= g
    (:func:`bpa.radii.normal_reach`); ``g`` is the scan's line gap of the points farthest from
    the axis (:attr:`~hardware.scan_loop.ScanResolution.line_gap_mm`).

    Parameters
    ----------
    resolution : hardware.scan_loop.ScanResolution
    radius : float
        The ball radius (mm).
    normals_k : int, optional
        Neighbours of the normals' fit; default the scan's (``resolution.normals_k``).

    Returns
    -------
    dict
        ``line_gap_mm``, ``line_spacing_mm``, ``radius_mm``, ``bridged_gap_mm`` (the widest gap
        the ball bridges), ``normals_reach_mm``, ``ball_bridges``, ``normals_reach_next_line``,
        ``steps_needed`` (the fewest steps at which both hold; None when no step count does)
        and ``warning``: None, or the text that says what is wrong and what would fix it.
    """
    radius = positive_float("radius", radius)
    k = resolution.normals_k if normals_k is None else positive_int("normals_k", normals_k, 3)
    s, g = resolution.line_spacing_mm, resolution.line_gap_mm
    out = {"line_gap_mm": g, "line_spacing_mm": s, "radius_mm": radius, "normals_k": k,
           "bridged_gap_mm": None, "normals_reach_mm": None, "ball_bridges": True,
           "normals_reach_next_line": True, "steps_needed": resolution.steps_for(radius, k),
           "warning": None}
    if not (math.isfinite(s) and s > 0 and g > 0):
        return out   # nothing measured (a scan of single points per line)
    out["bridged_gap_mm"] = bridged_gap(radius, s)
    out["normals_reach_mm"] = 0.5 * (k - 1) * s
    out["ball_bridges"] = bool(out["bridged_gap_mm"] >= g)
    out["normals_reach_next_line"] = bool(out["normals_reach_mm"] >= g)
    if out["ball_bridges"] and out["normals_reach_next_line"]:
        return out
    short = []
    if not out["ball_bridges"]:
        short.append(f"the ball r = {radius:.4g} mm bridges lines up to {out['bridged_gap_mm']:.3g} mm apart")
    if not out["normals_reach_next_line"]:
        short.append(f"the {k}-neighbour normals reach {out['normals_reach_mm']:.3g} mm along a line")
    out["warning"] = (
        f"the laser lines lie up to {g:.3g} mm apart ({resolution.steps} steps of "
        f"{resolution.step_deg:.3g} deg, points up to {resolution.axis_distance_mm:.3g} mm from the "
        f"axis, {s:.3g} mm apart along a line), but {' and '.join(short)}: the mesh will cover "
        f"little of the surface; {_steps_advice(resolution, radius, k)}")
    return out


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


@contextmanager
def _demo_folder(out, force: bool):
    """The folder to work in: ``out`` (checked), or a temporary one removed afterwards."""
    if out is None:
        with tempfile.TemporaryDirectory(prefix="bpa-demo-") as tmp:
            yield Path(tmp)
    else:
        folder = Path(out)
        _check_demo_out(folder, force)
        yield folder


class _Stages:
    """Seconds per stage, and the progress lines."""

    def __init__(self, progress: bool):
        self.progress = progress
        self.timings: dict[str, float] = {}

    def say(self, text: str) -> None:
        say(self.progress, text)

    def timed(self, name: str, fn, *args, **kwargs):
        t = time.perf_counter()
        value = fn(*args, **kwargs)
        self.timings[name] = time.perf_counter() - t
        return value


def _auto_normals(vs: VirtualScan) -> tuple[list, int]:
    """The camera clouds' normals for ``radius="auto"``: the scan's where its fit reached the
    next laser line, else refitted over :func:`bpa.radii.normal_neighbours` (reaching twice as
    far), and the neighbour count."""
    res = vs.resolution
    k = res.normals_k if res is not None else 16
    if res is None or not (math.isfinite(res.line_spacing_mm) and res.line_gap_mm > 0):
        return vs.normals, k
    if res.normals_reach_next_line:
        return vs.normals, k
    need = normal_neighbours(res.line_gap_mm, res.line_spacing_mm, least=res.normals_k)
    return [estimate_normals(cl.points, k=need, view_dirs=cl.view_dirs) if len(cl) >= need
            else nrm for cl, nrm in zip(vs.clouds, vs.normals)], need


def _measured_lines(res) -> bool:
    """Whether a scan's resolution records a line gap and the spacing along a line."""
    return res is not None and math.isfinite(res.line_spacing_mm) and res.line_spacing_mm > 0 \
        and res.line_gap_mm > 0


def _auto_ball(vs: VirtualScan, av: AveragedCloud, c: float, d_value: float) -> tuple:
    """``radius="auto"``: the paper's radius, then the radii the scan's recorded gap needs."""
    res = vs.resolution
    if _measured_lines(res):
        return auto_radii(av.points, c=c, d=d_value, line_gap=res.line_gap_mm,
                          line_spacing=res.line_spacing_mm)
    return auto_radii(av.points, c=c, d=d_value)


def crease_radius(resolution, d: float, c: float = 2.5) -> float | None:
    """The demo's first, smaller ball: r = :data:`CREASE_FACTOR` · d, or None where it is not used.

    It is used where it is smaller than the paper's c · d and bridges the scan's recorded line
    gap, r >= ½·sqrt(g² + s²) (:func:`bpa.radii.bridging_radius`; the test of
    :func:`resolution_check`, so the demo never pivots a ball it would warn about). Where it
    falls short it would only make fragments between the lines, and the paper's ball alone
    meshes the scan.

    Parameters
    ----------
    resolution : hardware.scan_loop.ScanResolution or None
        The scan's line gap ``g`` and spacing along a line ``s``; None (or a scan with no gap
        measured): no smaller ball, there is nothing to check it against.
    d : float
        d(P') (mm), > 0.
    c : float
        The paper's constant, > 0.

    Returns
    -------
    float or None
        The radius (mm).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> lines_400 = SimpleNamespace(line_gap_mm=0.81, line_spacing_mm=0.2)
    >>> round(crease_radius(lines_400, 0.4), 3)      # 1.5 * 0.4 bridges 0.81 mm
    0.6
    >>> crease_radius(SimpleNamespace(line_gap_mm=1.62, line_spacing_mm=0.2), 0.4) is None
    True
    """
    d, c = positive_float("d", d), positive_float("c", c)
    radius = CREASE_FACTOR * d
    if radius >= c * d or not _measured_lines(resolution):
        return None
    need = bridging_radius(resolution.line_gap_mm, resolution.line_spacing_mm)
    return radius if radius >= need else None


def _demo_radii(vs: VirtualScan, av: AveragedCloud, c: float, d: str, radius) -> tuple:
    """The ball radii of :func:`scan_to_mesh` for a checked ``radius``, increasing, and whether
    the first is the smaller crease ball (:func:`crease_radius`)."""
    if radius is not None and not isinstance(radius, str):
        return (radius,), False
    paper = _radius(av, c, d)
    if radius == PAPER:
        return (paper,), False
    d_value = av.d_estimate if d == "estimate" else av.d_measured
    radii = _auto_ball(vs, av, c, d_value) if radius == AUTO else (paper,)
    fine = crease_radius(vs.resolution, d_value, c)
    return (radii, False) if fine is None else ((fine, *radii), True)


def scan_to_mesh(mesh=None, *, steps: int = DEFAULT_STEPS, out=None, c: float = 2.5,
                 d: str = "estimate", method=None, width: int = 1280, height: int = 960, seed: int = 0,
                 scale=None, samples: int = 20_000, preview: bool = True, progress: bool = False,
                 force: bool = False, radius=None, color_pass: bool = False,
                 weights: str = "sigma", max_sigma=AUTO) -> DemoResult:
    """Scan an object on the virtual rig and turn it into a mesh: what ``bpa demo`` does.

    Stages: place the object (:func:`hardware.place_object`), scan it (:func:`virtual_scan`),
    average the two clouds (:func:`average`), Ball-Pivoting with r = c · d(P')
    (:func:`paper_radius`) after a smaller ball for sharp creases (:func:`crease_radius`),
    measure against the true surface (:func:`bpa.app.report.mesh_report`), and, with ``out``,
    write ``camera1.ply``,
    ``camera2.ply`` (the scan's), ``averaged.ply`` (with per-camera counts ``count_0``,
    ``count_1``), ``mesh.ply``, ``report.json`` and ``preview.png``.

    Parameters
    ----------
    mesh : None, str, Path or trimesh.Trimesh
        See :func:`hardware.place_object`; default the pencil holder.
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
    radius : float, "auto" or "paper", optional
        Default: a smaller ball r = :data:`CREASE_FACTOR` · d(P') first where it bridges the
        scan's laser lines (:func:`crease_radius`: sharp creases get shorter edges), then the
        paper's c · d(P'); else c · d(P') alone. ``"paper"``: c · d(P') alone, the paper's
        method. A number: that one radius (mm). ``"auto"``: the default's radii, then the
        larger radii that the scan's recorded line gap needs (:func:`bpa.radii.auto_radii`),
        with the camera clouds' normals refitted over enough neighbours to reach the next
        line (:func:`bpa.radii.normal_neighbours`); see ``docs/resolution.md``.
    color_pass : bool
        Colour from a lit colour pass per step (see :func:`virtual_scan`). Either way a scan
        with colour gets ``report.json``'s ``color`` (:func:`color_audit`).
    weights : {"sigma", "equal"}
        How merged points weigh their members (see :func:`average`): ``"sigma"`` (default) by
        inverse variance, with the sigma the scan gives every point; ``"equal"``, the paper's
        plain means, bit for bit as before. With ``"sigma"``, ``averaged.ply`` keeps the
        merged sigma (``1/sqrt(sum 1/sigma²)``) and the report the ``confidence`` table.
    max_sigma : float, "auto" or None
        Leave the averaged points whose merged sigma exceeds this (mm) out of the meshing
        (:func:`bpa.reconstruct`'s ``max_sigma``; they belong to no face). ``"auto"``
        (default): :data:`SIGMA_FACTOR` times the median merged sigma, and nothing left out
        when the averaging had no sigma (``weights="equal"``, or a scan without sigma).
        ``None``: keep every point. A number needs a sigma (``weights="sigma"`` and a scan
        that carries one). docs/accuracy.md measures what it gains.

    Returns
    -------
    DemoResult

    Warns
    -----
    bpa.radii.ResolutionWarning
        Before meshing, when the ball (without ``"auto"``) or the scan's normals do not bridge
        the scan's laser lines (:func:`resolution_check`); it names the steps that would.

    Raises
    ------
    ValueError
        A bad argument (named in the message).
    FileExistsError
        ``out`` holds a finished demo or an earlier run's files and ``force`` is false.
    """
    settings = _scan_settings(steps, width, height, seed, color_pass)
    weights = _weights_choice(weights)
    max_sigma = _sigma_limit(max_sigma, weights)
    c = positive_float("c", c)
    if isinstance(radius, str) and radius not in (AUTO, PAPER):
        raise ValueError(f"radius must be a positive number or {AUTO!r} or {PAPER!r}, got {radius!r}")
    auto, paper = isinstance(radius, str) and radius == AUTO, isinstance(radius, str) and radius == PAPER
    if radius is not None and not (auto or paper):
        radius = positive_float("radius", radius)
    d = d_choice(d)
    samples = positive_int("samples", samples, 100)
    t_all = time.perf_counter()
    st = _Stages(progress)
    with _demo_folder(out, force) as folder:
        placement = st.timed("place", place_object, mesh, scale=scale)
        st.say(f"[1/5] scan: {placement.source}, {placement.size:.1f} mm, {settings['steps']} steps, "
               f"2 cameras {settings['width']}x{settings['height']}")
        vs = st.timed("scan", _virtual_scan, placement, settings, folder, progress=progress, force=force)
        n = [len(cl) for cl in vs.clouds]
        if sum(n) < 3:
            raise ValueError(f"the scan found {sum(n)} points: is the object in the cameras' view? "
                             f"(placement: {placement.rule})")
        st.say(f"      {n[0]} + {n[1]} points in {st.timings['scan']:.1f} s")

        st.say("[2/5] average the two clouds")
        kw = {} if method is None else {"method": method}
        normals, normals_k = st.timed("normals", _auto_normals, vs) if auto else (vs.normals, None)
        kw.update(_sigma_options(vs.clouds, None, weights))
        kw.update(_color_options(vs.clouds, None, None, None))
        av = st.timed("average", average_clouds, [cl.points for cl in vs.clouds], normals=normals, **kw)
        d_union = st.timed("d_union", mean_spacing, np.concatenate([cl.points for cl in vs.clouds]))
        radii, crease = st.timed("radii", _demo_radii, vs, av, c, d, radius)
        st.say(f"      P' = {len(av.points)} points, s = {av.region_size:.4g}, d(P') = "
               f"{av.d_estimate:.4g} (2 min d(P_i)), measured {av.d_measured:.4g}; "
               + (f"r = {radius:.4g} mm (given)" if radius is not None and not (auto or paper) else
                  f"r = {c:g} * {d} = {radii[0]:.4g} mm" if len(radii) == 1 else
                  f"radii {', '.join(f'{r:.4g}' for r in radii)} mm" + (" (auto)" if auto else "")))
        check = _check_resolution(vs, radii[-1], auto, normals_k)

        st.say("[3/5] Ball-Pivoting")
        cloud = _cloud(av.points, av.colors, av.color_valid)
        limit = _sigma_threshold(av, max_sigma)
        sigma_kw = {} if limit is None else {"sigma": av.sigma, "max_sigma": limit}
        m = st.timed("reconstruct", reconstruct, cloud, radii if len(radii) > 1 else radii[0],
                     normals=av.normals, progress=progress, **sigma_kw)
        st.say(f"      {m.n_faces} faces in {st.timings['reconstruct']:.1f} s"
               + ("" if limit is None else f"; {m.stats.low_confidence} points with sigma above "
                                           f"{limit:.3g} mm left out"))

        st.say("[4/5] audit against the true surface")
        keep = None if limit is None else av.sigma <= limit
        aud = st.timed("audit", mesh_report, m, placement.mesh, samples=samples, seed=seed, keep=keep)
        dist = aud["distance"]
        if dist["mesh_to_truth"]:
            st.say(f"      mesh->truth Hausdorff {dist['mesh_to_truth']['hausdorff']:.3g} mm, "
                   f"RMS {dist['mesh_to_truth']['rms']:.3g} mm; truth->mesh Hausdorff "
                   f"{dist['truth_to_mesh']['hausdorff']:.3g} mm (object {aud['object_size_mm']:.1f} mm)")
        report = _demo_report(vs, av, d_union, m, aud, c=c, d=d)
        report["averaging"]["max_sigma"] = _sigma_filter_report(max_sigma, limit, m)
        report.update(st.timed("truth_distances", _point_errors, av, m, placement.mesh, samples, seed))
        _say_point_errors(st, report)
        report["resolution"] = check
        report["color"] = _color_stage(st, vs, av, m, normals, method, seed)
        report["ball"]["rule"] = _ball_rule(report["ball"]["rule"], radius, auto, paper, crease)
        paths = {}
        if out is not None:
            paths = _write_demo(folder, vs, av, m, radii, aud, report.get("color"), preview=preview,
                                stages=st)
        st.timings["total"] = time.perf_counter() - t_all
        report["timings_s"] = {k: float(v) for k, v in st.timings.items()}
        if out is not None:
            paths["report.json"] = folder / "report.json"
            (folder / "report.json").write_text(json.dumps(json_safe(report), indent=1, allow_nan=False) + "\n")
        return DemoResult(vs.clouds, av, m, placement.mesh, radii[0], report, paths, tuple(radii))


def _ball_rule(paper_rule: str, radius, auto: bool, paper: bool, crease: bool) -> str:
    """``report.json``'s ``ball.rule``: how :func:`scan_to_mesh` chose its radii."""
    if radius is not None and not (auto or paper):
        return "given"
    first = (f"r = {CREASE_FACTOR:g} * d(P') first (sharp creases; it bridges the laser lines), then "
             if crease else "")
    if auto:
        return (f"auto: {first}r = c * d(P'){' first' if not crease else ''}, then the radii that the "
                f"scan's line gap needs (bpa.radii.auto_radii)")
    return first + paper_rule


def _sigma_limit(max_sigma, weights: str):
    """A checked ``max_sigma`` of :func:`scan_to_mesh`: None, ``"auto"`` or a float > 0."""
    if max_sigma is None or (isinstance(max_sigma, str) and max_sigma == AUTO):
        return max_sigma
    if isinstance(max_sigma, str):
        raise ValueError(f"max_sigma must be a number > 0 (mm), {AUTO!r} or None, got {max_sigma!r}")
    value = positive_float("max_sigma", max_sigma)
    if weights == "equal":
        raise ValueError("max_sigma needs the merged sigma: give weights='sigma' (or max_sigma=None)")
    return value


def _sigma_threshold(av: AveragedCloud, max_sigma) -> float | None:
    """The sigma (mm) above which averaged points are left out of the meshing, or None."""
    if max_sigma is None or (max_sigma == AUTO and av.sigma is None):
        return None
    if av.sigma is None:
        raise ValueError(f"max_sigma = {max_sigma:g} mm, but the scan's points carry no sigma to "
                         f"compare with it")
    return SIGMA_FACTOR * float(np.median(av.sigma)) if max_sigma == AUTO else float(max_sigma)


def _sigma_filter_report(max_sigma, limit, m: Mesh) -> dict:
    """``report.json``'s ``averaging.max_sigma``: the rule, the threshold and the points left out."""
    rule = ("none" if limit is None else
            f"{SIGMA_FACTOR:g} * median sigma (auto)" if max_sigma == AUTO else "given")
    return {"rule": rule, "mm": limit, "left_out": int(m.stats.low_confidence)}


def _point_errors(av: AveragedCloud, m: Mesh, truth, samples: int, seed: int) -> dict:
    """``report.json``'s ``vertices`` (:func:`~bpa.app.report.vertex_report`) and ``confidence``
    (:func:`~bpa.app.report.confidence_report` by sigma decile; None when the averaging had no
    sigma), from one exact measurement of the distance to the true surface of ``samples`` of
    the vertices the faces use (seeded; all of them when fewer)."""
    used = np.unique(m.faces) if m.n_faces else np.zeros(0, np.int64)
    pick = used if len(used) <= samples else \
        np.sort(np.random.default_rng(seed).choice(used, samples, replace=False))
    dist = distances_to_truth(av.points[pick], truth)
    conf = None
    if av.sigma is not None and len(pick) >= 10:
        conf = confidence_report(av.points[pick], av.sigma[pick], distances=dist)
    return {"vertices": vertex_report(dist, used=len(used)), "confidence": conf}


def _say_point_errors(st: _Stages, report: dict) -> None:
    v = report["vertices"]
    st.say(f"      {100 * v['far_fraction']:.2f} % of the mesh vertices ({v['far']} of {v['judged']} sampled) lie "
           f"farther than {v['far_mm']:g} mm from the truth")
    conf = report["confidence"]
    if conf is not None:
        best, worst = conf["rows"][0], conf["rows"][-1]
        st.say(f"      by sigma decile: best RMS error {best['error_rms']:.3g} mm (sigma {best['sigma_rms']:.3g}), "
               f"worst {worst['error_rms']:.3g} mm (sigma {worst['sigma_rms']:.3g})")


def _color_stage(st: _Stages, vs: VirtualScan, av: AveragedCloud, m: Mesh, normals, method, seed):
    """``report.json``'s ``color`` (:func:`color_audit`), None for a scan without colour."""
    if av.colors is None:
        return None
    color = st.timed("color_audit", color_audit, vs, av, m, normals=normals, method=method, seed=seed)
    de = color["mesh"]["delta_e00"]
    st.say(f"      colour: CIEDE2000 mean {de['mean']:.2f}, p95 {de['p95']:.2f}; "
           f"{color['mesh_vertices']['without_color']} vertices without colour" if de else
           "      colour: no vertex has a colour")
    return color


def _member_truth(vs: VirtualScan, members: list) -> tuple:
    """Per camera cloud, for the points where ``members[i]`` is true: the true linear colour the
    camera recorded there (:meth:`hardware.virtual.VirtualScene.true_colors`: under the rig's
    light, at the platform angle of the step that saw it)
    and the albedo; zero elsewhere. Two lists of (n_i, 3) float64."""
    recorded, albedo = [], []
    for cl, take in zip(vs.clouds, members):
        rec, alb = np.zeros((len(cl), 3)), np.zeros((len(cl), 3))
        if take.any():
            # at the platform angle of the step that saw it, under the light that coloured it
            angles = None if vs.angles_deg is None else np.radians(vs.angles_deg[cl.frame[take]])
            rec[take] = vs.scene.true_colors(cl.points[take], angles_rad=angles,
                                             lit=vs.settings.get("color_pass", False))
            alb[take] = vs.placement.albedo_at(cl.points[take])
        recorded.append(rec)
        albedo.append(alb)
    return recorded, albedo


def _averaged_truth(vs: VirtualScan, normals, method, truth: list, valid: list) -> np.ndarray:
    """The true colours of the averaged points: the cameras' true colours (8-bit sRGB) averaged
    exactly as the measured ones were (the same members and weights), in linear light; only
    outputs all of whose ``valid`` members carry their truth are meaningful."""
    kw = {} if method is None else {"method": method}
    av = average_clouds([cl.points for cl in vs.clouds], normals=normals,
                        colors=[linear_to_srgb(t, dtype=np.uint8) for t in truth], color_valid=valid,
                        view_dirs=[cl.view_dirs for cl in vs.clouds], **kw)
    return srgb_to_linear(av.colors)


def color_audit(vs: VirtualScan, av: AveragedCloud, mesh: Mesh, *, normals=None, method=None,
                samples: int = 5000, seed: int = 0) -> dict:
    """The colours of a virtual scan's mesh against the truth (``report.json``'s ``color``).

    Each mesh vertex is an averaged point; its true colour is the cameras' true colours at its
    members (the colour each camera would have recorded there, noise-free, under the rig's
    light at that step) averaged exactly as the measured colours were (the same averaging call
    with the true colours in place of the measured ones). The error is CIEDE2000 between the
    two (:func:`bpa.app.report.color_report`). ``albedo`` divides the shading out: the vertex
    colour times the ratio of the true albedo to the true recorded colour of its members,
    against the albedo at the nearest true surface point (:meth:`hardware.Placement.albedo_at`).
    The vertices judged are a seeded sample of those the faces use (the true colours need the
    nearest surface point of each member, about 0.2 ms each).

    Parameters
    ----------
    vs : VirtualScan
        A scan with colour (its clouds carry ``colors``) and its ``scene``.
    av : averaging.AveragedCloud
        Its averaged cloud, with colours.
    mesh : bpa.Mesh
        Faces index ``av.points``.
    normals : list of (n_i, 3) float64, optional
        The normals the averaging was given (default the scan's).
    method : str, optional
        The averaging method used.
    samples : int
        How many used vertices to judge (all of them when fewer are used), >= 1.
    seed : int
        Seed of the sample.

    Returns
    -------
    dict
        ``points``: per camera the points with and without a colour; ``mesh`` and ``albedo``:
        :func:`~bpa.app.report.color_report` of the sampled vertices; ``mesh_vertices``: the
        used vertices, and of them ``without_color``; ``samples``; ``target``.

    Raises
    ------
    ValueError
        The scan or the averaged cloud has no colour, or no scene; a bad ``samples``.
    """
    samples = positive_int("samples", samples)
    if av.colors is None or any(cl.colors is None for cl in vs.clouds):
        raise ValueError("color_audit needs a scan and an averaged cloud with colour")
    if vs.scene is None:
        raise ValueError("color_audit needs the scan's scene (a virtual scan) for the true colours")
    normals = vs.normals if normals is None else normals
    used = np.unique(mesh.faces) if mesh.n_faces else np.zeros(0, np.int64)
    pick = used if len(used) <= samples else \
        np.sort(np.random.default_rng(seed).choice(used, samples, replace=False))
    chosen = np.zeros(len(av.points), bool)
    chosen[pick] = True
    members = [chosen[inv] for inv in av.inverse]
    recorded, albedo = _member_truth(vs, members)
    valid = [cl.color_valid & take for cl, take in zip(vs.clouds, members)]
    true_recorded = _averaged_truth(vs, normals, method, recorded, valid)[pick]
    true_albedo = _averaged_truth(vs, normals, method, albedo, valid)[pick]
    measured = srgb_to_linear(av.colors[pick])
    # the shading divided out: measured x (albedo / recorded) of the same members
    unshaded = np.clip(measured * true_albedo / np.maximum(true_recorded, 1e-6), 0.0, 1.0)
    nearest_albedo = vs.placement.albedo_at(av.points[pick])
    return {
        "target": COLOR_TARGET, "samples": int(len(pick)),
        "points": {f"camera{i + 1}": {"colored": int(np.count_nonzero(cl.color_valid)),
                                      "without_color": int(np.count_nonzero(~cl.color_valid))}
                   for i, cl in enumerate(vs.clouds)},
        "mesh_vertices": {"used": int(len(used)),
                          "without_color": int(np.count_nonzero(~av.color_valid[used]))},
        "mesh": color_report(av.colors[pick], true_recorded, color_valid=av.color_valid[pick]),
        "albedo": color_report(linear_to_srgb(unshaded, dtype=np.uint8), nearest_albedo,
                               color_valid=av.color_valid[pick]),
    }


def _check_resolution(vs: VirtualScan, radius: float, auto: bool, normals_k) -> dict:
    """``report.json``'s ``resolution``: the scan's figures and :func:`resolution_check` of
    ``radius`` (the largest) with the normals used; warns (:class:`bpa.radii.ResolutionWarning`)
    when they do not bridge the lines."""
    if vs.resolution is None:
        return {"scan": None, "check": None, "auto": auto}
    check = resolution_check(vs.resolution, radius, normals_k=normals_k)
    if check["warning"]:
        warnings.warn(check["warning"], ResolutionWarning, stacklevel=3)
    return {"scan": vs.resolution.as_dict(), "check": check, "auto": auto}


def weighting_shift(clouds, averaged: AveragedCloud) -> dict | None:
    """How far inverse-variance weighting moved the merged points from the equal-weight mean of
    the same members: what the weighting changed (None for an equal-weight average).

    Parameters
    ----------
    clouds : sequence of (n_i, 3) array_like of float
        The averaged clouds, in the order given to :func:`averaging.average_clouds`.
    averaged : averaging.AveragedCloud
        Their average (``averaged.inverse`` maps each input point to its output).

    Returns
    -------
    dict or None
        ``merged_points`` and the distance between the weighted and the equal-weight position
        of each merged point: ``mean_mm``, ``rms_mm``, ``p95_mm``, ``max_mm``.
    """
    if averaged.sigma is None:
        return None
    total = np.zeros_like(averaged.points)
    for points, inverse in zip(clouds, averaged.inverse):
        np.add.at(total, inverse, np.asarray(points, dtype=np.float64))
    equal = total / averaged.counts.sum(axis=1)[:, None]
    moved = np.linalg.norm(averaged.points - equal, axis=1)[averaged.merged]
    if not len(moved):
        return {"merged_points": 0, "mean_mm": 0.0, "rms_mm": 0.0, "p95_mm": 0.0, "max_mm": 0.0}
    return {"merged_points": int(len(moved)), "mean_mm": float(moved.mean()),
            "rms_mm": float(np.sqrt(np.mean(moved ** 2))), "p95_mm": float(np.percentile(moved, 95)),
            "max_mm": float(moved.max())}


def _demo_report(vs: VirtualScan, av: AveragedCloud, d_union: float, m: Mesh, aud: dict, *,
                 c: float, d: str) -> dict:
    """``report.json`` of a demo, less its timings."""
    n = [len(cl) for cl in vs.clouds]
    rule = "2 * min d(P_i) (the paper)" if d == "estimate" else "measured"
    return {
        "format": "bpa-demo/1",
        "object": vs.placement.as_dict(),
        "scan": dict(vs.settings, points={f"camera{i + 1}": k for i, k in enumerate(n)},
                     points_total=int(sum(n)), timings_s=vs.timings),
        "averaging": {
            "method": av.method, "weights": "equal" if av.sigma is None else "sigma",
            "weighting_shift": weighting_shift([cl.points for cl in vs.clouds], av),
            "region_size": float(av.region_size), "max_shift": float(av.max_shift),
            "points": int(len(av.points)), "merged_points": int(np.count_nonzero(av.merged)),
            "d": {**{f"P{i + 1}": float(x) for i, x in enumerate(av.d_clouds)}, "P": float(d_union),
                  "P_prime_estimate": float(av.d_estimate), "P_prime_measured": float(av.d_measured)},
        },
        "ball": {"c": c, "d": d, "d_value": float(av.d_estimate if d == "estimate" else av.d_measured),
                 "radii": [float(r) for r in m.stats.radii], "rule": f"r = c * d(P'), d(P') = {rule}"},
        "mesh": {k: v for k, v in aud.items() if k != "distance"},
        "distance": aud["distance"],
        "bpa_stats": m.stats.as_dict(),
    }


def _write_demo(folder: Path, vs: VirtualScan, av: AveragedCloud, m: Mesh, radii: tuple, aud: dict,
                color: dict | None, *, preview: bool, stages: _Stages) -> dict:
    """Write averaged.ply, mesh.ply and preview.png; the paths of every demo file but report.json."""
    t = time.perf_counter()
    paths = {"camera1.ply": vs.paths[0], "camera2.ply": vs.paths[1]}
    paths["averaged.ply"] = write_averaged(folder / "averaged.ply", av, force=True)
    paths["mesh.ply"] = Path(m.save(folder / "mesh.ply", force=True))
    stages.timings["write"] = time.perf_counter() - t
    if preview:
        stages.say("[5/5] preview.png")
        dist = aud["distance"]
        balls = ", ".join(f"{r:.3g}" for r in radii)
        title = [f"{vs.placement.source}: {m.n_faces} faces, r = {balls} mm",
                 f"mesh->truth Hausdorff {dist['mesh_to_truth']['hausdorff']:.3g} mm, "
                 f"RMS {dist['mesh_to_truth']['rms']:.3g} mm" if dist["mesh_to_truth"] else "empty mesh",
                 *_color_title(color),
                 ("magenta" if m.colors is not None else "orange") + ": back side, seen through holes"]
        paths["preview.png"] = stages.timed("preview", save_preview, m, folder / "preview.png", title=title,
                                            force=True, views=PREVIEW_VIEWS, width=560, height=600,
                                            color_valid=av.color_valid)
    return paths



def _color_title(color: dict | None) -> list:
    """The preview's caption line on colour: the CIEDE2000 error and the vertices without one."""
    if not color:
        return []
    de, count = color["mesh"]["delta_e00"], color["mesh_vertices"]
    text = (f"colour: CIEDE2000 mean {de['mean']:.2f}, p95 {de['p95']:.2f}" if de else "colour: none measured")
    return [f"{text}; {count['without_color']} of {count['used']} vertices without colour (grey-blue)"]
