"""A corpus of files written by the libraries users have (plyfile, trimesh, Open3D, pypcd4,
laspy, pye57, pandas): ``bpa.io.read_points`` must give the points, normals, colours and faces
that the writing library itself holds for each file."""
from __future__ import annotations

import numpy as np
import pytest

from bpa.io import read_points

RNG = np.random.default_rng(14)


def _cloud(n=57):
    points = RNG.normal(size=(n, 3)) * [3.0, 2.0, 1.0] + [10.0, -4.0, 0.5]
    normals = RNG.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    colors = RNG.integers(0, 256, size=(n, 3), dtype=np.uint8)
    return points, normals, colors


def _naive_fan(polygons):
    """Each polygon a b c d ... as triangles a b c, a c d, ... (the reference for fan splitting)."""
    out = []
    for poly in polygons:
        poly = [int(i) for i in poly]
        for k in range(1, len(poly) - 1):
            out.append([poly[0], poly[k], poly[k + 1]])
    return np.array(out, dtype=np.int64).reshape(-1, 3)


# --- PLY written by plyfile ---------------------------------------------------------------

def _plyfile_mesh(path, text, byte_order, polygons, face_colors=True, edges=True):
    plyfile = pytest.importorskip("plyfile")
    points, normals, colors = _cloud(40)
    vertex = np.zeros(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("nx", "f4"), ("ny", "f4"),
                                          ("nz", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                                          ("alpha", "u1"), ("confidence", "f8"), ("camera", "i2")])
    for k, name in enumerate("xyz"):
        vertex[name] = points[:, k]
        vertex["n" + name] = normals[:, k]
    for k, name in enumerate(("red", "green", "blue")):
        vertex[name] = colors[:, k]
    vertex["alpha"] = 200
    vertex["confidence"] = RNG.random(len(points))
    vertex["camera"] = RNG.integers(-3, 3, len(points))
    fields = [("vertex_indices", "i4", (len(polygons[0]),))] if len({len(p) for p in polygons}) == 1 \
        else [("vertex_indices", "O")]
    if face_colors:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    face = np.zeros(len(polygons), dtype=fields)
    for k, poly in enumerate(polygons):
        face["vertex_indices"][k] = np.array(poly, dtype=np.int32)
    if face_colors:
        face["red"] = np.arange(len(polygons)) % 256
    elements = [plyfile.PlyElement.describe(vertex, "vertex"), plyfile.PlyElement.describe(face, "face")]
    if edges:
        edge = np.zeros(5, dtype=[("vertex1", "i4"), ("vertex2", "i4"), ("red", "u1")])
        edge["vertex1"], edge["vertex2"] = np.arange(5), np.arange(1, 6)
        elements.append(plyfile.PlyElement.describe(edge, "edge"))
    plyfile.PlyData(elements, text=text, byte_order=byte_order).write(str(path))
    return plyfile.PlyData.read(str(path))


QUADS = [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11], [3, 2, 12, 13]]
MIXED = [[0, 1, 2], [3, 4, 5, 6], [7, 8, 9, 10, 11, 12], [13, 14, 15], [1, 0, 16, 17, 18]]
TRIANGLES = [[0, 1, 2], [2, 1, 3], [4, 5, 6]]


@pytest.mark.parametrize("text,byte_order", [(True, "="), (False, "<"), (False, ">")],
                         ids=["ascii", "binary_le", "binary_be"])
@pytest.mark.parametrize("polygons", [TRIANGLES, QUADS, MIXED], ids=["triangles", "quads", "mixed"])
def test_plyfile_meshes_read_as_plyfile_holds_them(tmp_path, text, byte_order, polygons):
    path = tmp_path / "mesh.ply"
    held = _plyfile_mesh(path, text, byte_order, polygons)
    v = held["vertex"].data
    got = read_points(path)
    np.testing.assert_array_equal(got.points, np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64))
    np.testing.assert_array_equal(got.normals, np.column_stack([v["nx"], v["ny"], v["nz"]]).astype(np.float64))
    assert got.colors.dtype == np.uint8
    np.testing.assert_array_equal(got.colors, np.column_stack([v["red"], v["green"], v["blue"]]))
    assert sorted(got.properties) == ["alpha", "camera", "confidence"]
    assert got.properties["camera"].dtype == np.int16 and got.properties["camera"].dtype.isnative
    np.testing.assert_array_equal(got.properties["camera"], v["camera"])
    np.testing.assert_array_equal(got.properties["confidence"], v["confidence"])
    np.testing.assert_array_equal(got.faces, _naive_fan(held["face"].data["vertex_indices"]))
    assert got.faces.dtype == np.int64


def test_plyfile_point_cloud_without_faces_or_normals(tmp_path):
    plyfile = pytest.importorskip("plyfile")
    points, _, colors = _cloud()
    vertex = np.zeros(len(points), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "f4"),
                                          ("green", "f4"), ("blue", "f4")])
    for k, name in enumerate("xyz"):
        vertex[name] = points[:, k]
    for k, name in enumerate(("red", "green", "blue")):
        vertex[name] = colors[:, k] / 255.0   # float colours 0..1
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")]).write(str(tmp_path / "c.ply"))
    got = read_points(tmp_path / "c.ply")
    np.testing.assert_array_equal(got.points, points)
    assert got.normals is None and got.faces is None and got.properties == {}
    np.testing.assert_array_equal(got.colors, colors)


# --- meshes written by trimesh ------------------------------------------------------------

@pytest.mark.parametrize("file_type", ["stl", "stl_ascii"])
def test_trimesh_stl_reads_as_shared_vertices(tmp_path, file_type):
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.icosphere(subdivisions=2)
    path = tmp_path / "m.stl"
    mesh.export(path, file_type=file_type)
    soup = trimesh.load(path, process=False)          # what trimesh holds: 3 vertices per face
    triangles = np.asarray(soup.vertices)[np.asarray(soup.faces)]
    got = read_points(path)
    distinct = {tuple(p) for p in np.asarray(soup.vertices).tolist()}
    assert len(got.points) == len(distinct) == len(mesh.vertices)
    np.testing.assert_array_equal(got.points[got.faces], triangles)
    assert got.normals is None and got.colors is None


def test_trimesh_obj_with_faces_and_colours(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.box()
    colors = RNG.integers(0, 256, size=(len(mesh.vertices), 4), dtype=np.uint8)
    colors[:, 3] = 255
    mesh.visual.vertex_colors = colors
    path = tmp_path / "m.obj"
    mesh.export(path)
    held = trimesh.load(path, process=False)
    got = read_points(path)
    np.testing.assert_array_equal(got.points, held.vertices)
    np.testing.assert_array_equal(got.faces, held.faces)
    np.testing.assert_array_equal(got.colors, np.asarray(held.visual.vertex_colors)[:, :3])


def test_trimesh_obj_without_faces_reads_as_points(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    points, _, _ = _cloud()
    path = tmp_path / "v.obj"
    trimesh.Trimesh(points, np.zeros((0, 3), int), process=False).export(path)
    held = trimesh.load(path, process=False)
    got = read_points(path)
    np.testing.assert_array_equal(got.points, held.vertices)
    assert got.faces is None and len(got.points) == len(points)


# --- normals of mesh files read as clouds ------------------------------------------------

def _trimesh_with_normals(trimesh):
    """An icosphere whose vertex normals are not its face-derived ones (so a reader that
    recomputes them is caught)."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    normals = mesh.vertices + RNG.normal(scale=0.2, size=mesh.vertices.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_normals=normals, process=False)


@pytest.mark.parametrize("suffix", [".obj", ".glb", ".ply"])
def test_trimesh_mesh_files_give_the_vertex_normals_they_hold(tmp_path, suffix):
    trimesh = pytest.importorskip("trimesh")
    path = tmp_path / f"m{suffix}"
    written = _trimesh_with_normals(trimesh)
    written.export(path)
    held = trimesh.load(path, process=False, force="mesh")
    got = read_points(path)
    np.testing.assert_allclose(got.points, held.vertices, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(got.faces, held.faces)
    assert got.normals is not None
    # the normals trimesh wrote (as float32 in PLY and GLB, 8 decimals in OBJ): a mesh that
    # trimesh.load hands back recomputes its vertex normals from the faces when asked
    np.testing.assert_allclose(got.normals, written.vertex_normals, rtol=0, atol=1e-6)
    # not the normals trimesh would compute from the faces
    assert np.abs(got.normals - trimesh.Trimesh(held.vertices, held.faces).vertex_normals).max() > 0.05


def test_open3d_obj_gives_its_vn_matched_to_the_vertices(tmp_path):
    o3d = pytest.importorskip("open3d")
    trimesh = pytest.importorskip("trimesh")
    source = _trimesh_with_normals(trimesh)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.array(source.vertices)),
                                     o3d.utility.Vector3iVector(np.array(source.faces)))
    mesh.vertex_normals = o3d.utility.Vector3dVector(np.array(source.vertex_normals))
    path = tmp_path / "m.obj"
    assert o3d.io.write_triangle_mesh(str(path), mesh, write_vertex_normals=True)
    held = o3d.io.read_triangle_mesh(str(path))
    got = read_points(path)
    # match each vertex Open3D holds to the one read, by position
    from scipy.spatial import cKDTree
    dist, idx = cKDTree(got.points).query(np.asarray(held.vertices))
    assert dist.max() < 1e-6 and len(got.points) == len(source.vertices)
    np.testing.assert_allclose(got.normals[idx], np.asarray(held.vertex_normals), atol=1e-6)


def test_an_obj_with_two_normals_at_one_vertex_gives_the_first(tmp_path):
    path = tmp_path / "edge.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                    "vn 0 0 1\nvn 0 1 0\n"
                    "f 1//1 2//1 3//1\nf 1//2 3//2 4//2\n")
    got = read_points(path)
    np.testing.assert_array_equal(got.points, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    np.testing.assert_array_equal(got.normals, [[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 1, 0]])
    np.testing.assert_array_equal(got.faces, [[0, 1, 2], [0, 2, 3]])


def test_a_vertex_only_obj_pairs_its_vn_with_its_v_in_order(tmp_path):
    points, normals, _ = _cloud(20)
    path = tmp_path / "cloud.obj"
    path.write_text("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in points.tolist()) +
                    "".join(f"vn {x!r} {y!r} {z!r}\n" for x, y, z in normals.tolist()))
    got = read_points(path)
    np.testing.assert_array_equal(got.points, points)
    np.testing.assert_array_equal(got.normals, normals)
    assert got.faces is None
    # as many vn as v, or none: a partial list is not guessed at
    path.write_text("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in points.tolist()) + "vn 0 0 1\n")
    assert read_points(path).normals is None


@pytest.mark.parametrize("file_type", ["stl", "off"])
def test_stl_face_normals_and_off_are_no_vertex_normals(tmp_path, file_type):
    trimesh = pytest.importorskip("trimesh")
    path = tmp_path / f"m.{file_type}"
    _trimesh_with_normals(trimesh).export(path)
    assert read_points(path).normals is None


# --- clouds written by Open3D -------------------------------------------------------------

def _open3d_cloud(o3d):
    points, normals, colors = _cloud()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    cloud.colors = o3d.utility.Vector3dVector(colors / 255.0)
    return cloud


@pytest.mark.parametrize("name,ascii_,has_normals,has_colors", [
    ("c.ply", False, True, True), ("c.ply", True, True, True), ("c.pcd", False, True, True),
    ("c.pcd", True, True, True), ("c.xyz", True, False, False), ("c.xyzn", True, True, False),
    ("c.xyzrgb", True, False, True), ("c.pts", True, False, True)])
def test_open3d_files_read_as_open3d_holds_them(tmp_path, name, ascii_, has_normals, has_colors):
    o3d = pytest.importorskip("open3d")
    if name.endswith(".pcd"):
        pytest.importorskip("pypcd4")
    path = tmp_path / name
    assert o3d.io.write_point_cloud(str(path), _open3d_cloud(o3d), write_ascii=ascii_)
    held = o3d.io.read_point_cloud(str(path))
    got = read_points(path)
    want = np.asarray(held.points)
    if name == "c.pcd" and ascii_:   # the file declares float32 (SIZE 4); Open3D reads its text as doubles
        want = want.astype(np.float32).astype(np.float64)
    np.testing.assert_array_equal(got.points, want)
    if has_normals:
        np.testing.assert_allclose(got.normals, np.asarray(held.normals), rtol=1e-7, atol=1e-7)
    else:
        assert got.normals is None
    if has_colors:
        np.testing.assert_array_equal(got.colors, np.rint(np.asarray(held.colors) * 255).astype(np.uint8))
    else:
        assert got.colors is None


# --- PCD written by pypcd4 ----------------------------------------------------------------

@pytest.mark.parametrize("encoding,rgb_type", [("ascii", np.uint32), ("binary", np.float32),
                                               ("binary_compressed", np.float32), ("binary", np.uint32)])
def test_pypcd4_files_read_as_pypcd4_holds_them(tmp_path, encoding, rgb_type):
    pypcd4 = pytest.importorskip("pypcd4")
    points, normals, colors = _cloud()
    rgb = pypcd4.PointCloud.encode_rgb(colors).ravel().view(rgb_type)   # packed as PCL packs it
    intensity = RNG.random(len(points)).astype(np.float32)
    fields = ("x", "y", "z", "normal_x", "normal_y", "normal_z", "rgb", "intensity")
    types = (np.float32,) * 6 + (rgb_type, np.float32)
    columns = [*points.T.astype(np.float32), *normals.T.astype(np.float32), rgb.ravel(), intensity]
    cloud = pypcd4.PointCloud.from_points(columns, fields, types)
    path = tmp_path / "c.pcd"
    cloud.save(path, encoding=pypcd4.Encoding(encoding))
    held = pypcd4.PointCloud.from_path(path).pc_data
    got = read_points(path)
    np.testing.assert_array_equal(got.points, np.column_stack([held["x"], held["y"], held["z"]]).astype(np.float64))
    np.testing.assert_array_equal(got.normals, np.column_stack([held["normal_x"], held["normal_y"],
                                                                held["normal_z"]]).astype(np.float64))
    np.testing.assert_array_equal(got.colors, colors)
    np.testing.assert_array_equal(got.properties["intensity"], held["intensity"])


# --- LAS/LAZ written by laspy -------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_laspy_files_read_as_laspy_holds_them(tmp_path, suffix):
    laspy = pytest.importorskip("laspy")
    if suffix == ".laz":
        pytest.importorskip("lazrs")
    points, _, colors = _cloud()
    las = laspy.create(point_format=3, file_version="1.2")
    las.header.offsets = points.min(axis=0)
    las.header.scales = [1e-4, 1e-4, 1e-4]
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    las.red, las.green, las.blue = (colors[:, k].astype(np.uint16) * 257 for k in range(3))
    las.intensity = RNG.integers(0, 65535, len(points))
    las.classification = RNG.integers(0, 10, len(points))
    path = tmp_path / f"c{suffix}"
    las.write(path)
    held = laspy.read(path)
    got = read_points(path)
    np.testing.assert_array_equal(got.points, np.column_stack([held.x, held.y, held.z]))
    np.testing.assert_allclose(got.points, points, atol=1e-4)
    np.testing.assert_array_equal(got.colors, colors)
    np.testing.assert_array_equal(got.properties["intensity"], np.asarray(held.intensity))
    np.testing.assert_array_equal(got.properties["classification"], np.asarray(held.classification))
    assert "X" not in got.properties and "red" not in got.properties


# --- E57 written by pye57 -----------------------------------------------------------------

def test_pye57_files_read_as_pye57_holds_them(tmp_path):
    pye57 = pytest.importorskip("pye57")
    points, _, colors = _cloud()
    path = tmp_path / "c.e57"
    writer = pye57.E57(str(path), mode="w")
    writer.write_scan_raw({"cartesianX": points[:, 0], "cartesianY": points[:, 1], "cartesianZ": points[:, 2],
                           "colorRed": colors[:, 0], "colorGreen": colors[:, 1], "colorBlue": colors[:, 2],
                           "intensity": RNG.random(len(points))})
    writer.write_scan_raw({"cartesianX": points[:5, 0] + 1, "cartesianY": points[:5, 1],
                           "cartesianZ": points[:5, 2], "colorRed": colors[:5, 0], "colorGreen": colors[:5, 1],
                           "colorBlue": colors[:5, 2], "intensity": RNG.random(5)})
    writer.close()
    reader = pye57.E57(str(path))
    scans = [reader.read_scan(k, colors=True, intensity=True, ignore_missing_fields=True) for k in range(2)]
    reader.close()
    got = read_points(path)
    want = np.vstack([np.column_stack([s["cartesianX"], s["cartesianY"], s["cartesianZ"]]) for s in scans])
    np.testing.assert_array_equal(got.points, want)
    np.testing.assert_array_equal(got.colors, np.vstack([colors, colors[:5]]))
    np.testing.assert_array_equal(got.properties["intensity"], np.concatenate([s["intensity"] for s in scans]))


# --- CSV with a header, written by pandas -------------------------------------------------

@pytest.mark.parametrize("names", [["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "label"],
                                   ["X", "Y", "Z", "Nx", "Ny", "Nz", "R", "G", "B", "label"]])
def test_pandas_csv_with_a_header_reads_by_its_names(tmp_path, names):
    pd = pytest.importorskip("pandas")
    points, normals, colors = _cloud()
    label = RNG.integers(0, 5, len(points))
    frame = pd.DataFrame(np.column_stack([points, normals, colors, label]), columns=names)
    frame = frame[[names[k] for k in (3, 4, 5, 9, 0, 1, 2, 6, 7, 8)]]   # columns in any order
    frame[names[6:9]] = frame[names[6:9]].astype(int)
    path = tmp_path / "c.csv"
    frame.to_csv(path, index=False)
    held = pd.read_csv(path)
    got = read_points(path)
    np.testing.assert_array_equal(got.points, held[names[:3]].to_numpy(dtype=np.float64))
    np.testing.assert_array_equal(got.normals, held[names[3:6]].to_numpy(dtype=np.float64))
    np.testing.assert_array_equal(got.colors, colors)
    np.testing.assert_array_equal(got.properties["label"], label)


def test_cloudcompare_style_header_and_comma_separated_xyz(tmp_path):
    points, _, colors = _cloud()
    rows = "\n".join(",".join(f"{v:.6f}" for v in p) + "," + ",".join(str(c) for c in col)
                     for p, col in zip(points, colors))
    (tmp_path / "cc.txt").write_text("//X,Y,Z,R,G,B\n" + rows + "\n")
    got = read_points(tmp_path / "cc.txt")
    np.testing.assert_allclose(got.points, points, atol=5e-7)
    np.testing.assert_array_equal(got.colors, colors)
    (tmp_path / "c.xyz").write_text("\n".join(",".join(f"{v!r}" for v in p) for p in points.tolist()))
    np.testing.assert_array_equal(read_points(tmp_path / "c.xyz").points, points)
