"""Scans of one object in several poses, fused into one model: what ``bpa fuse`` and
``bpa demo --poses N`` do.

A turntable never sees the face an object stands on; a second scan with the object on its side
sees it. The flow, each step a function::

    rest_rotations(mesh, n)          -> (3, 3) rotations    upright, then other stable poses
    predicted_seen(placement, ...)   -> (n,) bool            what the rig would see of a pose
    scan_poses(mesh, n, out=...)     -> list of PoseScan     one virtual scan per pose
    read_pose_scans(folders)         -> list of PoseScan     finished scans (bpa scan --pose)
    fuse_poses(poses)                -> FusedModel           registration, averaging, BPA, holes
    truth_report(model, poses, truth) -> dict                errors against the known truth

:func:`fuse_poses` registers every pose into the frame of the first
(:func:`averaging.register_poses`, with the normals that face each point's camera), averages
all the poses' camera clouds as sources of one averaging (one ``counts`` column per camera of
each pose), runs Ball-Pivoting with the paper's radius r = c · d(P'), d(P') = 2 · min d(P_i)
over all sources, and optionally closes the holes no pose saw (:func:`bpa.close_holes`). A
registration that fails raises :class:`averaging.RegistrationError` naming the pose and why:
a model fused from a wrong alignment is never made. Files are written at the end, under
temporary names first and renamed, so that a run that fails writes nothing.

Example
-------
>>> from bpa.app.poses import demo_poses                  # doctest: +SKIP
>>> result = demo_poses("bunny", poses=2, steps=400, out="bunny-poses")   # doctest: +SKIP
>>> result.report["truth"]["covered_fraction"]             # doctest: +SKIP
"""
from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import trimesh

from averaging import (AveragedCloud, PoseRegistration, RegistrationError, average_clouds,
                       ball_radius, register_poses)
from bpa import HoleClosing, Mesh, close_holes
from bpa.app._checks import integer, positive_float, positive_int
from bpa.app._config import DEFAULT_STEPS
from bpa.app.pipeline import (PREVIEW_VIEWS, average, mesh_from_cloud, read_scan_clouds,
                              read_scan_colors, say, write_averaged)
from bpa.app.preview import save_preview
from bpa.app.report import surface_distances
from bpa.audit import edge_report
from bpa.io import json_safe
from bpa.spacing import mean_spacing
from hardware import Placement, RigGeometry, load_scan, place_object, rest_poses, scan, virtual_rig
from hardware.scan_loop import POSES_DIR

__all__ = ["PoseScan", "FusedModel", "PosesResult", "rest_rotations", "predicted_seen",
           "rest_pose_placement",
           "true_transform", "pose_folder", "scan_poses", "find_pose_folders", "read_pose_scans",
           "fuse_poses", "truth_report", "write_model", "demo_poses", "summary", "COVER_TOL_MM",
           "POSES_FOLDER", "DEMO_POSES_FILES", "RegistrationError"]

#: Folder of a scan that holds its poses: ``OUT/poses/NAME/`` (``bpa scan --pose NAME``).
POSES_FOLDER = POSES_DIR

#: A truth sample within this distance of the mesh counts as covered (mm).
COVER_TOL_MM = 0.5

#: Files ``bpa demo --poses N`` writes into its folder, besides ``poses/NAME/`` per pose.
DEMO_POSES_FILES = ("averaged.ply", "mesh.ply", "report.json", "preview.png")

#: Two resting poses are the same pose when the directions they turn down differ by less than
#: this (degrees): a spin about the vertical changes nothing the turntable sees.
SAME_POSE_DEGREES = 30.0

#: Views of the demo's picture: from the front-right above, and from the back-left below (the
#: face the object stands on in the upright pose, which only another pose sees).
POSES_PREVIEW_VIEWS = (PREVIEW_VIEWS[0], (210.0, -35.0))

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")

#: Resting poses of :func:`hardware.rest_poses` searched for distinct faces down.
_REST_POSES_SEARCHED = 64

#: ``rest_rotations(choose="coverage")``: the most probable resting poses it chooses among, and
#: the samples of the surface whose predicted visibility decides.
COVERAGE_CANDIDATES = 12
COVERAGE_SAMPLES = 2000

#: The platform hides what lies below this height (mm); a ray must meet a face this much more
#: than the cosine of its angle to count (a grazing ray gives no stripe); rays start this far
#: off the surface, so that they do not hit the face they start on.
_PLATFORM_HIDDEN_MM = 0.5
_GRAZING_COS = 0.05
_RAY_OFFSET_MM = 1e-3


# ----------------------------------------------------------------------------------------------
# results

class PoseScan(NamedTuple):
    """One pose's camera clouds.

    Attributes
    ----------
    name : str
    clouds : list of (n_i, 3) float64
        One cloud per camera, in this pose's own frame (mm).
    normals : list of (n_i, 3) float64
        Unit normals facing the camera that saw each point.
    folder : Path or None
        Where the scan lies.
    line_gap : float or None
        The largest distance between neighbouring laser lines of the scan (mm; what its
        ``scan.json`` records), or None when unknown.
    truth : (4, 4) float64 or None
        On the virtual rig: the true transform from this pose's frame into the first pose's.
    placement : hardware.Placement or None
        On the virtual rig: the object as it lay in this pose.
    colors : list of (n_i, 3) uint8 or None
        sRGB per point, one entry per camera (None for a camera without colour); None when the
        scan has no colour.
    color_valid : list of (n_i,) bool or None
        False where a point has no colour; None exactly when ``colors`` is.
    """

    name: str
    clouds: list
    normals: list
    folder: Path | None = None
    line_gap: float | None = None
    truth: np.ndarray | None = None
    placement: Placement | None = None
    colors: list | None = None
    color_valid: list | None = None


@dataclass
class FusedModel:
    """What :func:`fuse_poses` made.

    Attributes
    ----------
    registration : averaging.PoseRegistration
        Every pose's transform into the first pose's frame.
    averaged : averaging.AveragedCloud
        All poses' camera clouds averaged, in the first pose's frame; ``counts`` has one column
        per camera cloud, pose by pose (``sources`` names them).
    sources : list of (int, int)
        (pose, camera) of each ``counts`` column.
    mesh : bpa.Mesh
        The Ball-Pivoting mesh over ``averaged.points`` (then the vertices hole closing added).
    holes : bpa.HoleClosing or None
        What hole closing did (None when it was not asked for).
    pivoted : bpa.Mesh
        The Ball-Pivoting mesh that hole closing started from: Ball-Pivoting's faces less its
        lone triangles (faces that share no edge with another: no hole closing can close one),
        in their order (``mesh`` itself when no hole closing was asked for).
    radius : float
        The ball radius r = c · d(P').
    report : dict
        What ``report.json`` holds (:func:`fuse_poses`'s keys; :func:`truth_report` adds
        ``truth``).
    """

    registration: PoseRegistration
    averaged: AveragedCloud
    sources: list
    mesh: Mesh
    holes: HoleClosing | None
    pivoted: Mesh
    radius: float
    report: dict


@dataclass
class PosesResult:
    """What :func:`demo_poses` made: the poses, the model, and the files written."""

    poses: list
    model: FusedModel
    truth: object
    paths: dict = field(default_factory=dict)

    @property
    def report(self) -> dict:
        return self.model.report


# ----------------------------------------------------------------------------------------------
# poses of the virtual object

def rest_rotations(mesh=None, count: int = 2, *, choose: str = "probable") -> list:
    """Rotations that lay an object in its resting poses: upright first, then stable poses
    (:func:`hardware.rest_poses`) in which another face is down.

    Parameters
    ----------
    mesh : None, str, Path or trimesh.Trimesh
        What :func:`hardware.place_object` takes (None: the pencil holder), +y up.
    count : int
        How many rotations (>= 1).
    choose : {"probable", "coverage"}
        ``"probable"`` (the default): the most probable poses, in order. ``"coverage"``: each
        next pose is, among the :data:`COVERAGE_CANDIDATES` most probable resting poses, the
        one that the virtual rig is predicted to see the most of what the poses before it did
        not (:func:`predicted_seen`; the most probable one on a tie). The prediction casts
        rays on the mesh, which takes seconds to minutes for the bundled meshes (docs/poses.md
        has the figures).

    Returns
    -------
    list of (3, 3) float64
        Proper rotations, the first the identity; give one to :func:`hardware.place_object` as
        ``rotation``. A pose whose face down is less than :data:`SAME_POSE_DEGREES` from that of
        a pose already chosen is not chosen again (a spin about the vertical changes nothing
        the turntable sees). The first k of ``count`` rotations do not depend on ``count``.

    Raises
    ------
    ValueError
        ``count`` < 1, ``choose`` unknown, or the object has fewer distinct resting poses than
        ``count`` (among the candidates searched).
    """
    count = positive_int("count", count)
    if choose not in ("coverage", "probable"):
        raise ValueError(f"choose must be 'coverage' or 'probable', got {choose!r}")
    rotations = [np.eye(3)]
    if count == 1:
        return rotations
    down = np.array([0.0, -1.0, 0.0])
    searched = _REST_POSES_SEARCHED if choose == "probable" else COVERAGE_CANDIDATES
    candidates = [(r, r.T @ down) for r in rest_poses(mesh, n=searched)]
    faces_down = [down]

    def distinct(turned_down):
        return min(_degrees_between(turned_down, d) for d in faces_down) >= SAME_POSE_DEGREES

    if choose == "coverage":
        points, normals = _surface_samples(mesh)
        upright, geometry = place_object(mesh), RigGeometry()
        caster = _input_caster(upright)
        seen = _seen(upright, points, normals, geometry, caster)
        scores = {}
    while len(rotations) < count:
        left = [(k, r, d) for k, (r, d) in enumerate(candidates) if distinct(d)]
        if not left:
            raise ValueError(f"the object has {len(rotations)} distinct resting poses, fewer "
                             f"than the {count} asked for")
        if choose == "probable":
            _, rotation, turned_down = left[0]
        else:
            for k, r, _ in left:
                if k not in scores:
                    scores[k] = _seen(place_object(mesh, rotation=r), points, normals,
                                      geometry, caster)
            gains = [np.count_nonzero(scores[k] & ~seen) for k, _, _ in left]
            best = int(np.argmax(gains))            # the first, most probable, on a tie
            k, rotation, turned_down = left[best]
            seen = seen | scores[k]
        rotations.append(rotation)
        faces_down.append(turned_down)
    return rotations


def _surface_samples(mesh) -> tuple:
    """:data:`COVERAGE_SAMPLES` seeded samples of the object's surface and their normals, in
    the coordinates of its input (what :attr:`hardware.Placement.rotation` turns)."""
    upright = place_object(mesh)
    points, face = trimesh.sample.sample_surface(upright.mesh, COVERAGE_SAMPLES, seed=0)
    rotation = np.asarray(upright.rotation, dtype=np.float64)
    inputs = ((np.asarray(points) - np.asarray(upright.offset)) / upright.scale) @ rotation
    normals = np.asarray(upright.mesh.face_normals[face]) @ rotation
    return inputs, normals


def predicted_seen(placement: Placement, points, normals, *, geometry=None) -> np.ndarray:
    """Which points of an object the virtual rig would measure with it placed as
    ``placement``: a cheap prediction of a scan's coverage, without rendering.

    A point on the turntable crosses the laser plane, on the laser's side, at one angle of the
    turn; it is measured when it lies above the platform (0.5 mm) and, at that angle, both the
    laser and at least one camera (:class:`hardware.virtual.RigGeometry`: their positions)
    face it and reach it without the object in the way (rays cast on ``placement.mesh``).
    The cameras' field of view and the laser's fan are not modelled.

    Parameters
    ----------
    placement : hardware.Placement
    points, normals : (n, 3) array_like of float
        Points of the object and their outward normals, in the coordinates of its input
        (placed at ``scale * rotation @ x + offset``).
    geometry : hardware.virtual.RigGeometry, optional
        The rig's geometry (default: the default rig's, what :func:`scan_poses` scans with).

    Returns
    -------
    (n,) bool

    Raises
    ------
    TypeError
        ``placement`` is not a :class:`hardware.Placement`, or ``geometry`` not a
        :class:`hardware.virtual.RigGeometry`.
    ValueError
        ``points`` or ``normals`` not (n, 3) of one length, not finite, or a normal of length 0.
    """
    if not isinstance(placement, Placement):
        raise TypeError(f"placement must be a hardware.Placement, got {type(placement).__name__}")
    if geometry is not None and not isinstance(geometry, RigGeometry):
        raise TypeError(f"geometry must be a hardware.virtual.RigGeometry, got "
                        f"{type(geometry).__name__}")
    points = _finite_rows(points, "points")
    normals = _finite_rows(normals, "normals")
    if len(normals) != len(points):
        raise ValueError(f"normals must have one row per point ({len(points)}), got {len(normals)}")
    length = np.linalg.norm(normals, axis=1)
    if len(length) and not length.min() > 0:
        raise ValueError(f"normals[{int(np.argmin(length))}] has length 0: no outward direction")
    # unit normals: the grazing test compares a cosine
    return _seen(placement, points, normals / length[:, None], geometry or RigGeometry(),
                 _input_caster(placement))


def _finite_rows(values, name: str) -> np.ndarray:
    """``values`` as an (n, 3) float64 array of finite numbers, else ValueError naming ``name``."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (n, 3) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be an (n, 3) array, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (row {int(np.argwhere(~np.isfinite(arr))[0, 0])} "
                         f"is not)")
    return arr


def _input_caster(placement: Placement):
    """A ray caster on the placed mesh moved back into its input's coordinates: one for every
    placement of the object (building it costs more than its queries)."""
    rotation = np.asarray(placement.rotation, dtype=np.float64)
    vertices = ((np.asarray(placement.mesh.vertices) - np.asarray(placement.offset))
                / placement.scale) @ rotation
    mesh = trimesh.Trimesh(vertices, np.asarray(placement.mesh.faces), process=False)
    return trimesh.ray.ray_triangle.RayMeshIntersector(mesh)


def _seen(placement, points, normals, geometry, caster) -> np.ndarray:
    """:func:`predicted_seen`, with ``caster`` (:func:`_input_caster`) given."""
    rotation = np.asarray(placement.rotation, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    placed = points @ rotation.T * placement.scale + placement.offset
    turned_normals = np.asarray(normals, dtype=np.float64) @ rotation.T
    # the turn that brings each point into the laser plane (x = 0) on the laser's side (z > 0)
    angle = np.arctan2(placed[:, 0], placed[:, 2])
    cos, sin = np.cos(angle), np.sin(angle)
    alpha = math.radians(geometry.camera_angle_deg)
    sources = [(0.0, geometry.laser_height, geometry.laser_distance)] + [
        (side * geometry.camera_distance * math.sin(alpha), geometry.camera_height,
         geometry.camera_distance * math.cos(alpha)) for side in (1.0, -1.0)]
    above = placed[:, 1] > _PLATFORM_HIDDEN_MM

    def reached(source):
        # the source turned back by the point's angle: where it stands in the object's frame
        x, y, z = source
        at = np.stack([cos * x + sin * z, np.full(len(placed), y), cos * z - sin * x], axis=1)
        ray = at - placed
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        out = above & (np.einsum("ij,ij->i", ray, turned_normals) > _GRAZING_COS)
        index = np.flatnonzero(out)
        if len(index):
            back = ray[index] @ rotation             # the rays in the input's coordinates
            start = points[index] + (_RAY_OFFSET_MM / placement.scale) * back
            out[index] = ~caster.intersects_any(start, back)
        return out

    cameras = reached(sources[1]) | reached(sources[2])
    return reached(sources[0]) & cameras


def _degrees_between(a, b) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def true_transform(placement: Placement, reference: Placement) -> np.ndarray:
    """The rigid transform from ``placement``'s frame into ``reference``'s: two placements of
    one object (:func:`hardware.place_object` with the same scale, other rotations).

    Returns
    -------
    (4, 4) float64
        ``T`` with ``reference.mesh.vertices == placement.mesh.vertices @ T[:3, :3].T + T[:3, 3]``.

    Raises
    ------
    ValueError
        The placements differ in scale (then no rigid transform relates them).
    """
    if not math.isclose(placement.scale, reference.scale, rel_tol=1e-12):
        raise ValueError(f"the placements are scaled differently ({placement.scale:g} and "
                         f"{reference.scale:g}): no rigid transform takes one onto the other")
    rotation = np.asarray(reference.rotation) @ np.asarray(placement.rotation).T
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = np.asarray(reference.offset) - rotation @ np.asarray(placement.offset)
    return out


def rest_pose_placement(mesh=None, k: int = 0, *, scale=None) -> Placement:
    """The object placed on the platform in its ``k``-th resting pose (:func:`rest_rotations`;
    0 is upright), scaled as the upright object is.

    Raises
    ------
    ValueError
        ``k`` < 0, the object has no ``k``-th resting pose, or what
        :func:`hardware.place_object` refuses.
    """
    k = positive_int("k", k, 0)
    if k == 0:
        return place_object(mesh, scale=scale)
    return place_object(mesh, scale=scale, rotation=rest_rotations(mesh, k + 1)[k])


def pose_folder(out, name: str) -> Path:
    """``out/poses/name``, the folder of one pose of a scan.

    Raises
    ------
    ValueError
        ``name`` is not a plain folder name (1 to 100 letters, digits, ``_ . -``, starting with
        a letter or digit; what :func:`hardware.scan` takes as ``pose``).
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name) or len(name) > 100:
        raise ValueError(f"pose name must be a plain folder name (letters, digits, '_', '.', '-', "
                         f"starting with a letter or digit), got {name!r}")
    return Path(out) / POSES_FOLDER / name


def scan_poses(mesh=None, poses: int = 2, *, steps: int = DEFAULT_STEPS, out, width: int = 1280,
               height: int = 960, seed: int = 0, scale=None, progress: bool = False,
               force: bool = False, choose: str = "probable") -> list:
    """Scan an object on the virtual rig in its ``poses`` resting poses (:func:`rest_rotations`).

    Pose ``k`` is placed by :func:`hardware.place_object` with its rotation (every pose scaled
    alike) and scanned into ``out/poses/pose<k>/`` (:func:`hardware.scan` with ``pose``).

    Parameters
    ----------
    mesh, scale
        What :func:`hardware.place_object` takes.
    poses : int
        Number of poses (>= 1).
    steps, width, height, seed, progress, force
        As for :func:`bpa.app.pipeline.virtual_scan`; pose ``k`` uses the noise seed ``seed + k``.
    choose : {"probable", "coverage"}
        Which resting poses (:func:`rest_rotations`).

    Returns
    -------
    list of PoseScan
        With ``truth`` (the true transform into pose 0's frame) and ``placement``.
    """
    poses = positive_int("poses", poses)
    seed = integer("seed", seed)
    if out is None:
        raise ValueError("out must be a folder for the scans")
    scans, upright = [], None
    for k, rotation in enumerate(rest_rotations(mesh, poses, choose=choose)):
        placement = place_object(mesh, scale=scale, rotation=None if k == 0 else rotation)
        if k == 0:
            upright = placement
        name = f"pose{k}"
        say(progress, f"      pose {k + 1}/{poses} ({name}): {_rotation_words(rotation)}")
        rig = virtual_rig(mesh=placement, width=width, height=height, seed=seed + k)
        res = scan(rig, steps=steps, out=out, pose=name, progress=progress, force=force)
        gap = None if res.resolution is None else _finite_or_none(res.resolution.line_gap_mm)
        colored = any(c.colors is not None for c in res.clouds)
        scans.append(PoseScan(name, [c.points for c in res.clouds], list(res.normals), res.out, gap,
                              true_transform(placement, upright), placement,
                              [c.colors for c in res.clouds] if colored else None,
                              [c.color_valid for c in res.clouds] if colored else None))
    return scans


def _rotation_words(rotation) -> str:
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(rotation) - 1.0) / 2.0))))
    return "upright" if angle < 1e-9 else f"turned {angle:.1f} deg onto another resting face"


# ----------------------------------------------------------------------------------------------
# finished scans

def find_pose_folders(folders) -> list:
    """The pose folders of the given scan folders, in order: a folder that holds camera clouds
    is one pose; a folder with ``poses/NAME/`` subfolders gives each of them, by name (after
    its own clouds, if it has any).

    Returns
    -------
    list of (str, Path)
        Pose name (the folder's name) and folder.

    Raises
    ------
    FileNotFoundError
        A folder that does not exist.
    ValueError
        A path that is not a folder, a folder with neither camera clouds nor poses, a pose
        folder given twice.
    """
    if isinstance(folders, (str, Path)):
        folders = [folders]
    found = []
    for folder in map(Path, folders):
        if not folder.exists():
            raise FileNotFoundError(f"scan folder {str(folder)!r} does not exist")
        if not folder.is_dir():
            raise ValueError(f"scan {str(folder)!r} is not a folder")
        poses_dir = folder / POSES_FOLDER
        subs = sorted(p for p in poses_dir.iterdir() if p.is_dir()) if poses_dir.is_dir() else []
        own = (folder / "camera1.ply").exists() or (folder / "scan.json").exists()
        if not own and not subs:
            raise ValueError(f"scan {str(folder)!r} holds no camera clouds (camera1.ply ...) and "
                             f"no {POSES_FOLDER}/ folder: is it a finished scan?")
        found += ([(folder.resolve().name, folder)] if own else []) + [(p.name, p) for p in subs]
    seen = {}
    for name, folder in found:
        key = folder.resolve()
        if key in seen:
            raise ValueError(f"the pose folder {str(folder)!r} is given twice (also as "
                             f"{str(seen[key])!r}): give each pose once")
        seen[key] = folder
    return found


def _camera_count(folder: Path) -> int:
    """How many camera clouds a scan folder should hold: what its finished scan.json lists,
    else the camera<i>.ply present from 1 on."""
    if (folder / "scan.json").exists():
        meta = load_scan(folder)
        if not meta.get("finished"):
            raise ValueError(f"scan {str(folder)!r} is not finished (its scan.json says so): "
                             f"resume it with `bpa scan --resume` first")
        files = [f for f in meta.get("files", ()) if re.fullmatch(r"camera\d+\.ply", str(f))]
        if files:
            return len(files)
    count = 0
    while (folder / f"camera{count + 1}.ply").exists():
        count += 1
    if count == 0:
        raise ValueError(f"scan {str(folder)!r} holds no camera1.ply")
    return count


def read_pose_scans(folders) -> list:
    """The camera clouds of finished scans, one :class:`PoseScan` per pose folder
    (:func:`find_pose_folders`).

    Raises
    ------
    ValueError
        Fewer than two poses, a pose folder missing a camera cloud (or its normals), an
        unfinished scan, two poses that hold the same points (one scan given twice).
    FileNotFoundError
        A folder that does not exist.
    """
    found = find_pose_folders(folders)
    if len(found) < 2:
        raise ValueError(f"fusing needs at least two poses, found {len(found)} in "
                         f"{', '.join(str(f) for _, f in found) or 'nothing'}")
    scans = []
    for name, folder in found:
        clouds = read_scan_clouds(folder, cameras=_camera_count(folder))
        gap = _finite_or_none((clouds.settings.get("resolution") or {}).get("line_gap_mm"))
        colors = read_scan_colors(folder, cameras=len(clouds.clouds))
        scans.append(PoseScan(name, list(clouds.clouds), list(clouds.normals), folder, gap,
                              colors=colors.colors, color_valid=colors.color_valid))
    return scans


def _finite_or_none(value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) and value > 0 else None


def _check_distinct(poses) -> None:
    stacked = [np.concatenate(p.clouds) for p in poses]
    for i in range(len(poses)):
        for j in range(i):
            if stacked[i].shape == stacked[j].shape and np.array_equal(stacked[i], stacked[j]):
                raise ValueError(f"poses {j} ({poses[j].name!r}) and {i} ({poses[i].name!r}) hold "
                                 f"the same points: one scan given twice; give scans of "
                                 f"different poses")


# ----------------------------------------------------------------------------------------------
# fusion

def _moved(array, transform, translate: bool = True):
    out = np.asarray(array, dtype=np.float64) @ transform[:3, :3].T
    return out + transform[:3, 3] if translate else out


def _check_poses(poses) -> list:
    if isinstance(poses, (str, bytes)) or not hasattr(poses, "__len__"):
        raise TypeError(f"poses must be a sequence of PoseScan, got {type(poses).__name__}")
    poses = list(poses)
    if len(poses) < 2:
        raise ValueError(f"poses must hold at least two poses, got {len(poses)}")
    for k, p in enumerate(poses):
        if not isinstance(p, PoseScan):
            raise TypeError(f"poses[{k}] must be a PoseScan, got {type(p).__name__}")
        if len(p.clouds) != len(p.normals) or not p.clouds:
            raise ValueError(f"poses[{k}] ({p.name!r}) must hold one normal array per camera cloud")
    _check_distinct(poses)
    return poses


def fuse_poses(poses, *, c: float = 2.5, close_holes_max_edges=None, max_distance=None,
               seed: int = 0, progress: bool = False) -> FusedModel:
    """Register the poses, average all their clouds, run Ball-Pivoting, and close holes.

    Parameters
    ----------
    poses : sequence of PoseScan
        At least two; the first is the reference frame. Not modified.
    c : float
        Ball radius constant: r = c · d(P'), d(P') = 2 · min d(P_i) over every camera cloud of
        every pose (the paper's rule).
    close_holes_max_edges : int, optional
        Close every hole of at most this many edges (:func:`bpa.close_holes`), after dropping
        the lone triangles (faces sharing no edge with another, which no hole closing can
        close; ``report["holes"]["lone_faces_dropped"]`` counts them); None: none.
    max_distance : float, optional
        Correspondence distance of the registration (:func:`averaging.register_poses`).
        Default: the larger of three mean spacings of the first pose and the largest laser-line
        gap the poses record (``PoseScan.line_gap``): a point of one pose lies between two
        lines of the other, up to half a gap from the nearest of their points, and must still
        count as overlap.
    seed : int
        Seed of the registration's samples.
    progress : bool
        Stage lines and Ball-Pivoting's progress bar on stderr.

    Returns
    -------
    FusedModel

    Raises
    ------
    averaging.RegistrationError
        A pose could not be registered (too little overlap, a symmetric object, ...): the
        message names the pose and the reason. Nothing is made from a failed registration.
    ValueError, TypeError
        Bad arguments; two poses that hold the same points.
    """
    poses = _check_poses(poses)
    c = positive_float("c", c)
    seed = integer("seed", seed)
    if close_holes_max_edges is not None:
        close_holes_max_edges = positive_int("close_holes_max_edges", close_holes_max_edges, 3)
    timings = {}
    t = time.perf_counter()
    say(progress, f"[1/4] register {len(poses)} poses into the frame of {poses[0].name!r}")
    kept = [[(i, j) for j, cl in enumerate(p.clouds) if len(cl)] for i, p in enumerate(poses)]
    stacked = [np.concatenate(p.clouds) for p in poses]
    if max_distance is None:
        max_distance = _correspondence_distance(stacked[0], poses)
    else:
        max_distance = positive_float("max_distance", max_distance)
    reg = register_poses(stacked, normals=[np.concatenate(p.normals) for p in poses],
                         max_distance=max_distance, seed=seed)
    timings["register"] = time.perf_counter() - t
    if not reg.ok:
        names = {f"pose {i}:": f"pose {i} ({p.name!r}):" for i, p in enumerate(poses)}
        reason = re.sub(r"pose \d+:", lambda m: names.get(m.group(0), m.group(0)), reg.reason)
        raise RegistrationError(f"registration failed, nothing fused: {reason}")
    for i, r in enumerate(reg.registrations, start=1):
        say(progress, f"      pose {i} ({poses[i].name!r}): overlap {r.overlap:.1%}, RMS {r.rms:.3g}")
    t = time.perf_counter()
    sources = [s for pose in kept for s in pose]
    say(progress, f"[2/4] average {len(sources)} camera clouds of {len(poses)} poses")
    av = average([_moved(poses[i].clouds[j], reg.transforms[i]) for i, j in sources],
                 [_moved(poses[i].normals[j], reg.transforms[i], False) for i, j in sources],
                 **_source_colors(poses, sources))
    timings["average"] = time.perf_counter() - t
    radius = float(ball_radius(c, av.d_estimate))
    say(progress, f"[3/4] Ball-Pivoting: {len(av.points)} points, r = {c:g} * {av.d_estimate:.4g} "
                  f"= {radius:.4g}")
    t = time.perf_counter()
    mesh = mesh_from_cloud(av, radius=radius, c=c, progress=progress)
    timings["reconstruct"] = time.perf_counter() - t
    holes, pivoted, lone = None, mesh, 0
    if close_holes_max_edges is not None:
        say(progress, f"[4/4] close holes of up to {close_holes_max_edges} edges")
        t = time.perf_counter()
        pivoted, lone = _without_lone_faces(mesh)
        holes = close_holes(pivoted, max_edges=close_holes_max_edges)
        timings["close_holes"] = time.perf_counter() - t
        mesh = holes.mesh     # close_holes keeps the colours and colours its patches
    report = _fusion_report(poses, reg, av, sources, mesh, holes, c, radius, close_holes_max_edges)
    if holes is not None:
        report["holes"]["lone_faces_dropped"] = lone
    report["timings_s"] = timings
    return FusedModel(reg, av, sources, mesh, holes, pivoted, radius, report)


def _source_colors(poses, sources) -> dict:
    """``colors`` and ``color_valid`` of :func:`bpa.app.pipeline.average`, one entry per
    (pose, camera) source; nothing when no pose has colour (the averaging then runs as it
    always did)."""
    if all(p.colors is None for p in poses):
        return {}
    colors = [None if poses[i].colors is None else poses[i].colors[j] for i, j in sources]
    valid = [None if poses[i].color_valid is None else poses[i].color_valid[j] for i, j in sources]
    return {"colors": colors, "color_valid": valid}


def _without_lone_faces(mesh: Mesh) -> tuple:
    """``mesh`` without its lone triangles (faces that share no edge with another face: no
    hole closing can close one, it would glue a face onto its own back), and how many."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        return mesh, 0
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    keys = edges[:, 0] * (int(faces.max()) + 1) + edges[:, 1]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    lone = (counts[inverse].reshape(-1, 3) == 1).all(axis=1)
    if not lone.any():
        return mesh, 0
    return replace(mesh, faces=faces[~lone],
                   face_radius=np.asarray(mesh.face_radius)[~lone]), int(np.count_nonzero(lone))


def _correspondence_distance(reference, poses) -> float:
    """Three mean spacings of ``reference``, or the largest recorded line gap of the poses
    when that is larger."""
    floor = 3.0 * mean_spacing(reference) if len(reference) >= 2 else 0.0
    return float(max([floor] + [p.line_gap for p in poses if p.line_gap is not None]))


def _mesh_summary(mesh: Mesh) -> dict:
    """Edge counts and watertightness (trimesh's ``is_watertight``, ``is_winding_consistent``)."""
    summary = edge_report(np.asarray(mesh.faces))
    tm = mesh.to_trimesh(drop_unused=True)
    summary.update(watertight=bool(len(tm.faces) and tm.is_watertight),
                   winding_consistent=bool(len(tm.faces) and tm.is_winding_consistent))
    return summary


def _fusion_report(poses, reg, av, sources, mesh, holes, c, radius, max_edges) -> dict:
    counts = np.asarray(av.counts)
    pose_of = np.array([i for i, _ in sources])
    entries = []
    for i, pose in enumerate(poses):
        seen = counts[:, pose_of == i].sum(axis=1) > 0
        entry = {"name": pose.name, "folder": None if pose.folder is None else str(pose.folder),
                 "points": {f"camera{j + 1}": int(len(cl)) for j, cl in enumerate(pose.clouds)},
                 "share_of_model": float(np.mean(seen)) if len(seen) else 0.0,
                 "registration": None}
        if i > 0:
            r = reg.registrations[i - 1]
            entry["registration"] = {
                "ok": bool(r.ok), "reason": r.reason, "rms": float(r.rms),
                "plane_rms": float(r.plane_rms), "overlap": float(r.overlap),
                "converged": bool(r.converged), "conditioning": float(r.conditioning),
                "runner_up_overlap": float(r.runner_up_overlap),
                "transform": np.asarray(reg.transforms[i]).tolist()}
        entries.append(entry)
    report = {
        "format": "bpa-fuse/1",
        "poses": entries,
        "registration": {"ok": bool(reg.ok), "reason": reg.reason},
        "averaging": {"sources": [f"{poses[i].name}/camera{j + 1}" for i, j in sources],
                      "points": int(len(av.points)), "merged_points": int(np.count_nonzero(av.merged)),
                      "region_size": float(av.region_size), "d_estimate": float(av.d_estimate)},
        "ball": {"c": c, "radius": radius, "rule": "r = c * d(P'), d(P') = 2 * min d(P_i) over "
                                                   "every camera cloud of every pose (the paper)"},
        "mesh": _mesh_summary(mesh),
        "holes": None,
        "color": None if av.colors is None else {
            "points_with_color": float(np.mean(av.color_valid)) if len(av.points) else 0.0},
    }
    if holes is not None:
        report["holes"] = {"max_edges": max_edges, "closed": len(holes.closed),
                           "left": len(holes.left), "left_reasons": sorted(set(holes.left_reasons)),
                           "left_edges": sorted((len(loop) for loop in holes.left), reverse=True),
                           "faces_added": int(holes.faces_added),
                           "vertices_added": int(holes.vertices_added)}
    return report


# ----------------------------------------------------------------------------------------------
# against the truth (virtual rig)

def _rotation_error_deg(a, b) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(a @ b.T) - 1.0) / 2.0))))


def truth_report(model: FusedModel, poses, truth, *, per_pose_meshes: bool = True,
                 samples: int = 20_000, seed: int = 0, c: float = 2.5) -> dict:
    """How the fused model compares with the true surface; also stored as
    ``model.report["truth"]``.

    Parameters
    ----------
    model : FusedModel
    poses : sequence of PoseScan
        With ``truth`` transforms (:func:`scan_poses`).
    truth : trimesh.Trimesh
        The true surface in the first pose's frame.
    per_pose_meshes : bool
        Also mesh each pose alone (its own cameras, the paper's radius) and measure how much of
        the truth it covers: the one-pose figure to compare the fused one with.
    samples, seed : int
        Surface samples per direction (see :func:`bpa.app.report.surface_distances`).
    c : float
        Ball radius constant of the one-pose meshes.

    Returns
    -------
    dict
        ``covered_fraction`` (truth samples within :data:`COVER_TOL_MM` of the mesh),
        ``truth_to_mesh`` and ``mesh_to_truth`` distances, ``object_size_mm``,
        ``truth_to_mesh_hausdorff_relative``, ``before_holes`` (the coverage and distances of
        the mesh before hole closing; None when no hole was closed), and per pose:
        ``turned_deg`` (how far its placement turned the object from upright),
        ``rotation_error_deg``,
        ``translation_error_mm``, ``max_displacement_mm`` of the registration against the true
        transform, and (``per_pose_meshes``) ``covered_fraction`` of that pose alone.
    """
    size = float(np.max(truth.extents))
    dist = surface_distances(model.mesh, truth, samples=samples, seed=seed, cover_tol=COVER_TOL_MM)
    out = {"object_size_mm": size, "cover_tol_mm": COVER_TOL_MM,
           "covered_fraction": dist["covered_fraction"], "truth_to_mesh": dist["truth_to_mesh"],
           "mesh_to_truth": dist["mesh_to_truth"],
           "truth_to_mesh_hausdorff_relative": dist["truth_to_mesh"]["hausdorff"] / size,
           "before_holes": None, "poses": []}
    if model.holes is not None:
        before = surface_distances(model.pivoted, truth, samples=samples, seed=seed,
                                   cover_tol=COVER_TOL_MM)
        out["before_holes"] = {"covered_fraction": before["covered_fraction"],
                               "truth_to_mesh": before["truth_to_mesh"]}
    for i, pose in enumerate(poses):
        entry = {"name": pose.name}
        if pose.placement is not None:
            entry["turned_deg"] = _rotation_error_deg(np.asarray(pose.placement.rotation), np.eye(3))
        if pose.truth is not None:
            est, true = np.asarray(model.registration.transforms[i]), np.asarray(pose.truth)
            points = np.concatenate(pose.clouds)
            entry.update(rotation_error_deg=_rotation_error_deg(est[:3, :3], true[:3, :3]),
                         translation_error_mm=float(np.linalg.norm(est[:3, 3] - true[:3, 3])),
                         max_displacement_mm=float(np.max(np.linalg.norm(
                             _moved(points, est) - _moved(points, true), axis=1))))
        if per_pose_meshes:
            entry["covered_fraction"] = _single_pose_coverage(pose, model.registration.transforms[i],
                                                              truth, c, samples, seed)
        out["poses"].append(entry)
    model.report["truth"] = out
    return out


def _single_pose_coverage(pose: PoseScan, transform, truth, c: float, samples: int, seed: int):
    """Share of the truth that the mesh of one pose alone covers (its cameras averaged, the
    paper's radius), moved into the first pose's frame by ``transform``."""
    clouds = [(cl, n) for cl, n in zip(pose.clouds, pose.normals) if len(cl)]
    av = average_clouds([cl for cl, _ in clouds], normals=[n for _, n in clouds])
    mesh = mesh_from_cloud(av, c=c)
    moved = replace(mesh, vertices=_moved(mesh.vertices, np.asarray(transform)),
                    normals=_moved(mesh.normals, np.asarray(transform), False))
    return surface_distances(moved, truth, samples=samples, seed=seed,
                             cover_tol=COVER_TOL_MM)["covered_fraction"]


def summary(report: dict) -> list:
    """The text summary of a fusion report (what ``bpa fuse`` and ``bpa demo --poses`` print),
    as lines."""
    lines = []
    for k, pose in enumerate(report["poses"]):
        points = " + ".join(str(n) for n in pose["points"].values())
        line = (f"pose {k}  : {pose['name']}: {points} points, "
                f"{100 * pose['share_of_model']:.1f} % of the model")
        reg = pose["registration"]
        if reg is None:
            line += " (the reference frame)"
        else:
            line += (f"; registered with overlap {100 * reg['overlap']:.1f} %, RMS {reg['rms']:.3g}, "
                     f"{'converged' if reg['converged'] else 'NOT converged'}")
        lines.append(line)
    av, ball, m = report["averaging"], report["ball"], report["mesh"]
    lines.append(f"averaged: {av['points']} points from {len(av['sources'])} camera clouds; "
                 f"r = {ball['c']:g} * {av['d_estimate']:.4g} = {ball['radius']:.4g}")
    lines.append(f"mesh    : {m['faces']} faces, {m['boundary_edges']} boundary edges, "
                 f"{m['holes']} holes, {m['non_manifold_edges']} non-manifold, "
                 f"{m['misoriented_edges']} misoriented edges; watertight: "
                 f"{'yes' if m['watertight'] and m['winding_consistent'] else 'no'}")
    if report.get("color") is not None:
        lines.append(f"colour  : {100 * report['color']['points_with_color']:.1f} % of the averaged "
                     f"points carry a colour")
    holes = report.get("holes")
    if holes is not None:
        largest = f", the largest {holes['left_edges'][0]} edges" if holes["left_edges"] else ""
        lines.append(f"holes   : {holes['closed']} closed, {holes['left']} left{largest} (up to "
                     f"{holes['max_edges']} edges closed), {holes['faces_added']} faces added")
    return lines


# ----------------------------------------------------------------------------------------------
# writing

def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.stem}.partial-{os.getpid()}{path.suffix}")


def write_model(model: FusedModel, mesh_path, *, report_path=None, averaged_path=None,
                preview_path=None, title=None, force: bool = False) -> dict:
    """Write the fused mesh (and its report, averaged cloud and picture), all or nothing.

    Every file is written under a temporary name beside its place first and renamed only when
    all are written; on any failure the temporary files are removed and nothing is left.

    Parameters
    ----------
    model : FusedModel
    mesh_path : str or Path
        ``.ply``, ``.obj``, ``.stl`` or ``.off``.
    report_path, averaged_path, preview_path : str or Path, optional
        ``model.report`` as JSON; the averaged cloud as PLY with ``count_<k>`` per source; a PNG.
    title : sequence of str, optional
        Caption of the picture.
    force : bool
        Overwrite existing files.

    Returns
    -------
    dict of str -> Path
        The files written, by their names.

    Raises
    ------
    FileExistsError
        A file exists and ``force`` is false (checked before anything is written).
    """
    targets = [(k, Path(p)) for k, p in (("mesh", mesh_path), ("averaged", averaged_path),
                                          ("preview", preview_path), ("report", report_path))
               if p is not None]
    existing = [str(p) for _, p in targets if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{', '.join(existing)} exist(s); pass --force (force=True) to "
                              f"overwrite")
    written = []
    try:
        for key, path in targets:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = _temporary(path)
            written.append((tmp, path))
            _write_one(key, model, tmp, title)
        for tmp, path in written:
            os.replace(tmp, path)
    finally:
        for tmp, _ in written:
            if tmp.exists():
                tmp.unlink()
    return {path.name: path for _, path in targets}


def _write_one(key: str, model: FusedModel, path: Path, title) -> None:
    if key == "mesh":
        model.mesh.save(path, force=True)
    elif key == "averaged":
        write_averaged(path, model.averaged, force=True)
    elif key == "preview":
        save_preview(model.mesh, path, title=title, force=True, views=POSES_PREVIEW_VIEWS,
                     width=560, height=600)
    else:
        path.write_text(json.dumps(json_safe(model.report), indent=1, allow_nan=False) + "\n")


# ----------------------------------------------------------------------------------------------
# the demo

def _check_demo_folder(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file, not a folder")
    present = [n for n in DEMO_POSES_FILES if (out / n).exists()]
    if (out / POSES_FOLDER).is_dir() and any((out / POSES_FOLDER).iterdir()):
        present.append(f"{POSES_FOLDER}/")
    if present and not force:
        raise FileExistsError(f"out {str(out)!r} holds files of an earlier run ({', '.join(present)}); "
                              f"pass --force (force=True) to overwrite them, or choose another folder")
    if force and (out / "report.json").exists():
        (out / "report.json").unlink()   # a run cut short must not leave a report that looks finished


def demo_poses(mesh=None, *, poses: int = 2, steps: int = DEFAULT_STEPS, out, c: float = 2.5,
               close_holes_max_edges=None, width: int = 1280, height: int = 960, seed: int = 0,
               scale=None, samples: int = 20_000, preview: bool = True, progress: bool = False,
               force: bool = False, choose: str = "coverage") -> PosesResult:
    """Scan an object on the virtual rig in ``poses`` resting poses, fuse them, and measure the
    model against the truth: what ``bpa demo --poses N`` does.

    Writes ``out/poses/pose<k>/`` (each pose's scan), then, all or nothing,
    ``out/averaged.ply``, ``out/mesh.ply``, ``out/report.json`` and ``out/preview.png``.

    Parameters
    ----------
    mesh, scale, steps, width, height, seed
        As for :func:`scan_poses`.
    poses : int
        Resting poses to scan (>= 2): upright, then others (``choose``).
    choose : {"coverage", "probable"}
        Which others (:func:`rest_rotations`): by default those the rig is predicted to see
        the most of what the poses before them did not (the bunny at 400 steps: 99.1 % of its
        surface covered by two poses, against 97.2 % with the most probable other pose;
        docs/poses.md); ``"probable"``: the most probable ones.
    out : str or Path
        The folder; one that holds an earlier run's files is refused unless ``force``.
    c, close_holes_max_edges
        As for :func:`fuse_poses`.
    samples : int
        Surface samples per direction for the distances.
    preview, progress, force : bool

    Returns
    -------
    PosesResult

    Raises
    ------
    averaging.RegistrationError
        A pose could not be registered; the scans are on disk, nothing else is written.
    """
    poses = positive_int("poses", poses, 2)
    samples = positive_int("samples", samples, 100)
    c = positive_float("c", c)
    if out is None:
        raise ValueError("out must be a folder")
    folder = Path(out)
    _check_demo_folder(folder, force)
    t0 = time.perf_counter()
    say(progress, f"[scan] {poses} poses, {steps} steps each")
    scans = scan_poses(mesh, poses, steps=steps, out=folder, width=width, height=height, seed=seed,
                       scale=scale, progress=progress, force=force, choose=choose)
    t_scan = time.perf_counter() - t0
    model = fuse_poses(scans, c=c, close_holes_max_edges=close_holes_max_edges, seed=seed,
                       progress=progress)
    truth = scans[0].placement.mesh
    t = time.perf_counter()
    say(progress, "[audit] against the true surface (and each pose alone)")
    truth_report(model, scans, truth, samples=samples, seed=seed, c=c)
    model.report["timings_s"].update(scan=t_scan, audit=time.perf_counter() - t)
    model.report["object"] = scans[0].placement.as_dict()
    model.report["scan"] = {"steps": steps, "width": width, "height": height, "seed": seed,
                            "choose": choose}
    tr = model.report["truth"]
    title = [f"{scans[0].placement.source}: {poses} poses fused, {model.mesh.n_faces} faces",
             f"{100 * tr['covered_fraction']:.1f} % of the truth covered, truth->mesh Hausdorff "
             f"{tr['truth_to_mesh']['hausdorff']:.3g} mm", "right: from below"]
    model.report["timings_s"]["total"] = time.perf_counter() - t0
    paths = write_model(model, folder / "mesh.ply", report_path=folder / "report.json",
                        averaged_path=folder / "averaged.ply",
                        preview_path=folder / "preview.png" if preview else None, title=title,
                        force=force)
    return PosesResult(scans, model, truth, paths)
