"""The empty-ball guarantee far from the origin, at every scale, and where float64 gives out.

Every mesh here is judged by the exact audit (:mod:`bpa.audit`: rigorous float64 filters and
rational arithmetic where they cannot decide), never by a float64 re-check of the kernels.
"""
from __future__ import annotations

import warnings
from fractions import Fraction

import numpy as np
import pytest

import bpa
import bpa.pivoting
from bpa._grid import GUARANTEED_EXTENT_RADII, bounds, local_origin, translated
from bpa._sweep import IN_MEMORY_BYTES_PER_POINT, SWEEP_BYTES_PER_POINT
from bpa._tiles import reconstruct_tile
from bpa.audit import empty_ball_check
from naive import edge_report
from surfaces import fibonacci_sphere, random_ellipsoid


def _audit(points, mesh):
    """The exact verdict on every face of ``mesh``: (violations, faces without a ball)."""
    report = empty_ball_check(points, mesh.faces, mesh.face_radius, sample=10**7)
    assert report["checked"] == mesh.n_faces
    return report["violations"], report["no_ball"]


@pytest.fixture(scope="module")
def sphere():
    points, normals = fibonacci_sphere(4000)
    mesh = bpa.reconstruct(points, normals=normals, workers=1)
    assert _audit(points, mesh) == (0, 0)
    return points, normals, mesh.n_faces


def test_local_origin_translation_is_exact_and_leaves_clouds_at_the_origin_alone():
    rng = np.random.default_rng(5)
    for _ in range(200):
        offset = rng.choice([-1.0, 1.0], 3) * 10.0 ** rng.uniform(-300, 300, 3)
        cloud = offset * (1.0 + rng.uniform(0.0, 1.0, (50, 3)))   # within a factor 2: shifted
        origin = local_origin(cloud.min(axis=0), cloud.max(axis=0))
        assert (origin != 0).all()
        moved = translated(cloud, origin)
        for x, o, d in zip(cloud.ravel(), np.tile(origin, 50), moved.ravel()):
            assert Fraction(float(x)) - Fraction(float(o)) == Fraction(float(d))
    # straddling zero, touching zero, or wider than a factor 2: left alone
    for lo, hi in (([-1.0, 0.0, 1.0], [1.0, 5.0, 2.5]), ([-3.0, -1e8, 1e-300], [-1.0, -4e7, 1.0])):
        assert not local_origin(np.array(lo), np.array(hi)).any()
    p = np.ones((4, 3))
    assert translated(p, np.zeros(3)) is p


def test_the_translated_box_is_the_box_translated():
    # bpa.reconstruct lays its grids from bounds(points) - origin, not from the bounds of the
    # translated cloud: the same values, since x - origin rounds monotonically in x
    rng = np.random.default_rng(8)
    for _ in range(300):
        offset = rng.choice([-1.0, 0.0, 1.0], 3) * 10.0 ** rng.uniform(-300, 300, 3)
        spread = 10.0 ** rng.uniform(-300, 300, 3)
        cloud = offset + spread * rng.uniform(-1.0, 1.0, (40, 3))
        cloud[rng.integers(0, 40, 5), rng.integers(0, 3, 5)] *= -0.0   # signed zeros
        lo, hi = bounds(cloud)
        for origin in (local_origin(lo, hi), rng.choice(cloud)):
            moved = translated(cloud, origin)
            mlo, mhi = bounds(moved)
            np.testing.assert_array_equal(mlo, lo - origin)
            np.testing.assert_array_equal(mhi, hi - origin)


@pytest.mark.parametrize("radius, offset", [
    (1e-3, 1e8),      # the reported case: offset / spacing = 1.9e12
    (1e-3, 1e10),     # 1.9e14
    (200.0, 1e13),    # 9e11, coordinates where float64 resolves only 0.002
    (1e-3, -3e9),     # the mirror image
])
def test_a_far_cloud_keeps_every_ball_empty(sphere, radius, offset):
    p, n, faces_at_origin = sphere
    q = p * radius + offset
    mesh = bpa.reconstruct(q, normals=n, workers=1)
    assert _audit(q, mesh) == (0, 0)
    assert mesh.n_faces >= 0.99 * faces_at_origin
    assert edge_report(mesh.faces)["nonmanifold"] == 0


def test_a_far_cloud_with_estimated_normals_and_two_radii_keeps_every_ball_empty(sphere):
    p, _, _ = sphere
    q = p * 1e-3 + np.array([1e8, -2e8, 5e7])
    mesh = bpa.reconstruct(q, workers=2)
    assert mesh.n_faces > 7000 and _audit(q, mesh) == (0, 0)
    r = mesh.stats.radii[0]
    two = bpa.reconstruct(q, [r, 1.6 * r], normals=mesh.normals, workers=2)
    assert _audit(q, two) == (0, 0)


def test_an_offset_cloud_meshes_bit_for_bit_as_its_exact_translate(sphere):
    p, n, _ = sphere
    q = p * 1e-3 + 1e10
    near = q - local_origin(q.min(axis=0), q.max(axis=0))   # exact: the same geometry
    r = (2.5 * 5.4e-5, 4.0 * 5.4e-5)
    for workers in (1, 2):
        far_mesh = bpa.reconstruct(q, r, normals=n, workers=workers)
        near_mesh = bpa.reconstruct(near, r, normals=n, workers=workers)
        np.testing.assert_array_equal(far_mesh.faces, near_mesh.faces)
    owned = q[:, 0] < 1e10 + 2e-4
    np.testing.assert_array_equal(reconstruct_tile(q, n, owned, r).faces,
                                  reconstruct_tile(near, n, owned, r).faces)


def test_the_out_of_core_sweep_measures_from_the_local_origin(monkeypatch):
    monkeypatch.setattr(bpa.pivoting, "_MIN_SLAB_POINTS", 3_000)
    p, n = random_ellipsoid(16_000, (8.0, 1.0, 1.0), np.random.default_rng(2))
    q = p * 1e-3 + 1e9
    near = q - local_origin(q.min(axis=0), q.max(axis=0))
    budget = len(q) * SWEEP_BYTES_PER_POINT + 2 * 4_000 * IN_MEMORY_BYTES_PER_POINT
    far_mesh = bpa.reconstruct(q, normals=n, workers=2, max_memory=budget)
    near_mesh = bpa.reconstruct(near, far_mesh.stats.radii, normals=n, workers=2,
                                max_memory=budget)
    assert far_mesh.stats.slabs >= 3
    np.testing.assert_array_equal(far_mesh.faces, near_mesh.faces)
    assert _audit(q, far_mesh) == (0, 0)


@pytest.mark.parametrize("k", [-30, 30])
def test_a_power_of_two_scale_gives_the_same_faces(sphere, k):
    p, n, _ = sphere
    r = 0.135
    ref = bpa.reconstruct(p, r, normals=n, workers=1)
    scaled = bpa.reconstruct(np.ldexp(p, k), np.ldexp(r, k), normals=n, workers=1)
    np.testing.assert_array_equal(ref.faces, scaled.faces)


@pytest.mark.parametrize("scale, offset", [(1e-9, 0.0), (1e-9, 1e-1), (1e9, 0.0), (1e9, 1e20)])
def test_every_scale_keeps_every_ball_empty(sphere, scale, offset):
    p, n, faces_at_origin = sphere
    q = p * scale + offset
    mesh = bpa.reconstruct(q, normals=n, workers=1)
    assert mesh.n_faces >= 0.99 * faces_at_origin
    assert _audit(q, mesh) == (0, 0)


def test_parts_far_apart_within_the_guaranteed_extent_keep_every_ball_empty(sphere):
    p, n, _ = sphere
    r = 0.135
    half = 0.45 * GUARANTEED_EXTENT_RADII * r       # the two parts 0.9e7 radii apart
    q = np.vstack([p + [-half, 0, 0], p + [half, 0.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mesh = bpa.reconstruct(q, r, normals=np.vstack([n, n]), workers=1)
    assert _audit(q, mesh) == (0, 0)
    assert mesh.n_faces >= 2 * 0.99 * 7996


def test_parts_farther_apart_than_the_guarantee_are_warned_of(sphere):
    p, n, _ = sphere
    q = np.vstack([p, p + [2e7, 0.0, 0.0]])
    with pytest.warns(RuntimeWarning, match=r"1\.48e\+08 times the ball radius 0\.135: beyond "
                                             r"1e\+07 radii float64 cannot guarantee"):
        bpa.reconstruct(q, 0.135, normals=np.vstack([n, n]), workers=1)


def test_a_cloud_that_float64_has_merged_says_so(sphere):
    p, n, _ = sphere
    q = p * 1e-3 + 1e14             # ulp 0.016: the 4000 points round onto one
    mesh = bpa.reconstruct(q, normals=n)
    assert mesh.n_faces == 0
    assert "all points coincide" in mesh.stats.reason
    assert "float64 resolves coordinates 1e+14 from the origin only to 0.0156" in mesh.stats.reason
    # an empty result of a well-resolved cloud does not blame float64
    small = bpa.reconstruct(p, 1e-3, normals=n)
    assert small.n_faces == 0 and small.stats.reason and "float64" not in small.stats.reason
