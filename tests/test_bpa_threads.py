"""The slab threads of bpa.reconstruct's first pass: same guarantees, deterministic, merge paths."""
from __future__ import annotations

import numpy as np
import pytest

import bpa
import bpa.pivoting
from surfaces import bunny_with_radii
from naive import edge_report, empty_ball_violations, normal_disagreements


@pytest.fixture(scope="module")
def cloud():
    return bunny_with_radii(40_000, seed=5)


@pytest.fixture()
def small_slabs(monkeypatch):
    # threads need 50,000 points each by default; let 40,000 points run on three
    monkeypatch.setattr(bpa.pivoting, "_MIN_POINTS_PER_WORKER", 5_000)


def test_three_threads_keep_every_guarantee_and_are_deterministic(cloud, small_slabs):
    points, normals, radii = cloud
    one = bpa.reconstruct(points, radii, normals=normals, workers=1)
    a = bpa.reconstruct(points, radii, normals=normals, workers=3)
    b = bpa.reconstruct(points, radii, normals=normals, workers=3)
    assert a.stats.workers == 3 and a.stats.seam_pivots > 0
    np.testing.assert_array_equal(a.faces, b.faces)
    assert abs(a.n_faces - one.n_faces) <= 1e-3 * one.n_faces
    report = edge_report(a.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert a.stats.boundary_edge_count == report["boundary"]
    assert len(normal_disagreements(points, normals, a.faces)) == 0
    rng = np.random.default_rng(0)
    for r in radii:
        idx = np.flatnonzero(a.face_radius == r)
        pick = rng.choice(idx, size=min(300, len(idx)), replace=False)
        assert len(empty_ball_violations(points, a.faces[pick], r)) == 0


def test_a_thread_that_outgrows_its_region_gives_the_same_mesh(cloud, small_slabs, monkeypatch):
    # regions far too small: every thread grows into private arrays, and the merge copies them
    points, normals, radii = cloud
    ref = bpa.reconstruct(points, radii, normals=normals, workers=2)
    monkeypatch.setattr(bpa.pivoting, "_REGION_FACES_PER_POINT", 0.01)
    grown = bpa.reconstruct(points, radii, normals=normals, workers=2)
    np.testing.assert_array_equal(grown.faces, ref.faces)
    np.testing.assert_array_equal(grown.face_radius, ref.face_radius)
