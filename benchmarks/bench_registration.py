"""Benchmarks of averaging.register: success over random rest poses, and speed at 200 k points.

CI: ``python -m pytest benchmarks/bench_registration.py --benchmark-disable`` (2 pose pairs per
mesh at 15 k points, clouds of 20 k: a smoke test). Full: ``BPA_BENCH_FULL=1 python -m pytest
benchmarks/bench_registration.py --benchmark-only -s`` (20 pose pairs per mesh at 60 k points,
two clouds of 200 k, Open3D's point-to-plane ICP side by side where it is installed).

A trial lays a bundled mesh (scaled to 80 mm) or the pencil holder on the platform in two stable poses drawn at
random (trimesh's ``compute_stable_poses``), each spun and shifted at random, keeps what a
turntable sees of each (points above 0.5 mm), and registers the second scan onto the first
with no hint. It succeeds when ``ok`` and the rotation is within 0.05° and every point within
0.02 mm of the truth; it fails *detected* when ``ok`` is False, and *silently* when ``ok`` is
True but the transform is wrong (which must never happen).

``test_biased_upward_faces_are_never_passed``: the same trials of the pencil holder, with the
target's faces that look up (normal within 26° of vertical) put 0.16-0.48 mm above the
surface, as the upright scan of the virtual rig puts its rim and notch floors: where only
they hold a motion the result must be flagged, never passed.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from benchconf import FULL, report, sizes

from averaging import register
from tests.test_registration import rest_pose_scan, stable_pose_count, transform_errors

TRIALS = 20 if FULL else 2
TRIAL_POINTS = 60_000 if FULL else 15_000
CLOUD_POINTS = sizes(small=[20_000], full=[200_000])
MAX_DEGREES, MAX_SHIFT = 0.05, 0.02


@pytest.fixture(scope="module", autouse=True)
def warm():
    """Compile (or load from cache) the Numba kernels outside the timed region."""
    pts, nrm, _ = rest_pose_scan("spot", 0, n=3000, seed=0)
    register(pts, pts, source_normals=nrm, target_normals=nrm)


def _lift_upward_faces(points, normals, seed):
    """``points`` with those whose normal looks up moved 0.16-0.48 mm along it (seeded)."""
    up = normals[:, 2] > 0.9
    out = points.copy()
    out[up] += np.random.default_rng(seed).uniform(0.16, 0.48, (up.sum(), 1)) * normals[up]
    return out


def _trials(name, trials, n, seed, disturb=None):
    rng = np.random.default_rng(seed)
    poses = stable_pose_count(name)
    out = {"success": 0, "detected": 0, "silent": 0, "worst_degrees": 0.0, "worst_shift": 0.0,
           "seconds": []}
    for k in range(trials):
        first, second = rng.choice(poses, 2, replace=False)
        a_pts, a_nrm, a_true = rest_pose_scan(name, int(first), n=n, seed=1000 * seed + 2 * k)
        b_pts, b_nrm, b_true = rest_pose_scan(name, int(second), n=n, seed=1000 * seed + 2 * k + 1)
        if disturb is not None:
            a_pts = disturb(a_pts, a_nrm, k)
        start = time.perf_counter()
        reg = register(b_pts, a_pts, source_normals=b_nrm, target_normals=a_nrm)
        out["seconds"].append(time.perf_counter() - start)
        angle, shift = transform_errors(reg.transform, a_true @ np.linalg.inv(b_true), b_pts)
        right = angle <= MAX_DEGREES and shift <= MAX_SHIFT
        if reg.ok and right:
            out["success"] += 1
            out["worst_degrees"] = max(out["worst_degrees"], angle)
            out["worst_shift"] = max(out["worst_shift"], shift)
        elif reg.ok:
            out["silent"] += 1
        else:
            out["detected"] += 1
    return out


@pytest.mark.parametrize("name", ["bunny", "spot", "fandisk", "pencil_holder"])
def test_rest_pose_success_rate(benchmark, name):
    out = benchmark.pedantic(_trials, args=(name, TRIALS, TRIAL_POINTS, 7), rounds=1, iterations=1)
    assert out["silent"] == 0, out
    if FULL:     # the target; the smoke run's two trials of small clouds only check the code runs
        assert out["success"] >= 0.95 * TRIALS, out
    report(benchmark, mesh=name, trials=TRIALS, points=TRIAL_POINTS, success=out["success"],
           detected_failures=out["detected"], silent_failures=out["silent"],
           success_rate=round(out["success"] / TRIALS, 3),
           worst_degrees=round(out["worst_degrees"], 5), worst_shift_mm=round(out["worst_shift"], 5),
           median_s=round(float(np.median(out["seconds"])), 3))


def test_biased_upward_faces_are_never_passed(benchmark):
    out = benchmark.pedantic(_trials, args=("pencil_holder", TRIALS, TRIAL_POINTS, 7),
                             kwargs={"disturb": _lift_upward_faces}, rounds=1, iterations=1)
    assert out["silent"] == 0, out
    if FULL:     # flagging every trial would pass the line above: most must still register
        assert out["success"] >= 0.8 * TRIALS, out
    report(benchmark, mesh="pencil_holder, upward faces lifted", trials=TRIALS,
           points=TRIAL_POINTS, success=out["success"], detected_failures=out["detected"],
           silent_failures=out["silent"], median_s=round(float(np.median(out["seconds"])), 3))


def _two_clouds(n):
    a_pts, a_nrm, a_true = rest_pose_scan("bunny", 0, n=int(n * 1.15), seed=11)
    b_pts, b_nrm, b_true = rest_pose_scan("bunny", 1, n=int(n * 1.15), seed=12)
    return (a_pts[:n], a_nrm[:n]), (b_pts[:n], b_nrm[:n]), a_true @ np.linalg.inv(b_true)


@pytest.fixture(scope="module", params=CLOUD_POINTS, ids=lambda n: f"n={n}")
def clouds(request):
    return _two_clouds(request.param)


def test_register_two_clouds(benchmark, clouds):
    (a, na), (b, nb), truth = clouds
    reg = benchmark.pedantic(register, args=(b, a),
                             kwargs=dict(source_normals=nb, target_normals=na), rounds=3,
                             iterations=1)
    angle, shift = transform_errors(reg.transform, truth, b)
    assert reg.ok and angle <= MAX_DEGREES and shift <= MAX_SHIFT, (reg.reason, angle, shift)
    report(benchmark, points=len(a), degrees=round(angle, 5), shift_mm=round(shift, 5),
           overlap=round(reg.overlap, 3), rms_mm=round(reg.rms, 4))


def _start(truth):
    """The truth nudged by 3 degrees and 1.2 mm: a start both refinements converge from."""
    axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    c, s = np.cos(np.radians(3.0)), np.sin(np.radians(3.0))
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    nudge = np.eye(4)
    nudge[:3, :3] = np.eye(3) + s * k + (1 - c) * k @ k
    nudge[:3, 3] = [1.0, -0.5, 0.5]
    return nudge @ truth


def test_refinement_side_by_side_with_open3d(clouds):
    """Our refinement (register with init=) and Open3D's point-to-plane ICP from one start,
    interleaved, medians of 3; Open3D gets the same correspondence distance."""
    o3d = pytest.importorskip("open3d")
    (a, na), (b, nb), truth = clouds
    start = _start(truth)
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(a))
    target.normals = o3d.utility.Vector3dVector(na)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(b))
    ours_s, theirs_s = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        ours = register(b, a, source_normals=nb, target_normals=na, init=start)
        t1 = time.perf_counter()
        theirs = o3d.pipelines.registration.registration_icp(
            source, target, ours.max_distance, start,
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=60))
        t2 = time.perf_counter()
        ours_s.append(t1 - t0)
        theirs_s.append(t2 - t1)
    ours_err = transform_errors(ours.transform, truth, b)
    theirs_err = transform_errors(np.asarray(theirs.transformation), truth, b)
    assert ours.ok and ours_err[0] <= MAX_DEGREES and ours_err[1] <= MAX_SHIFT, ours_err
    print(f"\n[refinement n={len(a)}] ours {np.median(ours_s):.3f} s "
          f"({ours_err[0]:.5f} deg, {ours_err[1]:.5f} mm); open3d {np.median(theirs_s):.3f} s "
          f"({theirs_err[0]:.5f} deg, {theirs_err[1]:.5f} mm, fitness {theirs.fitness:.3f})")
