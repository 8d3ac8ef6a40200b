"""Vertex colours through bpa.distributed.reconstruct: the input's colours on the gathered mesh,
from an array, a cloud object or a folder of coloured PLY files, and the faces unchanged."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import bpa  # noqa: E402
import bpa.distributed as bd  # noqa: E402
import bpa.io  # noqa: E402
from bpa.samples import sample_cloud  # noqa: E402

RADII = (0.0025,)


@pytest.fixture(scope="module")
def coloured():
    points, normals = sample_cloud("bunny", 60_000, seed=4)
    codes = np.random.default_rng(9).integers(0, 256, (len(points), 3)).astype(np.uint8)
    return points, normals, codes


@pytest.fixture(scope="module")
def plain_mesh(client, coloured):
    points, normals, _ = coloured
    mesh = bd.reconstruct(points, RADII, normals=normals, client=client, tile=20_000)
    assert mesh.colors is None and mesh.stats.workers >= 2
    return mesh


def test_colours_given_beside_an_array_leave_the_faces_bit_identical(client, coloured, plain_mesh):
    points, normals, codes = coloured
    mesh = bd.reconstruct(points, RADII, normals=normals, colors=codes, client=client, tile=20_000)
    np.testing.assert_array_equal(mesh.faces, plain_mesh.faces)
    np.testing.assert_array_equal(mesh.face_radius, plain_mesh.face_radius)
    assert mesh.colors.dtype == np.float64
    np.testing.assert_array_equal(np.rint(mesh.colors * 255).astype(np.uint8), codes)
    # floats 0..1 are taken as they are
    mesh = bd.reconstruct(points, RADII, normals=normals, colors=codes / 255.0, client=client,
                          tile=20_000)
    np.testing.assert_array_equal(mesh.colors, codes / 255.0)


def test_a_cloud_object_carries_its_colours_as_bpa_reconstruct_does(client, coloured, plain_mesh):
    points, normals, codes = coloured
    cloud = SimpleNamespace(points=points, normals=normals, colors=codes)
    mesh = bd.reconstruct(cloud, RADII, client=client, tile=20_000)
    np.testing.assert_array_equal(mesh.faces, plain_mesh.faces)
    single = bpa.reconstruct(cloud, RADII, workers=1)
    np.testing.assert_array_equal(mesh.colors, single.colors)
    np.testing.assert_array_equal(np.rint(mesh.colors * 255).astype(np.uint8), codes)


def test_an_open3d_cloud_carries_its_colours(client, coloured, plain_mesh):
    o3d = pytest.importorskip("open3d")
    points, normals, codes = coloured
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.normals = o3d.utility.Vector3dVector(normals)
    pc.colors = o3d.utility.Vector3dVector(codes / 255.0)
    mesh = bd.reconstruct(pc, RADII, client=client, tile=20_000)
    np.testing.assert_array_equal(mesh.faces, plain_mesh.faces)
    np.testing.assert_allclose(mesh.colors, codes / 255.0, atol=1e-12)


def test_a_folder_of_coloured_ply_files_gives_its_colours_in_vertex_order(client, coloured,
                                                                           tmp_path):
    points, normals, codes = coloured
    folder = tmp_path / "parts"
    folder.mkdir()
    for i, a in enumerate(range(0, len(points), 25_000)):
        bpa.io.write_points(folder / f"part{i:02d}.ply", points[a:a + 25_000],
                            normals[a:a + 25_000], colors=codes[a:a + 25_000])
    mesh = bd.reconstruct(folder, RADII, client=client, tile=20_000)
    # the PLY files hold float32 coordinates: compare with the array mesh of those points
    stored = np.concatenate([bpa.io.read_points(p).points for p in sorted(folder.iterdir())])
    want = bd.reconstruct(stored, RADII, normals=mesh.normals, client=client, tile=20_000)
    np.testing.assert_array_equal(mesh.faces, want.faces)
    np.testing.assert_array_equal(np.rint(mesh.colors * 255).astype(np.uint8), codes)
    # and saved, the colours are in the file
    back = bpa.io.read_points(mesh.save(tmp_path / "m.ply"))
    np.testing.assert_array_equal(back.colors, codes)


def test_a_folder_without_colours_gives_none(client, coloured, tmp_path):
    points, normals, _ = coloured
    bpa.io.write_points(tmp_path / "a.ply", points, normals)
    assert bd.reconstruct(tmp_path, RADII, client=client, tile=20_000).colors is None


@pytest.mark.parametrize("colors, error, match", [
    (np.zeros((5, 3), np.uint8), ValueError, r"colors: its colours must have shape \(60000, 3\)"),
    (np.full((60_000, 3), 300), ValueError, r"colors: its integer colours must lie in 0\.\.255"),
    (np.full((60_000, 3), 1.5), ValueError, r"colors: its colours must lie in \[0, 1\]"),
    (np.full((60_000, 3), "x"), TypeError, r"colors: its colours must hold real numbers"),
])
def test_bad_colours_are_refused_before_any_cluster(coloured, colors, error, match):
    points, normals, _ = coloured
    with pytest.raises(error, match=match):
        bd.reconstruct(points, RADII, normals=normals, colors=colors, client=object())


def test_a_coloured_cloud_without_normals_gives_the_faces_of_the_uncoloured_one(client, coloured):
    points, _, codes = coloured
    plain = bd.reconstruct(points, RADII, client=client, tile=20_000)
    got = bd.reconstruct(SimpleNamespace(points=points, normals=None, colors=codes), RADII,
                         client=client, tile=20_000)
    assert plain.stats.normals_estimated and got.stats.normals_estimated
    np.testing.assert_array_equal(got.faces, plain.faces)
    np.testing.assert_array_equal(got.normals, plain.normals)
    np.testing.assert_array_equal(np.rint(got.colors * 255).astype(np.uint8), codes)
