"""Calibration on rendered views: intrinsics, laser plane, turntable axis, the rig file, and the
scan of a known sphere with the calibrated (not the true) parameters."""
from __future__ import annotations

import json

import numpy as np
import pytest

from triangulation import Camera, CameraPoints, LaserPlane, Turntable, find_laser_line, triangulate
from triangulation.calibration import (CalibrationError, RigCalibration, board_pose,
                                       calibrate_camera, calibrate_laser_plane,
                                       calibrate_turntable, find_chessboard, relative_pose)
from triangulation.geometry import rotation_about_axis
from triangulation.synthetic import (chessboard_points, render_chessboard, render_stripe_on_board,
                                     render_stripe_on_sphere, to_dtype)

PATTERN = (9, 6)
SQUARE = 12.0                       # mm
W, H = 560, 420
DIST = (-0.18, 0.07, 0.0006, -0.0004, 0.0)
OBJ = chessboard_points(PATTERN, SQUARE)
BOARD_CENTRE = OBJ.mean(axis=0)
# the paper's frame: origin at the platform centre, y up (axis), laser plane x = 0
TRUE_LASER = LaserPlane((1.0, 0.0, 0.0), 0.0)
TRUE_TABLE = Turntable((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
LASER_ORIGIN = np.array([0.0, 90.0, 420.0])


def true_cameras():
    left = Camera.look_at((-140.0, 110.0, 330.0), (0.0, 45.0, 0.0), fx=700.0, fy=702.0,
                          cx=W / 2 + 3.2, cy=H / 2 - 2.1, width=W, height=H, distortion=DIST)
    right = Camera.look_at((150.0, 105.0, 320.0), (0.0, 45.0, 0.0), fx=690.0, fy=689.0,
                           cx=W / 2 - 4.0, cy=H / 2 + 1.5, width=W, height=H, distortion=DIST)
    return [left, right]


def look_pose(normal_tilt_x, normal_tilt_y, spin, depth, shift=(0.0, 0.0)):
    """Board-to-camera pose: board centre at `depth` on (near) the optical axis, tilted."""
    r = (rotation_about_axis([1, 0, 0], np.radians(normal_tilt_x))
         @ rotation_about_axis([0, 1, 0], np.radians(normal_tilt_y))
         @ rotation_about_axis([0, 0, 1], np.radians(spin)))
    t = np.array([shift[0], shift[1], depth]) - r @ BOARD_CENTRE
    return r, t


# (tilt about x, tilt about y, spin, depth, shift): tilted views that reach the image corners,
# so that distortion is observed where it is large
INTRINSIC_VIEWS = [(0, 0, 0, 250, (0, 0)), (25, -10, 3, 240, (-35, -25)),
                   (-25, 10, -4, 240, (35, 25)), (10, 30, 2, 250, (35, -25)),
                   (-10, -30, -2, 250, (-35, 25)), (30, 20, 8, 270, (0, -25)),
                   (-30, -20, -6, 260, (0, 25)), (15, -28, 5, 240, (-35, 0)),
                   (-15, 28, -5, 240, (35, 0))]


def render_gray(cam, r, t, rng):
    img = render_chessboard(cam, r, t, PATTERN, SQUARE)
    return to_dtype(img * 255 + rng.normal(0, 1.5, img.shape), np.uint8)


def platform_board_pose(angle, offset, height=30.0):
    """Board standing on the platform facing +z at distance `offset` from the axis, turned by
    `angle` with the platform (board x → world x, board y → world -y)."""
    r_obj = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    t_obj = np.array([-4 * SQUARE, height + 5 * SQUARE, offset])
    rot = rotation_about_axis(TRUE_TABLE.axis_direction, angle)
    return rot @ r_obj, TRUE_TABLE.axis_point + rot @ (t_obj - TRUE_TABLE.axis_point)


def world_to_cam(cam, r, t):
    return cam.rotation @ r, cam.rotation @ t + cam.translation


@pytest.fixture(scope="module")
def rig():
    pytest.importorskip("cv2")
    rng = np.random.default_rng(20)
    cams = true_cameras()
    out = {"true": cams}
    # 1. intrinsics per camera from tilted views (board poses in the camera frame)
    calibs = []
    for ci, cam in enumerate(cams):
        pix = []
        for v in INTRINSIC_VIEWS:
            r, t = look_pose(*v)
            pix.append(find_chessboard(render_gray(cam.with_pose(np.eye(3), np.zeros(3)), r, t,
                                                   rng), PATTERN, view=len(pix)))
        calibs.append(calibrate_camera(OBJ, pix, (W, H)))
    out["intrinsics"] = calibs
    # 2. the board on the platform at several angles, seen by both cameras
    angles = np.radians(np.arange(-30, 31, 10.0))
    poses = {0: [], 1: []}
    for a in angles:
        rw, tw = platform_board_pose(a, 45.0)
        for ci, cam in enumerate(cams):
            pix = find_chessboard(render_gray(cam, rw, tw, rng), PATTERN)
            poses[ci].append(board_pose(calibs[ci].camera, OBJ, pix)[:2])
    # camera 0's frame is the world for now; camera 1 from the shared views
    r10, t10 = relative_pose(poses[0], poses[1])
    cam0 = calibs[0].camera
    cam1 = calibs[1].camera.with_pose(r10, t10)
    out["table"] = calibrate_turntable(poses[0], angles, OBJ)
    # 3. laser plane: boards at several depths/tilts in front of the rig, stripe images
    laser_poses = [platform_board_pose(a, z, h) for a, z, h in
                   [(0.0, -20.0, 20.0), (0.25, 30.0, 25.0), (-0.3, 60.0, 15.0), (0.1, 90.0, 30.0),
                    (-0.15, 5.0, 35.0)]]
    world_poses, covs, lines = [], [], []
    for rw, tw in laser_poses:
        pix = find_chessboard(render_gray(cams[0], rw, tw, rng), PATTERN)
        bp = board_pose(cam0, OBJ, pix)
        world_poses.append((bp.rotation, bp.translation))
        covs.append(bp.covariance)
        stripe = render_stripe_on_board(cams[0], rw, tw, TRUE_LASER, thickness=0.6,
                                        pattern_size=PATTERN, square=SQUARE, supersample=1)
        lines.append(find_laser_line(to_dtype(stripe * 200 + rng.normal(0, 2, stripe.shape),
                                              np.uint8)))
    extent = (-SQUARE, PATTERN[0] * SQUARE, -SQUARE, PATTERN[1] * SQUARE)
    out["laser"] = calibrate_laser_plane(cam0, world_poses, lines, board_extent=extent,
                                         pose_covariances=covs)
    out["rig_cam0_frame"] = RigCalibration([cam0, cam1], out["laser"].plane,
                                           out["table"].turntable, {"units": "mm"})
    return out


def test_intrinsics_recovered(rig):
    for calib, cam in zip(rig["intrinsics"], rig["true"]):
        est = calib.camera
        assert calib.rms < 0.1, calib.rms
        # tolerances: ~4 standard errors (the detector's own bias is ~0.02 px)
        assert abs(est.fx - cam.fx) / cam.fx < 3e-3 and abs(est.fy - cam.fy) / cam.fy < 3e-3
        assert abs(est.cx - cam.cx) < 2.0 and abs(est.cy - cam.cy) < 2.0
        assert abs(est.distortion[0] - cam.distortion[0]) < 0.01   # k2 and k3 trade off
        # what matters: the calibrated model maps rays like the true one over the image
        vv, uu = np.mgrid[10:H - 10:25, 10:W - 10:25]
        px = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
        ident = cam.with_pose(np.eye(3), np.zeros(3))
        d = ident.pixel_rays(px)
        # focal length and principal point errors (0.2 %, 0.5 px) show here uncompensated by a pose
        assert np.abs(est.project(d * 300.0) - px).max() < 1.5
        assert calib.std_errors["fx"] < 2.0 and calib.outlier_views == ()


def test_axis_recovered(rig):
    tt = rig["table"]
    cam0 = rig["true"][0]
    # true axis in camera 0's frame
    d_true = cam0.rotation @ TRUE_TABLE.axis_direction
    p_true = cam0.rotation @ TRUE_TABLE.axis_point + cam0.translation
    d = tt.turntable.axis_direction
    assert np.degrees(np.arccos(min(1.0, d @ d_true))) < 0.2     # sign recovered too
    off = tt.turntable.axis_point - p_true
    assert np.linalg.norm(off - (off @ d_true) * d_true) < 0.3  # mm, distance between the axes
    assert tt.angle_rms_deg < 0.1 and tt.center_spread < 5 * tt.expected_spread


def test_laser_plane_recovered(rig):
    lp = rig["laser"]
    cam0 = rig["true"][0]
    true_in_cam = TRUE_LASER.transformed(cam0.rotation, cam0.translation)
    n = lp.plane.normal * np.sign(lp.plane.normal @ true_in_cam.normal)
    assert np.degrees(np.arccos(min(1.0, n @ true_in_cam.normal))) < 0.15
    # distance of the true plane from the fitted points: the calibrated camera's depth scale is
    # off by its focal-length error (0.2 % of ~370 mm), consistently for everything it measures
    assert np.abs(true_in_cam.signed_distance(lp.points[lp.inliers])).max() < 1.2
    assert lp.plane.residual_rms < 3 * lp.line_rms


def test_save_load_round_trip(rig, tmp_path):
    path = tmp_path / "rig.json"
    rig["rig_cam0_frame"].save(path)
    text = path.read_text()
    doc = json.loads(text)
    assert doc["format"] == "bpa-scan/rig-calibration" and len(doc["cameras"]) == 2
    again = RigCalibration.load(path)
    assert again.to_dict() == rig["rig_cam0_frame"].to_dict()
    with pytest.raises(ValueError, match="not a bpa-scan/rig-calibration document"):
        RigCalibration.from_dict({"cameras": []})
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a JSON calibration file"):
        RigCalibration.load(bad)


def test_sphere_scan_with_calibrated_rig(rig):
    """Ray-cast an analytic sphere, profile, triangulate with the calibrated parameters."""
    cal = rig["rig_cam0_frame"].in_paper_frame()
    true_cams = rig["true"]
    center_obj = np.array([12.0, 45.0, -8.0])
    radius = 28.0
    rng = np.random.default_rng(21)
    parts = []
    for frame, angle in enumerate(np.radians([0.0, 72.0, 144.0, 216.0, 288.0])):
        c_world = TRUE_TABLE.to_world(center_obj[None], angle)[0]
        for ci, cam in enumerate(true_cams):
            img = render_stripe_on_sphere(cam, c_world, radius, TRUE_LASER, thickness=0.6,
                                          laser_origin=LASER_ORIGIN, supersample=2)
            img8 = to_dtype(img * 220 + 8 + rng.normal(0, 1.5, img.shape), np.uint8)
            line = find_laser_line(img8)
            parts.append(triangulate(line, cal.cameras[ci], cal.laser, cal.turntable, angle,
                                     camera_index=ci, frame=frame))
    pts = CameraPoints.concatenate(parts)
    assert len(pts) > 500 and set(pts.camera.tolist()) == {0, 1}
    # least-squares sphere (algebraic, then geometric refinement)
    p = pts.points
    a = np.column_stack([2 * p, np.ones(len(p))])
    sol, *_ = np.linalg.lstsq(a, (p ** 2).sum(axis=1), rcond=None)
    c = sol[:3]
    r = np.sqrt(sol[3] + c @ c)
    from scipy.optimize import least_squares

    fit = least_squares(lambda q: np.linalg.norm(p - q[:3], axis=1) - q[3], np.r_[c, r])
    r_fit = fit.x[3]
    resid = np.linalg.norm(p - fit.x[:3], axis=1) - r_fit
    print(f"sphere: {len(p)} points, radius {r_fit:.4f} (true {radius}), "
          f"rel. error {abs(r_fit - radius) / radius:.2e}, residual RMS {np.sqrt(np.mean(resid ** 2)):.4f}")
    assert abs(r_fit - radius) / radius < 1e-3, (r_fit, radius)
    # the scatter is the profiler's (1.5 grey levels of noise, σ ≈ 1.2 px stripes): the true
    # parameters give the same 0.05 mm
    assert np.sqrt(np.mean(resid ** 2)) < 2.5e-3 * radius
