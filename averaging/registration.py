"""Registration of scans of one object taken in different poses, with no hint where they lie.

A turntable never sees the face an object rests on; scanning it again on its side sees that
face, and the two clouds must be brought into one frame before they are fused.
:func:`register` finds the rigid transform that lays ``source`` onto ``target``:

1. **Global alignment.** The principal axes of both clouds give 24 orientation hypotheses (the
   rotations of a cube that map one frame of axes onto the other; 72 when the shape is nearly
   round about an axis, spun about it). Each is refined by a few point-to-plane ICP steps on a
   small sample of the source against a sample of the target, with a correspondence distance
   that shrinks step by step, and scored by its trimmed overlap (the fraction of source points
   that land within the final distance of the target, with a compatible normal). The best
   distinct ones are refined further, those close to the best on the whole target, and the
   one with the largest overlap there is kept. Where a cloud is nearly round about an axis,
   the best of them is also spun about that axis and refined the same way (the ribs of a cup
   tie on the small samples).
2. **Refinement.** Point-to-plane ICP on a larger sample of the source against the whole
   target, keeping only pairs closer than ``max_distance`` (by default three target spacings)
   whose normals agree, so that only the overlap of the two scans counts. Its residuals are
   measured along the bisector of both normals (the symmetric objective, Rusinkiewicz 2019)
   and weighted by Tukey's biweight, so that neither the curvature between two scans' laser
   lines nor the points a scan put off the surface bias the result. Each step is the multiple
   of the Gauss-Newton step that lowers that robust cost (lengthened where successive steps
   point the same way, as they do along a weakly held motion); it has converged when the
   cost and the motion have settled.
3. **Checks.** The result is flagged, never silently wrong: too little overlap, a second,
   distinct alignment that fits about as well (a discrete symmetry), point-to-plane normal
   equations that leave a motion unconstrained (a sphere, a cylinder, a plane: a continuous
   symmetry), or a motion held mostly by pairs the robust weights reject (scan errors decide
   it) set ``ok=False`` and say why in ``reason``.

:func:`register_poses` registers several poses: each to the growing model of the poses before
it, then all of them again, each against all the others (a joint refinement).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from bpa.normals import estimate_normals
from bpa.spacing import spatial_tree

from . import _registration_kernels as K
from ._checks import _as_list, as_normals, as_points

__all__ = ["PoseRegistration", "Registration", "RegistrationError", "register", "register_poses"]

#: Source points used to score each orientation hypothesis.
COARSE_SOURCE_POINTS = 300
#: Target points the hypotheses are scored against (a seeded sample of the target).
COARSE_TARGET_POINTS = 10_000
#: Source points of the refinement: first a smaller sample until it converges, then a larger
#: one for the last steps and the scores (all points when the source is smaller).
MID_SOURCE_POINTS = 5_000
FINE_SOURCE_POINTS = 10_000
#: ICP steps for every hypothesis, then for the survivors.
COARSE_STEPS = (6, 10)
#: Two principal variances closer than this fraction of the larger leave the axes in their
#: plane undetermined: the hypotheses are then also spun about the third axis by this step.
DEGENERATE_GAP = 0.2
SPIN_DEGREES = 30
#: Hypotheses kept after the first steps.
SURVIVORS = 8
#: Spins of the best contender about a round axis are tried on this many source points, and
#: refined further where their overlap there comes within ``PROBE_MARGIN`` of the contender's.
PROBE_POINTS = 1000
PROBE_MARGIN = 0.03
#: At most this many spins (the best fits on the probe sample) are refined further.
PROBE_KEEP = 3
#: A step that no multiple of lowers the robust cost counts as settled while it is shorter
#: than this many times the convergence tolerance.
STALL_FACTOR = 10.0
#: Largest number of refinement steps, on the smaller sample then on the larger one.
FINE_STEPS = (60, 8)
#: The correspondence distance starts at this fraction of the target's RMS radius; each step
#: it becomes ``SPREAD`` times the RMS distance of the pairs kept, at most ``SHRINK_MAX`` times
#: the last distance and never below ``max_distance``.
START_DISTANCE = 0.25
SPREAD = 3.0
SHRINK_MAX = 0.85
#: Damping of each Gauss-Newton step, relative to the mean diagonal of its normal equations.
DAMPING = 1e-3
#: The refinement's steps weight each pair by Tukey's biweight of its point-to-plane residual,
#: with this many robust standard deviations (``MAD_TO_SIGMA`` times the median absolute
#: residual) as its scale: points a scan put off the surface, at silhouettes and occlusions,
#: would otherwise pull the source off by a fraction of their error.
TUKEY_C = 4.685
MAD_TO_SIGMA = 1.4826
#: ... but never below this fraction of the correspondence distance: residuals that small are
#: the scans' own noise, and on exact samples (fandisk's flat faces, a median residual near 0)
#: a smaller scale rejects pairs that agree with the fit to 1e-4 mm.
ROBUST_FLOOR = 0.05
#: Default ``max_distance``: this many mean target spacings.
DISTANCE_SPACINGS = 3.0
#: Pairs whose normals differ by more than 60 degrees are not counted.
NORMAL_MIN_COS = 0.5
#: Converged when a step moves the source by less than this fraction of the target spacing.
STEP_TOLERANCE = 1e-3
#: The refinement's line search: a step may grow to this many times its Gauss-Newton length
#: when it points within about 25 degrees of the step before (cosine ``ALIGNED_COS``), and is
#: halved at most ``BACKTRACKS`` times when it raises the robust cost.
MAX_STEP_SCALE = 16.0
ALIGNED_COS = 0.9
BACKTRACKS = 2
#: Default least overlap of a trusted registration.
MIN_OVERLAP = 0.3
#: Two alignments differ when their rotations differ by more than this (degrees) or they put
#: the source's centroid this fraction of the target's RMS radius apart.
DISTINCT_DEGREES = 3.0
DISTINCT_SHIFT = 0.03
#: Distinct coarse alignments whose overlap reaches this fraction of the best one's are all
#: refined on the whole target before one is chosen (at most ``CONTENDERS`` of them): near
#: symmetries (the eight ribs of the pencil holder) tie on the coarse sample and differ only
#: at the target's full resolution.
CONTENDER_RATIO = 0.8
CONTENDERS = 8
#: A distinct refined alignment whose overlap is within this much of the best one's (a
#: fraction of the source, on the same sample) makes the registration ambiguous.
AMBIGUITY_MARGIN = 0.01
#: Smallest eigenvalue of the normalised point-to-plane system, over its largest, below which
#: a motion is unconstrained by the geometry (measured: 1.8e-4 on a sphere, 2.9e-4 on a
#: cylinder; 0.13 to 0.24 on two poses of each bundled mesh, see docs/poses.md).
MIN_CONDITIONING = 1e-3
#: Least robust conditioning (Tukey-weighted) as a fraction of the plain one (measured at the
#: solution: 0.16 on the 400-step scans of the pencil holder, whose shift along the axis rests
#: on scan errors; 0.92 and 0.86 on those of the bunny and spot; see docs/poses.md).
ROBUST_SUPPORT = 0.4
#: Fewest points a cloud may have.
MIN_POINTS = 10
_SPACING_SAMPLE = 2000


class RegistrationError(ValueError):
    """A registration that failed its checks, raised by :meth:`Registration.check`."""


@dataclass(frozen=True)
class Registration:
    """The rigid transform that lays a source cloud onto a target cloud, and how well it fits.

    Attributes
    ----------
    transform : (4, 4) float64
        Homogeneous transform taking source coordinates into the target's frame:
        ``target ≈ source @ transform[:3, :3].T + transform[:3, 3]``.
    rms : float
        Root-mean-square distance from the kept source points to their nearest target points.
    plane_rms : float
        Root-mean-square point-to-plane distance of the kept pairs.
    overlap : float
        Fraction of the (sampled) source points within ``max_distance`` of the target with a
        compatible normal: the part of the source the target also saw.
    converged : bool
        The refinement's robust cost and motion settled: its last step moved the source by
        less than ``STEP_TOLERANCE`` spacings, or no multiple of it lowered the cost.
    iterations : int
        Refinement steps taken.
    ok : bool
        Converged, overlap at least ``min_overlap``, not ambiguous, well conditioned.
    reason : str
        Why ``ok`` is False ("" when it is True).
    max_distance : float
        The correspondence distance of the refinement.
    runner_up_overlap : float
        Overlap of the best alignment distinct from the chosen one, refined the same way and
        measured on the same sample as the chosen one's (0 when none came close on the coarse
        sample).
    conditioning : float
        Smallest over largest eigenvalue of the normalised point-to-plane normal equations at
        the solution; near 0 when the geometry leaves a motion free.
    hypotheses : int
        Orientation hypotheses tried (0 when refined from a given start).
    robust_conditioning : float
        ``conditioning`` of the normal equations with the refinement's robust (Tukey) weights.
        Below ``ROBUST_SUPPORT`` times ``conditioning``, a motion is held mostly by pairs the
        fit rejects as off the surface, and the result is flagged: on a 400-step scan of the
        pencil holder only the rim and the notch floors hold the shift along its axis, and the
        upright scan put them 0.12 to 0.26 mm above the true surface.
    """

    transform: np.ndarray
    rms: float
    plane_rms: float
    overlap: float
    converged: bool
    iterations: int
    ok: bool
    reason: str
    max_distance: float
    runner_up_overlap: float
    conditioning: float
    hypotheses: int
    robust_conditioning: float

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) float64, the rotation part of ``transform``."""
        return self.transform[:3, :3].copy()

    @property
    def translation(self) -> np.ndarray:
        """(3,) float64, the translation part of ``transform``."""
        return self.transform[:3, 3].copy()

    def apply(self, points) -> np.ndarray:
        """``points`` ((n, 3) array_like) moved into the target's frame, a new (n, 3) float64."""
        pts = as_points(points, "points")
        return K._moved(pts, np.ascontiguousarray(self.transform[:3, :3]),
                        np.ascontiguousarray(self.transform[:3, 3]))

    def check(self) -> "Registration":
        """Return ``self``; raise :class:`RegistrationError` with ``reason`` when not ``ok``."""
        if not self.ok:
            raise RegistrationError(f"registration failed: {self.reason}")
        return self


@dataclass(frozen=True)
class PoseRegistration:
    """Several poses of one object brought into the frame of the first.

    Attributes
    ----------
    transforms : tuple of (4, 4) float64
        Pose i's coordinates into pose 0's frame; ``transforms[0]`` is the identity.
    registrations : tuple of Registration
        For each pose from 1 on, its registration against all the other poses after the
        joint refinement (against the growing model where it failed).
    ok : bool
        Every pose registered.
    reason : str
        Which poses failed and why ("" when ``ok``).
    """

    transforms: tuple
    registrations: tuple
    ok: bool
    reason: str

    def merged(self, clouds) -> np.ndarray:
        """The clouds (one (n_i, 3) array per pose) moved into pose 0's frame and stacked."""
        clouds = _as_list(clouds, "clouds must be a sequence of (n, 3) arrays")
        if len(clouds) != len(self.transforms):
            raise ValueError(f"clouds has {len(clouds)} entries but {len(self.transforms)} poses "
                             f"were registered")
        return np.concatenate([_apply(as_points(c, f"clouds[{i}]"), t)
                               for i, (c, t) in enumerate(zip(clouds, self.transforms))])


def _apply(points, transform):
    return K._moved(points, np.ascontiguousarray(transform[:3, :3]),
                    np.ascontiguousarray(transform[:3, 3]))


def _motion(x) -> float:
    """How far step ``x`` moves the source: the larger of its turn (scaled) and its shift."""
    return max(float(np.linalg.norm(x[:3])), float(np.linalg.norm(x[3:])))


def _rodrigues(omega):
    """The rotation matrix of the rotation vector ``omega`` (3,)."""
    angle = float(np.linalg.norm(omega))
    if angle < 1e-300:
        return np.eye(3)
    k = omega / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * (cross @ cross)


def _rotation_degrees(a, b):
    """Angle of the rotation a bᵀ, in degrees."""
    c = (np.trace(a @ b.T) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


@dataclass
class _Cloud:
    """A cloud with its normals and (for targets) its tree, centroid and RMS radius."""

    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree | None = None
    centre: np.ndarray | None = None
    scale: float = 1.0

    def __post_init__(self):
        self.centre = self.points.mean(axis=0)
        self.scale = float(np.sqrt(((self.points - self.centre) ** 2).sum(axis=1).mean())) or 1.0


def _target(points, normals):
    cloud = _Cloud(points, normals, spatial_tree(points))
    return cloud


def _spacing(cloud, rng, workers):
    """Mean nearest-neighbour distance of the target, estimated on a seeded sample of it."""
    n = len(cloud.points)
    pick = rng.choice(n, min(n, _SPACING_SAMPLE), replace=False)
    d, _ = cloud.tree.query(cloud.points[pick], k=2, workers=workers)
    d = d[:, 1]
    d = d[np.isfinite(d) & (d > 0)]
    return float(d.mean()) if len(d) else 0.0


class _Aligner:
    """Point-to-plane ICP of one source sample against one target.

    ``fine`` (the refinement, once the alignment is near): the symmetric objective (the
    bisector of both normals), and the steps' pairs weighted by Tukey's biweight of their
    residuals (``TUKEY_C``; the scores count every pair). On laser lines about 1 mm apart this
    takes the worst point of a bunny scan from 0.033 to 0.004 mm of where the truth puts it
    (docs/poses.md): the plane of the nearest target point alone puts a source point between
    two lines off a curved surface, and points off the surface pull."""

    def __init__(self, source, target, use_normals, workers, fine=False):
        self.source, self.target, self.workers = source, target, workers
        self.normals = source.normals if use_normals else np.zeros((0, 3))
        self.centre, self.scale = target.centre, target.scale
        self.fine = fine
        self._queried = {}

    def _pairs(self, rotation, translation, distance):
        """The kernels' arguments at one pose: moved points and normals, nearest targets.

        A step's line search queries the tree at the pose it accepts; the next step reuses
        that answer (``_queried``, emptied each step)."""
        key = (rotation.tobytes(), translation.tobytes(), distance)
        args = self._queried.get(key)
        if args is None:
            moved = K._moved(self.source.points, rotation, translation)
            normals = (K._moved(self.normals, rotation, np.zeros(3)) if len(self.normals)
                       else self.normals)
            _, index = self.target.tree.query(moved, k=1, distance_upper_bound=distance,
                                              workers=self.workers)
            args = (moved, normals, self.target.points, self.target.normals,
                    index.astype(np.int64), distance, NORMAL_MIN_COS)
            self._queried[key] = args
        return args

    def _robust_scale(self, args):
        """Tukey's scale at one pose: ``TUKEY_C`` robust deviations of the residuals, at
        least ``ROBUST_FLOOR`` times the correspondence distance."""
        residuals = np.abs(K._plane_residuals(*args, True))
        residuals = residuals[np.isfinite(residuals)]
        median = float(np.median(residuals)) if len(residuals) >= 6 else 0.0
        # exact data (most residuals 0) keeps the plain objective
        if median == 0.0:
            return math.inf
        return max(TUKEY_C * MAD_TO_SIGMA * median, ROBUST_FLOOR * args[5])

    def system(self, rotation, translation, distance, weighted=False):
        """Normal equations at one pose (:func:`K._plane_system`) and the robust scale used."""
        args = self._pairs(rotation, translation, distance)
        robust_scale = self._robust_scale(args) if weighted and self.fine else math.inf
        return K._plane_system(*args, self.centre, self.scale, self.fine, robust_scale), \
            robust_scale

    def _cost(self, rotation, translation, distance, robust_scale):
        args = self._pairs(rotation, translation, distance)
        return K._robust_cost(K._plane_residuals(*args, self.fine), robust_scale, distance)

    def _stepped(self, rotation, translation, x):
        """The pose after step ``x`` (a rotation about the target's centre, then a shift)."""
        delta = _rodrigues(x[:3] / self.scale)
        return delta @ rotation, delta @ (translation - self.centre) + self.centre + x[3:]

    def _line_search(self, rotation, translation, x, distance, robust_scale, aligned):
        """The multiple of step ``x`` that lowers this step's robust cost most; 0 when none.

        Along a direction the pairs hardly hold (the spin of a ribbed cup about its axis),
        Tukey-weighted steps fall short: each covers a fixed fraction of what is left, so
        that successive steps point the same way (``aligned``) and shrink slowly. There the
        step is doubled while the cost keeps falling (at most ``MAX_STEP_SCALE`` times, never
        beyond ``distance``); a step that raises the cost is halved (at most
        ``BACKTRACKS`` times)."""
        cost = self._cost(rotation, translation, distance, robust_scale)
        best, best_cost = 0.0, cost
        length = float(np.linalg.norm(x))
        alpha = 1.0
        while alpha == 1.0 or (alpha <= MAX_STEP_SCALE and alpha * length <= distance):
            trial = self._cost(*self._stepped(rotation, translation, alpha * x), distance,
                               robust_scale)
            if trial >= best_cost:
                break
            best, best_cost = alpha, trial
            if not aligned:
                break
            alpha *= 2.0
        for _ in range(BACKTRACKS if best == 0.0 else 0):
            alpha = 0.5 * (alpha if alpha < 1.0 else 1.0)
            trial = self._cost(*self._stepped(rotation, translation, alpha * x), distance,
                               robust_scale)
            if trial < best_cost:
                best, best_cost = alpha, trial
                break
        return best

    def run(self, rotation, translation, start, floor, steps, tolerance):
        """ICP steps; returns (rotation, translation, distance reached, steps, converged).

        Converged: at ``floor``, a step moved the source by less than ``tolerance``; or
        (``fine``) no multiple of a step shorter than ``STALL_FACTOR * tolerance`` lowered the
        robust cost (:func:`K._robust_cost`): the cost and the motion have settled. A longer
        step that no multiple of lowers the cost ends the run unconverged."""
        distance = max(start, floor)
        previous = None
        for step in range(1, steps + 1):
            (system, rhs, kept, _, sum_sq), robust_scale = self.system(
                rotation, translation, distance, weighted=True)
            if kept < 6:
                return rotation, translation, distance, step, False
            # damped (Levenberg-Marquardt): a direction the pairs hardly constrain (the axis of
            # a cup whose wall alone is matched) must not take a wild step
            damping = DAMPING * np.trace(system) / 6.0
            try:
                x = np.linalg.solve(system + damping * np.eye(6), rhs)
            except np.linalg.LinAlgError:
                x = np.linalg.lstsq(system, rhs, rcond=None)[0]
            length = float(np.linalg.norm(x))
            if length > distance:        # no step beyond what the pairs can vouch for
                x *= distance / length
            alpha = 1.0
            if self.fine:
                aligned = previous is not None and float(x @ previous) > ALIGNED_COS * float(
                    np.linalg.norm(x) * np.linalg.norm(previous))
                alpha = self._line_search(rotation, translation, x, distance, robust_scale,
                                          aligned)
            # a stalled line search (no multiple lowers the cost) has settled only where the
            # step it refused was short itself: a long refused step means the linearised fit
            # and the robust cost disagree, which is not convergence (the 400-step spot scan
            # refuses one of 2 tolerances, 0.65 µm, where the cost has settled)
            moved_by = _motion(x) / STALL_FACTOR
            x = alpha * x
            previous = x if alpha > 0.0 else None
            if alpha > 0.0:
                rotation, translation = self._stepped(rotation, translation, x)
                moved_by = _motion(x)
            key = (rotation.tobytes(), translation.tobytes(), distance)
            self._queried = {k: v for k, v in self._queried.items() if k == key}
            at_floor = distance <= floor
            # shrink toward the pairs' own spread, never below the floor: a fixed schedule
            # outruns a start that is still a few degrees off and loses every pair
            distance = max(floor, min(distance * SHRINK_MAX, SPREAD * math.sqrt(sum_sq / kept)))
            if at_floor and moved_by < tolerance:
                return rotation, translation, distance, step, True
            if at_floor and alpha == 0.0:     # the same pose and pairs would stall again
                return rotation, translation, distance, step, False
        return rotation, translation, distance, steps, False

    def score(self, rotation, translation, distance):
        """The fit at one pose and ``distance`` (:class:`_Score`)."""
        (system, _, kept, plane, point), _ = self.system(rotation, translation, distance)
        n = len(self.source.points)
        if kept < 6:
            return _Score(kept / n, math.inf, math.inf, 0.0, 0.0)
        conditioning = _conditioning(system)
        robust = conditioning
        if self.fine:
            robust = _conditioning(self.system(rotation, translation, distance, True)[0][0])
        return _Score(kept / n, math.sqrt(point / kept), math.sqrt(plane / kept), conditioning,
                      robust)


class _Score(NamedTuple):
    """How well an alignment fits (:meth:`_Aligner.score`): ``robust_conditioning`` is that
    of the normal equations with Tukey's weights (``fine`` only; else ``conditioning``)."""

    overlap: float
    rms: float
    plane_rms: float
    conditioning: float
    robust_conditioning: float


def _conditioning(system):
    """Smallest over largest eigenvalue of a (6, 6) normal-equation matrix (0 when empty)."""
    eig = np.linalg.eigvalsh(system)
    return float(eig[0] / eig[-1]) if eig[-1] > 0 else 0.0


def _frame(points):
    """Centroid, principal axes (columns, by decreasing variance, right-handed), variances."""
    centre = points.mean(axis=0)
    variances, axes = np.linalg.eigh(np.cov((points - centre).T))
    axes = axes[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return centre, axes, variances[::-1]


def _spin(axis, degrees):
    """Rotation by ``degrees`` about coordinate axis ``axis`` (0, 1 or 2)."""
    v = np.zeros(3)
    v[axis] = math.radians(degrees)
    return _rodrigues(v)


def _round_axes(source_variances, target_variances):
    """Principal axes (0 or 2) about which either cloud is nearly round: its other two
    principal variances are closer than ``DEGENERATE_GAP`` of the larger."""
    return [k for k, (i, j) in ((2, (0, 1)), (0, (1, 2)))
            if any(v[i] - v[j] < DEGENERATE_GAP * v[i]
                   for v in (source_variances, target_variances))]


def _hypotheses(source_variances, target_variances):
    """The rotations, in the principal frames, that the global alignment starts from.

    The 24 rotations of the cube; where two principal variances of either cloud are nearly
    equal (a shape nearly round about the third axis, such as a ribbed cup), the axes in that
    plane are arbitrary, so each of the 24 is also spun about the third axis by SPIN_DEGREES
    steps."""
    out = list(_CUBE)
    for k in _round_axes(source_variances, target_variances):
        out += [_spin(k, angle) @ cube for angle in range(SPIN_DEGREES, 90, SPIN_DEGREES)
                for cube in _CUBE]
    return out


def _cube_rotations():
    """The 24 rotations that map the coordinate axes onto themselves."""
    out = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        for signs in ((1, 1, 1), (1, 1, -1), (1, -1, 1), (1, -1, -1),
                      (-1, 1, 1), (-1, 1, -1), (-1, -1, 1), (-1, -1, -1)):
            m = np.zeros((3, 3))
            for row, (col, s) in enumerate(zip(perm, signs)):
                m[row, col] = s
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


_CUBE = _cube_rotations()


def _sample(cloud, k, rng):
    n = len(cloud.points)
    if n <= k:
        return cloud
    pick = np.sort(rng.choice(n, k, replace=False))
    return _Cloud(np.ascontiguousarray(cloud.points[pick]), np.ascontiguousarray(cloud.normals[pick]))


def _global(source, target, use_normals, rng, workers):
    """Best coarse alignment of the orientation hypotheses; (candidates, scores, distance)."""
    coarse_target = _sample(target, COARSE_TARGET_POINTS, rng)
    coarse_target = _target(coarse_target.points, coarse_target.normals)
    coarse_source = _sample(source, COARSE_SOURCE_POINTS, rng)
    aligner = _Aligner(coarse_source, coarse_target, use_normals, 1, False)
    floor = DISTANCE_SPACINGS * _spacing(coarse_target, rng, workers)
    start = START_DISTANCE * aligner.scale
    cs, source_axes, source_variances = _frame(_sample(source, COARSE_TARGET_POINTS, rng).points)
    ct, target_axes, target_variances = _frame(coarse_target.points)
    hypotheses = _hypotheses(source_variances, target_variances)
    runs = []
    for cube in hypotheses:
        rotation = target_axes @ cube @ source_axes.T
        translation = ct - rotation @ cs
        r, t, d, _, _ = aligner.run(rotation, translation, start, floor, COARSE_STEPS[0], 0.0)
        runs.append((aligner.score(r, t, floor)[0], r, t, d))
    runs.sort(key=lambda run: -run[0])
    survivors = []                       # the best distinct ones: ties of one basin count once
    for run in runs:
        if all(_distinct((run[1], run[2]), (kept[1], kept[2]), cs, aligner.scale)
               for kept in survivors):
            survivors.append(run)
        if len(survivors) == SURVIVORS:
            break
    finals = []
    for _, r, t, d in survivors:
        r, t, _, _, _ = aligner.run(r, t, d, floor, COARSE_STEPS[1], 0.0)
        overlap, rms = aligner.score(r, t, floor)[:2]
        finals.append((overlap, -rms, r, t))
    finals.sort(key=lambda run: (-run[0], -run[1]))
    spins = [(target_axes[:, k], ct) for k in _round_axes(source_variances, target_variances)]
    return finals, aligner.scale, cs, floor, len(hypotheses), spins


def _distinct(a, b, centroid, scale):
    (ra, ta), (rb, tb) = a, b
    shift = np.linalg.norm((ra @ centroid + ta) - (rb @ centroid + tb))
    return _rotation_degrees(ra, rb) > DISTINCT_DEGREES or shift > DISTINCT_SHIFT * scale


def _checked_options(max_distance, min_overlap, seed, workers):
    if max_distance is not None:
        if isinstance(max_distance, (bool, np.bool_)) or not isinstance(max_distance, numbers.Real):
            raise TypeError(f"max_distance must be a number, got {max_distance!r}")
        if not (math.isfinite(max_distance) and max_distance > 0):
            raise ValueError(f"max_distance must be finite and > 0, got {max_distance!r}")
    if isinstance(min_overlap, (bool, np.bool_)) or not isinstance(min_overlap, numbers.Real):
        raise TypeError(f"min_overlap must be a number, got {min_overlap!r}")
    if not 0.0 <= min_overlap <= 1.0:
        raise ValueError(f"min_overlap must be between 0 and 1, got {min_overlap!r}")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if isinstance(workers, (bool, np.bool_)) or not isinstance(workers, numbers.Integral) or \
            (workers < 1 and workers != -1):
        raise ValueError(f"workers must be a positive integer or -1 (all cores), got {workers!r}")


def _checked_cloud(points, normals, name, estimate):
    pts = as_points(points, name)
    if len(pts) < MIN_POINTS:
        raise ValueError(f"{name} must hold at least {MIN_POINTS} points, got {len(pts)}")
    if normals is None:
        if not estimate:
            return _Cloud(pts, np.zeros((0, 3))), False
        return _Cloud(pts, np.ascontiguousarray(estimate_normals(pts))), False
    nrm = as_normals(normals, f"{name}_normals", len(pts))
    nrm = np.ascontiguousarray(nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
    return _Cloud(pts, nrm), True


def _tolerance(floor):
    return STEP_TOLERANCE * floor / DISTANCE_SPACINGS


def _polish(source, target, rotation, translation, floor, use_normals, rng, workers, steps):
    """The last steps on the larger sample, and the scores; (r, t, steps, converged, score)."""
    fine = _Aligner(_sample(source, FINE_SOURCE_POINTS, rng), target, use_normals, workers, True)
    r, t, _, more, converged = fine.run(rotation, translation, floor, floor, FINE_STEPS[1],
                                        _tolerance(floor))
    return r, t, steps + more, converged, fine.score(r, t, floor)


def _refine(source, target, rotation, translation, start, floor, use_normals, rng, workers,
            plain_first=False):
    """Refinement and scoring at ``floor``; (rotation, translation, steps, converged, score).

    ``plain_first``: the steps begin without the bisector and Tukey's weights, as the
    contenders of the global alignment are refined (for a start that may be degrees off)."""
    sample = _sample(source, MID_SOURCE_POINTS, rng)
    steps = 0
    if plain_first:
        plain = _Aligner(sample, target, use_normals, 1)
        rotation, translation, _, steps, _ = plain.run(rotation, translation, start, floor,
                                                       FINE_STEPS[0], _tolerance(floor))
    mid = _Aligner(sample, target, use_normals, 1, True)
    r, t, _, more, _ = mid.run(rotation, translation, start, floor, FINE_STEPS[0],
                               _tolerance(floor))
    return _polish(source, target, r, t, floor, use_normals, rng, workers, steps + more)


def _contenders(finals, centroid, scale):
    """The distinct coarse alignments close enough to the best one, best first."""
    out = []
    for run in finals:
        if run[0] < CONTENDER_RATIO * finals[0][0] or len(out) == CONTENDERS:
            break
        if all(_distinct((run[2], run[3]), (kept[2], kept[3]), centroid, scale) for kept in out):
            out.append(run)
    return out


def _spun(rotation, translation, axis, centre, degrees):
    """The alignment (rotation, translation) followed by a spin of ``degrees`` about the line
    through ``centre`` along the unit vector ``axis``."""
    spin = _rodrigues(math.radians(degrees) * axis)
    return spin @ rotation, spin @ (translation - centre) + centre


def _choose(source, target, finals, spins, centroid, scale, start, floor, use_normals, rng):
    """Refine the contenders on the whole target and keep the best one.

    Returns (rotation, translation, steps, overlap, runner-up overlap), the overlaps measured
    on one sample of the source at ``floor``. The contenders are refined the plain way, not
    ``fine``: refined with the bisector and Tukey's robust weights (which discount the pairs
    that contradict an alignment), the scans of
    ``tests/test_registration.py::test_pencil_holder_ribs_do_not_fool_the_global_alignment``
    chose the holder turned by three ribs (135°), and passed it as ok.

    Where a cloud is nearly round about an axis (``spins``: the axis and a point on it), the
    best contender is also spun about it by every ``SPIN_DEGREES`` and refined the same way:
    the coarse sample cannot tell the eight ribs of the pencil holder apart, and on a scan of
    it 120 steps round the coarse contenders were all turned by some ribs (the best by 92°)."""
    mid = _Aligner(_sample(source, MID_SOURCE_POINTS, rng), target, use_normals, 1)

    def refined(rotation, translation):
        r, t, _, steps, _ = mid.run(rotation, translation, start, floor, FINE_STEPS[0],
                                    _tolerance(floor))
        overlap, rms = mid.score(r, t, floor)[:2]
        return overlap, -rms, r, t, steps

    runs = sorted((refined(run[2], run[3]) for run in _contenders(finals, centroid, scale)),
                  key=lambda run: (-run[0], -run[1]))
    runs += [refined(r, t) for r, t in _probes(source, target, runs[0], spins, start, floor,
                                                use_normals, rng)]
    runs.sort(key=lambda run: (-run[0], -run[1]))
    overlap, _, r, t, steps = runs[0]
    runner_up = next((run[0] for run in runs[1:]
                      if _distinct((run[2], run[3]), (r, t), centroid, scale)), 0.0)
    return r, t, steps, overlap, runner_up


def _probes(source, target, best, spins, start, floor, use_normals, rng):
    """The spins of the best refined contender about the round axes that fit about as well.

    Each spin (every ``SPIN_DEGREES`` about each axis of ``spins``) takes ``sum(COARSE_STEPS)``
    steps on a sample of ``PROBE_POINTS`` source points against the whole target; those whose
    overlap comes within ``PROBE_MARGIN`` of the best contender's, on that sample, are returned
    (as (rotation, translation) starts) to be refined as the contenders were."""
    if not spins:
        return []
    probe = _Aligner(_sample(source, PROBE_POINTS, rng), target, use_normals, 1)
    least = probe.score(best[2], best[3], floor)[0] - PROBE_MARGIN
    out = []
    for axis, centre in spins:
        for angle in range(SPIN_DEGREES, 360, SPIN_DEGREES):
            r, t = _spun(best[2], best[3], axis, centre, angle)
            r, t = probe.run(r, t, start, floor, sum(COARSE_STEPS), _tolerance(floor))[:2]
            overlap = probe.score(r, t, floor)[0]
            if overlap >= least:
                out.append((overlap, len(out), r, t))
    # a sphere ties at every spin: refining them all (22) tripled its time, and the best few
    # decide both the pencil holder's rib and the ambiguity flag
    out.sort(key=lambda probe_fit: (-probe_fit[0], probe_fit[1]))
    return [(r, t) for _, _, r, t in out[:PROBE_KEEP]]


def _result(rotation, translation, steps, converged, score, floor, runner_up, hypotheses,
            min_overlap, reasons):
    overlap, rms, plane_rms, conditioning, robust_conditioning = score
    if not converged:
        reasons.append(f"the refinement did not converge in {sum(FINE_STEPS)} steps")
    if overlap < min_overlap:
        reasons.append(f"low overlap: {overlap:.1%} of the source lies within {floor:.4g} of the "
                       f"target (min_overlap {min_overlap:.0%})")
    if conditioning < MIN_CONDITIONING:
        reasons.append(f"ambiguous: the overlap leaves a motion unconstrained (conditioning "
                       f"{conditioning:.2g} < {MIN_CONDITIONING:g}; a symmetric shape such as "
                       f"a sphere, a cylinder or a plane)")
    elif robust_conditioning < ROBUST_SUPPORT * conditioning:
        reasons.append(f"ambiguous: a motion is held mostly by pairs the robust fit rejects "
                       f"(conditioning {robust_conditioning:.2g} with Tukey's weights against "
                       f"{conditioning:.2g} without): scan errors where the scans overlap "
                       f"decide it")
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = rotation, translation
    return Registration(transform=transform, rms=float(rms), plane_rms=float(plane_rms),
                        overlap=float(overlap), converged=bool(converged), iterations=int(steps),
                        ok=not reasons, reason="; ".join(reasons), max_distance=float(floor),
                        runner_up_overlap=float(runner_up), conditioning=float(conditioning),
                        hypotheses=hypotheses, robust_conditioning=float(robust_conditioning))


def register(source, target, *, source_normals=None, target_normals=None, init=None,
             max_distance=None, min_overlap: float = MIN_OVERLAP, seed: int = 0,
             workers: int = -1) -> Registration:
    """Find the rigid transform that lays ``source`` onto ``target``, with no starting guess.

    Parameters
    ----------
    source, target : (n, 3) array_like of float
        Two scans of one object (in any poses), at least ``MIN_POINTS`` points each. Not
        modified.
    source_normals : (n, 3) array_like of float, optional
        Normals of ``source``, oriented as ``target_normals`` are (both outward, or both
        toward their cameras); with them, pairs whose normals disagree by more than 60° are
        not counted, which rejects inside-out alignments. Without them every pair counts.
    target_normals : (m, 3) array_like of float, optional
        Normals of ``target``; estimated by :func:`bpa.estimate_normals` when not given
        (which costs about as much as the registration itself on large clouds).
    init : (4, 4) array_like of float, optional
        A rough transform to start from (a rigid motion, last row 0 0 0 1): the global
        alignment is skipped and only the refinement runs (``hypotheses`` is 0, and no
        discrete symmetry is looked for).
    max_distance : float, optional
        Pairs farther apart are not counted in the refinement; default three mean spacings of
        the target. Raise it for noisy scans.
    min_overlap : float
        Least fraction of the source that must land on the target (0 to 1).
    seed : int
        Seed of the samples drawn from both clouds: the same seed gives the same result.
    workers : int
        Threads of the tree queries (-1: all cores).

    Returns
    -------
    Registration
        The transform and its checks; ``ok`` is False, with ``reason``, when the overlap is too
        small, two distinct alignments fit about equally well, or the geometry leaves a motion
        free. :meth:`Registration.check` raises :class:`RegistrationError` then.

    Raises
    ------
    TypeError
        Non-numeric clouds or options.
    ValueError
        A cloud of the wrong shape, with NaN or too few points; normals of the wrong length or
        zero; an option out of range.

    Examples
    --------
    >>> import numpy as np, averaging
    >>> from scipy.spatial.transform import Rotation
    >>> from bpa.samples import sample_cloud
    >>> target, normals = sample_cloud("spot", 5000)
    >>> rot = Rotation.from_euler("xyz", [30, -50, 120], degrees=True).as_matrix()
    >>> source = (target - [0.1, 0.0, 0.2]) @ rot             # the same cloud, moved
    >>> reg = averaging.register(source, target, source_normals=normals @ rot,
    ...                          target_normals=normals)
    >>> bool(reg.ok), bool(np.abs(reg.apply(source) - target).max() < 1e-9)
    (True, True)
    """
    _checked_options(max_distance, min_overlap, seed, workers)
    start_transform = None if init is None else _checked_transform(init, "init")
    tgt, _ = _checked_cloud(target, target_normals, "target", True)
    src, use_normals = _checked_cloud(source, source_normals, "source", False)
    if not use_normals:
        src.normals = np.zeros((len(src.points), 3))
    tgt.tree = spatial_tree(tgt.points)
    rng = np.random.default_rng(seed)
    floor = float(max_distance) if max_distance is not None else \
        DISTANCE_SPACINGS * _spacing(tgt, rng, workers)
    if floor <= 0:
        raise ValueError("target has no two distinct points: its spacing is 0")
    reasons = []
    if start_transform is not None:
        rotation, translation = start_transform[:3, :3].copy(), start_transform[:3, 3].copy()
        r, t, steps, converged, score = _refine(src, tgt, rotation, translation, 4.0 * floor,
                                                floor, use_normals, rng, workers, True)
        runner_up, hypotheses = 0.0, 0
    else:
        finals, scale, centroid, coarse_floor, hypotheses, spins = _global(src, tgt, use_normals,
                                                                           rng, workers)
        r, t, steps, best, runner_up = _choose(src, tgt, finals, spins, centroid, scale,
                                               max(floor, coarse_floor), floor, use_normals, rng)
        r, t, steps, converged, score = _polish(src, tgt, r, t, floor, use_normals, rng,
                                                workers, steps)
        if best > 0 and runner_up >= best - AMBIGUITY_MARGIN:
            reasons.append(f"ambiguous: a distinct alignment fits about as well (overlap "
                           f"{runner_up:.1%} against {best:.1%}; a symmetric object)")
    return _result(r, t, steps, converged, score, floor, runner_up, hypotheses, min_overlap,
                   reasons)


def _checked_transform(value, name):
    """A (4, 4) float64 rigid transform, after checking it."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a (4, 4) array of numbers, got {value!r}") from None
    if arr.shape != (4, 4) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be a finite (4, 4) array, got shape {arr.shape}")
    rotation = arr[:3, :3]
    if (not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0])
            or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)
            or np.linalg.det(rotation) <= 0):
        raise ValueError(f"{name} must be a rigid motion: an orthonormal rotation with "
                         f"determinant 1 and a last row of 0 0 0 1")
    return arr


def _refined_against(source, target, transform, floor, use_normals, rng, workers, min_overlap):
    tgt = _target(target.points, target.normals)
    r, t, steps, converged, score = _refine(source, tgt, transform[:3, :3].copy(),
                                            transform[:3, 3].copy(), floor, floor, use_normals,
                                            rng, workers)
    return _result(r, t, steps, converged, score, floor, 0.0, 0, min_overlap, [])


def register_poses(clouds, *, normals=None, max_distance=None, min_overlap: float = MIN_OVERLAP,
                   refine_rounds: int = 2, seed: int = 0, workers: int = -1) -> PoseRegistration:
    """Bring several poses of one object into the frame of the first.

    Pose i (from 1 on) is registered by :func:`register` against the model of the poses
    before it that registered (their clouds moved into pose 0's frame); then, ``refine_rounds``
    times, every pose from 1 on is refined against all the others, from where it is.

    Parameters
    ----------
    clouds : sequence of (n_i, 3) array_like of float
        One cloud per pose, at least two. Not modified.
    normals : sequence of (n_i, 3) array_like of float, optional
        One normal array per cloud, all oriented alike (outward, or toward the cameras);
        estimated by :func:`bpa.estimate_normals` when not given.
    max_distance, min_overlap, seed, workers
        As for :func:`register`.
    refine_rounds : int
        Rounds of the joint refinement (0: none).

    Returns
    -------
    PoseRegistration
        ``ok`` is False, naming the poses and their reasons, when any pose failed; a failed
        pose is left out of the model the later poses register to.

    Raises
    ------
    TypeError, ValueError
        As for :func:`register`; fewer than two clouds; ``normals`` not one array per cloud.
    """
    clouds = _as_list(clouds, "clouds must be a sequence of (n, 3) arrays",
                      "; give one cloud per pose in a list")
    if len(clouds) < 2:
        raise ValueError(f"clouds must hold at least two poses, got {len(clouds)}")
    if normals is not None:
        normals = _as_list(normals, "normals must be a sequence with one (n_i, 3) array per cloud")
        if len(normals) != len(clouds):
            raise ValueError(f"normals has {len(normals)} entries but there are {len(clouds)} clouds")
    if isinstance(refine_rounds, (bool, np.bool_)) or not isinstance(refine_rounds, numbers.Integral) \
            or refine_rounds < 0:
        raise ValueError(f"refine_rounds must be an integer >= 0, got {refine_rounds!r}")
    _checked_options(max_distance, min_overlap, seed, workers)
    poses = [_checked_cloud(c, None if normals is None else normals[i], f"clouds[{i}]", True)[0]
             for i, c in enumerate(clouds)]
    transforms = [np.eye(4)] + [None] * (len(poses) - 1)
    registrations = [None] * len(poses)
    for i in range(1, len(poses)):
        model = _model(poses, transforms, exclude=i)
        reg = register(poses[i].points, model.points, source_normals=poses[i].normals,
                       target_normals=model.normals, max_distance=max_distance,
                       min_overlap=min_overlap, seed=seed, workers=workers)
        registrations[i] = reg
        transforms[i] = reg.transform if reg.ok else None
    rng = np.random.default_rng(seed)
    for _ in range(refine_rounds):
        for i in range(1, len(poses)):
            if transforms[i] is None:
                continue
            model = _model(poses, transforms, exclude=i)
            floor = registrations[i].max_distance
            reg = _refined_against(poses[i], model, transforms[i], floor, True, rng, workers,
                                   min_overlap)
            registrations[i] = reg
            transforms[i] = reg.transform if reg.ok else None
    failed = [(i, registrations[i].reason) for i in range(1, len(poses)) if transforms[i] is None]
    out = tuple(t if t is not None else registrations[i].transform
                for i, t in enumerate(transforms))
    reason = "; ".join(f"pose {i}: {why}" for i, why in failed)
    return PoseRegistration(transforms=out, registrations=tuple(registrations[1:]),
                            ok=not failed, reason=reason)


def _model(poses, transforms, exclude):
    """The registered poses other than ``exclude``, moved into pose 0's frame, as one cloud."""
    points, normals = [], []
    for j, (pose, transform) in enumerate(zip(poses, transforms)):
        if j == exclude or transform is None:
            continue
        points.append(_apply(pose.points, transform))
        normals.append(K._moved(pose.normals, np.ascontiguousarray(transform[:3, :3]), np.zeros(3)))
    return _Cloud(np.ascontiguousarray(np.concatenate(points)),
                  np.ascontiguousarray(np.concatenate(normals)))
