"""averaging.register and register_poses: accuracy where the truth is known, failures flagged."""
from __future__ import annotations

import doctest
import functools

import numpy as np
import pytest
import trimesh

import averaging
from averaging import _registration_kernels as K
from averaging import registration
from averaging.registration import RegistrationError, register, register_poses
from bpa.samples import mesh_path
from hardware import pencil_holder

#: Object size of the virtual scans (largest extent, mm) and the height below which the
#: platform hides the surface.
SIZE = 80.0
PLATFORM = 0.5


@functools.lru_cache(maxsize=None)
def _scaled_mesh(name):
    if name == "pencil_holder":                  # the virtual rig's default object, 80 mm wide
        mesh = pencil_holder()
    else:
        mesh = trimesh.load(mesh_path(name), process=False, force="mesh")
        mesh.apply_scale(SIZE / mesh.extents.max())
    transforms, _ = trimesh.poses.compute_stable_poses(mesh)
    return mesh, transforms


def rest_pose_scan(name, pose, *, n=40_000, seed=0):
    """A turntable's view of a bundled mesh (or the pencil holder) in one of its stable poses.

    The mesh (scaled to SIZE; the pencil holder as it is) is laid on the platform in stable pose ``pose`` (trimesh's
    order, most likely first), spun by a seeded angle about the vertical and shifted on the
    platform; ``n`` points are sampled from its surface and those below PLATFORM mm (the face
    it rests on, which the turntable never sees) dropped.

    Returns
    -------
    points, normals : (k, 3) float64
    transform : (4, 4) float64
        Mesh coordinates into this scan's coordinates (the truth).
    """
    mesh, transforms = _scaled_mesh(name)
    rng = np.random.default_rng(seed)
    spin = trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), [0, 0, 1])
    spin[:2, 3] = rng.uniform(-20, 20, 2)
    transform = spin @ transforms[pose % len(transforms)]
    posed = mesh.copy()
    posed.apply_transform(transform)
    points, face = trimesh.sample.sample_surface(posed, n, seed=seed + 1)
    normals = np.asarray(posed.face_normals[face])
    keep = points[:, 2] > PLATFORM
    return np.asarray(points[keep]), normals[keep], transform


def stable_pose_count(name):
    return len(_scaled_mesh(name)[1])


def transform_errors(found, truth, points):
    """(rotation error in degrees, largest displacement error over ``points`` in mm)."""
    delta = found[:3, :3] @ truth[:3, :3].T
    angle = np.degrees(np.arccos(np.clip((np.trace(delta) - 1) / 2, -1, 1)))
    moved = points @ found[:3, :3].T + found[:3, 3]
    true = points @ truth[:3, :3].T + truth[:3, 3]
    return float(angle), float(np.linalg.norm(moved - true, axis=1).max())


@pytest.mark.parametrize("name, poses", [("bunny", (0, 1)), ("spot", (0, 2)), ("fandisk", (1, 0))])
def test_two_rest_poses_register_to_the_truth(name, poses):
    a_pts, a_nrm, a_true = rest_pose_scan(name, poses[0], seed=1)
    b_pts, b_nrm, b_true = rest_pose_scan(name, poses[1], seed=2)
    given = (b_pts.copy(), a_pts.copy())
    reg = register(b_pts, a_pts, source_normals=b_nrm, target_normals=a_nrm)
    assert reg.ok, reg.reason
    assert reg.converged and reg.reason == "" and reg.hypotheses >= 24
    truth = a_true @ np.linalg.inv(b_true)
    angle, shift = transform_errors(reg.transform, truth, b_pts)
    assert angle <= 0.05 and shift <= 0.02, (angle, shift)
    assert reg.overlap > 0.6 and reg.runner_up_overlap < 0.9 * reg.overlap
    assert reg.rms < reg.max_distance
    assert np.array_equal(b_pts, given[0]) and np.array_equal(a_pts, given[1])
    assert np.allclose(reg.apply(b_pts), b_pts @ reg.rotation.T + reg.translation)


def test_pencil_holder_ribs_do_not_fool_the_global_alignment():
    # Eight ribs: alignments 45 degrees apart tie on the coarse sample, and only the three rim
    # notches tell them apart at the target's full resolution. These two scans were once
    # flagged ambiguous instead of registered: a Gauss-Newton step along the weakly held axis
    # of the cup threw the right hypothesis off the target, and the ties were decided on the
    # coarse sample.
    a_pts, a_nrm, a_true = rest_pose_scan("pencil_holder", 1, n=60_000, seed=3)
    b_pts, b_nrm, b_true = rest_pose_scan("pencil_holder", 0, n=60_000, seed=4)
    reg = register(b_pts, a_pts, source_normals=b_nrm, target_normals=a_nrm)
    assert reg.ok, reg.reason
    assert reg.hypotheses > 24                   # the cup is round: hypotheses spun about its axis
    angle, shift = transform_errors(reg.transform, a_true @ np.linalg.inv(b_true), b_pts)
    assert angle <= 0.05 and shift <= 0.02, (angle, shift)


def test_refinement_from_a_given_start():
    a_pts, a_nrm, a_true = rest_pose_scan("bunny", 0, seed=1)
    b_pts, b_nrm, b_true = rest_pose_scan("bunny", 1, seed=2)
    truth = a_true @ np.linalg.inv(b_true)
    nudge = trimesh.transformations.rotation_matrix(np.radians(3.0), [1.0, 1.0, 0.0])
    nudge[:3, 3] = [1.0, -0.5, 0.5]
    reg = register(b_pts, a_pts, source_normals=b_nrm, target_normals=a_nrm, init=nudge @ truth)
    assert reg.ok and reg.hypotheses == 0
    angle, shift = transform_errors(reg.transform, truth, b_pts)
    assert angle <= 0.05 and shift <= 0.02, (angle, shift)


def test_estimated_normals_register_too():
    a_pts, _, a_true = rest_pose_scan("spot", 0, seed=3)
    b_pts, _, b_true = rest_pose_scan("spot", 1, seed=4)
    reg = register(b_pts, a_pts)                             # target normals estimated, none for source
    assert reg.ok, reg.reason
    angle, shift = transform_errors(reg.transform, a_true @ np.linalg.inv(b_true), b_pts)
    assert angle <= 0.05 and shift <= 0.02, (angle, shift)


def test_three_poses_to_the_frame_of_the_first():
    scans = [rest_pose_scan("bunny", pose, n=30_000, seed=10 + pose) for pose in (0, 1, 2)]
    result = register_poses([s[0] for s in scans], normals=[s[1] for s in scans])
    assert result.ok, result.reason
    assert len(result.transforms) == 3 and len(result.registrations) == 2
    assert np.array_equal(result.transforms[0], np.eye(4))
    for (pts, _, true), found in zip(scans[1:], result.transforms[1:]):
        angle, shift = transform_errors(found, scans[0][2] @ np.linalg.inv(true), pts)
        assert angle <= 0.05 and shift <= 0.02, (angle, shift)
    merged = result.merged([s[0] for s in scans])
    assert merged.shape == (sum(len(s[0]) for s in scans), 3)


def test_exact_copy_under_a_rigid_motion_is_recovered_exactly():
    pts, nrm, _ = rest_pose_scan("fandisk", 0, n=20_000, seed=5)
    rot = trimesh.transformations.rotation_matrix(2.0, [0.3, -0.5, 0.8])[:3, :3]
    source = (pts - [4.0, -7.0, 1.0]) @ rot
    reg = register(source, pts, source_normals=nrm @ rot, target_normals=nrm)
    assert reg.ok and np.abs(reg.apply(source) - pts).max() < 1e-6
    same = register(pts, pts, source_normals=nrm, target_normals=nrm)
    assert same.ok and np.abs(same.transform - np.eye(4)).max() < 1e-9
    # started at the answer, every residual is exactly 0: the robust weights' scale (a median
    # residual) is 0 and must not divide
    at_rest = register(pts, pts, source_normals=nrm, target_normals=nrm, init=np.eye(4))
    assert at_rest.ok and np.abs(at_rest.transform - np.eye(4)).max() < 1e-9


def _sphere(n, seed, radius=40.0):
    p = np.random.default_rng(seed).normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return radius * p, p


def test_sphere_is_flagged_ambiguous():
    a, na = _sphere(20_000, 1)
    b, nb = _sphere(20_000, 2)
    keep = a[:, 2] > -35.0
    reg = register(b, a[keep], source_normals=nb, target_normals=na[keep])
    assert not reg.ok and "ambiguous" in reg.reason
    assert reg.conditioning < registration.MIN_CONDITIONING
    with pytest.raises(RegistrationError, match="registration failed: .*ambiguous"):
        reg.check()


def test_cylinder_is_flagged_ambiguous():
    cyl = trimesh.creation.cylinder(radius=20.0, height=60.0, sections=128)
    p, fp = trimesh.sample.sample_surface(cyl, 30_000, seed=1)
    q, fq = trimesh.sample.sample_surface(cyl, 30_000, seed=2)
    rot = trimesh.transformations.rotation_matrix(1.0, [1.0, 2.0, 3.0])[:3, :3]
    reg = register(np.asarray(q) @ rot.T, np.asarray(p), source_normals=cyl.face_normals[fq] @ rot.T,
                   target_normals=cyl.face_normals[fp])
    assert not reg.ok and "ambiguous" in reg.reason


def test_clouds_without_overlap_are_flagged():
    pts, nrm, _ = rest_pose_scan("bunny", 0, n=60_000, seed=6)
    low, high = np.quantile(pts[:, 2], [0.4, 0.6])
    top, bottom = pts[:, 2] > high, pts[:, 2] < low
    reg = register(pts[top], pts[bottom], source_normals=nrm[top], target_normals=nrm[bottom])
    assert not reg.ok and "low overlap" in reg.reason
    assert reg.overlap < registration.MIN_OVERLAP


def test_failed_pose_is_named_and_left_out_of_the_model():
    a_pts, a_nrm, _ = rest_pose_scan("spot", 0, n=30_000, seed=7)
    b_pts, b_nrm, _ = rest_pose_scan("spot", 1, n=30_000, seed=8)
    s, ns = _sphere(20_000, 3)
    result = register_poses([a_pts, b_pts, s], normals=[a_nrm, b_nrm, ns])
    assert not result.ok and result.reason.startswith("pose 2:")
    assert result.registrations[0].ok and not result.registrations[1].ok


def _naive_plane_system(moved, moved_normals, target, target_normals, index, max_distance,
                        min_cos, centre, scale, symmetric=False, robust_scale=np.inf):
    system, rhs, kept, plane, point = np.zeros((6, 6)), np.zeros(6), 0, 0.0, 0.0
    for i, j in enumerate(index):
        if j >= len(target):
            continue
        d = moved[i] - target[j]
        if d @ d > max_distance ** 2:
            continue
        n = target_normals[j]
        if len(moved_normals) and moved_normals[i] @ n < min_cos:
            continue
        if symmetric and len(moved_normals):
            n = (n + moved_normals[i]) / np.linalg.norm(n + moved_normals[i])
        r = d @ n
        if abs(r) >= robust_scale:
            continue
        w = (1 - (r / robust_scale) ** 2) ** 2                  # Tukey's biweight; 1 at inf
        row = np.concatenate([np.cross((moved[i] - centre) / scale, n), n])
        system += w * np.outer(row, row)
        rhs -= w * row * r
        kept += 1
        plane += r * r
        point += d @ d
    return system, rhs, kept, plane, point


def _random_pairs(with_normals):
    rng = np.random.default_rng(0)
    target = rng.normal(size=(200, 3))
    target_normals = rng.normal(size=(200, 3))
    target_normals /= np.linalg.norm(target_normals, axis=1, keepdims=True)
    moved = rng.normal(size=(150, 3))
    normals = rng.normal(size=(150, 3)) if with_normals else np.zeros((0, 3))
    if with_normals:
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    index = rng.integers(0, 201, 150).astype(np.int64)      # 200 = no neighbour
    return moved, normals, target, target_normals, index


@pytest.mark.parametrize("symmetric, robust_scale", [(False, np.inf), (True, np.inf),
                                                     (False, 0.5), (True, 0.5)])
@pytest.mark.parametrize("with_normals", [False, True])
def test_plane_system_against_naive(with_normals, symmetric, robust_scale):
    moved, normals, target, target_normals, index = _random_pairs(with_normals)
    centre, scale = np.array([0.1, -0.2, 0.3]), 1.7
    args = (moved, normals, target, target_normals, index, 2.0, 0.2, centre, scale, symmetric,
            robust_scale)
    got, want = K._plane_system(*args), _naive_plane_system(*args)
    assert 0 < got[2] == want[2] < 150
    for g, w in zip(got, want):
        assert np.allclose(g, w, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("symmetric", [False, True])
def test_plane_residuals_are_those_the_system_keeps(symmetric):
    moved, normals, target, target_normals, index = _random_pairs(True)
    residuals = K._plane_residuals(moved, normals, target, target_normals, index, 2.0, 0.2,
                                   symmetric)
    kept = np.isfinite(residuals)
    _, _, count, plane, _ = K._plane_system(moved, normals, target, target_normals, index, 2.0,
                                            0.2, np.zeros(3), 1.0, symmetric)
    assert kept.sum() == count and np.sum(residuals[kept] ** 2) == pytest.approx(plane, rel=1e-12)
    limit = np.median(np.abs(residuals[kept]))
    _, _, trimmed, _, _ = K._plane_system(moved, normals, target, target_normals, index, 2.0,
                                          0.2, np.zeros(3), 1.0, symmetric, limit)
    assert trimmed == np.count_nonzero(np.abs(residuals[kept]) < limit) < count


def test_symmetric_residual_of_two_points_of_one_sphere_is_zero():
    # Two samples of one sphere, 20 degrees apart: the plane of either puts the other off the
    # surface by R (1 - cos 20 deg); the bisector of their normals does not.
    angle = np.radians(20.0)
    a = np.array([[0.0, 0.0, 10.0]])
    b = np.array([[10.0 * np.sin(angle), 0.0, 10.0 * np.cos(angle)]])
    args = (a, a / 10.0, b, b / 10.0, np.zeros(1, dtype=np.int64), 5.0, 0.5)
    assert abs(K._plane_residuals(*args, False)[0]) == pytest.approx(10.0 * (1 - np.cos(angle)))
    assert abs(K._plane_residuals(*args, True)[0]) < 1e-12


def test_points_pushed_off_the_surface_on_one_side_do_not_pull_the_registration():
    # A scan puts some points off the surface where the laser grazes it, all on one side of
    # the object; the steps leave their residuals out, so they do not drag the source along.
    a_pts, a_nrm, a_true = rest_pose_scan("bunny", 0, n=30_000, seed=1)
    b_pts, b_nrm, b_true = rest_pose_scan("bunny", 1, n=30_000, seed=2)
    rng = np.random.default_rng(5)
    off = (rng.random(len(b_pts)) < 0.05) & (b_pts[:, 0] > np.median(b_pts[:, 0]))
    b_pts[off] += 0.5 * b_nrm[off]
    reg = register(b_pts, a_pts, source_normals=b_nrm, target_normals=a_nrm)
    assert reg.ok, reg.reason
    angle, shift = transform_errors(reg.transform, a_true @ np.linalg.inv(b_true), b_pts)
    assert angle <= 0.005 and shift <= 0.005, (angle, shift)      # 0.0057 deg, 0.0196 mm without


def _upright_and_on_its_rim(n=60_000):
    """The pencil holder standing (the target) and lying on its notched rim (the source)."""
    up = next(i for i in range(stable_pose_count("pencil_holder"))
              if (_scaled_mesh("pencil_holder")[1][i][:3, :3] @ [0, 1, 0])[2] > 0.99)
    down = next(i for i in range(stable_pose_count("pencil_holder"))
                if (_scaled_mesh("pencil_holder")[1][i][:3, :3] @ [0, 1, 0])[2] < -0.99)
    a_pts, a_nrm, a_true = rest_pose_scan("pencil_holder", up, n=n, seed=3)
    b_pts, b_nrm, b_true = rest_pose_scan("pencil_holder", down, n=n, seed=4)
    axis = a_true[:3, :3] @ [0.0, 1.0, 0.0]                   # the cup's axis, in a's frame
    return a_pts, a_nrm, b_pts, b_nrm, a_true @ np.linalg.inv(b_true), axis


def test_a_shift_held_only_by_faces_the_fit_rejects_is_flagged():
    # The upright scan of the pencil holder puts the faces it sees from above (the rim, the
    # notch floors) 0.12-0.26 mm above the true surface, scattered; only they hold the shift
    # along the cup's axis. Tukey's weights reject them, the rest says nothing about that
    # shift, and the result is wherever the plain steps left it: 0.33 mm off, once passed as ok.
    a_pts, a_nrm, b_pts, b_nrm, truth, _ = _upright_and_on_its_rim()
    up = a_nrm[:, 2] > 0.9
    a_pts[up] += np.random.default_rng(0).uniform(0.16, 0.48, (up.sum(), 1)) * a_nrm[up]
    reg = register(b_pts, a_pts, source_normals=b_nrm, target_normals=a_nrm)
    assert transform_errors(reg.transform, truth, b_pts)[1] > 0.02
    assert not reg.ok and "held mostly by pairs the robust fit rejects" in reg.reason
    assert reg.robust_conditioning < registration.ROBUST_SUPPORT * reg.conditioning
    with pytest.raises(RegistrationError, match="ambiguous: a motion is held mostly"):
        reg.check()


def test_a_start_turned_about_the_cup_axis_is_turned_back():
    # Refined from a start turned 1 degree about the cup's axis, robust steps alone reject
    # the pairs on the ribs that would turn it back and stayed 1 degree off, passed as ok;
    # plain steps first bring it into reach of the robust ones.
    a_pts, a_nrm, b_pts, b_nrm, truth, axis = _upright_and_on_its_rim()
    for degrees in (1.0, 3.0):
        nudge = trimesh.transformations.rotation_matrix(np.radians(degrees), axis,
                                                        a_pts.mean(axis=0))
        nudge[:3, 3] += 0.3 * axis
        reg = register(b_pts, a_pts, source_normals=b_nrm, target_normals=a_nrm,
                       init=nudge @ truth)
        assert reg.ok, reg.reason
        angle, shift = transform_errors(reg.transform, truth, b_pts)
        assert angle <= 0.05 and shift <= 0.02, (degrees, angle, shift)


def test_the_ribs_turned_contender_is_spun_back():
    # The coarse sample cannot tell the holder's eight ribs apart: when every coarse contender
    # is turned by some ribs, the spins of the best one about the round axis find the right one.
    a_pts, a_nrm, b_pts, b_nrm, truth, axis = _upright_and_on_its_rim(30_000)
    source, target = registration._Cloud(b_pts, b_nrm), registration._target(a_pts, a_nrm)
    rng = np.random.default_rng(0)
    floor = registration.DISTANCE_SPACINGS * registration._spacing(target, rng, 1)
    turned = registration._spun(truth[:3, :3], truth[:3, 3], axis, a_pts.mean(axis=0), 90.0)
    finals = [(0.5, 0.0, *turned)]
    found = registration._choose(source, target, finals, [], target.centre, target.scale,
                                 2 * floor, floor, True, np.random.default_rng(1))
    assert transform_errors(np.block([[found[0], found[1][:, None]], [0, 0, 0, 1]]), truth,
                            b_pts)[0] > 80                                     # no spins given
    spun = registration._choose(source, target, finals, [(axis, a_pts.mean(axis=0))],
                                target.centre, target.scale, 2 * floor, floor, True,
                                np.random.default_rng(1))
    transform = np.block([[spun[0], spun[1][:, None]], [0, 0, 0, 1]])
    assert transform_errors(transform, truth, b_pts)[0] < 1.0
    assert spun[3] > found[3] + 0.02 and spun[4] <= spun[3]


def _naive_robust_cost(residuals, robust_scale, max_distance):
    total = 0.0
    for r in residuals:
        if np.isnan(r):
            total += robust_scale ** 2 / 6 if np.isfinite(robust_scale) else max_distance ** 2
        elif np.isfinite(robust_scale):
            total += robust_scale ** 2 / 6 * (1 - max(0.0, 1 - (r / robust_scale) ** 2) ** 3)
        else:
            total += min(r * r, max_distance ** 2)
    return total / len(residuals)


@pytest.mark.parametrize("robust_scale", [np.inf, 0.3, 2.0])
def test_robust_cost_against_naive(robust_scale):
    residuals = np.random.default_rng(3).normal(scale=0.5, size=200)
    residuals[::7] = np.nan
    got = K._robust_cost(residuals, robust_scale, 1.2)
    assert got == pytest.approx(_naive_robust_cost(residuals, robust_scale, 1.2), rel=1e-12)
    assert K._robust_cost(np.zeros(0), robust_scale, 1.2) == 0.0


def test_line_search_never_raises_the_robust_cost():
    # Every step of the refinement is a multiple of the Gauss-Newton step that lowers the
    # step's robust cost (0 when none does): started off, the costs fall step by step.
    a_pts, a_nrm, a_true = rest_pose_scan("bunny", 0, n=20_000, seed=1)
    b_pts, b_nrm, b_true = rest_pose_scan("bunny", 1, n=20_000, seed=2)
    truth = a_true @ np.linalg.inv(b_true)
    source, target = registration._Cloud(b_pts, b_nrm), registration._target(a_pts, a_nrm)
    aligner = registration._Aligner(source, target, True, 1, True)
    rotation = trimesh.transformations.rotation_matrix(0.02, [1, 0, 0])[:3, :3] @ truth[:3, :3]
    translation = truth[:3, 3] + [0.3, 0.0, -0.2]
    distance = 2.0
    for _ in range(6):
        (system, rhs, _, _, _), scale = aligner.system(rotation, translation, distance, True)
        x = np.linalg.solve(system, rhs)
        before = aligner._cost(rotation, translation, distance, scale)
        alpha = aligner._line_search(rotation, translation, x, distance, scale, True)
        assert alpha in (0.0, 0.25, 0.5) or alpha >= 1.0
        rotation, translation = aligner._stepped(rotation, translation, alpha * x)
        assert aligner._cost(rotation, translation, distance, scale) <= before
    assert transform_errors(np.block([[rotation, translation[:, None]], [0, 0, 0, 1]]), truth,
                            b_pts)[1] < 0.05


def test_a_long_step_the_line_search_refuses_is_not_convergence(monkeypatch):
    # A refused step (no multiple lowers the robust cost) ends the run; it counts as
    # converged only where that step was short: started 0.3 mm off, a refinement whose every
    # step is refused has not converged, started at the answer it has.
    a_pts, a_nrm, a_true = rest_pose_scan("bunny", 0, n=20_000, seed=1)
    b_pts, b_nrm, b_true = rest_pose_scan("bunny", 1, n=20_000, seed=2)
    truth = a_true @ np.linalg.inv(b_true)
    source, target = registration._Cloud(b_pts, b_nrm), registration._target(a_pts, a_nrm)
    aligner = registration._Aligner(source, target, True, 1, True)
    monkeypatch.setattr(registration._Aligner, "_line_search", lambda self, *args: 0.0)
    floor, tolerance = 1.0, registration._tolerance(1.0)
    off = aligner.run(truth[:3, :3], truth[:3, 3] + [0.3, 0.0, 0.0], floor, floor, 20, tolerance)
    assert off[3] == 1 and off[4] is False
    # the cloud itself as its target: at the identity every residual is 0 and so is the step
    itself = registration._Aligner(source, registration._target(b_pts, b_nrm), True, 1, True)
    at_answer = itself.run(np.eye(3), np.zeros(3), floor, floor, 20, tolerance)
    assert at_answer[3] == 1 and at_answer[4] is True


def test_probes_refine_at_most_the_best_few_spins():
    # a sphere fits as well at every spin about every axis: only PROBE_KEEP are refined
    points, normals = _sphere(20_000, seed=3)
    source, target = registration._Cloud(points, normals), registration._target(points, normals)
    best = (None, None, np.eye(3), np.zeros(3))
    spins = [(np.eye(3)[k], np.zeros(3)) for k in range(3)]
    starts = registration._probes(source, target, best, spins, 6.0, 3.0, True,
                                  np.random.default_rng(0))
    assert len(starts) == registration.PROBE_KEEP


def test_moved_against_numpy():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(50, 3))
    rot = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])[:3, :3]
    assert np.allclose(K._moved(pts, rot, np.array([1.0, 2.0, 3.0])), pts @ rot.T + [1, 2, 3],
                       rtol=1e-14, atol=1e-14)


def test_public_names():
    assert averaging.register is register and averaging.register_poses is register_poses
    assert averaging.Registration is registration.Registration


def test_docstring_example():
    result = doctest.testmod(registration, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


_CLOUD = np.random.default_rng(2).normal(size=(50, 3))


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(source=np.zeros((5, 3))), ValueError, "source must hold at least 10 points"),
    (dict(target=np.zeros((50, 2))), ValueError, r"target must have shape \(n, 3\)"),
    (dict(source=np.full((50, 3), np.nan)), ValueError, "source contains NaN"),
    (dict(source="cloud"), TypeError, "source must be an"),
    (dict(target_normals=np.ones((49, 3))), ValueError, "target_normals has 49 rows"),
    (dict(source_normals=np.zeros((50, 3))), ValueError, "source_normals contains zero-length"),
    (dict(max_distance=-1.0), ValueError, "max_distance must be finite and > 0"),
    (dict(max_distance="1"), TypeError, "max_distance must be a number"),
    (dict(min_overlap=1.5), ValueError, "min_overlap must be between 0 and 1"),
    (dict(min_overlap=None), TypeError, "min_overlap must be a number"),
    (dict(seed=-1), ValueError, "seed must be an integer >= 0"),
    (dict(workers=0), ValueError, "workers must be a positive integer or -1"),
    (dict(init=np.eye(3)), ValueError, r"init must be a finite \(4, 4\) array"),
    (dict(init=2 * np.eye(4)), ValueError, "init must be a rigid motion"),
    (dict(init=np.diag([1.0, 1.0, -1.0, 1.0])), ValueError, "init must be a rigid motion"),
])
def test_register_bad_arguments(kwargs, error, match):
    args = dict(source=_CLOUD, target=_CLOUD, target_normals=np.ones((50, 3)))
    args.update(kwargs)
    source, target = args.pop("source"), args.pop("target")
    with pytest.raises(error, match=match):
        register(source, target, **args)


@pytest.mark.parametrize("clouds, kwargs, match", [
    ([_CLOUD], {}, "at least two poses"),
    (_CLOUD, {}, "give one cloud per pose in a list"),
    ([_CLOUD, _CLOUD], dict(normals=[np.ones((50, 3))]), "normals has 1 entries"),
    ([_CLOUD, _CLOUD], dict(refine_rounds=-1), "refine_rounds must be an integer >= 0"),
    ([_CLOUD, _CLOUD[:3]], dict(normals=[np.ones((50, 3)), np.ones((3, 3))]),
     r"clouds\[1\] must hold at least 10 points"),
])
def test_register_poses_bad_arguments(clouds, kwargs, match):
    with pytest.raises(ValueError, match=match):
        register_poses(clouds, **kwargs)
