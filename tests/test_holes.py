"""bpa.close_holes: loops found, filled, refined and faired; old faces never touched."""
from __future__ import annotations

import dataclasses
import doctest
import itertools
import warnings

import numpy as np
import pytest
import trimesh

import bpa
from bpa import _holes_kernels as HK
from bpa import holes
from bpa.holes import HoleClosing, boundary_loops, close_holes
from tests.naive import edge_report as naive_edge_report

R = 40.0


def _mesh(vertices, faces):
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    normals = vertices / np.maximum(np.linalg.norm(vertices, axis=1, keepdims=True), 1e-300)
    return bpa.Mesh(vertices, faces, normals, bpa.ReconstructionStats(), np.ones(len(faces)))


def _sphere(subdivisions=4):
    s = trimesh.creation.icosphere(subdivisions, radius=R)
    return np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int64)


def _holed_sphere(caps=((0.15,), (0.3,), (0.5,)), seed=0):
    """An icosphere with a cap of faces cut away around each of a few seeded directions."""
    v, f = _sphere()
    rng = np.random.default_rng(seed)
    centres = v[f].mean(axis=1) / R
    keep = np.ones(len(f), bool)
    for (angle,) in caps:
        d = rng.normal(size=3)
        keep &= centres @ (d / np.linalg.norm(d)) < np.cos(angle)
    return v, f[keep]


def _naive_boundary_half_edges(faces):
    directed = {(int(a), int(b)) for f in faces for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    return {e for e in directed if (e[1], e[0]) not in directed}


def test_sphere_with_holes_becomes_watertight_and_old_faces_stay():
    v, faces = _holed_sphere()
    mesh = _mesh(v, faces)
    before = (mesh.vertices.copy(), mesh.faces.copy())
    result = close_holes(mesh)
    assert isinstance(result, HoleClosing)
    assert len(result.closed) == 3 and result.left == ()
    assert result.watertight and result.boundary_edges == 0
    tm = result.mesh.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent
    report = naive_edge_report(result.mesh.faces)
    assert report["nonmanifold"] == 0 and report["boundary"] == 0
    # old vertices and old faces unchanged, in their order; the caller's mesh untouched
    assert np.array_equal(result.mesh.vertices[:len(v)], v)
    assert np.array_equal(result.mesh.faces[:len(faces)], faces)
    assert np.array_equal(mesh.vertices, before[0]) and np.array_equal(mesh.faces, before[1])
    assert result.faces_added == len(result.mesh.faces) - len(faces)
    assert result.vertices_added == len(result.mesh.vertices) - len(v) > 0
    # the new vertices follow the sphere's curvature (a flat patch over the largest cap, of
    # half-angle 0.5 rad, would dip to R cos 0.5 = 0.88 R)
    radii = np.linalg.norm(result.mesh.vertices[len(v):], axis=1)
    assert radii.min() > 0.97 * R and radii.max() < 1.01 * R
    assert abs(tm.volume - 4 / 3 * np.pi * R ** 3) < 0.01 * 4 / 3 * np.pi * R ** 3
    # new faces point outward like their neighbours; their normals are unit
    assert np.allclose(np.linalg.norm(result.mesh.normals[len(v):], axis=1), 1.0)
    assert (np.einsum("ij,ij->i", result.mesh.normals[len(v):], result.mesh.vertices[len(v):]) > 0).all()
    assert np.isnan(result.mesh.face_radius[len(faces):]).all()
    assert result.mesh.stats.boundary_edge_count == 0


def test_a_coloured_mesh_keeps_its_colours_and_the_patches_take_the_loops_colour():
    v, faces = _holed_sphere()
    # a colour that varies smoothly over the sphere: red with height, blue against it
    colors = np.stack([0.5 + 0.4 * v[:, 2] / R, np.full(len(v), 0.3), 0.5 - 0.4 * v[:, 2] / R], 1)
    mesh = dataclasses.replace(_mesh(v, faces), colors=colors)
    before = colors.copy()
    result = close_holes(mesh)
    got = result.mesh.colors
    assert got.shape == (len(result.mesh.vertices), 3)
    assert np.array_equal(got[:len(v)], colors) and np.array_equal(mesh.colors, before)
    new = got[len(v):]
    assert ((new >= 0) & (new <= 1)).all()
    # a patch interpolates the loop around it: near the colour of the surface it replaces
    expected = np.stack([0.5 + 0.4 * result.mesh.vertices[len(v):, 2] / R,
                         np.full(len(new), 0.3),
                         0.5 - 0.4 * result.mesh.vertices[len(v):, 2] / R], 1)
    assert np.abs(new - expected).max() < 0.05
    assert close_holes(_mesh(v, faces)).mesh.colors is None     # no colours: none added


def test_without_smoothing_new_vertices_stay_inside_the_sphere():
    v, faces = _holed_sphere()
    flat = close_holes(_mesh(v, faces), smooth=False)
    faired = close_holes(_mesh(v, faces))
    assert flat.watertight and np.array_equal(flat.mesh.faces, faired.mesh.faces)
    r_flat = np.linalg.norm(flat.mesh.vertices[len(v):], axis=1)
    r_faired = np.linalg.norm(faired.mesh.vertices[len(v):], axis=1)
    assert np.abs(r_faired - R).mean() < 0.25 * np.abs(r_flat - R).mean()


def _stretched_sphere_without_caps(directions=((1.0, 0.0, 0.0), (-0.6, 0.0, 0.8)), angle=0.6):
    """A latitude-longitude sphere of 24 rings and 96 segments (triangles about four times as
    long as they are wide, as a scan's are along its laser lines) with a cap of faces cut away
    around each direction; the unused vertices dropped."""
    s = trimesh.creation.uv_sphere(R, count=[24, 96])
    s.merge_vertices()
    v, f = np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int64)
    centres = v[f].mean(axis=1)
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    keep = np.ones(len(f), bool)
    for d in directions:
        keep &= centres @ (np.asarray(d) / np.linalg.norm(d)) < np.cos(angle)
    used = np.unique(f[keep])
    index = np.full(len(v), -1, np.int64)
    index[used] = np.arange(len(used))
    return v[used], index[f[keep]]


def test_patches_follow_the_sphere_where_the_triangles_are_long():
    # uniform weights tie each new vertex to the mean of its neighbours whatever their
    # distances, and dent the patches by up to 4.9 % of the radius here (1.3 % with the
    # cotangent Laplace-Beltrami operator, which measures the surface, not the tessellation)
    v, faces = _stretched_sphere_without_caps()
    result = close_holes(_mesh(v, faces), max_edges=500)
    assert result.watertight and len(result.closed) == 2
    radii = np.linalg.norm(result.mesh.vertices[len(v):], axis=1)
    assert len(radii) > 50
    assert np.abs(radii - R).max() < 0.025 * R
    assert np.abs(radii - R).mean() < 0.01 * R


def _naive_cotangent_laplacian(vertices, faces):
    """(n, n) dense: (L x)_i = Σ_j ½(cot α_ij + cot β_ij)(x_j − x_i) / (a third of the area of
    the faces at i), summed face by face."""
    n = len(vertices)
    weights, area = np.zeros((n, n)), np.zeros(n)
    for face in faces:
        for k in range(3):
            i, j, o = face[k], face[(k + 1) % 3], face[(k + 2) % 3]
            u, w = vertices[i] - vertices[o], vertices[j] - vertices[o]
            cot = np.dot(u, w) / np.linalg.norm(np.cross(u, w))
            weights[i, j] += cot / 2
            weights[j, i] += cot / 2
        a, b, c = vertices[face]
        area[face] += np.linalg.norm(np.cross(b - a, c - a)) / 6
    return (weights - np.diag(weights.sum(axis=1))) / area[:, None]


def test_fairing_operator_matches_a_naive_cotangent_bilaplacian():
    # a jittered icosphere: no obtuse or sliver corner reaches the weights' clipping
    s = trimesh.creation.icosphere(1, radius=R)
    rng = np.random.default_rng(3)
    v = np.asarray(s.vertices) * (1 + 0.05 * rng.standard_normal((len(s.vertices), 1)))
    f = np.asarray(s.faces, np.int64)
    new = np.array([0, 5, 17])
    laplacian = _naive_cotangent_laplacian(v, f)
    expected = (laplacian @ laplacian)[new]
    got = holes._bilaplacian(v, f, new).toarray()
    assert np.allclose(got, expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max())


def test_a_straight_rim_makes_flat_faces_that_do_not_fold_the_patch():
    # a rectangular hole in a flat grid: its rim runs straight, so its least-area triangulation
    # has a face of zero area (three corners on a line), whose infinite cotangents folded the
    # patch out to 190 grid steps away
    n = 21
    v = np.array([(i, j, 0.0) for i in range(n) for j in range(n)], np.float64)
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            if not (7 <= i < 13 and 8 <= j < 12):            # the hole: 6 x 4 cells
                a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
                faces += [[a, b, c], [a, c, d]]
    mesh = bpa.Mesh(v, np.array(faces, np.int64), np.tile([0.0, 0.0, 1.0], (len(v), 1)),
                    bpa.ReconstructionStats(), np.ones(len(faces)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = close_holes(mesh, max_edges=30)             # the hole, not the grid's rim
    assert len(result.closed) == 1 and len(result.left) == 1
    new = result.mesh.vertices[len(v):]
    assert len(new) > 5 and np.isfinite(new).all()
    assert np.abs(new[:, 2]).max() < 1e-9                    # a flat rim gives a flat patch
    assert new[:, 0].min() > 7 and new[:, 0].max() < 13
    assert new[:, 1].min() > 8 and new[:, 1].max() < 12
    added = result.mesh.faces[len(faces):]
    p = result.mesh.vertices
    turn = np.cross(p[added[:, 1]] - p[added[:, 0]], p[added[:, 2]] - p[added[:, 0]])[:, 2]
    assert (turn <= 1e-9).all() or (turn >= -1e-9).all()     # no face folded over the others


def test_three_edge_loop_gets_back_the_face_that_was_removed():
    v, f = _sphere(2)
    removed = f[7]
    result = close_holes(_mesh(v, np.delete(f, 7, axis=0)))
    assert result.watertight and result.faces_added == 1 and result.vertices_added == 0
    new = result.mesh.faces[-1]
    rotations = [np.roll(removed, s) for s in range(3)]
    assert any(np.array_equal(new, r) for r in rotations)


def test_figure_eight_boundary_two_holes_at_one_vertex():
    v, f = _sphere(2)
    # two faces that share exactly one vertex: their holes meet at it
    pair = next((i, j) for i, j in itertools.combinations(range(len(f)), 2)
                if len(set(f[i]) & set(f[j])) == 1)
    faces = np.delete(f, pair, axis=0)
    mesh = _mesh(v, faces)
    loops = boundary_loops(mesh)
    assert sorted(len(loop) for loop in loops) == [3, 3]
    shared = set(f[pair[0]]) & set(f[pair[1]])
    assert all(shared <= set(loop.tolist()) for loop in loops)
    result = close_holes(mesh)
    assert result.watertight and len(result.closed) == 2
    tm = result.mesh.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent


def test_loop_larger_than_max_edges_is_left_and_reported():
    v, faces = _holed_sphere(caps=((0.5,),))
    mesh = _mesh(v, faces)
    k = len(boundary_loops(mesh)[0])
    result = close_holes(mesh, max_edges=k - 1)
    assert result.closed == () and len(result.left) == 1 and len(result.left[0]) == k
    assert f"more than max_edges={k - 1}" in result.left_reasons[0]
    assert not result.watertight and result.boundary_edges == k and result.faces_added == 0
    assert np.array_equal(result.mesh.faces, faces)
    assert close_holes(mesh, max_edges=k).watertight


def test_lone_triangle_is_not_glued_onto_itself():
    result = close_holes(_mesh(np.eye(3), [[0, 1, 2]]))
    assert result.closed == () and "lone face" in result.left_reasons[0]
    assert not result.watertight and result.faces_added == 0


def test_open_surface_rim_is_closed_as_a_loop():
    # a square of 4 triangles around a centre vertex: one loop of 4 edges
    v = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0.2]]
    faces = [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
    result = close_holes(_mesh(v, faces))
    assert result.watertight and len(result.closed) == 1
    assert result.mesh.to_trimesh().is_winding_consistent


def test_boundary_loops_match_naive_boundary_edges():
    v, faces = _holed_sphere(seed=3)
    loops = boundary_loops(_mesh(v, faces))
    walked = {(int(l[i]), int(l[(i + 1) % len(l)])) for l in loops for i in range(len(l))}
    assert walked == _naive_boundary_half_edges(faces)
    assert sum(len(l) for l in loops) == len(walked)


def _naive_min_area(points, polygon):
    """Least total area over every triangulation of a small polygon (enumerated)."""
    def area(a, b, c):
        return 0.5 * np.linalg.norm(np.cross(points[b] - points[a], points[c] - points[a]))

    def best(i, j):
        if j - i < 2:
            return 0.0
        return min(best(i, m) + best(m, j) + area(polygon[i], polygon[m], polygon[j])
                   for m in range(i + 1, j))
    return best(0, len(polygon) - 1)


@pytest.mark.parametrize("seed", range(4))
def test_min_area_triangulation_against_enumeration(seed):
    rng = np.random.default_rng(seed)
    k = 7
    angle = np.sort(rng.uniform(0, 2 * np.pi, k))
    points = np.stack([np.cos(angle), np.sin(angle), rng.normal(scale=0.3, size=k)], 1)
    polygon = np.arange(k, dtype=np.int64)
    tris = HK._min_area_triangulation(points, polygon, np.zeros((k, k), bool))
    assert tris.shape == (k - 2, 3)
    got = sum(0.5 * np.linalg.norm(np.cross(points[b] - points[a], points[c] - points[a]))
              for a, b, c in tris)
    assert got == pytest.approx(_naive_min_area(points, polygon), rel=1e-12)
    # every polygon edge is used once, in the polygon's direction
    directed = {(a, b) for t in tris for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    assert all((i, (i + 1) % k) in directed for i in range(k - 1)) and (0, k - 1) not in directed


def test_forbidden_chords_are_avoided():
    k = 5
    angle = np.linspace(0, 2 * np.pi, k, endpoint=False)
    points = np.stack([np.cos(angle), np.sin(angle), np.zeros(k)], 1)
    forbidden = np.zeros((k, k), bool)
    for i, j in itertools.combinations(range(k), 2):
        if (j - i) % k not in (1, k - 1) and 2 not in (i, j):
            forbidden[i, j] = forbidden[j, i] = True     # only chords from corner 2 allowed
    tris = HK._min_area_triangulation(points, np.arange(k, dtype=np.int64), forbidden)
    assert all(2 in t for t in tris.tolist())
    forbidden[:] = True
    assert HK._min_area_triangulation(points, np.arange(k, dtype=np.int64), forbidden).shape == (0, 3)


def test_reconstructed_mesh_holes_close_without_breaking_it():
    rng = np.random.default_rng(5)
    p = rng.normal(size=(3000, 3))
    p = R * p / np.linalg.norm(p, axis=1, keepdims=True)
    mesh = bpa.reconstruct(p, radii=[0.9 * bpa.mean_spacing(p)], normals=p / R)
    assert mesh.stats.boundary_edge_count > 0
    result = close_holes(mesh, max_edges=60)
    assert np.array_equal(result.mesh.faces[:mesh.n_faces], mesh.faces)
    report = naive_edge_report(result.mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0
    assert result.boundary_edges < mesh.stats.boundary_edge_count
    assert len(result.closed) > 0


@pytest.mark.parametrize("bad, error, match", [
    ("mesh", TypeError, "mesh must be a bpa.Mesh"),
    (2, ValueError, "max_edges must be at least 3"),
    (True, TypeError, "max_edges must be an integer"),
    (3.5, TypeError, "max_edges must be an integer"),
])
def test_bad_arguments(bad, error, match):
    v, f = _sphere(1)
    mesh = _mesh(v, f[1:])
    with pytest.raises(error, match=match):
        close_holes(bad if bad == "mesh" else mesh, **({} if bad == "mesh" else {"max_edges": bad}))


@pytest.mark.parametrize("faces, match", [
    ([[0, 1, 2], [0, 1, 3]], "not oriented and edge-manifold"),
    ([[0, 1, 1]], "repeat a vertex"),
    ([[0, 1, 9]], "outside 0..3"),
    ([[0.0, 1.0, 2.0]], "array of integers"),
])
def test_bad_faces(faces, match):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    mesh = bpa.Mesh(v, np.asarray(faces), v, bpa.ReconstructionStats(), np.ones(len(faces)))
    with pytest.raises(ValueError, match=match):
        close_holes(mesh)


def test_non_finite_vertices():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], float)
    with pytest.raises(ValueError, match="NaN or infinite"):
        close_holes(bpa.Mesh(v, np.array([[0, 1, 2]]), v, bpa.ReconstructionStats(), np.ones(1)))


def test_docstring_example():
    result = doctest.testmod(holes, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize("name", ["bunny", "spot"])
def test_ball_pivoting_mesh_becomes_watertight(name):
    from bpa.samples import sample_cloud

    points, normals = sample_cloud(name, 30_000, seed=0)
    mesh = bpa.reconstruct(points, normals=normals)
    assert mesh.stats.boundary_edge_count > 0
    result = close_holes(mesh)
    assert result.watertight and result.left == ()
    tm = result.mesh.to_trimesh(drop_unused=True)
    assert tm.is_watertight and tm.is_winding_consistent
    assert np.array_equal(result.mesh.faces[:mesh.n_faces], mesh.faces)
    assert np.array_equal(result.mesh.vertices[:len(points)], mesh.vertices)


def test_patches_of_ball_pivoting_holes_lie_on_the_true_surface():
    # spot: its holes are the reconstruction's, not the mesh's (the bunny's base is open in
    # the bundled mesh itself, where a patch meets no true surface)
    from bpa.samples import mesh_path, sample_cloud

    points, normals = sample_cloud("spot", 30_000, seed=0)
    result = close_holes(bpa.reconstruct(points, normals=normals))
    truth = trimesh.load(mesh_path("spot"), process=False, force="mesh")
    new = result.mesh.vertices[len(points):]
    assert len(new) > 500
    _, distance, _ = trimesh.proximity.closest_point(truth, new)
    size = float(truth.extents.max())
    assert np.median(distance) < 0.0005 * size and distance.max() < 0.01 * size


def test_loop_whose_every_chord_is_taken_gets_a_fan():
    # Ball-Pivoting on fandisk leaves a four-edge hole whose two diagonals are both edges of
    # the mesh already: no triangulation over its corners keeps the mesh edge-manifold
    from bpa.samples import sample_cloud

    points, normals = sample_cloud("fandisk", 30_000, seed=0)
    mesh = bpa.reconstruct(points, normals=normals)
    loops = boundary_loops(mesh)
    n = len(points)
    edges = {tuple(sorted(e)) for f in mesh.faces.tolist() for e in zip(f, f[1:] + f[:1])}
    blocked = [l for l in loops if len(l) == 4
               and {tuple(sorted((int(l[0]), int(l[2])))), tuple(sorted((int(l[1]), int(l[3]))))} <= edges]
    assert blocked, "the fixture lost its blocked loop"
    result = close_holes(mesh)
    assert result.watertight and result.left == ()
    report = naive_edge_report(result.mesh.faces)
    assert report["nonmanifold"] == 0 and report["boundary"] == 0
    assert result.vertices_added > 0 and len(result.mesh.vertices) > n
