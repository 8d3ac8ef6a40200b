"""Scans in several poses at the front door (bpa.app.poses): resting poses of the virtual object,
registration into one frame, fusion of every camera cloud, hole closing, the truth audit, and
the refusals (no overlap, the same scan twice, a symmetric object, a pose folder missing a
camera), with nothing written half.

The virtual scans are small (60 steps, 320 x 240 images) so that the module runs in well under
a minute; at that resolution the laser lines lie ~5 mm apart, so the registration is coarser
than on a full scan (docs/poses.md has the figures at 400 steps).
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import averaging
import bpa
from bpa.app import poses as P
from hardware import place_object


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """Two poses of the bunny scanned, fused with hole closing, measured against the truth."""
    out = tmp_path_factory.mktemp("bunny-poses")
    return P.demo_poses("bunny", poses=2, steps=60, out=out, width=320, height=240,
                        close_holes_max_edges=200, samples=4000, preview=False,
                        choose="probable")        # the coverage choice: test_fuse_cli.py


def _box():
    return trimesh.creation.box(extents=(60.0, 20.0, 40.0))


def _down(rotation):
    """The object's direction that ``rotation`` turns down."""
    return rotation.T @ np.array([0.0, -1.0, 0.0])


# ---------------------------------------------------------------- resting poses

def test_rest_rotations_start_upright_then_turn_another_face_down():
    rotations = P.rest_rotations(_box(), 3)
    assert np.array_equal(rotations[0], np.eye(3))
    for r in rotations:
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-9) and np.linalg.det(r) == pytest.approx(1.0)
    downs = np.array([_down(r) for r in rotations])
    # a box rests on a face: each pose turns one of its six face normals down, each another one
    assert np.allclose(np.abs(downs).max(axis=1), 1.0, atol=1e-6)
    assert len({tuple(np.round(d).astype(int)) for d in downs}) == 3
    # upright it lies on a 60 x 40 mm face; the most probable other pose is on the opposite
    # one (upside down), then on a 60 x 20 mm face
    assert np.allclose(downs[0], [0, -1, 0]) and np.allclose(downs[1], [0, 1, 0], atol=1e-6)
    assert np.abs(downs[2, 2]) == pytest.approx(1.0, abs=1e-6)


def test_a_pose_lies_flat_on_the_platform_and_its_truth_maps_it_back():
    upright, placed = P.rest_pose_placement(_box(), 0), P.rest_pose_placement(_box(), 2)
    v = np.asarray(placed.mesh.vertices)
    assert v[:, 1].min() == pytest.approx(0.0, abs=1e-9)
    assert np.count_nonzero(np.abs(v[:, 1]) < 1e-9) == 4          # a whole face on the platform
    assert placed.scale == 1.0 and upright.scale == 1.0
    assert np.ptp(v[:, 1]) == pytest.approx(40.0)                    # the 40 mm side now stands up
    t = P.true_transform(placed, upright)
    assert np.abs(v @ t[:3, :3].T + t[:3, 3] - np.asarray(upright.mesh.vertices)).max() < 1e-9
    with pytest.raises(ValueError, match="scaled differently"):
        P.true_transform(P.rest_pose_placement(_box(), 2, scale=2.0), upright)


def test_rest_rotations_refuse_more_poses_than_the_object_has():
    with pytest.raises(ValueError, match="distinct resting poses, fewer than the 7"):
        P.rest_rotations(_box(), 7)
    with pytest.raises(ValueError, match="count must be an integer >= 1"):
        P.rest_rotations(_box(), 0)


@pytest.mark.parametrize("name", ["../up", "", "a/b", ".hidden", 3])
def test_pose_folder_refuses_names_that_are_not_plain_folder_names(name, tmp_path):
    with pytest.raises(ValueError, match="pose name must be a plain folder name"):
        P.pose_folder(tmp_path, name)
    assert P.pose_folder(tmp_path, "side-1") == tmp_path / "poses" / "side-1"


# ---------------------------------------------------------------- fusion of a virtual scan

def test_the_true_transform_takes_each_pose_onto_the_upright_one(demo):
    upright = np.asarray(demo.poses[0].placement.mesh.vertices)
    for pose in demo.poses:
        v = np.asarray(pose.placement.mesh.vertices)
        back = v @ pose.truth[:3, :3].T + pose.truth[:3, 3]
        assert np.abs(back - upright).max() < 1e-9


def test_two_poses_register_close_to_the_truth(demo):
    truth = demo.report["truth"]["poses"]
    assert truth[0]["turned_deg"] == 0.0 and 30.0 < truth[1]["turned_deg"] <= 180.0
    assert demo.model.registration.ok
    # laser lines ~6 mm apart at 60 steps: 0.10 deg and 0.11 mm (0.55 deg and 0.58 mm with the
    # plane of the target point alone and no robust rejection); 0.0026 deg at 400 (docs/poses.md)
    assert truth[1]["rotation_error_deg"] < 0.25
    assert truth[1]["max_displacement_mm"] < 0.25
    reg = demo.report["poses"][1]["registration"]
    assert reg["ok"] and reg["overlap"] > 0.5


def test_every_camera_cloud_of_every_pose_is_a_source_of_the_averaging(demo):
    av = demo.model.averaged
    lengths = [len(c) for p in demo.poses for c in p.clouds]
    assert av.counts.shape[1] == 4 and demo.model.sources == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert av.counts.sum(axis=0).tolist() == lengths     # every input point in exactly one output
    shares = [p["share_of_model"] for p in demo.report["poses"]]
    assert all(0.2 < s < 1.0 for s in shares) and sum(shares) > 1.0   # the poses overlap


def test_paper_radius_over_every_source(demo):
    av = demo.model.averaged
    assert demo.model.radius == pytest.approx(2.5 * 2 * min(av.d_clouds))
    assert demo.model.pivoted.stats.radii == (demo.model.radius,)


def test_two_poses_cover_more_of_the_truth_than_either_alone(demo):
    truth = demo.report["truth"]
    alone = [p["covered_fraction"] for p in truth["poses"]]
    assert truth["before_holes"]["covered_fraction"] > max(alone) + 0.05
    assert truth["covered_fraction"] >= truth["before_holes"]["covered_fraction"]


def test_lone_triangles_are_dropped_and_counted():
    # a square of two faces, and a lone triangle beside it that shares only a vertex
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5]])
    mesh = bpa.Mesh(v, faces, np.tile([0.0, 0, 1], (6, 1)), bpa.ReconstructionStats(),
                    np.array([1.0, 2.0, 3.0]))
    kept, lone = P._without_lone_faces(mesh)
    assert lone == 1 and kept.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert kept.face_radius.tolist() == [1.0, 2.0] and kept.vertices is mesh.vertices
    assert P._without_lone_faces(kept)[0] is kept


def test_hole_closing_keeps_every_face_and_is_watertight(demo):
    model = demo.model
    n = len(model.pivoted.faces)
    lone = demo.report["holes"]["lone_faces_dropped"]
    assert n + lone == sum(model.pivoted.stats.faces_per_radius)   # what Ball-Pivoting made
    assert np.array_equal(model.mesh.faces[:n], model.pivoted.faces)
    assert np.array_equal(model.mesh.vertices[:len(model.pivoted.vertices)], model.pivoted.vertices)
    tm = model.mesh.to_trimesh(drop_unused=True)
    mesh = demo.report["mesh"]
    assert mesh["watertight"] == tm.is_watertight and mesh["winding_consistent"] == tm.is_winding_consistent
    assert mesh["non_manifold_edges"] == 0
    holes = demo.report["holes"]
    assert len(holes["left_edges"]) == holes["left"]
    assert holes["closed"] == len(model.holes.closed) and holes["faces_added"] == len(model.mesh.faces) - n
    if holes["left"] == 0:
        assert mesh["watertight"] and mesh["boundary_edges"] == 0


def test_demo_writes_its_files_and_a_report(demo):
    folder = demo.paths["mesh.ply"].parent
    assert sorted(demo.paths) == ["averaged.ply", "mesh.ply", "report.json"]
    for pose in ("pose0", "pose1"):
        assert (folder / "poses" / pose / "camera1.ply").exists()
        assert (folder / "poses" / pose / "camera2.ply").exists()
    assert not list(folder.glob(".*partial*"))
    loaded = trimesh.load(folder / "mesh.ply", process=False)
    assert len(loaded.faces) == len(demo.model.mesh.faces)


def test_demo_refuses_its_own_folder_without_force(demo):
    folder = demo.paths["mesh.ply"].parent
    with pytest.raises(FileExistsError, match="holds files of an earlier run"):
        P.demo_poses("bunny", poses=2, steps=60, out=folder, width=320, height=240)


# ---------------------------------------------------------------- refusals

def test_the_same_scan_twice_is_refused(demo):
    twice = [demo.poses[0], demo.poses[0]._replace(name="copy")]
    with pytest.raises(ValueError, match=r"poses 0 \('pose0'\) and 1 \('copy'\) hold the same points"):
        P.fuse_poses(twice)


def test_scans_with_no_overlap_are_refused(demo):
    pose = demo.poses[0]
    points, normals = np.concatenate(pose.clouds), np.concatenate(pose.normals)
    y = points[:, 1]
    top, bottom = y > np.quantile(y, 0.6), y < np.quantile(y, 0.35)
    halves = [P.PoseScan("top", [points[top]], [normals[top]]),
              P.PoseScan("bottom", [points[bottom]], [normals[bottom]])]
    with pytest.raises(averaging.RegistrationError,
                       match=r"registration failed, nothing fused: pose 1 \('bottom'\): "
                             r".*low overlap: 1?\d\.\d%"):
        P.fuse_poses(halves)


def test_a_sphere_is_flagged_as_symmetric():
    rng = np.random.default_rng(3)
    scans = []
    for k in range(2):
        n = rng.normal(size=(6000, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        keep = n[:, 1] > -0.5                                      # the platform hides the bottom
        rot = Rotation.from_euler("xyz", [0, 40 * k, 90 * k], degrees=True).as_matrix()
        scans.append(P.PoseScan(f"s{k}", [(40.0 * n[keep]) @ rot.T], [n[keep] @ rot.T]))
    with pytest.raises(averaging.RegistrationError, match=r"pose 1 \('s1'\): ambiguous"):
        P.fuse_poses(scans)


def test_a_pose_folder_missing_a_camera_is_refused(demo, tmp_path):
    source = demo.poses[1].folder
    broken = tmp_path / "scan" / "poses" / "b"
    shutil.copytree(source, broken)
    (broken / "camera2.ply").unlink()
    shutil.copytree(demo.poses[0].folder, tmp_path / "scan" / "poses" / "a")
    with pytest.raises(ValueError, match=r"is not a finished scan: .*camera2\.ply missing"):
        P.read_pose_scans([tmp_path / "scan"])


def test_an_unfinished_pose_scan_is_refused(demo, tmp_path):
    folder = tmp_path / "half"
    shutil.copytree(demo.poses[0].folder, folder)
    text = (folder / "scan.json").read_text().replace('"finished": true', '"finished": false')
    (folder / "scan.json").write_text(text)
    with pytest.raises(ValueError, match="is not finished"):
        P.read_pose_scans([folder, demo.poses[1].folder])


def test_find_pose_folders(demo, tmp_path):
    root = demo.paths["mesh.ply"].parent
    assert [name for name, _ in P.find_pose_folders([root])] == ["pose0", "pose1"]
    with pytest.raises(ValueError, match="is given twice"):
        P.find_pose_folders([root, root / "poses" / "pose1"])
    with pytest.raises(ValueError, match="holds no camera clouds"):
        P.find_pose_folders([tmp_path])
    with pytest.raises(FileNotFoundError, match="does not exist"):
        P.find_pose_folders([tmp_path / "nope"])
    with pytest.raises(ValueError, match="at least two poses, found 1"):
        P.read_pose_scans([root / "poses" / "pose0"])


@pytest.mark.parametrize("kwargs, error, message", [
    (dict(c=0), ValueError, "c must be a positive number"),
    (dict(close_holes_max_edges=2), ValueError, "close_holes_max_edges must be an integer >= 3"),
    (dict(max_distance=-1.0), ValueError, "max_distance must be a positive number"),
])
def test_fuse_poses_checks_its_options(demo, kwargs, error, message):
    with pytest.raises(error, match=message):
        P.fuse_poses(demo.poses, **kwargs)


def test_fuse_poses_checks_its_poses(demo):
    with pytest.raises(ValueError, match="at least two poses, got 1"):
        P.fuse_poses(demo.poses[:1])
    with pytest.raises(TypeError, match=r"poses\[1\] must be a PoseScan, got ndarray"):
        P.fuse_poses([demo.poses[0], np.zeros((5, 3))])
    with pytest.raises(TypeError, match="poses must be a sequence of PoseScan"):
        P.fuse_poses("scan")


def test_writing_is_all_or_nothing(demo, tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(OSError, match="File exists|Not a directory"):
        P.write_model(demo.model, tmp_path / "mesh.ply", report_path=tmp_path / "file" / "report.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    paths = P.write_model(demo.model, tmp_path / "mesh.ply", report_path=tmp_path / "r.json")
    assert sorted(paths) == ["mesh.ply", "r.json"]
    with pytest.raises(FileExistsError, match="pass --force"):
        P.write_model(demo.model, tmp_path / "mesh.ply")


def test_the_fused_mesh_keeps_the_scans_colours(demo):
    model = demo.model
    assert all(p.colors is not None for p in demo.poses)        # the virtual rig records colour
    assert model.averaged.colors is not None and model.averaged.colors.dtype == np.uint8
    assert demo.report["color"]["points_with_color"] > 0.9
    assert model.pivoted.colors is not None
    assert model.mesh.colors.shape == model.mesh.vertices.shape   # new hole vertices included
    n = len(model.pivoted.vertices)
    assert np.array_equal(model.mesh.colors[:n], model.pivoted.colors)
    # the patches take colours from the loops around them, not one grey for all
    new = model.mesh.colors[n:]
    assert len(new) and ((new >= 0) & (new <= 1)).all() and not np.allclose(new, 128 / 255)


def test_colour_does_not_change_the_geometry(demo):
    plain = [p._replace(colors=None, color_valid=None) for p in demo.poses]
    model = P.fuse_poses(plain)
    assert model.averaged.colors is None and model.mesh.colors is None
    assert np.array_equal(model.mesh.faces, demo.model.pivoted.faces)
    assert np.array_equal(model.averaged.points, demo.model.averaged.points)


# ---------------------------------------------------------------- predicted coverage of a pose

def _box_samples(n=600):
    """Samples of the box's surface and their normals, in its input coordinates."""
    box = _box()
    points, face = trimesh.sample.sample_surface(box, n, seed=0)
    return np.asarray(points), np.asarray(box.face_normals[face])


def test_the_rig_never_sees_the_face_an_object_stands_on():
    points, normals = _box_samples()
    placement = place_object(_box())
    seen = P.predicted_seen(placement, points, normals)
    placed_y = points[:, 1] * placement.scale + placement.offset[1]
    bottom, top = normals[:, 1] < -0.99, normals[:, 1] > 0.99
    sides = ~bottom & ~top
    assert not seen[bottom].any()                       # on the platform
    assert seen[top].mean() > 0.9 and seen[sides & (placed_y > 1.0)].mean() > 0.9
    assert np.array_equal(seen, P.predicted_seen(placement, points.copy(), normals.copy()))


def test_a_point_hidden_behind_the_object_is_not_seen():
    # a point inside the box, facing up: every ray to it crosses the box's top face
    placement = place_object(_box())
    inside = np.array([[0.0, 0.0, 0.0]])
    assert not P.predicted_seen(placement, inside, np.array([[0.0, 1.0, 0.0]]))[0]


def test_predicted_seen_takes_normals_of_any_length():
    points, normals = _box_samples(200)
    placement = place_object(_box())
    assert np.array_equal(P.predicted_seen(placement, points, 3.0 * normals),
                          P.predicted_seen(placement, points, normals))


@pytest.mark.parametrize("change, error, match", [
    (dict(placement="box"), TypeError, "placement must be a hardware.Placement"),
    (dict(geometry=1.0), TypeError, "geometry must be a hardware.virtual.RigGeometry"),
    (dict(points=np.zeros((4, 2))), ValueError, r"points must be an \(n, 3\) array, got shape \(4, 2\)"),
    (dict(points=[[0.0, np.nan, 0.0]] * 4), ValueError, r"points must be finite \(row 0"),
    (dict(normals=np.ones((3, 3))), ValueError, r"normals must have one row per point \(4\), got 3"),
    (dict(normals=np.zeros((4, 3))), ValueError, "normals\\[0\\] has length 0"),
    (dict(points="abc"), ValueError, "points must be an"),
])
def test_predicted_seen_refuses_bad_input(change, error, match):
    args = dict(placement=place_object(_box()), points=np.zeros((4, 3)), normals=np.ones((4, 3)))
    args.update(change)
    geometry = args.pop("geometry", None)
    with pytest.raises(error, match=match):
        P.predicted_seen(args["placement"], args["points"], args["normals"], geometry=geometry)


def test_the_coverage_choice_adds_the_face_the_upright_pose_stood_on():
    points, normals = _box_samples()
    rotations = P.rest_rotations(_box(), 2, choose="coverage")
    assert np.array_equal(rotations[0], np.eye(3))
    upright = P.predicted_seen(place_object(_box()), points, normals)
    other = P.predicted_seen(place_object(_box(), rotation=rotations[1]), points, normals)
    bottom = normals[:, 1] < -0.99
    assert not upright[bottom].any() and other[bottom].mean() > 0.9
    assert (upright | other).mean() > 0.97


def test_rest_rotations_refuse_an_unknown_choice():
    with pytest.raises(ValueError, match="choose must be 'coverage' or 'probable'"):
        P.rest_rotations(_box(), 2, choose="best")
