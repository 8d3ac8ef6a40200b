"""Degenerate inputs terminate, stay manifold, and say why when nothing can be built."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

import bpa
from naive import edge_report, empty_ball_violations
from surfaces import fibonacci_sphere

UP = np.array([0.0, 0.0, 1.0])


def planar_grid(side, spacing=1.0):
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), [0.0]), -1).reshape(-1, 3)
    return g * spacing


def test_coplanar_square_grid_is_a_full_manifold_sheet():
    points = planar_grid(12)
    mesh = bpa.reconstruct(points, 0.75, normals=np.tile(UP, (len(points), 1)))
    assert mesh.n_faces == 2 * 11 * 11  # every co-circular square split into two triangles
    report = edge_report(mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert report["boundary"] == 4 * 11
    assert len(empty_ball_violations(points, mesh.faces, 0.75)) == 0


def test_cospherical_cubic_lattice_terminates_and_stays_manifold():
    # every unit cube's eight corners lie on one sphere: the worst case for ties
    g = np.array(list(itertools.product(range(6), repeat=3)), dtype=np.float64)
    normals = g - g.mean(axis=0) + 1e-3
    for rho in (0.8, 1.0, 1.5):
        mesh = bpa.reconstruct(g, rho, normals=normals)
        report = edge_report(mesh.faces)
        assert report["nonmanifold"] == 0 and report["misoriented"] == 0
        assert len(empty_ball_violations(g, mesh.faces, rho)) == 0
    again = bpa.reconstruct(g, 1.0, normals=normals)
    np.testing.assert_array_equal(again.faces, bpa.reconstruct(g, 1.0, normals=normals).faces)


def test_cocircular_points_terminate():
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], 1)
    points = np.vstack([ring, [[0.0, 0.0, 0.0]]])
    mesh = bpa.reconstruct(points, 1.2, normals=np.tile(UP, (len(points), 1)))
    report = edge_report(mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert mesh.n_faces == 40  # a fan around the centre


def test_duplicated_points_are_skipped_not_fatal():
    points, normals = fibonacci_sphere(2000)
    doubled = np.vstack([points, points[:500]])
    mesh = bpa.reconstruct(doubled, normals=np.vstack([normals, normals[:500]]))
    report = edge_report(mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert mesh.n_faces > 3000


def test_all_points_identical_gives_an_empty_mesh_with_a_reason():
    mesh = bpa.reconstruct(np.ones((10, 3)), normals=np.tile(UP, (10, 1)))
    assert mesh.n_faces == 0
    assert "coincide" in mesh.stats.reason


def test_collinear_points_give_an_empty_mesh_with_a_reason():
    points = np.stack([np.arange(20.0), np.zeros(20), np.zeros(20)], 1)
    mesh = bpa.reconstruct(points, 2.0, normals=np.tile(UP, (20, 1)))
    assert mesh.n_faces == 0
    assert "no seed triangle" in mesh.stats.reason


def test_radius_smaller_than_every_spacing_gives_an_empty_mesh_with_a_reason():
    points = planar_grid(8)
    mesh = bpa.reconstruct(points, 0.2, normals=np.tile(UP, (len(points), 1)))
    assert mesh.n_faces == 0
    assert "smaller than half the mean point spacing" in mesh.stats.reason


def test_normals_that_disagree_with_every_triangle_give_no_seed():
    points = planar_grid(6)
    sideways = np.tile([1.0, 0.0, 0.0], (len(points), 1))
    mesh = bpa.reconstruct(points, 0.8, normals=sideways)
    assert mesh.n_faces == 0 and mesh.stats.reason


@pytest.mark.parametrize("points, match", [
    (np.zeros((5, 2)), r"points must have shape \(n, 3\)"),
    (np.zeros((2, 3)), "at least 3 points"),
    (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0]], float), "NaN or infinite"),
    (np.array([[0, 0, 0], [1, 0, 0], [np.inf, 0, 0]], float), "NaN or infinite"),
    ([[0, 0], [1, 1, 1]], "points must be an"),
])
def test_bad_points_are_rejected_by_name(points, match):
    with pytest.raises(ValueError, match=match):
        bpa.reconstruct(points, 1.0, normals=None)


def test_non_numeric_points_are_a_type_error():
    with pytest.raises(TypeError, match="points must"):
        bpa.reconstruct("cloud.ply")


@pytest.mark.parametrize("radii, match", [
    (0.0, "radii must be > 0"), (-1.0, "radii must be > 0"), ([1.0, 0.5], "strictly increasing"),
    ([], "at least one radius"), ([np.nan], "finite"),
])
def test_bad_radii_are_rejected_by_name(radii, match):
    points = planar_grid(4)
    with pytest.raises(ValueError, match=match):
        bpa.reconstruct(points, radii, normals=np.tile(UP, (16, 1)))


def test_bad_normals_are_rejected_by_name():
    points = planar_grid(4)
    with pytest.raises(ValueError, match=r"normals must have shape \(16, 3\)"):
        bpa.reconstruct(points, 1.0, normals=np.tile(UP, (15, 1)))
    zero = np.tile(UP, (16, 1))
    zero[3] = 0
    with pytest.raises(ValueError, match="row 3 has zero length"):
        bpa.reconstruct(points, 1.0, normals=zero)
    with pytest.raises(ValueError, match="radius_factor must be a positive"):
        bpa.reconstruct(points, normals=np.tile(UP, (16, 1)), radius_factor=0)
