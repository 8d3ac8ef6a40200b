"""bpa.audit against the brute-force references of tests/naive.py."""
from __future__ import annotations

import numpy as np

import bpa
from bpa.audit import edge_report, empty_ball_check, faces_with_nonempty_ball
from naive import edge_report as naive_edges, empty_ball_violations
from surfaces import fibonacci_sphere


def test_audit_matches_brute_force_on_a_good_and_a_spoiled_mesh():
    points, normals = fibonacci_sphere(1500)
    mesh = bpa.reconstruct(points, normals=normals)
    r = mesh.stats.radii[0]
    assert empty_ball_check(points, mesh.faces, r, sample=10**6) == {
        "checked": mesh.n_faces, "violations": 0, "no_ball": 0}
    # spoil it: a point pushed into some balls, faces flipped, one face repeated
    bad_points = points.copy()
    bad_points[0] *= 0.97
    flipped = mesh.faces.copy()
    flipped[:5] = flipped[:5, ::-1]
    spoiled = np.vstack([flipped, flipped[:1]])
    expected = set(empty_ball_violations(bad_points, mesh.faces, r).tolist())
    got = set(np.flatnonzero(faces_with_nonempty_ball(bad_points, mesh.faces, r)).tolist())
    assert got == expected and len(got) > 0
    mine, ref = edge_report(spoiled), naive_edges(spoiled)
    assert mine["boundary_edges"] == ref["boundary"]
    assert mine["non_manifold_edges"] == ref["nonmanifold"] > 0
    assert mine["misoriented_edges"] == ref["misoriented"] > 0


def test_candidate_radii_pass_a_face_empty_for_any_of_them():
    points, normals = fibonacci_sphere(1500)
    mesh = bpa.reconstruct(points, normals=normals)
    r = mesh.stats.radii[0]
    # much smaller than the circumradius: no ball at all; the right radius among others passes
    assert empty_ball_check(points, mesh.faces, (0.1 * r,), sample=500)["no_ball"] == 500
    assert empty_ball_check(points, mesh.faces, (0.1 * r, r), sample=500)["violations"] == 0
