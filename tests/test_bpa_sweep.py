"""The out-of-core slab sweep of bpa.reconstruct (max_memory below the in-memory estimate)."""
from __future__ import annotations

import numpy as np
import pytest

import bpa
import bpa.pivoting
from bpa._sweep import IN_MEMORY_BYTES_PER_POINT
from bpa.audit import boundary_edge_count
from bpa.samples import sample_cloud
from surfaces import bunny_with_radii
from naive import edge_report, empty_ball_violations, normal_disagreements


@pytest.fixture(scope="module")
def cloud():
    return bunny_with_radii(60_000, seed=3)


@pytest.fixture()
def small_sweep_slabs(monkeypatch):
    # the sweep's smallest slab is 100,000 points; these tests cut 60,000 into ~10,000-point slabs
    monkeypatch.setattr(bpa.pivoting, "_MIN_SLAB_POINTS", 5_000)


def _tight(n, slab_points=10_000, threads=2):
    """A max_memory that sends n points through the sweep with slabs of about slab_points."""
    from bpa._sweep import SWEEP_BYTES_PER_POINT

    return n * SWEEP_BYTES_PER_POINT + threads * slab_points * IN_MEMORY_BYTES_PER_POINT


def test_sweep_gives_a_valid_mesh_close_to_the_in_memory_one(cloud, small_sweep_slabs):
    points, normals, radii = cloud
    before = points.copy()
    ref = bpa.reconstruct(points, radii, normals=normals, workers=2)
    mesh = bpa.reconstruct(points, radii, normals=normals, workers=2,
                           max_memory=_tight(len(points)))
    np.testing.assert_array_equal(points, before)              # the caller's array untouched
    assert ref.stats.slabs == 0 and mesh.stats.slabs >= 3  # two seams or more
    assert mesh.stats.seam_pivots > 0
    assert abs(mesh.n_faces - ref.n_faces) <= 1e-3 * ref.n_faces
    report = edge_report(mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert len(np.unique(np.sort(mesh.faces, axis=1), axis=0)) == mesh.n_faces  # no face twice
    assert len(normal_disagreements(points, normals, mesh.faces)) == 0
    assert mesh.stats.boundary_edge_count == report["boundary"]
    assert sum(mesh.stats.faces_per_radius) == mesh.n_faces
    # every face's ball (of the radius that made it) empty, checked by brute force on a sample
    rng = np.random.default_rng(0)
    for r in radii:
        idx = np.flatnonzero(mesh.face_radius == r)
        pick = rng.choice(idx, size=min(300, len(idx)), replace=False)
        assert len(empty_ball_violations(points, mesh.faces[pick], r)) == 0


def test_sweep_is_deterministic_and_reads_a_memmap(cloud, small_sweep_slabs, tmp_path):
    points, normals, radii = cloud
    path = tmp_path / "cloud.npy"
    np.save(path, points)
    mm = np.load(path, mmap_mode="r")
    a = bpa.reconstruct(points, radii, normals=normals, workers=2, max_memory=_tight(len(points)))
    b = bpa.reconstruct(mm, radii, normals=normals, workers=2, max_memory=_tight(len(points)))
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_radius, b.face_radius)


def test_sweep_with_default_radius_and_one_thread(cloud, small_sweep_slabs):
    points, normals, _ = cloud
    mesh = bpa.reconstruct(points, normals=normals, workers=1, max_memory=_tight(len(points), threads=1))
    ref = bpa.reconstruct(points, normals=normals, workers=1)
    assert mesh.stats.slabs >= 3 and mesh.stats.radii == ref.stats.radii
    assert abs(mesh.n_faces - ref.n_faces) <= 1e-3 * ref.n_faces


def test_a_cloud_too_short_to_cut_runs_as_one_slab(monkeypatch):
    # 40 x 30 points, radius 0.8: cuts would be closer than the seams need (2 * 10 * 0.8), so
    # no cut is made and the one slab is the whole cloud
    monkeypatch.setattr(bpa.pivoting, "_MIN_SLAB_POINTS", 500)
    g = np.stack(np.meshgrid(np.arange(40.0), np.arange(30.0), [0.0]), -1).reshape(-1, 3)
    normals = np.tile([0.0, 0.0, 1.0], (len(g), 1))
    mesh = bpa.reconstruct(g, 0.8, normals=normals, max_memory=1.0)
    ref = bpa.reconstruct(g, 0.8, normals=normals)
    assert mesh.stats.slabs == 1 and mesh.n_faces == ref.n_faces


@pytest.mark.parametrize("bad", [0, -5.0, float("nan"), "1GB", True])
def test_max_memory_must_be_a_positive_number(bad):
    g = np.random.default_rng(0).normal(size=(50, 3))
    with pytest.raises(ValueError, match="max_memory"):
        bpa.reconstruct(g, 1.0, max_memory=bad)


def test_boundary_count_against_a_sort_of_all_edges():
    rng = np.random.default_rng(1)
    points, normals = sample_cloud("bunny", 5_000, seed=1)
    mesh = bpa.reconstruct(points, normals=normals, workers=1)
    keep = mesh.faces[rng.random(mesh.n_faces) < 0.7]       # open many holes
    e = np.sort(np.concatenate([keep[:, [0, 1]], keep[:, [1, 2]], keep[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    assert boundary_edge_count(keep, len(points)) == int((cnt == 1).sum())
    assert boundary_edge_count(np.zeros((0, 3), np.int64), 10) == 0
