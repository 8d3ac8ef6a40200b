"""bpa.reconstruct(sigma=, max_sigma=): points less trusted than a threshold are left out."""
from __future__ import annotations

import numpy as np
import pytest

import bpa
import bpa.pivoting
from bpa.io import PointData
from naive import edge_report, empty_ball_violations, normal_disagreements
from surfaces import bunny_with_radii


@pytest.fixture(scope="module")
def cloud():
    points, normals, radii = bunny_with_radii(20_000, seed=3)
    rng = np.random.default_rng(11)
    sigma = rng.uniform(0.01, 0.1, size=len(points))
    return points, normals, radii, sigma


@pytest.fixture()
def small_slabs(monkeypatch):
    # threads need 50,000 points each by default; let 20,000 points run on two
    monkeypatch.setattr(bpa.pivoting, "_MIN_POINTS_PER_WORKER", 5_000)


MAX_SIGMA = 0.09   # leaves out about a ninth of the points of the fixture


def _same_mesh(a, b):
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_radius, b.face_radius)


def _mapped_back(sub_mesh, keep):
    """Faces of a reconstruction of ``points[keep]`` in the numbering of ``points``."""
    return keep[sub_mesh.faces]


@pytest.mark.parametrize("workers", [1, 2])
def test_sigma_without_max_sigma_changes_nothing(cloud, small_slabs, workers):
    points, normals, radii, sigma = cloud
    plain = bpa.reconstruct(points, radii, normals=normals, workers=workers)
    with_sigma = bpa.reconstruct(points, radii, normals=normals, workers=workers, sigma=sigma)
    _same_mesh(plain, with_sigma)
    np.testing.assert_array_equal(plain.normals, with_sigma.normals)
    assert with_sigma.stats.low_confidence == 0 and with_sigma.stats.workers == workers


def test_a_threshold_above_every_sigma_changes_nothing(cloud):
    points, normals, radii, sigma = cloud
    plain = bpa.reconstruct(points, radii, normals=normals, workers=1)
    loose = bpa.reconstruct(points, radii, normals=normals, workers=1, sigma=sigma,
                            max_sigma=float(sigma.max()))
    _same_mesh(plain, loose)
    assert loose.stats.low_confidence == 0


@pytest.mark.parametrize("workers", [1, 2])
def test_the_mesh_is_that_of_the_kept_points_in_the_callers_numbering(cloud, small_slabs,
                                                                       workers):
    points, normals, radii, sigma = cloud
    keep = np.flatnonzero(sigma <= MAX_SIGMA)
    mesh = bpa.reconstruct(points, radii, normals=normals, workers=workers, sigma=sigma,
                           max_sigma=MAX_SIGMA)
    sub = bpa.reconstruct(points[keep], radii, normals=normals[keep], workers=workers)
    np.testing.assert_array_equal(mesh.faces, _mapped_back(sub, keep))
    np.testing.assert_array_equal(mesh.face_radius, sub.face_radius)
    assert mesh.stats.workers == sub.stats.workers == workers
    assert mesh.stats.low_confidence == len(points) - len(keep) > 0
    assert mesh.stats.as_dict()["low_confidence"] == mesh.stats.low_confidence
    assert mesh.vertices is points and mesh.normals.shape == points.shape


def test_left_out_points_are_in_no_face_though_they_would_be(cloud):
    points, normals, radii, sigma = cloud
    dropped = np.flatnonzero(sigma > MAX_SIGMA)
    full = bpa.reconstruct(points, radii, normals=normals, workers=1)
    assert np.isin(dropped, full.faces).mean() > 0.9   # on the surface: the full mesh uses them
    mesh = bpa.reconstruct(points, radii, normals=normals, workers=1, sigma=sigma,
                           max_sigma=MAX_SIGMA)
    assert not np.isin(dropped, mesh.faces).any()
    assert mesh.n_faces > 0.8 * full.n_faces


def test_the_guarantees_hold_among_the_kept_points(cloud):
    points, normals, radii, sigma = cloud
    keep = np.flatnonzero(sigma <= MAX_SIGMA)
    mesh = bpa.reconstruct(points, radii, normals=normals, workers=1, sigma=sigma,
                           max_sigma=MAX_SIGMA)
    report = edge_report(mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert mesh.stats.boundary_edge_count == report["boundary"]
    assert len(normal_disagreements(points, normals, mesh.faces)) == 0
    # empty balls among the kept points (sampled faces of each pass, the kept points re-indexed)
    local = np.full(len(points), -1)
    local[keep] = np.arange(len(keep))
    rng = np.random.default_rng(0)
    for r in radii:
        idx = np.flatnonzero(mesh.face_radius == r)
        pick = rng.choice(idx, size=min(300, len(idx)), replace=False)
        assert len(empty_ball_violations(points[keep], local[mesh.faces[pick]], r)) == 0


def test_estimated_normals_and_radius_rule_are_those_of_the_kept_points(cloud):
    points, _, _, sigma = cloud
    keep = np.flatnonzero(sigma <= MAX_SIGMA)
    centre = points.mean(axis=0)
    viewpoints = points + 0.5 * (points - centre)   # one viewer per point, outside the bunny
    mesh = bpa.reconstruct(points, viewpoints=viewpoints, workers=1, sigma=sigma,
                           max_sigma=MAX_SIGMA)
    sub = bpa.reconstruct(points[keep], viewpoints=viewpoints[keep], workers=1)
    assert mesh.stats.normals_estimated and mesh.stats.radii == sub.stats.radii
    np.testing.assert_array_equal(mesh.faces, _mapped_back(sub, keep))
    np.testing.assert_array_equal(mesh.normals[keep], sub.normals)
    left_out = np.setdiff1d(np.arange(len(points)), keep)
    assert np.isnan(mesh.normals[left_out]).all()   # no normal was estimated for them


def test_auto_radii_and_a_cloud_object_with_colours(cloud):
    points, normals, _, sigma = cloud
    keep = np.flatnonzero(sigma <= MAX_SIGMA)
    colours = np.random.default_rng(2).integers(0, 256, size=(len(points), 3), dtype=np.uint8)
    data = PointData(points=points, normals=normals, colors=colours)
    mesh = bpa.reconstruct(data, "auto", workers=1, sigma=sigma, max_sigma=MAX_SIGMA)
    sub = bpa.reconstruct(PointData(points=points[keep], normals=normals[keep],
                                    colors=colours[keep]), "auto", workers=1)
    assert mesh.stats.radii == sub.stats.radii
    np.testing.assert_array_equal(mesh.faces, _mapped_back(sub, keep))
    np.testing.assert_array_equal(mesh.colors, colours / 255.0)   # every caller point's colour
    np.testing.assert_array_equal(mesh.normals, bpa.reconstruct(data, 1.0, workers=1).normals)


def test_duplicates_among_the_kept_points_are_merged_and_counted_apart(cloud):
    points, normals, radii, sigma = cloud
    stacked = np.concatenate([points, points[:500]])
    stacked_sigma = np.concatenate([sigma, sigma[:500]])
    stacked_normals = np.concatenate([normals, normals[:500]])
    mesh = bpa.reconstruct(stacked, radii, normals=stacked_normals, workers=1,
                           sigma=stacked_sigma, max_sigma=MAX_SIGMA)
    kept_copies = int((sigma[:500] <= MAX_SIGMA).sum())
    assert mesh.stats.duplicates == kept_copies
    assert mesh.stats.low_confidence == int((stacked_sigma > MAX_SIGMA).sum())
    alone = bpa.reconstruct(points, radii, normals=normals, workers=1, sigma=sigma,
                            max_sigma=MAX_SIGMA)
    np.testing.assert_array_equal(mesh.faces, alone.faces)


def test_the_callers_arrays_are_not_modified(cloud):
    points, normals, radii, sigma = cloud
    before = [a.copy() for a in (points, normals, sigma)]
    bpa.reconstruct(points, radii, normals=normals, workers=1, sigma=sigma, max_sigma=MAX_SIGMA)
    for a, b in zip(before, (points, normals, sigma)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kept", [0, 2])
def test_too_few_kept_points_give_an_empty_mesh_that_says_why(kept):
    points = np.random.default_rng(4).uniform(size=(50, 3))
    sigma = np.full(50, 1.0)
    sigma[:kept] = 0.1
    mesh = bpa.reconstruct(points, 0.3, normals=np.tile([0.0, 0.0, 1.0], (50, 1)), sigma=sigma,
                           max_sigma=0.5)
    assert mesh.n_faces == 0 and mesh.stats.low_confidence == 50 - kept
    assert "left out" in mesh.stats.reason and "max_sigma = 0.5" in mesh.stats.reason


@pytest.mark.parametrize("sigma, error, match", [
    (np.ones(9), ValueError, r"sigma must have shape \(10,\)"),
    (np.ones((10, 1)), ValueError, r"sigma must have shape \(10,\)"),
    (np.r_[np.ones(9), np.nan], ValueError, r"sigma contains NaN or infinite values .*index 9"),
    (np.r_[np.inf, np.ones(9)], ValueError, r"sigma contains NaN or infinite values .*index 0"),
    (np.r_[np.ones(3), 0.0, np.ones(6)], ValueError, r"sigma must be > 0 .*index 3"),
    (np.r_[np.ones(3), -1.0, np.ones(6)], ValueError, r"sigma must be > 0 .*index 3"),
    (np.array(["1"] * 10), TypeError, "sigma must hold real numbers"),
    (np.ones(10, dtype=complex), TypeError, "sigma must hold real numbers"),
    ("0.1", TypeError, "sigma must be an array of real numbers"),
])
def test_bad_sigma_is_refused(sigma, error, match):
    points = np.random.default_rng(0).uniform(size=(10, 3))
    with pytest.raises(error, match=match):
        bpa.reconstruct(points, 0.5, sigma=sigma, max_sigma=1.0)
    with pytest.raises(error, match=match):   # refused on its own too, not only with a threshold
        bpa.reconstruct(points, 0.5, sigma=sigma)


@pytest.mark.parametrize("max_sigma, error, match", [
    (0.0, ValueError, "max_sigma must be a positive finite number, got 0.0"),
    (-1.0, ValueError, "max_sigma must be a positive finite number"),
    (float("nan"), ValueError, "max_sigma must be a positive finite number"),
    (float("inf"), ValueError, "max_sigma must be a positive finite number"),
    (True, TypeError, "max_sigma must be a positive number, got True"),
    ("0.1", TypeError, "max_sigma must be a positive number, got '0.1'"),
    ([0.1], TypeError, "max_sigma must be a positive number"),
])
def test_bad_max_sigma_is_refused(max_sigma, error, match):
    points = np.random.default_rng(0).uniform(size=(10, 3))
    with pytest.raises(error, match=match):
        bpa.reconstruct(points, 0.5, sigma=np.ones(10), max_sigma=max_sigma)


def test_max_sigma_without_sigma_is_refused_naming_both():
    points = np.random.default_rng(0).uniform(size=(10, 3))
    with pytest.raises(ValueError, match="max_sigma needs sigma"):
        bpa.reconstruct(points, 0.5, max_sigma=0.1)
