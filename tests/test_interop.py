"""The objects users hold: Open3D and trimesh clouds and meshes, pandas DataFrames and
bpa.io.PointData go into every function that takes points through one converter,
bpa.as_cloud, and come out of a Mesh as Open3D and trimesh meshes with normals and colours.

Each conversion is checked against what the real library holds (importorskip), and each
function against the same call on the plain array."""
from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

import averaging
import bpa
import bpa.io
from bpa._mesh import Mesh
from bpa.spacing import nearest_neighbour_distances


def sphere_cloud(n=1500, seed=0):
    """(n, 3) points on the unit sphere and their outward normals, colours in [0, 1]."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p, p.copy(), rng.random((n, 3))


@pytest.fixture(scope="module")
def cloud():
    return sphere_cloud()


# ---------------------------------------------------------------- arrays stay as they were

def test_array_is_passed_through_without_a_copy(cloud):
    p, _, _ = cloud
    got = bpa.as_cloud(p)
    assert got.points is p
    assert got.normals is None and got.colors is None


def test_list_and_integer_arrays_become_float64():
    got = bpa.as_cloud([[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert got.points.dtype == np.float64 and got.points.flags.c_contiguous
    np.testing.assert_array_equal(got.points, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


@pytest.mark.parametrize("bad, error, match", [
    (None, TypeError, "points must be an \\(n, 3\\) array of numbers, got NoneType"),
    ("cloud.ply", TypeError, "got str"),
    (np.zeros((4, 2)), ValueError, "shape \\(n, 3\\), got \\(4, 2\\)"),
    (np.array([["a", "b", "c"]]), TypeError, "must hold real numbers"),
    (np.zeros((3, 3), dtype=complex), TypeError, "must hold real numbers"),
])
def test_bad_arrays_are_refused_by_name(bad, error, match):
    with pytest.raises(error, match=match):
        bpa.as_cloud(bad)


# ---------------------------------------------------------------- Open3D

def test_open3d_point_cloud_points_normals_colours(cloud):
    o3d = pytest.importorskip("open3d")
    p, n, c = cloud
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.normals = o3d.utility.Vector3dVector(n)
    pc.colors = o3d.utility.Vector3dVector(c)
    got = bpa.as_cloud(pc)
    np.testing.assert_array_equal(got.points, np.asarray(pc.points))
    np.testing.assert_array_equal(got.normals, np.asarray(pc.normals))
    np.testing.assert_array_equal(got.colors, np.asarray(pc.colors))


def test_open3d_point_cloud_without_normals_or_colours(cloud):
    o3d = pytest.importorskip("open3d")
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud[0]))
    got = bpa.as_cloud(pc)
    np.testing.assert_array_equal(got.points, cloud[0])
    assert got.normals is None and got.colors is None


def test_open3d_triangle_mesh_vertices_normals_colours():
    o3d = pytest.importorskip("open3d")
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=2.0, resolution=8)
    mesh.compute_vertex_normals()
    colours = np.random.default_rng(1).random((len(mesh.vertices), 3))
    mesh.vertex_colors = o3d.utility.Vector3dVector(colours)
    got = bpa.as_cloud(mesh)
    np.testing.assert_array_equal(got.points, np.asarray(mesh.vertices))
    np.testing.assert_array_equal(got.normals, np.asarray(mesh.vertex_normals))
    np.testing.assert_array_equal(got.colors, colours)


def test_open3d_tensor_point_cloud(cloud):
    o3d = pytest.importorskip("open3d")
    p, n, _ = cloud
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(p))
    pc.point.normals = o3d.core.Tensor(n)
    got = bpa.as_cloud(pc)
    np.testing.assert_array_equal(got.points, p)
    np.testing.assert_array_equal(got.normals, n)
    assert got.colors is None


def test_open3d_zero_normals_are_dropped():
    """Open3D leaves (0, 0, 0) normals on vertices no face uses: not normals to mesh with."""
    o3d = pytest.importorskip("open3d")
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]], dtype=float)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v),
                                     o3d.utility.Vector3iVector(np.array([[0, 1, 2]])))
    mesh.compute_vertex_normals()
    assert np.asarray(mesh.vertex_normals)[3].tolist() == [0.0, 0.0, 0.0]
    assert bpa.as_cloud(mesh).normals is None


def test_open3d_geometry_that_is_no_cloud_is_refused():
    o3d = pytest.importorskip("open3d")
    with pytest.raises(TypeError, match="got an Open3D LineSet"):
        bpa.as_cloud(o3d.geometry.LineSet())


# ---------------------------------------------------------------- trimesh

def test_trimesh_point_cloud_points_and_8bit_colours(cloud):
    trimesh = pytest.importorskip("trimesh")
    p = cloud[0]
    rgba = np.random.default_rng(2).integers(0, 256, size=(len(p), 4), dtype=np.uint8)
    pc = trimesh.PointCloud(p, colors=rgba)
    got = bpa.as_cloud(pc)
    np.testing.assert_array_equal(got.points, pc.vertices)
    np.testing.assert_array_equal(got.colors, rgba[:, :3] / 255.0)
    assert got.normals is None


def test_trimesh_point_cloud_without_colours(cloud):
    trimesh = pytest.importorskip("trimesh")
    got = bpa.as_cloud(trimesh.PointCloud(cloud[0]))
    assert got.colors is None and got.normals is None


def test_trimesh_mesh_vertex_normals_and_colours():
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    rgba = np.random.default_rng(3).integers(0, 256, size=(len(mesh.vertices), 4), dtype=np.uint8)
    mesh.visual.vertex_colors = rgba
    got = bpa.as_cloud(mesh)
    np.testing.assert_array_equal(got.points, mesh.vertices)
    np.testing.assert_array_equal(got.normals, mesh.vertex_normals)
    np.testing.assert_array_equal(got.colors, rgba[:, :3] / 255.0)


def test_trimesh_mesh_without_vertex_colours():
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.box()
    mesh.visual.face_colors = [255, 0, 0, 255]  # face colours are no vertex colours
    assert bpa.as_cloud(mesh).colors is None


# ---------------------------------------------------------------- pandas

def test_dataframe_columns_by_name_in_any_order_and_case(cloud):
    pd = pytest.importorskip("pandas")
    p, n, _ = cloud
    rgb = np.random.default_rng(4).integers(0, 256, size=(len(p), 3)).astype(np.uint8)
    frame = pd.DataFrame({"intensity": np.arange(len(p)), "Z": p[:, 2], "nx": n[:, 0],
                          "X": p[:, 0], "ny": n[:, 1], "Y": p[:, 1], "nz": n[:, 2],
                          "red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2]})
    got = bpa.as_cloud(frame)
    np.testing.assert_array_equal(got.points, p)
    np.testing.assert_array_equal(got.normals, n)
    np.testing.assert_array_equal(got.colors, rgb / 255.0)


def test_dataframe_short_colour_names_as_floats(cloud):
    pd = pytest.importorskip("pandas")
    p, _, c = cloud
    frame = pd.DataFrame({"x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                          "r": c[:, 0], "g": c[:, 1], "b": c[:, 2]})
    got = bpa.as_cloud(frame)
    np.testing.assert_array_equal(got.colors, c)
    assert got.normals is None


@pytest.mark.parametrize("columns, error, match", [
    ({"a": [0.0], "b": [1.0], "c": [2.0]}, ValueError, "needs columns x y z.*got \\['a', 'b', 'c'\\]"),
    ({"x": [0.0], "y": [1.0]}, ValueError, "some of the columns x y z but not z"),
    ({"x": [0.0], "y": [1.0], "z": [2.0], "nx": [1.0]}, ValueError, "but not ny nz"),
    ({"x": ["0"], "y": ["1"], "z": ["2"]}, TypeError, "must hold real numbers"),
    ({"x": [0.0], "y": [1.0], "z": [2.0], "red": [300], "green": [0], "blue": [0]},
     ValueError, "integer colours must lie in 0..255"),
    ({"x": [0.0], "y": [1.0], "z": [2.0], "r": [1.5], "g": [0.0], "b": [0.0]},
     ValueError, "colours must lie in \\[0, 1\\]"),
])
def test_bad_dataframes_are_refused_by_name(columns, error, match):
    pd = pytest.importorskip("pandas")
    with pytest.raises(error, match=match):
        bpa.as_cloud(pd.DataFrame(columns), name="scan")


# ---------------------------------------------------------------- bpa.io.PointData

def test_point_data_from_a_file_goes_straight_in(cloud, tmp_path):
    p, n, _ = cloud
    path = bpa.io.write_points(tmp_path / "cloud.ply", p, normals=n)
    got = bpa.as_cloud(bpa.io.read_points(path))
    np.testing.assert_array_equal(got.points, p)
    np.testing.assert_array_equal(got.normals, n)


def test_a_cloud_that_as_cloud_made_goes_straight_back_in(cloud):
    # bpa.Cloud is a named tuple: it used to be read as an array_like and refused
    p, n, c = cloud
    made = bpa.as_cloud(SimpleNamespace(points=p, normals=n, colors=c))
    again = bpa.as_cloud(made)
    for a, b in zip(again, made):
        np.testing.assert_array_equal(a, b)
    mesh = bpa.reconstruct(made, radii=[0.12])
    np.testing.assert_array_equal(mesh.faces, bpa.reconstruct(p, normals=n, radii=[0.12]).faces)
    assert mesh.colors is not None


def test_duck_typed_cloud_with_mismatched_normals_is_refused():
    class Holder:
        points = np.zeros((4, 3))
        normals = np.ones((3, 3))
    with pytest.raises(ValueError, match="points: its normals must have shape \\(4, 3\\), got \\(3, 3\\)"):
        bpa.as_cloud(Holder())


# ---------------------------------------------------------------- every function that takes points

def _foreign_clouds(p):
    """The same points as each library's object (those installed)."""
    out = {}
    try:
        import open3d as o3d
        out["open3d"] = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    except ImportError:
        pass
    try:
        import trimesh
        out["trimesh"] = trimesh.PointCloud(p)
    except ImportError:
        pass
    try:
        import pandas as pd
        out["pandas"] = pd.DataFrame(p, columns=["x", "y", "z"])
    except ImportError:
        pass
    return out


@pytest.fixture(scope="module")
def foreign(cloud):
    clouds = _foreign_clouds(cloud[0])
    if not clouds:
        pytest.skip("none of open3d, trimesh, pandas is installed")
    return clouds


def test_reconstruct_gives_the_same_faces_from_every_object(cloud, foreign):
    p, n, _ = cloud
    want = bpa.reconstruct(p, normals=n, workers=1)
    for lib, obj in foreign.items():
        got = bpa.reconstruct(obj, normals=n, workers=1)
        np.testing.assert_array_equal(got.faces, want.faces, err_msg=lib)
        np.testing.assert_array_equal(got.vertices, p, err_msg=lib)


def test_spacing_and_normals_take_every_object(cloud, foreign):
    p = cloud[0]
    d = bpa.mean_spacing(p)
    nn = nearest_neighbour_distances(p)
    normals = bpa.estimate_normals(p)
    for lib, obj in foreign.items():
        assert bpa.mean_spacing(obj) == d, lib
        np.testing.assert_array_equal(nearest_neighbour_distances(obj), nn, err_msg=lib)
        np.testing.assert_array_equal(bpa.estimate_normals(obj), normals, err_msg=lib)
        assert averaging.average_minimum_distance(obj) == d, lib
        np.testing.assert_array_equal(averaging.nearest_neighbour_distances(obj), nn, err_msg=lib)


def test_average_clouds_takes_objects(cloud, foreign):
    p = cloud[0]
    q = p + np.random.default_rng(5).normal(scale=1e-3, size=p.shape)
    want = averaging.average_clouds([p, q])
    q_objects = _foreign_clouds(q)
    for lib, obj in foreign.items():
        got = averaging.average_clouds([obj, q_objects[lib]])
        np.testing.assert_array_equal(got.points, want.points, err_msg=lib)
        assert got.normals is None


def test_average_clouds_uses_normals_every_cloud_carries(cloud):
    o3d = pytest.importorskip("open3d")
    pd = pytest.importorskip("pandas")
    p, n, _ = cloud
    q = p + np.random.default_rng(6).normal(scale=1e-3, size=p.shape)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.normals = o3d.utility.Vector3dVector(n)
    frame = pd.DataFrame(np.hstack([q, n]), columns=["x", "y", "z", "nx", "ny", "nz"])
    want = averaging.average_clouds([p, q], normals=[n, n])
    got = averaging.average_clouds([pc, frame])
    np.testing.assert_array_equal(got.points, want.points)
    np.testing.assert_array_equal(got.normals, want.normals)
    # one cloud without normals: none are used (the caller gave none)
    assert averaging.average_clouds([pc, q]).normals is None
    # normals the caller gives win over the carried ones
    flipped = averaging.average_clouds([pc, frame], normals=[-n, -n])
    np.testing.assert_array_equal(flipped.normals, -want.normals)


def test_average_clouds_names_the_cloud_of_a_bad_object():
    pd = pytest.importorskip("pandas")
    good = np.zeros((3, 3))
    with pytest.raises(ValueError, match="clouds\\[1\\]: a DataFrame needs columns x y z"):
        averaging.average_clouds([good, pd.DataFrame({"a": [1.0]})])


# ---------------------------------------------------------------- Mesh out to the libraries

@pytest.fixture(scope="module")
def coloured_mesh(cloud):
    p, n, c = cloud
    m = bpa.reconstruct(p, normals=n, workers=1)
    return Mesh(m.vertices, m.faces, m.normals, m.stats, m.face_radius, c)


def test_to_open3d_carries_normals_and_colours(coloured_mesh):
    pytest.importorskip("open3d")
    m = coloured_mesh
    o = m.to_open3d()
    np.testing.assert_array_equal(np.asarray(o.vertices), m.vertices)
    np.testing.assert_array_equal(np.asarray(o.triangles), m.faces)
    np.testing.assert_array_equal(np.asarray(o.vertex_normals), m.normals)
    np.testing.assert_array_equal(np.asarray(o.vertex_colors), m.colors)


def test_to_open3d_without_colours_and_dropping_unused(cloud):
    pytest.importorskip("open3d")
    p, n, _ = cloud
    extra = np.vstack([p, [[10.0, 10.0, 10.0]]])
    m = bpa.reconstruct(extra, normals=np.vstack([n, [[0.0, 0.0, 1.0]]]), workers=1)
    o = m.to_open3d(drop_unused=True)
    assert not o.has_vertex_colors()
    used = np.unique(m.faces)
    np.testing.assert_array_equal(np.asarray(o.vertices), m.vertices[used])
    np.testing.assert_array_equal(np.asarray(o.vertices)[np.asarray(o.triangles)],
                                  m.vertices[m.faces])


def test_to_trimesh_carries_normals_and_colours(coloured_mesh):
    pytest.importorskip("trimesh")
    m = coloured_mesh
    t = m.to_trimesh()
    np.testing.assert_array_equal(t.vertices, m.vertices)
    np.testing.assert_array_equal(t.faces, m.faces)
    np.testing.assert_allclose(t.vertex_normals, m.normals, atol=1e-12)
    np.testing.assert_array_equal(t.visual.vertex_colors[:, :3], np.round(m.colors * 255))
    back = bpa.as_cloud(m.to_trimesh(drop_unused=True))
    np.testing.assert_allclose(back.colors, m.colors[np.unique(m.faces)], atol=0.5 / 255)


def test_open3d_round_trip(coloured_mesh):
    pytest.importorskip("open3d")
    back = bpa.as_cloud(coloured_mesh.to_open3d())
    np.testing.assert_array_equal(back.points, coloured_mesh.vertices)
    np.testing.assert_array_equal(back.normals, coloured_mesh.normals)
    np.testing.assert_array_equal(back.colors, coloured_mesh.colors)


# ---------------------------------------------------------------- importing stays light

def test_converting_imports_none_of_the_libraries():
    code = ("import sys, numpy as np, bpa; bpa.as_cloud(np.zeros((3, 3))); "
            "bpa.as_cloud(type('C', (), {'points': np.zeros((3, 3))})()); "
            "print(sorted(m for m in ('open3d', 'trimesh', 'pandas') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_to_trimesh_leaves_the_mesh_arrays_writeable(coloured_mesh):
    """trimesh marks the arrays it caches read-only; the Mesh's own must stay as they were."""
    pytest.importorskip("trimesh")
    m = coloured_mesh
    flags = [a.flags.writeable for a in (m.vertices, m.faces, m.normals)]
    m.to_trimesh()
    assert [a.flags.writeable for a in (m.vertices, m.faces, m.normals)] == flags


def test_cloud_kind_names_the_reader_without_converting(cloud):
    from bpa._validate import cloud_kind
    p = cloud[0]
    assert cloud_kind(p) == "array" and cloud_kind(p.tolist()) == "array"
    assert cloud_kind("scan.ply") == "array" and cloud_kind(None) == "array"
    assert cloud_kind(bpa.io.PointData(points=p)) == "attributes"
    for lib, obj in _foreign_clouds(p).items():
        assert cloud_kind(obj) == lib


def test_reconstruct_uses_the_normals_and_colours_an_object_carries(cloud):
    o3d = pytest.importorskip("open3d")
    p, n, c = cloud
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.normals = o3d.utility.Vector3dVector(n)
    pc.colors = o3d.utility.Vector3dVector(c)
    want = bpa.reconstruct(p, normals=n, workers=1)
    got = bpa.reconstruct(pc, workers=1)
    np.testing.assert_array_equal(got.faces, want.faces)
    assert not got.stats.normals_estimated
    np.testing.assert_array_equal(got.colors, c)
    assert want.colors is None
    # normals the caller gives win over the carried ones
    flipped = bpa.reconstruct(pc, normals=-n, workers=1)
    np.testing.assert_array_equal(flipped.normals, -want.normals)


def test_audit_takes_every_object(cloud, foreign):
    from bpa.audit import empty_ball_check, faces_with_nonempty_ball
    p, n, _ = cloud
    mesh = bpa.reconstruct(p, normals=n, workers=1)
    radius = mesh.stats.radii[0]
    want = faces_with_nonempty_ball(p, mesh.faces, radius)
    for lib, obj in foreign.items():
        np.testing.assert_array_equal(faces_with_nonempty_ball(obj, mesh.faces, radius), want,
                                      err_msg=lib)
        assert empty_ball_check(obj, mesh.faces, mesh.face_radius) == \
            empty_ball_check(p, mesh.faces, mesh.face_radius), lib


def test_distributed_reconstruct_takes_an_open3d_cloud_with_its_normals(cloud):
    o3d = pytest.importorskip("open3d")
    pytest.importorskip("distributed")
    import bpa.distributed
    p, n, _ = cloud
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.normals = o3d.utility.Vector3dVector(n)
    want = bpa.distributed.reconstruct(p, normals=n, workers=1)
    got = bpa.distributed.reconstruct(pc, workers=1)
    np.testing.assert_array_equal(got.faces, want.faces)


def test_reconstruct_takes_auto_radii_measured_on_the_cloud(cloud):
    p, n, _ = cloud
    auto = bpa.auto_radii(p)
    got = bpa.reconstruct(p, normals=n, radii="auto", workers=1)
    want = bpa.reconstruct(p, normals=n, radii=auto, workers=1)
    assert got.stats.radii == auto
    np.testing.assert_array_equal(got.faces, want.faces)
    with pytest.raises(TypeError, match="radii must be .*'auto'"):
        bpa.reconstruct(p, normals=n, radii="automatic", workers=1)


# ------------------------------------------------------------ vertex colours in mesh files


@pytest.fixture(scope="module")
def saved_colour_mesh(cloud):
    """The sphere meshed from a cloud object carrying 8-bit colours (as floats k / 255)."""
    p, n, _ = cloud
    codes = np.random.default_rng(5).integers(0, 256, (len(p), 3)).astype(np.uint8)
    mesh = bpa.reconstruct(SimpleNamespace(points=p, normals=n, colors=codes / 255.0),
                           workers=1)
    assert mesh.colors is not None and mesh.n_faces > 1000
    return mesh, codes


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_saved_vertex_colours_read_back_with_trimesh(tmp_path, saved_colour_mesh, suffix):
    trimesh = pytest.importorskip("trimesh")
    mesh, codes = saved_colour_mesh
    path = mesh.save(tmp_path / f"m{suffix}")
    back = trimesh.load(path, process=False, force="mesh")
    assert back.visual.kind == "vertex"
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.visual.vertex_colors[:, :3], codes)
    np.testing.assert_array_equal(back.faces, mesh.faces)


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_saved_vertex_colours_read_back_with_open3d(tmp_path, saved_colour_mesh, suffix):
    o3d = pytest.importorskip("open3d")
    mesh, codes = saved_colour_mesh
    path = mesh.save(tmp_path / f"m{suffix}")
    back = o3d.io.read_triangle_mesh(str(path))
    vertices = np.asarray(back.vertices)
    colours = np.rint(np.asarray(back.vertex_colors) * 255).astype(np.uint8)
    assert len(colours) == len(vertices) > 0
    # Open3D may reorder or split vertices (OBJ): match every vertex read to the one written.
    from scipy.spatial import cKDTree
    dist, idx = cKDTree(mesh.vertices).query(vertices)
    assert dist.max() < 1e-6
    np.testing.assert_array_equal(colours, codes[idx])
    assert len(np.unique(idx)) == len(np.unique(mesh.faces))


def test_obj_vertex_lines_carry_the_colour_as_floats(tmp_path, saved_colour_mesh):
    mesh, codes = saved_colour_mesh
    text = mesh.save(tmp_path / "m.obj").read_text()
    first = next(line for line in text.splitlines() if line.startswith("v "))
    values = [float(x) for x in first.split()[1:]]
    assert len(values) == 6
    np.testing.assert_allclose(values[:3], mesh.vertices[0], atol=1e-7)
    np.testing.assert_allclose(np.array(values[3:]) * 255, codes[0], atol=1e-3)


def test_ply_header_declares_uchar_red_green_blue(tmp_path, saved_colour_mesh):
    plyfile = pytest.importorskip("plyfile")
    mesh, codes = saved_colour_mesh
    data = plyfile.PlyData.read(str(mesh.save(tmp_path / "m.ply")))
    vertex = data["vertex"]
    for name in ("red", "green", "blue"):
        assert vertex[name].dtype == np.uint8
    np.testing.assert_array_equal(np.column_stack([vertex["red"], vertex["green"],
                                                   vertex["blue"]]), codes)


def test_a_mesh_without_colours_saves_as_before(tmp_path, cloud):
    p, n, _ = cloud
    mesh = bpa.reconstruct(p, normals=n, workers=1)
    assert mesh.colors is None
    header = mesh.save(tmp_path / "m.ply").read_bytes().split(b"end_header")[0]
    assert b"red" not in header
    assert " " .join(next(line for line in mesh.save(tmp_path / "m.obj").read_text().splitlines()
                         if line.startswith("v ")).split()[1:]).count(" ") == 2


def _every_code_mesh():
    """256 vertices whose colours take every 8-bit code in each channel, each in a face."""
    n = 256
    vertices = np.random.default_rng(2).random((n, 3))
    codes = np.arange(n)
    colours = np.column_stack([codes, codes[::-1], (codes * 7) % n]).astype(np.uint8)
    faces = np.array([(i, (i + 1) % n, (i + 2) % n) for i in range(0, n, 2)])
    return vertices, faces, colours


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_meshlab_reads_every_8_bit_code_of_a_saved_mesh(tmp_path, suffix):
    pymeshlab = pytest.importorskip("pymeshlab")
    from scipy.spatial import cKDTree
    vertices, faces, colours = _every_code_mesh()
    path = bpa.io.write_mesh(tmp_path / f"m{suffix}", vertices, faces, vertex_colors=colours)
    meshes = pymeshlab.MeshSet()
    meshes.load_new_mesh(str(path))
    held = meshes.current_mesh()
    # MeshLab truncates float colours (OBJ) to 8 bits: the file must survive that
    got = np.rint(held.vertex_color_matrix()[:, :3] * 255).astype(np.uint8)
    idx = cKDTree(vertices).query(held.vertex_matrix())[1]
    np.testing.assert_array_equal(got, colours[idx])


def test_trimesh_and_open3d_read_every_8_bit_code_of_a_saved_obj(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    o3d = pytest.importorskip("open3d")
    from scipy.spatial import cKDTree
    vertices, faces, colours = _every_code_mesh()
    path = bpa.io.write_mesh(tmp_path / "m.obj", vertices, faces, vertex_colors=colours)
    held = trimesh.load(path, process=False)
    np.testing.assert_array_equal(np.asarray(held.visual.vertex_colors)[:, :3], colours)
    mesh = o3d.io.read_triangle_mesh(str(path))
    idx = cKDTree(vertices).query(np.asarray(mesh.vertices))[1]
    np.testing.assert_array_equal(np.rint(np.asarray(mesh.vertex_colors) * 255), colours[idx])
    # and the floats are within a millionth of code / 255
    first = next(line for line in path.read_text().splitlines() if line.startswith("v "))
    np.testing.assert_allclose(np.array(first.split()[4:], float), colours[0] / 255, atol=2e-6)
