"""The slab threads of bpa.reconstruct's first pass: same guarantees, deterministic, merge paths."""
from __future__ import annotations

import numpy as np
import pytest

import bpa
import bpa.pivoting
from naive import edge_report, empty_ball_violations, normal_disagreements


@pytest.fixture(scope="module")
def cloud(slab_cloud):
    return slab_cloud


def _assert_guarantees(points, normals, mesh, radii, seed=1):
    report = edge_report(mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert mesh.stats.boundary_edge_count == report["boundary"]
    assert len(normal_disagreements(points, normals, mesh.faces)) == 0
    assert len(np.unique(np.sort(mesh.faces, axis=1), axis=0)) == mesh.n_faces
    rng = np.random.default_rng(seed)
    for r in radii:
        idx = np.flatnonzero(mesh.face_radius == r)
        pick = rng.choice(idx, size=min(300, len(idx)), replace=False)
        assert len(empty_ball_violations(points, mesh.faces[pick], r)) == 0


def test_three_threads_keep_every_guarantee_and_are_deterministic(cloud, small_slabs):
    points, normals, radii = cloud
    one = bpa.reconstruct(points, radii, normals=normals, workers=1)
    a = bpa.reconstruct(points, radii, normals=normals, workers=3)
    b = bpa.reconstruct(points, radii, normals=normals, workers=3)
    assert a.stats.workers == 3 and a.stats.seam_pivots > 0
    np.testing.assert_array_equal(a.faces, b.faces)
    assert abs(a.n_faces - one.n_faces) <= 1e-3 * one.n_faces
    _assert_guarantees(points, normals, a, radii, seed=0)


def test_a_thread_that_outgrows_its_region_gives_the_same_mesh(cloud, small_slabs, monkeypatch):
    # regions far too small: every first-pass thread grows into private arrays, and the merge
    # copies them
    points, normals, radii = cloud
    ref = bpa.reconstruct(points, radii[:1], normals=normals, workers=2)
    monkeypatch.setattr(bpa.pivoting, "_REGION_FACES_PER_POINT", 0.01)
    grown = bpa.reconstruct(points, radii[:1], normals=normals, workers=2)
    np.testing.assert_array_equal(grown.faces, ref.faces)
    np.testing.assert_array_equal(grown.face_radius, ref.face_radius)


def test_later_radii_run_in_the_slab_threads(cloud, small_slabs, monkeypatch):
    points, normals, radii = cloud
    radii = (0.6 * radii[0], radii[0], radii[1])   # the later passes make most faces
    calls = []
    later = bpa.pivoting._later_pass
    monkeypatch.setattr(bpa.pivoting, "_later_pass", lambda *a: calls.append(1) or later(*a))
    one = bpa.reconstruct(points, radii, normals=normals, workers=1)
    assert calls == []
    a = bpa.reconstruct(points, radii, normals=normals, workers=3)
    assert calls == [1, 1]
    b = bpa.reconstruct(points, radii, normals=normals, workers=3)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_radius, b.face_radius)
    assert abs(a.n_faces - one.n_faces) <= 1e-3 * one.n_faces
    assert sum(a.stats.faces_per_radius[1:]) > 0.1 * a.n_faces
    _assert_guarantees(points, normals, a, radii)


def test_a_full_region_in_a_later_pass_leaves_its_edges_to_the_stitch(cloud, small_slabs,
                                                                       monkeypatch):
    # later-pass regions far too small: the threads stop, the stitch continues their edges
    points, normals, radii = cloud
    radii = (0.6 * radii[0], radii[0])
    ref = bpa.reconstruct(points, radii, normals=normals, workers=2)
    monkeypatch.setattr(bpa.pivoting, "_REGION_FACES_PER_POINT", 0.01)
    small = bpa.reconstruct(points, radii, normals=normals, workers=2)
    again = bpa.reconstruct(points, radii, normals=normals, workers=2)
    np.testing.assert_array_equal(small.faces, again.faces)
    assert abs(small.n_faces - ref.n_faces) <= 1e-3 * ref.n_faces
    _assert_guarantees(points, normals, small, radii)
