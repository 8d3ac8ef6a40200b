"""Virtual rig: objects, and the renderer checked against naive references (brute-force laser
occlusion, trimesh ray casting for camera visibility), noise, saturation, determinism."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from hardware.objects import FIT_SIZE_MM, pencil_holder, place_object, sphere
from hardware.virtual import RenderSettings, RigGeometry, VirtualScene, virtual_rig

SMALL = RigGeometry(width=320, height=240)


@pytest.fixture(scope="module")
def holder():
    return pencil_holder()


@pytest.fixture(scope="module")
def holder_scene(holder):
    return VirtualScene(holder, RigGeometry(width=480, height=360))


# ------------------------------------------------------------------------------ objects
def test_pencil_holder_shape(holder):
    assert holder.is_watertight and holder.is_winding_consistent and holder.volume > 0
    lo, hi = holder.bounds
    assert lo[1] == pytest.approx(0.0) and hi[1] == pytest.approx(100.0)
    assert 78.0 <= hi[0] - lo[0] <= 82.0 and 78.0 <= hi[2] - lo[2] <= 82.0
    assert np.allclose((lo[[0, 2]] + hi[[0, 2]]) / 2, 0.0, atol=0.5)
    # A cup, not a solid: the volume is the wall and bottom, far below the full cylinder's.
    assert holder.volume < 0.3 * math.pi * 40.0 ** 2 * 100.0


def test_pencil_holder_bad_arguments():
    with pytest.raises(ValueError, match="wall < radius"):
        pencil_holder(wall=50.0)
    with pytest.raises(ValueError, match="segments"):
        pencil_holder(segments=4)


def test_mesh_file_with_a_scale_is_placed(mesh_dir):
    mesh = place_object(mesh_dir / "spot.obj", scale=50.0).mesh
    lo, hi = mesh.bounds
    assert lo[1] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose((lo[[0, 2]] + hi[[0, 2]]) / 2, 0.0, atol=1e-9)


def test_mesh_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        place_object(tmp_path / "nope.obj")
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    with pytest.raises(ValueError, match="holds no triangles|cannot be read"):
        place_object(empty)
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00\x01garbage" * 3)
    with pytest.raises(ValueError, match="cannot be read|holds no triangles"):
        place_object(junk)
    with pytest.raises(ValueError, match="is a directory"):
        place_object(tmp_path)


# ---------------------------------------------------------------- placement rule

def test_default_is_the_pencil_holder_in_place():
    pl = place_object()
    assert pl.scale == 1.0 and np.all(pl.offset == 0)
    lo, hi = pl.mesh.bounds
    assert abs(lo[1]) < 1e-9 and abs(hi[1] - 100.0) < 1e-9
    assert pl.size == pytest.approx(100.0)


def test_standing_mesh_in_mm_is_scanned_where_it_is():
    box = trimesh.creation.box(extents=(40.0, 60.0, 30.0))
    box.apply_translation((0.0, 30.0, 0.0))  # stands on y = 0, centred on the axis
    pl = place_object(box)
    assert pl.scale == 1.0
    np.testing.assert_array_equal(pl.mesh.vertices, box.vertices)
    assert "where it is" in pl.rule


def test_off_centre_mesh_in_mm_is_moved_not_scaled():
    box = trimesh.creation.box(extents=(40.0, 60.0, 30.0))
    box.apply_translation((5.0, 12.0, -3.0))
    pl = place_object(box)
    assert pl.scale == 1.0
    lo, hi = pl.mesh.bounds
    assert lo[1] == pytest.approx(0.0, abs=1e-12)
    assert (lo[0] + hi[0]) / 2 == pytest.approx(0.0, abs=1e-12)
    assert (lo[2] + hi[2]) / 2 == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(pl.offset, [-5.0, -(12.0 - 30.0), 3.0])
    np.testing.assert_allclose(pl.mesh.extents, [40.0, 60.0, 30.0])


def test_sample_in_metres_is_scaled_to_fit_and_placed():
    pl = place_object("bunny")  # metres, 0.156 m largest extent
    assert pl.size == pytest.approx(FIT_SIZE_MM)
    assert pl.scale == pytest.approx(FIT_SIZE_MM / 0.155699, rel=1e-4)
    assert pl.mesh.bounds[0][1] == pytest.approx(0.0, abs=1e-9)
    assert pl.source == "bunny (bundled sample)"


def test_explicit_scale_wins_over_the_unit_rule():
    pl = place_object("bunny", scale=1000.0)
    assert pl.scale == 1000.0
    assert pl.size == pytest.approx(155.699, rel=1e-4)


def test_placement_never_modifies_the_callers_mesh():
    box = trimesh.creation.box(extents=(40.0, 60.0, 30.0))
    before = box.vertices.copy()
    place_object(box, scale=2.0)
    np.testing.assert_array_equal(box.vertices, before)


@pytest.mark.parametrize("bad, match", [
    (dict(mesh=12), "mesh must be"),
    (dict(mesh=None, scale=0.0), "scale must be a positive"),
    (dict(mesh=None, scale=float("nan")), "scale must be a positive"),
])
def test_place_object_rejects_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        place_object(**bad)


def test_rig_geometry_validation():
    with pytest.raises(ValueError, match="camera_angle_deg"):
        RigGeometry(camera_angle_deg=95.0)
    with pytest.raises(ValueError, match="stripe_sigma_px"):
        RenderSettings(stripe_sigma_px=0.1)


def test_cameras_either_side_of_the_laser_plane():
    cams = RigGeometry().cameras()
    c0, c1 = cams[0].center, cams[1].center
    assert c0[0] > 0 > c1[0] and c0[2] > 0 and c1[2] > 0
    assert np.allclose(c0 * [-1, 1, 1], c1)


# ------------------------------------------------------------------------------ renderer
def test_images_and_stripe(holder_scene):
    off = holder_scene.render(0, 0.3, False)
    on = holder_scene.render(0, 0.3, True)
    assert off.dtype == np.uint8 and off.shape == (360, 480) and on.shape == off.shape
    diff = on.astype(int) - off.astype(int)
    assert diff.max() > 100                      # a bright stripe
    assert np.abs(diff).mean() < 3.0             # ... and nothing else changes but noise
    from triangulation import find_laser_line

    line = find_laser_line(on, background=off)
    assert len(line) > 100


def _brute_force_lit(a2, b2, s2, own, tol_rel):
    lit = np.ones(len(s2), dtype=bool)
    e = b2 - a2
    for i, (p, j) in enumerate(zip(s2, own)):
        r = np.hypot(*p)
        u = p / r
        den = u[0] * e[:, 1] - u[1] * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a2[:, 0] * e[:, 1] - a2[:, 1] * e[:, 0]) / den
            w = (a2[:, 0] * u[1] - a2[:, 1] * u[0]) / den
        hit = (den != 0) & (t > tol_rel * r) & (t < r - tol_rel * r) & (w >= 0) & (w <= 1)
        hit[j] = False
        lit[i] = not hit.any()
    return lit


def test_laser_occlusion_matches_brute_force(holder):
    from hardware import _config as cfg
    from hardware._render_kernels import _laser_lit, _slice_plane

    rng = np.random.default_rng(1)
    verts = np.ascontiguousarray(holder.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(holder.faces, dtype=np.int32)
    m = len(faces)
    a, b, sf = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, np.int32)
    k = _slice_plane(verts, faces, np.array([1.0, 0.0, 0.0]), 0.0, a, b, sf)
    a, b = a[:k], b[:k]
    assert k > 50 and np.abs(a[:, 0]).max() < 1e-9
    src = np.array([0.0, 170.0, 320.0])
    e1 = np.array([0.0, 45.0 - 170.0, -320.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross([1.0, 0.0, 0.0], e1)
    basis = np.stack([e1, e2], axis=1)
    a2 = np.ascontiguousarray((a - src) @ basis)
    b2 = np.ascontiguousarray((b - src) @ basis)
    own = rng.integers(0, k, 600).astype(np.int32)
    w = rng.random(600)[:, None]
    s2 = np.ascontiguousarray(a2[own] + w * (b2[own] - a2[own]))
    lit = np.zeros(600, dtype=bool)
    _laser_lit(a2, b2, s2, own, cfg.LASER_BINS, cfg.LASER_TOL_REL, math.pi, lit)
    ref = _brute_force_lit(a2, b2, s2, own, cfg.LASER_TOL_REL)
    assert 10 < ref.sum() < 590      # the cup shadows part of its own section (the inside, the bottom)
    assert np.array_equal(lit, ref)


def test_camera_visibility_matches_ray_casting(holder_scene, holder):
    import trimesh

    sc = holder_scene
    angle = 0.7
    _, visible_pts = sc.stripe_image(1, angle)
    state = sc._state
    lit = state["samples"]
    world = trimesh.Trimesh(state["verts"], holder.faces, process=False)
    cam = sc.cameras[1]
    rng = np.random.default_rng(0)
    pick = rng.choice(len(lit), size=min(800, len(lit)), replace=False)
    pts = lit[pick]
    d = pts - cam.center
    dist = np.linalg.norm(d, axis=1)
    locs, ray_idx, _ = world.ray.intersects_location(np.repeat(cam.center[None], len(pts), 0),
                                                     d / dist[:, None], multiple_hits=False)
    first = np.full(len(pts), np.inf)
    first[ray_idx] = np.linalg.norm(locs - cam.center, axis=1)
    ref = first >= dist - 0.05
    got = np.isin(pts.view([("", pts.dtype)] * 3), visible_pts.view([("", pts.dtype)] * 3)).ravel()
    assert 0.05 < ref.mean() < 0.95        # some of the lit curve is hidden from this camera
    assert np.mean(got == ref) > 0.98     # disagreements only within a pixel of silhouettes


def test_noise_statistics_and_determinism():
    scene = VirtualScene(sphere(), SMALL, RenderSettings(read_noise=2.0, shot_gain=0.0, seed=3))
    a = scene.render(0, 0.0, False)
    assert np.array_equal(a, scene.render(0, 0.0, False))          # same state, same frame
    corner = a[:20, :20].astype(float)                               # background only
    assert corner.std() == pytest.approx(2.0, rel=0.25)
    assert corner.mean() == pytest.approx(5.0, abs=0.5)
    other = VirtualScene(sphere(), SMALL, RenderSettings(read_noise=2.0, shot_gain=0.0, seed=4))
    assert not np.array_equal(a, other.render(0, 0.0, False))
    b = scene.render(0, 0.0, True)
    assert not np.array_equal(a[:20, :20], b[:20, :20])             # on/off have their own noise


def test_saturation_clips_at_255():
    scene = VirtualScene(sphere(), SMALL, RenderSettings(laser_peak=3000.0))
    on = scene.render(0, 0.0, True)
    assert on.max() == 255 and (on == 255).sum() > 50


def test_render_does_not_change_the_mesh():
    mesh = sphere(subdivisions=3)
    before = mesh.vertices.copy()
    rig = virtual_rig(mesh, width=160, height=120)
    rig.turntable.move_to(40.0)
    rig.lasers[0].on()
    rig.cameras[0].capture()
    assert np.array_equal(mesh.vertices, before)


def test_virtual_rig_devices():
    from hardware.protocols import Camera, Laser, Turntable

    rig = virtual_rig(width=160, height=120, seed=5)
    assert all(isinstance(c, Camera) for c in rig.cameras) and len(rig.cameras) == 2
    assert isinstance(rig.lasers[0], Laser) and isinstance(rig.turntable, Turntable)
    with pytest.raises(ValueError, match="camera index"):
        rig.scene.render(2, 0.0, False)
    with pytest.raises(ValueError, match="angle_deg must be finite"):
        rig.turntable.move_to(float("inf"))
    assert rig.scene.settings.seed == 5
    assert replace(rig.scene.geometry, width=1280).width == 1280


def test_backface_culling_changes_nothing_on_a_closed_mesh(holder):
    depth = []
    for closed in (True, False):
        sc = VirtualScene(holder, RigGeometry(width=320, height=240))
        sc.closed = closed
        sc.render(0, 0.4, False)
        depth.append(sc._cam_cache[0]["zbuf"].copy())
    covered = depth[1] > 0
    assert covered.sum() > 5000
    assert np.allclose(depth[0][covered], depth[1][covered], rtol=1e-6)


def test_section_of_a_sphere_is_its_circle():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from hardware._render_kernels import _slice_plane

    mesh = sphere(40.0, center=(0.0, 45.0, 0.0), subdivisions=4)
    verts = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    m = len(faces)

    @settings(max_examples=25, deadline=None)
    @given(st.floats(-35.0, 35.0), st.floats(0.0, 2 * np.pi))
    def check(offset, tilt):
        normal = np.array([np.cos(tilt), 0.0, np.sin(tilt)])
        a, b, f = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, np.int32)
        k = _slice_plane(verts, faces, normal, offset, a, b, f)
        assert k >= 3
        assert np.abs(a[:k] @ normal - offset).max() < 1e-9
        assert np.abs(b[:k] @ normal - offset).max() < 1e-9
        perimeter = np.linalg.norm(a[:k] - b[:k], axis=1).sum()
        r = np.sqrt(40.0 ** 2 - offset ** 2)
        # an inscribed polygon: a little shorter than the circle, never longer
        assert 2 * np.pi * r * 0.985 < perimeter <= 2 * np.pi * r * (1 + 1e-9)

    check()


# -- poses: place_object(rotation=) and rest_poses ------------------------------------------------

def test_rotation_is_applied_before_the_placement_rule_and_recorded():
    from hardware.objects import rest_poses
    turn = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])   # 90° about x
    placed = place_object(rotation=turn)
    holder = pencil_holder()
    expected = holder.vertices @ turn.T
    lo, hi = expected.min(0), expected.max(0)
    expected = expected - np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    assert np.allclose(placed.mesh.vertices, expected, atol=1e-12)
    assert float(placed.mesh.bounds[0, 1]) == pytest.approx(0.0, abs=1e-12)
    assert np.array_equal(placed.rotation, turn) and placed.as_dict()["rotation"][1] == [0.0, 0.0, -1.0]
    assert np.array_equal(place_object().rotation, np.eye(3))
    # a 4 x 4 transform: its translation is ignored
    rigid = np.eye(4)
    rigid[:3, :3] = turn
    rigid[:3, 3] = (5.0, -7.0, 3.0)
    assert np.allclose(place_object(rotation=rigid).mesh.vertices, placed.mesh.vertices, atol=1e-12)
    # every pose of an object is scaled alike (the unit rule judges the unrotated input)
    scales = {round(place_object("bunny", rotation=r).scale, 9) for r in rest_poses("bunny", 3)}
    assert len(scales) == 1 and scales == {round(place_object("bunny").scale, 9)}


def test_rest_poses_are_proper_rotations_that_rest_the_object():
    from hardware.objects import rest_poses
    poses = rest_poses(None, 3)
    assert len(poses) == 3
    for r in poses:
        assert r.shape == (3, 3) and np.allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    # the most probable pose of the cup stands it on its bottom: y stays up
    assert abs(poses[0][1, 1]) == pytest.approx(1.0, abs=1e-9) and poses[0][1, 1] > 0
    # a resting pose lies on a face of the convex hull: three or more hull vertices touch y = 0
    hull = trimesh.convex.convex_hull(place_object(rotation=poses[1]).mesh)
    assert int(np.sum(hull.vertices[:, 1] < 1e-6)) >= 3
    assert float(place_object(rotation=poses[1]).mesh.extents[1]) < 90.0   # lying on its side


@pytest.mark.parametrize("bad, match", [
    (np.diag([1.0, 1.0, -1.0]), "proper rotation"),
    (2 * np.eye(3), "proper rotation"),
    (np.eye(2), r"\(3, 3\) or \(4, 4\)"),
    (np.full((3, 3), np.nan), "non-finite"),
    (np.ones((4, 4)), "last row 0 0 0 1"),
    ("x", "rotation must be"),
])
def test_place_object_rejects_bad_rotations(bad, match):
    with pytest.raises(ValueError, match=match):
        place_object(rotation=bad)


def test_rest_poses_rejects_bad_n():
    from hardware.objects import rest_poses
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        rest_poses(None, 0)
