"""The scan loop: turntable steps × cameras × (laser off, laser on) → profiler → triangulator → disk.

Layout of the output folder ``out``::

    out/scan.json              sidecar: settings, calibration, angles, library version, state
    out/platform.json          where the platform stands: written before and after every move
    out/frames/step_0000.npz   one file per step, written atomically as soon as the step is done
    out/camera1.ply, ...       one cloud per camera (normals + provenance), written at the end

With ``pose="NAME"`` all of this goes to ``out/poses/NAME/`` instead (one folder per resting pose
of the object; the poses of one object share ``out``), and that folder's ``scan.json`` records
the pose's name.

Colour. Cameras deliver ``(h, w, 3)`` uint8 RGB (sRGB) or grey ``(h, w)`` frames
(:class:`hardware.protocols.Camera`). The profiler reads a colour frame's laser channel (red,
channel 0, unless ``profiler_options`` names a ``channel``). Each stripe point takes its colour
from the laser-off frame of its step (:func:`triangulation.sample_colors`, bilinear at the
stripe's sub-pixel position, in the camera's own distorted pixels), or, with
``color_pass=True``, from a frame taken with the rig's light on (FabScan's lit colour pass),
the laser off. The flush rule: a colour frame is always one captured after ``laser.off()`` and a
``flush()`` (after the move, or after the light is switched), never one that may still hold
laser light. Points that get no colour (outside the image, a grey frame) are marked invalid and
counted (:attr:`ScanResult.points_without_color`); the clouds, frame files and camera PLYs of a
scan whose cameras are all grey carry no colour at all, as before colour existed. Camera PLYs
of a coloured scan carry ``red green blue`` (uchar) and ``color_valid`` (uchar 0/1).

``scan.json`` (key ``resolution``) and :attr:`ScanResult.resolution` record how finely the scan
samples the object (:func:`scan_resolution`): the gap between neighbouring laser lines (the
platform step times each point's distance from the turntable axis) against the spacing of the
points along one line, and the smallest ball that bridges the lines.

An interrupted scan loses at most the step in progress: ``resume=True`` (``bpa scan --resume``)
continues with the missing steps once it has proved that it continues the same scan: the same
steps, laser, start angle, cameras, calibration, profiler options, kind of rig and object (the
virtual rig's mesh, by :func:`hardware.virtual.object_fingerprint`; compared where both rigs
name one), and the platform where the scan left it. ``platform.json`` records the platform's
angle after every finished move and the target before every move starts; a resume tells the
turntable that it stands at the recorded angle (``set_angle``: a reconnected board counts from
0 again). After a move that did not finish (a board fault or a kill mid-move) where the platform
stands is unknown and a resume is refused unless the caller says where it stands
(``platform_deg``). A folder that holds a
finished scan is refused unless ``force=True``; nothing is deleted before that check.
"""
from __future__ import annotations

import io
import json
import math
import os
import time
import zipfile
from dataclasses import asdict, dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

import bpa
from bpa.io import write_points
from bpa.radii import bridged_gap, bridging_radius, normal_reach
from triangulation import CameraPoints, RigCalibration, find_laser_line, sample_colors, triangulate

from ._render_kernels import _copy_channel
from .errors import ScanExistsError
from .limits import MAX_STEPS
from .protocols import Rig

__all__ = ["scan", "load_scan", "scan_resolution", "ScanResult", "ScanResolution", "ScanTimings",
           "FORMAT", "GAP_QUANTILE", "STEPS_MARGIN", "POSES_DIR", "LASER_CHANNEL"]

FORMAT = "bpa-scan/1"
_SIDECAR = "scan.json"
_PLATFORM = "platform.json"
_FRAMES = "frames"

#: Sub-folder of a scan folder that holds one folder per pose (``scan(..., pose=NAME)``).
POSES_DIR = "poses"

#: The channel of an RGB frame the profiler reads by default: the red of a red line laser.
LASER_CHANNEL = 0

_POSE_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


@dataclass
class ScanTimings:
    """Seconds spent in each part of the loop (the steps done in this call only).

    ``capture_s`` is the cameras' time; on the virtual rig that is the rendering.
    ``color_s`` is the sampling of the stripe points' colours.
    """

    capture_s: float = 0.0
    color_s: float = 0.0
    profiling_s: float = 0.0
    triangulation_s: float = 0.0
    motion_s: float = 0.0
    io_s: float = 0.0
    normals_s: float = 0.0
    total_s: float = 0.0


#: The line gap a scan is judged by: the gap of the points this share of the cloud stays within
#: (the points farthest from the axis, less the farthest 1 %: stray points, a protruding tip).
GAP_QUANTILE = 0.99

#: :meth:`ScanResolution.steps_for` asks for this much more than the exact step count: the
#: spacing along a line, measured again on the finer scan, comes out a little different (at
#: 1280 x 960, 0.1842 mm at 60 steps, 0.1841 mm at 182).
STEPS_MARGIN = 1.02


@dataclass(frozen=True)
class ScanResolution:
    """How finely a scan samples its object (:func:`scan_resolution`); mm and degrees.

    Attributes
    ----------
    steps : int
        Steps per turn.
    step_deg : float
        The largest angle between neighbouring platform positions (360 / steps when even).
    points : int
        Points of all cameras.
    line_spacing_mm : float
        Median distance between neighbouring points of one laser line (the same camera and
        step, image rows one apart); NaN when no line holds two such points.
    axis_distance_mm : float
        The distance from the turntable axis that :data:`GAP_QUANTILE` of the points stay
        within.
    line_gap_mm : float
        The gap between neighbouring lines there: ``axis_distance_mm`` times the step in
        radians.
    line_gap_median_mm : float
        The gap at the median distance from the axis.
    bridging_radius_mm : float
        The smallest ball that bridges ``line_gap_mm`` (:func:`bpa.radii.bridging_radius`);
        NaN without a line spacing.
    normals_k : int
        Neighbours of the PCA normals written with the clouds.
    normals_reach_mm : float
        How far along a line those fits reach (:func:`bpa.radii.normal_reach`); when this is
        less than ``line_gap_mm`` the normals were fitted over one line and their direction
        across it is arbitrary.
    cameras : tuple of dict
        Per camera: ``points``, ``line_spacing_mm``, ``axis_distance_mm``, ``line_gap_mm``.
    """

    steps: int
    step_deg: float
    points: int
    line_spacing_mm: float
    axis_distance_mm: float
    line_gap_mm: float
    line_gap_median_mm: float
    bridging_radius_mm: float
    normals_k: int
    normals_reach_mm: float
    cameras: tuple = ()

    def bridges(self, radius: float) -> bool:
        """Whether a ball of ``radius`` (mm) bridges the lines (``radius >= bridging_radius_mm``)."""
        return bool(radius >= self.bridging_radius_mm)

    @property
    def normals_reach_next_line(self) -> bool:
        """Whether the written normals were fitted over more than one line."""
        return bool(self.normals_reach_mm >= self.line_gap_mm)

    def steps_for(self, radius: float, normals_k: int | None = None) -> int | None:
        """The fewest steps per turn at which a ball of ``radius`` bridges the lines and (with
        ``normals_k``) a normal fit over that many neighbours reaches the next line.

        Rounded up from :data:`STEPS_MARGIN` times the exact count, so that the spacing of
        the finer scan, which differs a little from this one's, does not leave it one step
        short. None when no step count does: the ball is smaller than half the spacing along
        a line (a finer camera, not more steps, would help), or nothing was measured.
        """
        s, rho = self.line_spacing_mm, self.axis_distance_mm
        if not (math.isfinite(s) and s > 0 and rho > 0 and radius > 0):
            return None
        gap = bridged_gap(radius, s)
        if normals_k is not None:
            gap = min(gap, normal_reach(int(normals_k), s))
        if gap <= 0:
            return None
        return max(1, math.ceil(STEPS_MARGIN * 2.0 * math.pi * rho / gap))

    def as_dict(self) -> dict:
        """JSON-ready (NaN as None), as ``scan.json`` holds it."""
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v
        out = {k: clean(v) for k, v in asdict(self).items() if k != "cameras"}
        out["cameras"] = [{k: clean(v) for k, v in c.items()} for c in self.cameras]
        return out


def _line_spacings(cloud: CameraPoints) -> np.ndarray:
    """Distances between points of one laser line in consecutive image rows (same step)."""
    if len(cloud) < 2:
        return np.zeros(0)
    # by step, then row, as one integer key (a stable sort of a cloud that is in step order
    # already: some 100 times faster than np.lexsort)
    row = cloud.row - cloud.row.min()
    order = np.argsort(cloud.frame * (int(row.max()) + 2) + row, kind="stable")
    frame, row, pts = cloud.frame[order], cloud.row[order], cloud.points[order]
    pairs = (frame[1:] == frame[:-1]) & (row[1:] - row[:-1] == 1)
    return np.linalg.norm(pts[1:] - pts[:-1], axis=1)[pairs]


def _axis_distances(points: np.ndarray, axis) -> np.ndarray:
    rel = points - axis.axis_point
    along = rel @ axis.axis_direction
    return np.sqrt(np.maximum(0.0, np.einsum("ij,ij->i", rel, rel) - along * along))


def _median(x) -> float:
    return float(np.median(x)) if len(x) else math.nan


def _quantile(x) -> float:
    return float(np.quantile(x, GAP_QUANTILE)) if len(x) else 0.0


def scan_resolution(clouds, angles_deg, turntable, *, normals_k: int = 16) -> ScanResolution:
    """Measure how finely a scan samples its object: line gap against in-line spacing.

    Parameters
    ----------
    clouds : sequence of triangulation.CameraPoints
        One per camera, object frame (``frame`` and ``row`` say which line a point is on).
    angles_deg : (steps,) array_like of float
        The platform angle of every step.
    turntable : triangulation.TurntableAxis
        The rotation axis (``rig.calibration.turntable``).
    normals_k : int
        Neighbours of the clouds' PCA normals.

    Returns
    -------
    ScanResolution

    Raises
    ------
    ValueError
        No angles, or angles that are not finite.
    """
    angles = np.asarray(angles_deg, dtype=np.float64).ravel()
    if angles.size == 0 or not np.isfinite(angles).all():
        raise ValueError(f"angles_deg must hold the finite angle of every step, got {angles.tolist()}")
    turn = np.unique(np.mod(angles, 360.0))
    step_deg = float(np.max(np.diff(np.append(turn, turn[0] + 360.0)))) if turn.size else 360.0
    step = math.radians(step_deg)
    per_camera, spacings, distances = [], [], []
    for cloud in clouds:
        sp, rho = _line_spacings(cloud), _axis_distances(cloud.points, turntable)
        spacings.append(sp)
        distances.append(rho)
        per_camera.append({"points": len(cloud), "line_spacing_mm": _median(sp),
                           "axis_distance_mm": _quantile(rho), "line_gap_mm": _quantile(rho) * step})
    sp, rho = np.concatenate(spacings or [np.zeros(0)]), np.concatenate(distances or [np.zeros(0)])
    s, far = _median(sp), _quantile(rho)
    gap = far * step
    bridging = bridging_radius(gap, s) if gap > 0 and math.isfinite(s) and s > 0 else math.nan
    reach = normal_reach(int(normals_k), s) if math.isfinite(s) and s > 0 else math.nan
    return ScanResolution(steps=int(angles.size), step_deg=step_deg, points=int(len(rho)),
                          line_spacing_mm=s, axis_distance_mm=far, line_gap_mm=gap,
                          line_gap_median_mm=(_median(rho) * step) if len(rho) else 0.0,
                          bridging_radius_mm=bridging, normals_k=int(normals_k),
                          normals_reach_mm=reach, cameras=tuple(per_camera))


@dataclass
class ScanResult:
    """What :func:`scan` returns.

    Attributes
    ----------
    clouds : list of triangulation.CameraPoints
        One per camera, object frame, ordered by step.
    normals : list of (n_c, 3) float64
        Unit normals per cloud, oriented toward the camera that saw each point.
    paths : list of Path
        ``out/camera1.ply``, ``out/camera2.ply``, ...
    out : Path
    sidecar : Path
        ``out/scan.json``.
    angles_deg : (steps,) float64
        Platform angle of every step, as the turntable reported it.
    steps : int
    steps_scanned : int
        Steps captured by this call (``steps - steps_scanned`` came from disk on resume).
    timings : ScanTimings
    render_times : dict
        Breakdown of the virtual rig's rendering (empty for real rigs).
    resolution : ScanResolution or None
        Line gap against in-line spacing (:func:`scan_resolution`); also in ``scan.json``.
    pose : str or None
        The pose's name when the scan was one pose of several (``out`` is then
        ``.../poses/NAME``).
    points_without_color : list of int
        Per camera, the points that have no colour (every point of a cloud without colour).
    """

    clouds: list
    normals: list
    paths: list
    out: Path
    sidecar: Path
    angles_deg: np.ndarray
    steps: int
    steps_scanned: int
    timings: ScanTimings
    render_times: dict = field(default_factory=dict)
    resolution: ScanResolution | None = None
    pose: str | None = None
    points_without_color: list = field(default_factory=list)

    @property
    def n_points(self) -> list:
        return [len(c) for c in self.clouds]


def _library_version() -> str:
    try:
        return version("bpa-scan")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


def _check_steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)):
        raise TypeError(f"steps must be an integer, got {type(steps).__name__}")
    if steps <= 0:
        raise ValueError(f"steps must be > 0, got {steps}")
    if steps > MAX_STEPS:
        raise ValueError(f"steps must be <= {MAX_STEPS} (0.0036 degrees a step), got {steps}")
    return int(steps)


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _write_json(path: Path, data: dict) -> None:
    _atomic_write_bytes(path, (json.dumps(data, indent=1, sort_keys=True) + "\n").encode("utf-8"))


def _frame_path(out: Path, k: int) -> Path:
    return out / _FRAMES / f"step_{k:04d}.npz"


def _save_frame(path: Path, k: int, angle_deg: float, parts: list) -> None:
    arrays = {"step": np.int64(k), "angle_deg": np.float64(angle_deg), "n_cameras": np.int64(len(parts))}
    for c, p in enumerate(parts):
        arrays[f"c{c}_points"] = p.points
        arrays[f"c{c}_view_dirs"] = p.view_dirs
        arrays[f"c{c}_row"] = p.row
        arrays[f"c{c}_col"] = p.col
        if p.colors is not None:
            arrays[f"c{c}_colors"] = p.colors
            arrays[f"c{c}_color_valid"] = p.color_valid
        if p.sigma is not None:
            arrays[f"c{c}_sigma"] = p.sigma
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    _atomic_write_bytes(path, buf.getvalue())


def _load_frame(path: Path, n_cameras: int):
    try:
        with np.load(path) as z:
            k = int(z["step"])
            angle = float(z["angle_deg"])
            parts = []
            for c in range(n_cameras):
                pts = np.asarray(z[f"c{c}_points"], dtype=np.float64).reshape(-1, 3)
                n = pts.shape[0]
                part = CameraPoints(pts, np.asarray(z[f"c{c}_view_dirs"], np.float64).reshape(-1, 3),
                                    np.full(n, c, np.int64), np.full(n, k, np.int64),
                                    np.asarray(z[f"c{c}_row"], np.int64),
                                    np.asarray(z[f"c{c}_col"], np.float64))
                if f"c{c}_colors" in z.files:
                    part = part.with_colors(np.asarray(z[f"c{c}_colors"]).reshape(-1, 3),
                                            np.asarray(z[f"c{c}_color_valid"]).reshape(-1))
                if f"c{c}_sigma" in z.files:    # a resumed scan keeps each point's sigma
                    part = part._replace(sigma=np.asarray(z[f"c{c}_sigma"], np.float64).reshape(-1))
                parts.append(part)
    except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"frame file {str(path)!r} is damaged ({exc}); delete it and resume to "
                         f"scan that step again") from exc
    return k, angle, parts


def _settings(rig, steps, laser, start_deg, profiler_options, color_pass) -> dict:
    settings = {"steps": steps, "laser": laser, "start_deg": float(start_deg),
                "n_cameras": len(rig.cameras), "profiler": dict(profiler_options),
                "calibration": rig.calibration.to_dict(), "rig": rig.name,
                "object": (rig.info or {}).get("object")}
    if color_pass:      # recorded only when on: a scan without it writes what it always wrote
        settings["color_pass"] = True
    return settings


def _check_pose(pose) -> str | None:
    """A pose name usable as one folder name (letters, digits, ``_ - .``), or None."""
    if pose is None:
        return None
    if not isinstance(pose, str):
        raise TypeError(f"pose must be a str (a folder name), got {type(pose).__name__}")
    if not pose or pose in (".", "..") or not set(pose) <= _POSE_CHARS or len(pose) > 100:
        raise ValueError(f"pose must be a name of 1 to 100 letters, digits, '_', '-' or '.' (not "
                         f"'.' or '..'), got {pose!r}")
    return pose


def _our_files(out: Path, n_cameras: int):
    files = [out / _SIDECAR, out / _PLATFORM] + [out / f"camera{c + 1}.ply" for c in range(n_cameras)]
    frames = sorted((out / _FRAMES).glob("step_*.npz")) if (out / _FRAMES).is_dir() else []
    return [f for f in files if f.exists()], frames


def _same_setting(key: str, before, now) -> bool:
    """Whether a setting recorded in ``scan.json`` equals this call's (JSON-normalised).

    A calibration is compared by its geometry (cameras, laser planes, turntable axis) after
    reading it back, so that a scan started with an older layout of the calibration (see
    :meth:`RigCalibration.from_dict`, which has no units) can be resumed.
    """
    now = json.loads(json.dumps(now))
    if key == "rig":   # the kind of rig ("virtual", "horus", ...): a board may come back on another port
        return str(before).split(":", 1)[0] == str(now).split(":", 1)[0]
    if key == "object" and (before is None or now is None):
        return True    # a rig that cannot name its object (real rigs)
    if key == "color_pass":
        return bool(before) == bool(now)
    if key == "calibration" and before != now:
        try:
            before = json.loads(json.dumps(RigCalibration.from_dict(before).to_dict()))
        except (ValueError, TypeError):
            return False
        return all(before[k] == now[k] for k in ("cameras", "laser_planes", "turntable"))
    return before == now


def _prepare_out(out: Path, settings: dict, resume: bool, force: bool) -> dict | None:
    """Check ``out`` before anything is written; returns the sidecar to resume from, or None."""
    n_cam = settings["n_cameras"]
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file, not a folder")
    sidecar = out / _SIDECAR
    previous = None
    if sidecar.exists():
        try:
            previous = json.loads(sidecar.read_text())
        except (OSError, ValueError) as exc:
            if not force:
                raise ValueError(f"out {str(out)!r}: {_SIDECAR} is unreadable ({exc}); pass "
                                 f"force=True (--force) to start over") from exc
    files, frames = _our_files(out, n_cam)
    if force:
        for f in files + frames:
            f.unlink()
        return None
    if previous is not None and previous.get("finished"):
        raise ScanExistsError(f"out {str(out)!r} already holds a finished scan "
                              f"({previous.get('settings', {}).get('steps')} steps); pass force=True (--force) to "
                              f"overwrite it, or choose another folder")
    if resume:
        if previous is None:
            if frames or files:
                raise ValueError(f"out {str(out)!r} has scan files but no {_SIDECAR}: cannot resume; "
                                 f"pass force=True (--force) to start over")
            return None
        for key in ("steps", "laser", "start_deg", "n_cameras", "calibration", "profiler", "rig",
                    "object", "color_pass"):
            if not _same_setting(key, previous.get("settings", {}).get(key), settings.get(key)):
                raise ValueError(f"cannot resume the scan in {str(out)!r}: its {key!r} differs from "
                                 f"this call's; use the same settings, or force=True (--force) to "
                                 f"start over")
        return previous
    if previous is not None or frames or files:
        raise ScanExistsError(f"out {str(out)!r} holds an unfinished scan: pass resume=True "
                              f"(--resume) to continue it, or force=True (--force) to start over")
    return None


def scan(rig, *, steps: int, out, resume: bool = False, force: bool = False,
         progress: bool = True, laser: int = 0, start_deg: float = 0.0,
         profiler_options: dict | None = None, normals_k: int = 16,
         platform_deg: float | None = None, pose: str | None = None,
         color_pass: bool = False) -> ScanResult:
    """Scan the object on ``rig``'s turntable through a full turn of ``steps`` equal steps.

    For every step the platform moves to ``start_deg + 360 k / steps``; then, with the laser
    off and then on, every camera captures a frame (cameras that have ``flush()`` are flushed
    after every move and laser switch); :func:`triangulation.find_laser_line` finds the stripe
    in ``on`` with ``off`` as background, and :func:`triangulation.triangulate` turns it into
    object-frame points with ``rig.calibration``. Each stripe point takes its colour from the
    laser-off frame (or the lit colour pass) where the cameras deliver colour (see the module's
    docstring). Each step is written to ``out/frames/step_XXXX.npz`` before the next one starts.

    Parameters
    ----------
    rig : hardware.protocols.Rig
        E.g. :func:`hardware.virtual.virtual_rig`, or a Rig of real devices.
    steps : int
        Steps per turn, > 0.
    out : str or Path
        Output folder (created).
    resume : bool
        Continue an interrupted scan in ``out`` (the settings must match).
    force : bool
        Start over even if ``out`` holds a (finished or unfinished) scan; deletes only this
        function's own files there.
    progress : bool
        Show a tqdm progress bar (steps, points).
    laser : int
        Which of ``rig.lasers`` to use (its plane is ``rig.calibration.planes[laser]``).
    start_deg : float
        Angle of step 0.
    profiler_options : dict, optional
        Extra keyword arguments of :func:`triangulation.find_laser_line` (``method``, ``roi`` ...).
    normals_k : int
        Neighbourhood of the PCA normals written to the PLY files.
    platform_deg : float, optional
        With ``resume``: where the platform stands now, in the scan's angles, when the scan
        could not record it (a move that did not finish). Otherwise the recorded angle is used.
    pose : str, optional
        Name of the object's pose (letters, digits, ``_ - .``): the scan is written to
        ``out/poses/NAME/`` (its own ``scan.json``, frames and camera PLYs; resume and force act
        on that folder only) and its ``scan.json`` records ``"pose": NAME``.
    color_pass : bool
        Per step, after the laser frames, switch the rig's ``light`` on (when the rig has one),
        flush, capture a colour frame with the laser off, and switch the light off: the colour
        then comes from that frame instead of the laser-off frame (for rooms too dim for it).

    Returns
    -------
    ScanResult

    Raises
    ------
    TypeError
        ``rig`` is not a Rig, ``steps`` not an integer, ``pose`` not a str.
    ValueError
        ``steps <= 0``, a bad ``laser`` index, settings, rig or object that differ from the scan
        to resume, a platform whose position the scan to resume could not record, a ``pose``
        that is not a plain folder name.
    ScanExistsError
        ``out`` holds a finished scan (or an unfinished one without ``resume``) and ``force``
        is false. It is both a ``FileExistsError`` and a ``ValueError``.
    hardware.errors.BoardError, hardware.errors.CameraError
        A device failed; every step already done is on disk, so ``resume=True`` continues.

    Examples
    --------
    >>> from hardware import virtual_rig, scan                # doctest: +SKIP
    >>> result = scan(virtual_rig(width=640, height=480), steps=90, out="holder-scan")
    >>> result.paths                                          # doctest: +SKIP
    [PosixPath('holder-scan/camera1.ply'), PosixPath('holder-scan/camera2.ply')]
    """
    if not isinstance(rig, Rig):
        raise TypeError(f"rig must be a hardware.Rig, got {type(rig).__name__}")
    steps = _check_steps(steps)
    if isinstance(laser, bool) or not isinstance(laser, (int, np.integer)) \
            or not 0 <= laser < len(rig.lasers):
        raise ValueError(f"laser must be an index in 0..{len(rig.lasers) - 1}, got {laser!r}")
    start_deg = float(start_deg)
    if not math.isfinite(start_deg):
        raise ValueError(f"start_deg must be finite, got {start_deg}")
    profiler_options = dict(profiler_options or {})
    pose = _check_pose(pose)
    out = Path(out) if pose is None else Path(out) / POSES_DIR / pose
    settings = _settings(rig, steps, int(laser), start_deg, profiler_options, bool(color_pass))
    if platform_deg is not None:
        platform_deg = float(platform_deg)
        if not resume or not math.isfinite(platform_deg):
            raise ValueError(f"platform_deg must be a finite angle, given with resume=True, got "
                             f"{platform_deg} (resume={resume})")
    previous = _prepare_out(out, settings, resume, force)
    at_deg = _place_platform(out, rig.turntable, previous, platform_deg)
    (out / _FRAMES).mkdir(parents=True, exist_ok=True)

    sidecar = out / _SIDECAR
    meta = _start_sidecar(sidecar, previous, settings, rig, steps)
    if pose is not None and meta.get("pose") != pose:
        meta["pose"] = pose
        _write_json(sidecar, meta)
    done = _frames_on_disk(out, len(rig.cameras), steps)
    todo = [k for k in range(steps) if k not in done]

    timings = ScanTimings()
    t_start = time.perf_counter()
    scene = getattr(rig, "scene", None)
    render0 = asdict(scene.times) if scene is not None else {}
    loop = _Loop(rig, int(laser), steps, start_deg, profiler_options, out, timings, at_deg,
                 bool(color_pass))
    loop.run(todo, done, progress)

    t0 = time.perf_counter()
    angles = np.array([done[k][0] for k in range(steps)], dtype=np.float64)
    clouds = [CameraPoints.concatenate([done[k][1][c] for k in range(steps)])
              for c in range(len(rig.cameras))]
    t1 = time.perf_counter()
    normals = []
    for cloud in clouds:
        if len(cloud) >= 3:
            normals.append(bpa.estimate_normals(cloud.points, k=normals_k, view_dirs=cloud.view_dirs))
        else:
            normals.append(np.zeros((len(cloud), 3)))
    t2 = time.perf_counter()
    timings.normals_s += t2 - t1
    paths = _write_clouds(out, clouds, normals)
    timings.io_s += (t1 - t0) + (time.perf_counter() - t2)
    timings.total_s = time.perf_counter() - t_start
    render_times = {}
    if scene is not None:
        now = asdict(scene.times)
        render_times = {k: now[k] - render0.get(k, 0.0) for k in now}
    resolution = scan_resolution(clouds, angles, rig.calibration.turntable, normals_k=normals_k)
    without = [len(c) - (int(np.count_nonzero(c.color_valid)) if c.colors is not None else 0)
               for c in clouds]
    meta.update({"finished": True, "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                 "angles_deg": angles.tolist(), "points": [len(c) for c in clouds],
                 "files": [p.name for p in paths], "timings": asdict(timings),
                 "render_times": render_times, "resolution": resolution.as_dict()})
    if any(c.colors is not None for c in clouds):
        meta["points_without_color"] = without
    _write_json(sidecar, meta)
    return ScanResult(clouds, normals, paths, out, sidecar, angles, steps, len(todo), timings,
                      render_times, resolution, pose, without)


def _start_sidecar(sidecar: Path, previous: dict | None, settings: dict, rig, steps: int) -> dict:
    """Write ``scan.json`` before the first step (a new one, or the resumed one, re-versioned)."""
    library_version = _library_version()
    meta = previous or {
        "format": FORMAT, "library_version": library_version, "finished": False,
        "settings": json.loads(json.dumps(settings)), "rig_info": json.loads(json.dumps(rig.info, default=str)),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "angles_deg": [None] * steps,
    }
    meta["library_version"] = library_version
    _write_json(sidecar, meta)
    return meta


def _place_platform(out: Path, turntable, previous: dict | None, platform_deg) -> float:
    """The platform's angle before this call's first move; on resume the turntable is told it.

    Raises ValueError when a resume cannot know where the platform stands (see the module's
    docstring) or cannot tell the turntable.
    """
    if previous is None:
        return float(turntable.angle_deg)
    at = platform_deg
    if at is None:
        record = None
        if (out / _PLATFORM).exists():
            try:
                record = json.loads((out / _PLATFORM).read_text())
                at = float(record["angle_deg"])
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise ValueError(f"cannot resume the scan in {str(out)!r}: {_PLATFORM} is damaged "
                                 f"({exc}); turn the platform to a known angle and pass it as "
                                 f"platform_deg (bpa scan --platform-deg), or force=True (--force) to start over") from exc
        elif any((out / _FRAMES).glob("step_*.npz")):
            raise ValueError(f"cannot resume the scan in {str(out)!r}: it records no platform "
                             f"position ({_PLATFORM} is missing); pass where the platform stands as "
                             f"platform_deg (bpa scan --platform-deg), or force=True (--force) to start over")
        else:
            return float(turntable.angle_deg)   # stopped before its first move
        moving_to = record.get("moving_to")
        if moving_to is not None and getattr(turntable, "simulated", False):
            at = float(moving_to)
        elif moving_to is not None:
            raise ValueError(f"cannot resume the scan in {str(out)!r}: a move from {at:g}° to "
                             f"{float(moving_to):g}° did not finish, so where the platform stands is "
                             f"unknown; turn it to one of these angles and pass that as "
                             f"platform_deg (bpa scan --platform-deg), or force=True (--force) to start over")
    set_angle = getattr(turntable, "set_angle", None)
    if set_angle is not None:
        set_angle(at)
    elif not math.isclose(float(turntable.angle_deg), at, rel_tol=0.0, abs_tol=1e-9):
        raise ValueError(f"cannot resume the scan in {str(out)!r}: the platform stands at {at:g}° "
                         f"but the turntable reports {float(turntable.angle_deg):g}° and has no "
                         f"set_angle() to be told")
    return float(at)


def _frames_on_disk(out: Path, n_cameras: int, steps: int) -> dict:
    """Step -> (angle_deg, parts) of every frame file already in ``out/frames`` (on resume)."""
    done = {}
    for path in sorted((out / _FRAMES).glob("step_*.npz")):
        k, angle, parts = _load_frame(path, n_cameras)
        if 0 <= k < steps:
            done[k] = (angle, parts)
    return done


def _write_clouds(out: Path, clouds: list, normals: list) -> list:
    """``out/camera1.ply`` ... : points, normals, colours (when the cloud has them) and per-point
    camera, frame, row, col (and ``color_valid``, and ``sigma``, the predicted standard deviation
    along the camera ray in mm, when the cloud has them)."""
    paths = []
    for c, (cloud, nrm) in enumerate(zip(clouds, normals)):
        path = out / f"camera{c + 1}.ply"
        properties = {"camera": cloud.camera.astype(np.int32), "frame": cloud.frame.astype(np.int32),
                      "row": cloud.row.astype(np.int32), "col": cloud.col.astype(np.float32)}
        if cloud.colors is not None:
            properties["color_valid"] = cloud.color_valid.astype(np.uint8)
        if cloud.sigma is not None:
            properties["sigma"] = cloud.sigma.astype(np.float32)
        write_points(path, cloud.points, nrm, properties, colors=cloud.colors, force=True)
        paths.append(path)
    return paths


def _channel(frame: np.ndarray, channel: int) -> np.ndarray:
    """One channel of an (h, w, c) frame as a contiguous (h, w) image (a copy)."""
    out = np.empty(frame.shape[:2], dtype=frame.dtype)
    if frame.dtype == np.uint8 and frame.flags.c_contiguous:
        _copy_channel(frame, channel, out)
    else:
        np.copyto(out, frame[:, :, channel])
    return out


class _Loop:
    """The steps of one :func:`scan` call: move, capture off/on, profile, triangulate, save.

    Its arguments are :func:`scan`'s, already checked there; ``timings`` is updated in place.
    """

    def __init__(self, rig, laser: int, steps: int, start_deg: float, profiler_options: dict,
                 out: Path, timings: ScanTimings, at_deg: float, color_pass: bool = False):
        self.rig, self.laser, self.steps, self.start_deg = rig, laser, steps, start_deg
        self.profiler_options, self.out, self.timings = profiler_options, out, timings
        self.plane = rig.calibration.planes[laser]
        self.at_deg = float(at_deg)   # where the platform stands (the last finished move)
        self.color_pass = bool(color_pass)
        # where the profile runs over columns, CameraPoints.row holds the image column
        self.swap_axes = profiler_options.get("axis", "rows") == "cols"

    def _move(self, target: float) -> float:
        """Move the platform to ``target``; ``platform.json`` says where it is at every moment.

        After a failed move, a turntable that says whether its board took the move
        (``move_started``) is recorded where that puts it: at ``target`` when the board
        acknowledged it (it turns there even if nobody waits), where it was when not. Without
        ``move_started`` the move stays recorded as unfinished.
        """
        turntable, path = self.rig.turntable, self.out / _PLATFORM
        if target != self.at_deg:
            _write_json(path, {"angle_deg": self.at_deg, "moving_to": target})
        try:
            turntable.move_to(target)
        except BaseException:
            started = getattr(turntable, "move_started", None)
            if target != self.at_deg and started is not None:
                _write_json(path, {"angle_deg": target if started else self.at_deg, "moving_to": None})
            raise
        self.at_deg = float(turntable.angle_deg)
        _write_json(path, {"angle_deg": self.at_deg, "moving_to": None})
        return self.at_deg

    def run(self, todo: list, done: dict, progress: bool) -> None:
        """Scan the steps ``todo``, adding each to ``done``; every laser is off afterwards."""
        rig, timings = self.rig, self.timings
        n_points = sum(len(p) for _, parts in done.values() for p in parts)
        bar = None
        if progress:
            from tqdm.auto import tqdm  # only for the progress bar; keeps `import hardware` light

            bar = tqdm(total=self.steps, initial=self.steps - len(todo), unit="step", desc="scan",
                       dynamic_ncols=True)
            bar.set_postfix(points=n_points)
        light = getattr(rig, "light", None)
        try:
            t0 = time.perf_counter()
            for las in rig.lasers:
                las.off()
            if light is not None:
                light.off()
            rig.turntable.enable()
            timings.motion_s += time.perf_counter() - t0
            for k in todo:
                angle_deg, parts = self._step(k)
                done[k] = (angle_deg, parts)
                n_points += sum(len(p) for p in parts)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(points=n_points)
        finally:
            for dev in [*rig.lasers, *([light] if light is not None else [])]:
                try:
                    dev.off()
                except Exception:  # noqa: BLE001 - do not hide the original failure
                    pass
            if bar is not None:
                bar.close()

    def _flush(self) -> None:
        for cam in self.rig.cameras:
            flush = getattr(cam, "flush", None)
            if flush is not None:
                flush()

    def _capture_all(self) -> list:
        t0 = time.perf_counter()
        frames = [cam.capture() for cam in self.rig.cameras]
        self.timings.capture_s += time.perf_counter() - t0
        return frames

    def _color_pass(self) -> list:
        """The lit colour frames of one step: light on (when the rig has one), flush, capture,
        light off; the laser is off throughout."""
        light = getattr(self.rig, "light", None)
        t0 = time.perf_counter()
        if light is not None:
            light.on()
        self._flush()
        self.timings.motion_s += time.perf_counter() - t0
        try:
            frames = self._capture_all()
        finally:
            t0 = time.perf_counter()
            if light is not None:
                light.off()
            self.timings.motion_s += time.perf_counter() - t0
        return frames

    def _colored(self, part: CameraPoints, frame) -> CameraPoints:
        """``part`` with the colours of ``frame`` at its stripe positions (a grey frame: none)."""
        if np.ndim(frame) != 3:
            return part
        rows, cols = (part.col, part.row) if self.swap_axes else (part.row, part.col)
        colors, valid = sample_colors(frame, rows, cols)
        return part.with_colors(colors, valid)

    def _laser_images(self, on, off):
        """The profiler's input from one camera's laser-on and laser-off frames: ``(image,
        background, options)``.

        Of a colour frame the profiler reads the laser's channel (:data:`LASER_CHANNEL`, or
        the int ``channel`` of ``profiler_options``), handed to it as a grey image of that
        channel alone: the profile is the same as that of the whole frame with that channel's
        weight 1 and the others 0, bit for bit, at a third of the reading, except that only the
        laser's channel is checked for saturation (a bright green or blue of the object does
        not mark the stripe's pixels as clipped). A camera that delivers the laser's channel
        alone with the laser on (the virtual rig's default) gets that channel of its colour
        laser-off frame as the background. Channel weights, a bad channel, frames of another
        shape or dtype go to :func:`triangulation.find_laser_line` as they are (it reports
        them).

        Raises
        ------
        ValueError
            A one-channel laser-on frame with a colour laser-off frame and a ``channel`` option
            that is not the index of one of its channels.
        """
        options = self.profiler_options
        channel = options.get("channel", LASER_CHANNEL)
        if np.ndim(on) == 2 and np.ndim(off) == 3:
            # a colour camera that delivers the laser's channel alone with the laser on
            if isinstance(channel, bool) or not isinstance(channel, (int, np.integer)) \
                    or not 0 <= channel < np.shape(off)[2]:
                raise ValueError(f"the camera delivers laser-on frames of one channel and colour "
                                 f"laser-off frames: profiler_options channel must be the index of "
                                 f"the laser's channel in the colour frames, got {channel!r}")
            options = {key: value for key, value in options.items() if key != "channel"}
            return on, _channel(np.asarray(off), int(channel)), options
        if np.ndim(on) != 3:
            return on, off, options
        if isinstance(on, np.ndarray) and isinstance(off, np.ndarray) and on.shape == off.shape \
                and on.dtype == off.dtype and isinstance(channel, (int, np.integer)) \
                and not isinstance(channel, bool) and 0 <= channel < on.shape[2]:
            options = {key: value for key, value in options.items() if key != "channel"}
            return _channel(on, int(channel)), _channel(off, int(channel)), options
        if "channel" not in options:
            options = {**options, "channel": LASER_CHANNEL}
        return on, off, options

    def _step(self, k: int):
        """Step ``k``: (the platform's reported angle in degrees, one CameraPoints per camera)."""
        rig, timings, laser = self.rig, self.timings, self.rig.lasers[self.laser]
        cal = rig.calibration
        target = self.start_deg + 360.0 * k / self.steps
        t0 = time.perf_counter()
        angle_deg = self._move(target)
        self._flush()
        timings.motion_s += time.perf_counter() - t0
        off = self._capture_all()
        t0 = time.perf_counter()
        laser.on()
        self._flush()
        timings.motion_s += time.perf_counter() - t0
        on = self._capture_all()
        t0 = time.perf_counter()
        laser.off()
        timings.motion_s += time.perf_counter() - t0
        colour = self._color_pass() if self.color_pass else off
        parts = []
        angle = math.radians(angle_deg)
        for c in range(len(rig.cameras)):
            t0 = time.perf_counter()
            image, background, options = self._laser_images(on[c], off[c])
            line = find_laser_line(image, background=background, **options)
            t1 = time.perf_counter()
            part = triangulate(line, cal.cameras[c], self.plane, cal.turntable, angle,
                               camera_index=c, frame=k)
            t2 = time.perf_counter()
            parts.append(self._colored(part, colour[c]))
            timings.profiling_s += t1 - t0
            timings.triangulation_s += t2 - t1
            timings.color_s += time.perf_counter() - t2
        t0 = time.perf_counter()
        _save_frame(_frame_path(self.out, k), k, angle_deg, parts)
        timings.io_s += time.perf_counter() - t0
        return angle_deg, parts


def load_scan(out) -> dict:
    """Read ``out/scan.json`` (raises ``FileNotFoundError`` / ``ValueError`` with the reason)."""
    path = Path(out) / _SIDECAR
    if not path.exists():
        raise FileNotFoundError(f"{str(path)!r} does not exist: {str(out)!r} is not a scan folder")
    try:
        return json.loads(path.read_text())
    except ValueError as exc:
        raise ValueError(f"{str(path)!r} is not valid JSON: {exc}") from exc
