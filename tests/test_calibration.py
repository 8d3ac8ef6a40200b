"""Calibration on rendered views: intrinsics, laser plane, turntable axis, the rig file, and the
scan of a known sphere with the calibrated (not the true) parameters."""
from __future__ import annotations

import json

import numpy as np
import pytest

from triangulation import CameraModel, CameraPoints, LaserPlane, TurntableAxis, find_laser_line, triangulate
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
TRUE_TABLE = TurntableAxis((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
LASER_ORIGIN = np.array([0.0, 90.0, 420.0])


def true_cameras():
    left = CameraModel.look_at((-140.0, 110.0, 330.0), (0.0, 45.0, 0.0), fx=700.0, fy=702.0,
                          cx=W / 2 + 3.2, cy=H / 2 - 2.1, width=W, height=H, distortion=DIST)
    right = CameraModel.look_at((150.0, 105.0, 320.0), (0.0, 45.0, 0.0), fx=690.0, fy=689.0,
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
    out["rig_cam0_frame"] = RigCalibration([cam0, cam1], [out["laser"].plane],
                                           out["table"].turntable, {"units": "mm"})
    return out


def test_intrinsics_recovered(rig):
    for calib, cam in zip(rig["intrinsics"], rig["true"]):
        est = calib.camera
        assert calib.rms < 0.05, calib.rms
        # achieved: fx, fy within 0.01 %, principal point within 0.15 px (stated tolerances ~5x)
        assert abs(est.fx - cam.fx) / cam.fx < 5e-4 and abs(est.fy - cam.fy) / cam.fy < 5e-4
        assert abs(est.cx - cam.cx) < 0.5 and abs(est.cy - cam.cy) < 0.5
        assert abs(est.distortion[0] - cam.distortion[0]) < 0.01   # k2 and k3 trade off
        # what matters: the calibrated model maps rays like the true one over the image
        vv, uu = np.mgrid[10:H - 10:25, 10:W - 10:25]
        px = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
        ident = cam.with_pose(np.eye(3), np.zeros(3))
        d = ident.pixel_rays(px)
        assert np.abs(est.project(d * 300.0) - px).max() < 0.3
        assert calib.std_errors["fx"] < 0.2 and calib.outlier_views == ()


def test_axis_recovered(rig):
    tt = rig["table"]
    cam0 = rig["true"][0]
    # true axis in camera 0's frame
    d_true = cam0.rotation @ TRUE_TABLE.axis_direction
    p_true = cam0.rotation @ TRUE_TABLE.axis_point + cam0.translation
    d = tt.turntable.axis_direction
    assert np.degrees(np.arccos(min(1.0, d @ d_true))) < 0.03    # sign recovered too
    off = tt.turntable.axis_point - p_true
    assert np.linalg.norm(off - (off @ d_true) * d_true) < 0.1  # mm, distance between the axes
    assert tt.angle_rms_deg < 0.02 and tt.center_spread < 3 * tt.expected_spread


def test_laser_plane_recovered(rig):
    lp = rig["laser"]
    cam0 = rig["true"][0]
    true_in_cam = TRUE_LASER.transformed(cam0.rotation, cam0.translation)
    n = lp.plane.normal * np.sign(lp.plane.normal @ true_in_cam.normal)
    assert np.degrees(np.arccos(min(1.0, n @ true_in_cam.normal))) < 0.03
    # distance of the fitted points from the true plane (the camera's depth scale error, 0.01 %
    # of ~370 mm, is part of it)
    assert np.abs(true_in_cam.signed_distance(lp.points[lp.inliers])).max() < 0.2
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
            parts.append(triangulate(line, cal.cameras[ci], cal.planes[0], cal.turntable, angle,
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


# ----------------------------------------------------------------- fast tests on projected corners
def projected_views(cam, views, rng, noise=0.03):
    ident = cam.with_pose(np.eye(3), np.zeros(3))
    out, poses = [], []
    for v in views:
        r, t = look_pose(*v)
        p = ident.project(OBJ @ r.T + t)
        out.append(p + rng.normal(0, noise, p.shape))
        poses.append((r, t))
    return out, poses


def test_calibrate_from_corners_without_opencv():
    rng = np.random.default_rng(30)
    cam = true_cameras()[0]
    pix, poses = projected_views(cam, INTRINSIC_VIEWS, rng)
    cal = calibrate_camera(OBJ, pix, (W, H), model="k1k2p1p2")
    assert abs(cal.camera.fx - cam.fx) < 4 * cal.std_errors["fx"] + 0.05
    assert abs(cal.camera.cx - cam.cx) < 4 * cal.std_errors["cx"] + 0.05
    assert 0.02 < cal.rms < 0.05   # ≈ the 0.03 px noise: neither overfitted nor underfitted
    r_err = [np.degrees(np.arccos(np.clip((np.trace(r.T @ rt) - 1) / 2, -1, 1)))
             for r, (rt, _) in zip(cal.rotations, poses)]
    assert max(r_err) < 0.1


def test_calibrate_numpy_matches_opencv():
    pytest.importorskip("cv2")
    rng = np.random.default_rng(31)
    pix, _ = projected_views(true_cameras()[1], INTRINSIC_VIEWS, rng)
    a = calibrate_camera(OBJ, pix, (W, H))
    b = calibrate_camera(OBJ, pix, (W, H), use_opencv=True)
    assert abs(a.rms - b.rms) < 1e-3
    assert abs(a.camera.fx - b.camera.fx) < 0.05 and abs(a.camera.cy - b.camera.cy) < 0.05


def test_refine_corners_numpy_only():
    rng = np.random.default_rng(32)
    cam = true_cameras()[0]
    rw, tw = platform_board_pose(0.2, 45.0)
    img = render_chessboard(cam, rw, tw, PATTERN, SQUARE)
    img = img + rng.normal(0, 0.005, img.shape)
    truth = cam.project(OBJ @ rw.T + tw)
    from triangulation.calibration import refine_corners

    start = truth + rng.uniform(-1.5, 1.5, truth.shape)
    got = refine_corners(img, start)
    assert np.sqrt(np.mean((got - truth) ** 2)) < 0.02
    assert np.abs(got - truth).max() < 0.05


def test_board_pose_recovers_pose_and_covariance():
    rng = np.random.default_rng(33)
    cam = true_cameras()[0]
    rw, tw = platform_board_pose(-0.3, 45.0)
    rc, tc = world_to_cam(cam, rw, tw)
    ident = cam.with_pose(np.eye(3), np.zeros(3))
    errs = []
    for _ in range(20):
        pix = ident.project(OBJ @ rc.T + tc) + rng.normal(0, 0.05, (len(OBJ), 2))
        bp = board_pose(cam, OBJ, pix)
        errs.append(bp.translation - tc)
    errs = np.array(errs)
    # the covariance predicts the scatter of the translation (within a factor 2 on the std)
    ratio = errs.std(axis=0) / np.sqrt(np.diag(bp.covariance)[3:])
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_degenerate_camera_calibrations():
    rng = np.random.default_rng(34)
    cam = true_cameras()[0]
    pix, _ = projected_views(cam, INTRINSIC_VIEWS, rng)
    with pytest.raises(ValueError, match="need at least 3 views"):
        calibrate_camera(OBJ, pix[:2], (W, H))
    parallel = [(20, 10, 0, 250, (dx, dy)) for dx, dy in [(0, 0), (-30, -20), (30, 20), (25, -20)]]
    ppix, _ = projected_views(cam, parallel, rng)
    with pytest.raises(CalibrationError, match="fx is not constrained.*parallel or coplanar"):
        calibrate_camera(OBJ, ppix, (W, H))
    same, _ = projected_views(cam, [(20, 10, 0, 250, (0, 0))] * 4, rng)
    with pytest.raises(CalibrationError, match="all 4 views are coplanar or parallel"):
        calibrate_camera(OBJ, same, (W, H))
    with pytest.raises(ValueError, match="view 1: 54 object points but 50 image points"):
        calibrate_camera(OBJ, [pix[0], pix[1][:50], pix[2]], (W, H))
    with pytest.raises(ValueError, match="at least 4 points"):
        calibrate_camera(OBJ[:3], [p[:3] for p in pix], (W, H))
    noisy = [p + rng.normal(0, 3.0, p.shape) for p in pix]
    with pytest.raises(CalibrationError, match="reprojection RMS .* exceeds max_rms"):
        calibrate_camera(OBJ, noisy, (W, H))


def test_no_chessboard_names_the_view():
    pytest.importorskip("cv2")
    blank = np.full((120, 160), 128, np.uint8)
    with pytest.raises(ValueError, match="view 3: no chessboard of 9x6 inner corners found"):
        find_chessboard(blank, (9, 6), view=3)


def turntable_poses(angles, slip=None):
    poses = []
    for i, a in enumerate(angles):
        r, t = platform_board_pose(a, 45.0)
        if slip is not None and i == slip:
            t = t + np.array([2.0, 0.0, 1.0])      # the board slid on the platform
        poses.append((r, t))
    return poses


def test_turntable_exact_and_gates():
    angles = np.radians([-40.0, -20.0, 0.0, 20.0, 40.0])
    cal = calibrate_turntable(turntable_poses(angles), angles, OBJ)
    np.testing.assert_allclose(cal.turntable.axis_direction, [0, 1, 0], atol=1e-9)
    assert np.hypot(cal.turntable.axis_point[0], cal.turntable.axis_point[2]) < 1e-9
    np.testing.assert_allclose(cal.angles_fitted, angles, atol=1e-9)
    # turning the other way flips the axis, not the angles
    cal2 = calibrate_turntable(turntable_poses(angles), -angles, OBJ)
    np.testing.assert_allclose(cal2.turntable.axis_direction, [0, -1, 0], atol=1e-9)
    with pytest.raises(ValueError, match="at least 3 platform angles"):
        calibrate_turntable(turntable_poses(angles[:2]), angles[:2], OBJ)
    with pytest.raises(ValueError, match="angles must have 5 entries"):
        calibrate_turntable(turntable_poses(angles), angles[:4], OBJ)
    with pytest.raises(ValueError, match="the platform must turn"):
        calibrate_turntable(turntable_poses(angles), np.zeros(5), OBJ)
    with pytest.raises(CalibrationError, match="did not rotate"):
        calibrate_turntable(turntable_poses(np.zeros(5)), angles, OBJ)
    with pytest.raises(CalibrationError, match="differ from the commanded"):
        calibrate_turntable(turntable_poses(angles), 1.5 * angles, OBJ)
    with pytest.raises(CalibrationError, match="board slipped"):
        calibrate_turntable(turntable_poses(angles, slip=2), angles, OBJ)
    # with pose covariances the residual is judged against the pose noise they predict
    covs = [np.diag([1e-8] * 3 + [1e-4] * 3)] * 5
    calibrate_turntable(turntable_poses(angles), angles, OBJ, pose_covariances=covs)
    with pytest.raises(CalibrationError, match="not circles about one axis"):
        calibrate_turntable(turntable_poses(angles, slip=2), angles, OBJ, pose_covariances=covs)


def stripe_lines_for(poses, cam, laser):
    lines = []
    for rw, tw in poses:
        stripe = render_stripe_on_board(cam, rw, tw, laser, thickness=0.6, pattern_size=PATTERN,
                                        square=SQUARE)
        lines.append(find_laser_line(stripe * 200.0))
    return lines


def test_laser_plane_exact_and_degenerate():
    cam = true_cameras()[0]
    poses = [platform_board_pose(a, z, h) for a, z, h in [(0.0, -20.0, 20.0), (0.3, 40.0, 25.0),
                                                           (-0.3, 80.0, 15.0)]]
    lines = stripe_lines_for(poses, cam, TRUE_LASER)
    cal = calibrate_laser_plane(cam, poses, lines)
    n = cal.plane.normal * np.sign(cal.plane.normal[0])
    assert np.degrees(np.arccos(min(1.0, n[0]))) < 0.02
    assert abs(cal.plane.offset) < 0.02 and cal.plane.residual_rms < 0.01
    with pytest.raises(ValueError, match="2 or more board poses"):
        calibrate_laser_plane(cam, poses[:1], lines[:1])
    with pytest.raises(CalibrationError, match="lie on one line"):
        calibrate_laser_plane(cam, [poses[0], poses[0]], [lines[0], lines[0]])
    with pytest.raises(ValueError, match="view 1: only 0 stripe points"):
        calibrate_laser_plane(cam, poses[:2], [lines[0], LaserLine_empty()])
    # the laser moved between the images: the gate catches it
    moved = stripe_lines_for(poses[1:2], cam, LaserPlane((1.0, 0.0, 0.0), 1.5))
    with pytest.raises(CalibrationError, match="view 1: .* outliers of the plane"):
        calibrate_laser_plane(cam, poses, [lines[0], moved[0], lines[2]])
    # tilted a little instead: one of the two gates (outlier views, residual) catches it
    tilted = stripe_lines_for(poses[2:3], cam, LaserPlane((1.0, 0.0, 0.004), 0.0))
    with pytest.raises(CalibrationError, match="laser plane: (view .* outliers|residual .* its expectation)"):
        calibrate_laser_plane(cam, poses, [lines[0], lines[1], tilted[0]])


def LaserLine_empty():
    from triangulation import LaserLine

    return LaserLine.empty()


def test_paper_frame_of_the_true_rig_is_the_identity():
    cams = true_cameras()
    c0 = cams[0]
    rig = RigCalibration(cams, [TRUE_LASER], TRUE_TABLE).transformed(c0.rotation, c0.translation)
    # axis_point: pick the true platform centre back
    paper = rig.in_paper_frame()
    for a, b in zip(paper.cameras, cams):
        np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
        np.testing.assert_allclose(a.translation, b.translation, atol=1e-9)
    np.testing.assert_allclose(paper.planes[0].normal, [1, 0, 0], atol=1e-12)
    assert abs(paper.planes[0].offset) < 1e-9


def test_reads_the_version_1_file(rig, tmp_path):
    """A file saved before a rig could have several lasers (one ``laser_plane``) still loads."""
    cal = rig["rig_cam0_frame"]
    doc = cal.to_dict()
    doc["version"] = 1
    doc["laser_plane"] = doc.pop("laser_planes")[0]
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    back = RigCalibration.load(path)
    assert back.to_dict() == cal.to_dict()
    del doc["laser_plane"]
    with pytest.raises(ValueError, match="missing key 'laser_plane'"):
        RigCalibration.from_dict(doc)


def test_reads_the_calibration_of_an_older_scan_json(rig):
    """``scan.json`` once held the calibration without format, as ``planes`` (one per laser)."""
    cal = rig["rig_cam0_frame"]
    legacy = {"cameras": [c.to_dict() for c in cal.cameras],
              "planes": [{"normal": [float(v) for v in p.normal], "offset": float(p.offset)}
                         for p in cal.planes],
              "turntable": cal.turntable.to_dict()}
    back = RigCalibration.from_dict(json.loads(json.dumps(legacy)))
    assert back.cameras == cal.cameras
    np.testing.assert_array_equal(back.planes[0].normal, cal.planes[0].normal)
    assert back.planes[0].offset == cal.planes[0].offset
    np.testing.assert_array_equal(back.turntable.axis_point, cal.turntable.axis_point)
    with pytest.raises(ValueError, match="missing key 'turntable'"):
        RigCalibration.from_dict({"cameras": [], "planes": []})


def test_rig_calibration_checks_its_parts(rig):
    cal = rig["rig_cam0_frame"]
    with pytest.raises(TypeError, match="planes must be a list of LaserPlane"):
        RigCalibration(cal.cameras, cal.planes[0], cal.turntable)
    with pytest.raises(TypeError, match=r"cameras\[1\] must be a CameraModel"):
        RigCalibration([cal.cameras[0], None], cal.planes, cal.turntable)
