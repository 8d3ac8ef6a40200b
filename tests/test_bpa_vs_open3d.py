"""Cross-check against Open3D's Ball-Pivoting on the same input (optional dependency)."""
from __future__ import annotations

import numpy as np
import pytest

import bpa
from bpa.samples import sample_cloud
from naive import edge_report, empty_ball_violations

o3d = pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def bunny_100k():
    points, normals = sample_cloud("bunny", 100_000, seed=1)
    from scipy.spatial import cKDTree

    d = cKDTree(points).query(points, k=2)[0][:, 1].mean()
    return points, normals, 2.5 * d


def test_bunny_100k_beats_open3d_on_the_same_input(bunny_100k):
    points, normals, radius = bunny_100k
    ours = bpa.reconstruct(points, radius, normals=normals)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    theirs = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
        cloud, o3d.utility.DoubleVector([radius]))
    their_faces = np.asarray(theirs.triangles)

    mine = edge_report(ours.faces)
    other = edge_report(their_faces)
    assert mine["boundary"] <= other["boundary"], (mine, other)
    assert ours.n_faces >= len(their_faces)
    assert mine["nonmanifold"] == 0 and mine["misoriented"] == 0
    assert ours.to_trimesh().is_winding_consistent
    # brute-force empty-ball audit on a seeded sample of faces
    rng = np.random.default_rng(0)
    sample = ours.faces[rng.choice(ours.n_faces, 3000, replace=False)]
    assert len(empty_ball_violations(points, sample, radius)) == 0
