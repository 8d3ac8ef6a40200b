"""Hostile clouds for the Ball-Pivoting core: far-apart parts, coincident points, duplicates.

Cases that once corrupted the heap run in a subprocess, so that a crash fails the test instead
of taking the test run down with it.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import bpa
from naive import edge_report
from surfaces import fibonacci_sphere


def run_isolated(code: str, timeout: float = 240.0) -> str:
    """Run ``code`` in a fresh interpreter; fail on a crash, return its stdout."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert "free(" not in proc.stderr and "corruption" not in proc.stderr, proc.stderr[-2000:]
    return proc.stdout


_SPHERES = """
import numpy as np, bpa
rng = np.random.default_rng(0)
p = rng.normal(size=(3000, 3)); p /= np.linalg.norm(p, axis=1, keepdims=True)
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_two_spheres_far_apart_along_one_axis_keep_both_meshes(workers):
    # 5e8 / (2 * 0.1) = 2.5e9 cells along x: more than an int32 cell coordinate holds
    out = run_isolated(_SPHERES + f"""
one = bpa.reconstruct(p, 0.1, normals=p, workers=1)
m = bpa.reconstruct(np.vstack([p, p + [5e8, 0, 0]]), 0.1, normals=np.vstack([p, p]),
                    workers={workers})
far = (m.faces >= 3000).all(axis=1).sum()
near = (m.faces < 3000).all(axis=1).sum()
print(len(one.faces), near, far, len(m.faces))
""")
    single, near, far, total = map(int, out.split())
    assert near + far == total
    assert near >= 0.99 * single and far >= 0.99 * single


def test_stray_point_far_from_a_small_patch_does_not_hide_the_patch():
    out = run_isolated(_SPHERES + """
pts = np.vstack([[0.0, 0.0, 0.0], 0.1 * p + [4.3e8, 0, 0]])
nrm = np.vstack([[1.0, 0.0, 0.0], p])
alone = bpa.reconstruct(0.1 * p + [4.3e8, 0, 0], 0.01, normals=p, workers=1)
m = bpa.reconstruct(pts, 0.01, normals=nrm, workers=4)
print(len(alone.faces), len(m.faces))
""")
    alone, got = map(int, out.split())
    assert alone > 5000 and got >= 0.99 * alone


def test_a_grid_of_more_than_2_62_cells_is_refused_with_the_extent():
    p, n = fibonacci_sphere(200)
    far = np.vstack([p, [[1e15, 1e15, 1e15]], [[-1e15, 2e15, -3e15]]])
    nrm = np.vstack([n, [[1.0, 0, 0]], [[1.0, 0, 0]]])
    with pytest.raises(ValueError, match=r"the cloud spans 1e\+16 cells along x, .* along z \(cells of side 2 \* radius = 0.2"):
        bpa.reconstruct(far, 0.1, normals=nrm)


def test_an_extent_beyond_int64_cells_along_one_axis_is_refused_not_wrapped():
    # 1e18 / 2e-9 = 5e26 cells along x: an int64 count would wrap to a one-cell grid
    p, n = fibonacci_sphere(200)
    far = np.vstack([p, [[1e18, 0.0, 0.0]]])
    with pytest.raises(ValueError, match=r"the cloud spans 5e\+26 cells along x, "):
        bpa.reconstruct(far, 1e-9, normals=np.vstack([n, [[1.0, 0, 0]]]))


# --- coincident points: d(P) and normals stay O(n log n) whatever the copies -----------------

def test_two_million_coincident_points_get_an_answer_in_seconds():
    code = """
import time, numpy as np, bpa
z = np.zeros((2_000_000, 3))
bpa.mean_spacing(z[:10]); bpa.reconstruct(z[:10])              # compile / load the kernels
t = time.perf_counter(); d = bpa.mean_spacing(z); t_d = time.perf_counter() - t
t = time.perf_counter(); m = bpa.reconstruct(z); t_r = time.perf_counter() - t
print(d, len(m.faces), m.stats.duplicates, round(t_d, 2), round(t_r, 2))
print(m.stats.reason)
"""
    try:
        out = run_isolated(code, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("2,000,000 coincident points: no answer within 120 s")
    first, reason = out.strip().splitlines()
    d, faces, dups, t_d, t_r = first.split()
    assert float(d) == 0.0 and int(faces) == 0 and int(dups) == 1_999_999
    assert float(t_d) < 60 and float(t_r) < 60      # measured: about 0.3 s and 1 s
    assert reason.startswith("all points coincide")


def test_many_copies_of_some_points_keep_spacing_exact_and_fast():
    from naive import nearest_neighbour_distances as brute

    p, _ = fibonacci_sphere(300)
    cloud = np.vstack([p, np.repeat(p[:3], 40_000, axis=0), [[-0.0, 2.0, 0.0], [0.0, 2.0, -0.0]]])
    small = np.vstack([p, np.repeat(p[:3], 4, axis=0), [[-0.0, 2.0, 0.0], [0.0, 2.0, -0.0]]])
    t = time.perf_counter()
    d = bpa.mean_spacing(cloud)
    nn = bpa.spacing.nearest_neighbour_distances(cloud)
    assert time.perf_counter() - t < 20                 # was 12 s per 40,000 copies
    expected = brute(small)
    assert expected[:3].min() == 0.0 and expected[-2:].max() == 0.0   # 0.0 and -0.0: one point
    np.testing.assert_array_equal(nn[:300], expected[:300])
    assert (nn[300:] == 0.0).all()
    import math
    assert d == math.fsum(expected[3:300]) / len(cloud)


def test_normals_of_a_point_with_many_copies_are_fitted_once():
    p, n = fibonacci_sphere(2000)
    cloud = np.vstack([p, np.repeat(p[:1], 200_000, axis=0)])
    t = time.perf_counter()
    est = bpa.estimate_normals(cloud)
    assert time.perf_counter() - t < 20
    np.testing.assert_array_equal(est[:2000], bpa.estimate_normals(p))
    assert (est[2000:] == est[0]).all()


# --- duplicates: merged into their first occurrence -----------------------------------------

def test_a_cloud_stacked_on_itself_gives_the_mesh_of_the_cloud():
    p, n = fibonacci_sphere(2000)
    alone = bpa.reconstruct(p, normals=n, workers=1)
    stacked = bpa.reconstruct(np.vstack([p, p]), normals=np.vstack([n, -n]), workers=1)
    assert stacked.stats.reason == "" and stacked.stats.duplicates == 2000
    np.testing.assert_array_equal(stacked.faces, alone.faces)      # first occurrences
    np.testing.assert_array_equal(stacked.normals[2000:], -alone.normals)   # the caller's rows
    assert stacked.stats.as_dict()["duplicates"] == 2000


def test_duplicates_in_any_order_index_their_first_occurrence():
    p, n = fibonacci_sphere(1500)
    rng = np.random.default_rng(5)
    rows = rng.permutation(np.concatenate([np.arange(1500)] * 3))
    mesh = bpa.reconstruct(p[rows], normals=n[rows], workers=1)
    first = {}
    for i, r in enumerate(rows):
        first.setdefault(r, i)
    firsts = np.array(sorted(first.values()))
    assert np.isin(mesh.faces, firsts).all()
    distinct = bpa.reconstruct(p[rows[firsts]], normals=n[rows[firsts]], workers=1)
    np.testing.assert_array_equal(mesh.faces, firsts[distinct.faces])
    report = edge_report(mesh.faces)
    assert report["nonmanifold"] == 0 and report["misoriented"] == 0


def test_sixteen_copies_of_each_point_estimate_the_normals_of_one():
    p, n = fibonacci_sphere(3000)
    once = bpa.estimate_normals(p)
    many = bpa.estimate_normals(np.repeat(p, 16, axis=0))
    np.testing.assert_array_equal(many, np.repeat(once, 16, axis=0))
    assert (np.einsum("ij,ij->i", many, np.repeat(n, 16, axis=0)) > np.cos(np.radians(30))).mean() > 0.99
    mesh = bpa.reconstruct(np.repeat(p, 16, axis=0), workers=1)
    np.testing.assert_array_equal(mesh.faces // 16 * 16, mesh.faces)     # first of each run
    assert mesh.n_faces == bpa.reconstruct(p, workers=1).n_faces


def test_copies_are_turned_toward_their_own_viewers():
    p, _ = fibonacci_sphere(1000)
    cloud = np.vstack([p, p])
    views = np.vstack([p * 3.0, -p * 3.0])         # outside for the first copies, inside after
    est = bpa.estimate_normals(cloud, viewpoints=views)
    np.testing.assert_array_equal(est[1000:], -est[:1000])
    assert (np.einsum("ij,ij->i", est[:1000], p) > 0).all()


def test_too_few_distinct_points_say_so():
    cloud = np.vstack([np.zeros((5, 3)), np.ones((4, 3))])
    mesh = bpa.reconstruct(cloud)
    assert mesh.n_faces == 0 and mesh.normals.shape == (9, 3)
    assert mesh.stats.reason == "only 2 distinct points: no triangle can be formed (7 exact duplicate points merged)"
    assert bpa.reconstruct(np.ones((10, 3)), 0.5).stats.reason.startswith(
        "all points coincide: no triangle can be formed")


def test_an_unaddressable_grid_is_refused_before_the_normals_are_estimated(monkeypatch):
    import bpa.pivoting

    def no_normals(*args, **kwargs):
        raise AssertionError("normals estimated before the grid was checked")

    monkeypatch.setattr(bpa.pivoting, "_estimated", no_normals)
    p, _ = fibonacci_sphere(200)
    far = np.vstack([p, [[1e15, 1e15, 1e15]], [[-1e15, 2e15, -3e15]]])
    with pytest.raises(ValueError, match=r"the cloud spans 1e\+16 cells along x"):
        bpa.reconstruct(far, [0.1, 0.2])
