"""Triangulator: exact on noise-free geometry, provenance, view directions, normals."""
from __future__ import annotations

import numpy as np
import pytest

from naive_triangulation import naive_triangulate, rodrigues, sphere_stripe_truth
import bpa
from triangulation import CameraModel, CameraPoints, LaserLine, LaserPlane, TurntableAxis, triangulate

DIST = (-0.21, 0.06, 0.0008, -0.0011, -0.005)


def cams():
    left = CameraModel.look_at((-180.0, 90.0, 330.0), (0.0, 40.0, 0.0), fx=950.0, fy=948.0,
                          cx=318.7, cy=243.1, width=640, height=480, distortion=DIST)
    right = CameraModel.look_at((190.0, 85.0, 320.0), (0.0, 40.0, 0.0), fx=960.0, fy=961.0,
                           cx=322.1, cy=238.4, width=640, height=480, distortion=DIST)
    return left, right


@pytest.mark.parametrize("plane, turntable", [
    (LaserPlane((1.0, 0.0, 0.0), 0.0), TurntableAxis()),                      # the paper's frame
    (LaserPlane((0.98, 0.05, -0.19), 3.0),                                  # any calibrated rig
     TurntableAxis((2.0, -1.0, 1.5), (0.03, 1.0, -0.02))),
])
@pytest.mark.parametrize("cam_index", [0, 1])
def test_noise_free_sphere_is_exact(plane, turntable, cam_index):
    cam = cams()[cam_index]
    center_obj = np.array([8.0, 45.0, 3.0])
    radius = 30.0
    rel_errs = []
    for frame, angle in enumerate([0.0, 0.7, 2.1, 4.0]):
        r = rodrigues(turntable.axis_direction, angle)
        center_world = turntable.axis_point + r @ (center_obj - turntable.axis_point)
        pts, rows, cols = sphere_stripe_truth(cam.to_dict(), plane.normal, plane.offset,
                                              center_world, radius, range(0, 480, 3))
        assert len(rows) > 20
        line = LaserLine(rows, cols, np.ones(len(rows)), np.ones(len(rows)), np.ones(len(rows)))
        res = triangulate(line, cam, plane, turntable, angle, camera_index=cam_index, frame=frame)
        assert len(res) == len(rows)
        truth_obj = turntable.axis_point + (pts - turntable.axis_point) @ r  # Rᵀ(X - a)
        scale = np.linalg.norm(truth_obj, axis=1).max()
        rel_errs.append(np.abs(res.points - truth_obj).max() / scale)
        np.testing.assert_allclose(np.linalg.norm(res.points - center_obj, axis=1), radius,
                                   rtol=1e-9)
        # provenance and view directions
        assert (res.camera == cam_index).all() and (res.frame == frame).all()
        np.testing.assert_array_equal(res.row, rows)
        np.testing.assert_array_equal(res.col, cols)
        v = cam.center - pts
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        np.testing.assert_allclose(res.view_dirs, v @ r, atol=1e-12)
    assert max(rel_errs) < 1e-9


def test_matches_naive_linear_solve():
    cam = cams()[0]
    plane = LaserPlane((0.9, 0.1, 0.2), 1.0)
    rng = np.random.default_rng(7)
    rows = np.sort(rng.choice(480, 60, replace=False)).astype(np.int64)
    cols = rng.uniform(250, 400, 60)
    line = LaserLine(rows, cols, np.ones(60), np.ones(60), np.ones(60))
    res = triangulate(line, cam, plane, TurntableAxis(), 0.0)
    ref = naive_triangulate(cam.to_dict(), cam.undistort_pixels(line.pixels), plane.normal,
                            plane.offset)
    np.testing.assert_allclose(res.points, ref, rtol=1e-10, atol=1e-10)


def test_rays_parallel_or_behind_are_dropped():
    cam = CameraModel.look_at((0.0, 0.0, 100.0), (0.0, 0.0, 0.0), fx=500, width=101, height=101)
    # plane z = 200 is behind this camera (it looks toward -z)
    plane = LaserPlane((0.0, 0.0, 1.0), 200.0)
    line = LaserLine(np.array([50, 10, 10]), np.array([50.0, 80.0, 20.0]), np.ones(3), np.ones(3),
                     np.ones(3))
    assert len(triangulate(line, cam, plane, TurntableAxis(), 0.0)) == 0
    # plane x = 10 is parallel to the central ray; col 20 looks toward -x, away from it
    plane2 = LaserPlane((1.0, 0.0, 0.0), 10.0)
    res = triangulate(line, cam, plane2, TurntableAxis(), 0.0)
    assert len(res) == 1 and res.row[0] == 10 and res.col[0] == 80.0
    assert abs(res.points[0, 0] - 10.0) < 1e-12


def test_empty_line_and_concatenate():
    cam = cams()[0]
    res = triangulate(LaserLine.empty(), cam, LaserPlane((1, 0, 0), 0), TurntableAxis(), 0.3)
    assert len(res) == 0 and res.points.shape == (0, 3)
    a = CameraPoints(np.zeros((2, 3)), np.ones((2, 3)), np.zeros(2, np.int64), np.zeros(2, np.int64),
                     np.arange(2), np.zeros(2))
    both = CameraPoints.concatenate([a, res, a])
    assert len(both) == 4 and both.row.tolist() == [0, 1, 0, 1]
    with pytest.raises(TypeError, match=r"parts\[1\] must be CameraPoints"):
        CameraPoints.concatenate([a, 3])


def test_bad_arguments():
    cam = cams()[0]
    line = LaserLine.empty()
    with pytest.raises(TypeError, match="line must be a LaserLine"):
        triangulate(np.zeros((3, 2)), cam, LaserPlane((1, 0, 0), 0), TurntableAxis(), 0.0)
    with pytest.raises(TypeError, match="camera must be a CameraModel"):
        triangulate(line, None, LaserPlane((1, 0, 0), 0), TurntableAxis(), 0.0)
    with pytest.raises(TypeError, match="angle must be a real number"):
        triangulate(line, cam, LaserPlane((1, 0, 0), 0), TurntableAxis(), "0")
    with pytest.raises(ValueError, match="camera_index must be >= 0"):
        triangulate(line, cam, LaserPlane((1, 0, 0), 0), TurntableAxis(), 0.0, camera_index=-1)


def test_normals_face_camera():
    """The scan loop's normals: the core's PCA turned toward each point's camera."""
    rng = np.random.default_rng(8)
    d = rng.normal(size=(800, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = 20.0 * d
    cam_center = np.array([0.0, 0.0, 200.0])
    view = cam_center - pts
    normals = bpa.estimate_normals(pts, k=12, view_dirs=view)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    assert (np.einsum("ij,ij->i", normals, view) >= 0).all()
    # on the visible hemisphere the PCA normal is the outward normal
    vis = d[:, 2] > 0.3
    assert np.abs(np.einsum("ij,ij->i", normals[vis], d[vis]) - 1).max() < 0.02
    with pytest.raises(ValueError, match="view_dirs must have the shape of points"):
        bpa.estimate_normals(pts, view_dirs=view[:5])
    with pytest.raises(ValueError, match="zero-length"):
        bpa.estimate_normals(pts, view_dirs=np.zeros_like(pts))


def test_result_types_behave_as_named_tuples():
    import copy
    import pickle

    line = LaserLine(np.arange(3), np.ones(3), np.ones(3), np.ones(3), np.ones(3))
    assert len(line) == 3                    # samples, not fields
    rows, cols, width, peak, quality, axis = line
    assert axis == "rows" and line._replace(axis="cols").axis == "cols"
    for other in (pickle.loads(pickle.dumps(line)), copy.deepcopy(line)):
        np.testing.assert_array_equal(other.rows, line.rows)
        assert len(other) == 3
    pts = CameraPoints.empty()._replace(points=np.zeros((2, 3)))
    assert len(pts) == 2
    assert len(line.select(line.rows > 0)) == 2
