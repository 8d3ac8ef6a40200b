"""Camera model: projection, exact distortion inverse, rays, pose, serialisation."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from triangulation import CameraModel, LaserPlane, TurntableAxis
from triangulation.geometry import fit_circle_3d, fit_plane, rotation_about_axis

DIST = (-0.25, 0.08, 0.0012, -0.0009, -0.01)


def make_camera(distortion=DIST):
    return CameraModel.look_at((250.0, 120.0, 420.0), (0.0, 40.0, 0.0), fx=1100.0, fy=1090.0,
                          cx=330.2, cy=241.7, width=640, height=480, distortion=distortion)


def test_project_pinhole_matches_formula():
    cam = CameraModel(800.0, 810.0, 320.0, 240.0, 640, 480)
    p = np.array([[10.0, -20.0, 400.0], [0.0, 0.0, 1.0]])
    px = cam.project(p)
    np.testing.assert_allclose(px[0], [320 + 800 * 10 / 400, 240 - 810 * 20 / 400], rtol=0, atol=1e-12)
    np.testing.assert_allclose(px[1], [320.0, 240.0], atol=1e-12)


def test_project_matches_opencv_when_available():
    cv2 = pytest.importorskip("cv2")
    cam = make_camera()
    rng = np.random.default_rng(1)
    p = rng.uniform(-60, 60, (200, 3)) + [0, 40, 0]
    rvec, _ = cv2.Rodrigues(np.asarray(cam.rotation))
    ref, _ = cv2.projectPoints(p, rvec, np.asarray(cam.translation), cam.K,
                               np.asarray(cam.distortion))
    np.testing.assert_allclose(cam.project(p), ref[:, 0, :], atol=1e-9)


def test_behind_camera_is_nan():
    cam = CameraModel(800.0, 800.0, 320.0, 240.0, 640, 480)
    px, depth = cam.project_with_depth([[0.0, 0.0, -5.0]])
    assert np.isnan(px).all() and depth[0] == -5.0


@settings(max_examples=40, deadline=None)
@given(u=st.floats(0, 639), v=st.floats(0, 479))
def test_undistort_is_exact_inverse(u, v):
    cam = make_camera()
    xy = cam.undistort_pixels([[u, v]])
    xd = np.array([[xy[0, 0], xy[0, 1], 1.0]])
    # project the camera-frame point back (identity pose camera with the same intrinsics)
    back = cam.with_pose(np.eye(3), np.zeros(3)).project(xd)
    assert np.abs(back - [[u, v]]).max() < 1e-9


def test_undistort_whole_image_round_trip():
    cam = make_camera()
    vv, uu = np.mgrid[0:480:7, 0:640:7]
    px = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    d = cam.pixel_rays(px)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
    back = cam.project(cam.center + 300.0 * d)
    assert np.abs(back - px).max() < 1e-6


def test_rays_point_at_the_projected_points():
    cam = make_camera()
    rng = np.random.default_rng(2)
    p = rng.uniform(-50, 50, (500, 3)) + [0, 40, 0]
    d = cam.pixel_rays(cam.project(p))
    v = p - cam.center
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    assert np.abs(d - v).max() < 1e-12


def test_look_at_conventions():
    cam = CameraModel.look_at((0.0, 0.0, 500.0), (0.0, 0.0, 0.0), fx=800, width=641, height=481)
    np.testing.assert_allclose(cam.center, [0, 0, 500], atol=1e-12)
    # world +x appears to the right, world +y (up) appears toward smaller rows
    px = cam.project([[0, 0, 0], [10, 0, 0], [0, 10, 0]])
    np.testing.assert_allclose(px[0], [320, 240], atol=1e-12)
    assert px[1, 0] > 320 and abs(px[1, 1] - 240) < 1e-9
    assert px[2, 1] < 240 and abs(px[2, 0] - 320) < 1e-9


def test_dict_json_round_trip():
    cam = make_camera()
    again = CameraModel.from_dict(json.loads(json.dumps(cam.to_dict())))
    assert again == cam
    np.testing.assert_array_equal(again.project([[1.0, 2.0, 3.0]]), cam.project([[1.0, 2.0, 3.0]]))


def test_caller_arrays_not_mutated_and_frozen():
    rot = np.eye(3)
    cam = CameraModel(800, 800, 320, 240, 640, 480, rotation=rot)
    p = np.array([[1.0, 2.0, 3.0]])
    p0 = p.copy()
    cam.project(p)
    np.testing.assert_array_equal(p, p0)
    with pytest.raises(ValueError, match="read-only"):
        cam.rotation[0, 0] = 2.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(fx=-1.0), "fx must be > 0"),
    (dict(width=0), "width must be >= 1"),
    (dict(rotation=np.diag([1.0, 1.0, -1.0])), "rotation must be a proper rotation"),
    (dict(distortion=(0.1, 0.2)), r"distortion must have shape \(5,\)"),
    (dict(translation=(0.0, np.nan, 0.0)), "translation contains NaN"),
])
def test_bad_camera_arguments(kwargs, match):
    base = dict(fx=800.0, fy=800.0, cx=320.0, cy=240.0, width=640, height=480)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        CameraModel(**base)


def test_bad_points_shape():
    cam = make_camera()
    with pytest.raises(ValueError, match=r"points_world must have shape \(n, 3\)"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"pixels must have shape \(n, 2\)"):
        cam.undistort_pixels(np.zeros((4, 3)))
    with pytest.raises(TypeError, match="fx must be a real number"):
        CameraModel("800", 800, 320, 240, 640, 480)


def test_turntable_round_trip_and_convention():
    t = TurntableAxis((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    # right-hand rule about +y: +x goes to -z after a quarter turn
    np.testing.assert_allclose(t.to_world([[1.0, 0.0, 0.0]], np.pi / 2), [[0, 0, -1]], atol=1e-15)
    t2 = TurntableAxis((5.0, 0.0, -3.0), (0.1, 1.0, 0.2))
    rng = np.random.default_rng(3)
    p = rng.normal(size=(50, 3))
    np.testing.assert_allclose(t2.to_object(t2.to_world(p, 1.234), 1.234), p, atol=1e-13)
    # points on the axis do not move
    on_axis = t2.axis_point + 7.0 * t2.axis_direction
    np.testing.assert_allclose(t2.to_world(on_axis[None], 2.0)[0], on_axis, atol=1e-12)
    assert TurntableAxis.from_dict(json.loads(json.dumps(t2.to_dict()))).to_dict() == t2.to_dict()


def test_rotation_matrices_batch():
    r = rotation_about_axis([0, 0, 1], np.array([0.0, np.pi / 2]))
    assert r.shape == (2, 3, 3)
    np.testing.assert_allclose(r[1] @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_plane_fit_robust_to_outliers():
    rng = np.random.default_rng(4)
    n_true = np.array([0.3, -0.2, 0.93])
    n_true /= np.linalg.norm(n_true)
    e1 = np.cross(n_true, [1, 0, 0]); e1 /= np.linalg.norm(e1)
    e2 = np.cross(n_true, e1)
    uv = rng.uniform(-50, 50, (400, 2))
    pts = 12.0 * n_true + uv[:, :1] * e1 + uv[:, 1:] * e2 + rng.normal(0, 0.01, (400, 1)) * n_true
    pts[:60] += rng.uniform(1, 20, (60, 1)) * n_true  # 15 % outliers on one side
    plane = LaserPlane.from_points(pts)
    assert np.degrees(np.arccos(min(1.0, abs(plane.normal @ n_true)))) < 0.01
    assert abs(plane.offset - 12.0) < 0.005
    assert plane.residual_rms < 0.015 and plane.n_inliers >= 330
    naive = fit_plane(pts, robust=False)
    assert abs(naive.offset - 12.0) > 0.1  # the outliers matter without the robust fit


def test_plane_fit_errors():
    with pytest.raises(ValueError, match="at least 3 points"):
        fit_plane(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="collinear"):
        fit_plane(np.outer(np.arange(10.0), [1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="normal must be non-zero"):
        LaserPlane((0, 0, 0), 1.0)


def test_circle_fit():
    rng = np.random.default_rng(5)
    th = rng.uniform(0, 2, 30)  # a partial arc
    n = np.array([0.0, 1.0, 0.05]); n /= np.linalg.norm(n)
    e1 = np.cross(n, [1, 0, 0]); e1 /= np.linalg.norm(e1); e2 = np.cross(n, e1)
    c = np.array([3.0, -2.0, 7.0])
    p = c + 40 * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    fit = fit_circle_3d(p)
    np.testing.assert_allclose(fit.center, c, atol=1e-9)
    assert abs(fit.radius - 40) < 1e-9 and fit.rms < 1e-9 and abs(abs(fit.normal @ n) - 1) < 1e-12
    with pytest.raises(ValueError, match="collinear"):
        fit_circle_3d(np.outer(np.arange(5.0), [1, 0, 0]))
