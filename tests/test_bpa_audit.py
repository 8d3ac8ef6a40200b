"""bpa.audit against the brute-force references of tests/naive.py."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import bpa
from bpa.audit import (boundary_edge_count, boundary_edges, edge_report, empty_ball_check,
                       faces_with_nonempty_ball)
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


def _naive_directed_boundary(faces):
    directed = [(int(f[i]), int(f[(i + 1) % 3])) for f in faces for i in range(3)]
    present = set(directed)
    return sum(1 for u, w in directed if (w, u) not in present)


def _naive_boundary_pairs(faces):
    uses = {}
    for f in np.asarray(faces, dtype=np.int64):
        for i in range(3):
            u, w = int(f[i]), int(f[(i + 1) % 3])
            uses[(min(u, w), max(u, w))] = uses.get((min(u, w), max(u, w)), 0) + 1
    return sorted(e for e, c in uses.items() if c == 1)


def test_edge_counts_match_brute_force_on_random_triangle_soups():
    # soups with repeated, flipped and degenerate faces (a vertex used twice) hit every branch
    rng = np.random.default_rng(3)
    for trial in range(200):
        n = int(rng.integers(3, 12))
        faces = rng.integers(0, n, size=(int(rng.integers(1, 25)), 3))
        if trial % 3 == 0:
            faces = np.vstack([faces, faces[:3], faces[:2, ::-1]])
        mine, ref = edge_report(faces), naive_edges(faces)
        assert (mine["boundary_edges"], mine["non_manifold_edges"], mine["misoriented_edges"]) == \
            (ref["boundary"], ref["nonmanifold"], ref["misoriented"])
        assert boundary_edges(faces).tolist() == [list(e) for e in _naive_boundary_pairs(faces)]
        assert boundary_edge_count(faces) == _naive_directed_boundary(faces)
        assert boundary_edge_count(faces, n) == _naive_directed_boundary(faces)


def test_mesh_boundary_edges_are_the_rims_of_the_holes():
    points, normals = fibonacci_sphere(1500)
    mesh = bpa.reconstruct(points, normals=normals)
    assert mesh.boundary_edges().shape == (0, 2) and mesh.stats.boundary_edge_count == 0
    open_mesh = bpa.Mesh(mesh.vertices, mesh.faces[3:], mesh.normals, mesh.stats, mesh.face_radius[3:])
    rims = open_mesh.boundary_edges()
    assert rims.dtype == np.int64 and rims.tolist() == [list(e) for e in _naive_boundary_pairs(mesh.faces[3:])]
    assert len(rims) == boundary_edge_count(mesh.faces[3:], len(points)) == edge_report(mesh.faces[3:])["boundary_edges"]


def test_edge_counts_refuse_bad_indices():
    with pytest.raises(ValueError, match="indices >= 0"):
        edge_report([[0, 1, -1]])
    with pytest.raises(ValueError, match="not below n_points"):
        boundary_edge_count([[0, 1, 5]], 5)
    assert boundary_edges(np.zeros((0, 3), int)).shape == (0, 2) and boundary_edge_count([]) == 0


_AUDIT_COMPILES = r"""
import numpy as np
from numba.core import event
from bpa.audit import edge_report
seen = []
class Listener(event.Listener):
    def on_start(self, ev):
        fn = ev.data["dispatcher"].py_func
        seen.append(f"{fn.__module__}.{fn.__qualname__}")
    def on_end(self, ev):
        pass
event.register("numba:compile", Listener())
edge_report(np.array([[0, 1, 2], [0, 2, 3]]))
for name in seen:
    print(name)
"""


def test_edge_report_compiles_each_kernel_once_and_no_np_full(tmp_path):
    """The audit's first call on a cold cache compiles its two kernels once each, and not
    Numba's ``np.full`` (a loop fills the labels: one library function fewer to compile)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    seen = subprocess.run([sys.executable, "-c", _AUDIT_COMPILES], capture_output=True, text=True,
                          env=env, check=True, timeout=600).stdout.split()
    ours = [k for k in seen if k.startswith("bpa.")]
    assert sorted(ours) == ["bpa.audit._directed_csr", "bpa.audit._edge_walk"]
    assert not [k for k in seen if "np_full" in k], seen
