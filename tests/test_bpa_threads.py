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
    # read off the glues of the copied fronts: the boundary of the faces
    assert grown.stats.boundary_edge_count == edge_report(grown.faces)["boundary"]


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
    assert small.stats.boundary_edge_count == edge_report(small.faces)["boundary"]
    _assert_guarantees(points, normals, small, radii)


@pytest.mark.parametrize("workers", [2, 3])
def test_cells_the_slab_threads_settled_are_cells_the_stitch_would_not_search(workers,
                                                                               small_slabs,
                                                                               monkeypatch):
    # merged noisy scans: hundreds of seed searches fail in the slab threads
    from bpa import _seam_kernels as S
    from bpa import _kernels as K
    from bpa.app.benchmarking import make_cloud

    points, normals, radii = make_cloud("five-scans", 60_000, seed=3)
    seen = []
    real = bpa.pivoting._stitch

    def stitch(f, pts, nrm, rho, grid, owner, threads, progress, settled=K.NO_SETTLED):
        ncells = len(grid.cell_start) - 1
        args = (pts, nrm, rho, grid, owner, f.v_used, 0, ncells, f.nb_ids)
        after = bpa.pivoting.run(f, pts, nrm, rho, grid, owner, -1, 0, 0, None)
        seen.append((int(settled.sum()), S.seed_cells(*args[:5], after.v_used, *args[6:], settled),
                     S.seed_cells(*args[:5], after.v_used, *args[6:], K.NO_SETTLED)))
        return real(after, pts, nrm, rho, grid, owner, threads, progress, settled)
    monkeypatch.setattr(bpa.pivoting, "_stitch", stitch)
    with_flags = bpa.reconstruct(points, radii[:1], normals=normals, workers=workers)
    n_settled, kept, kept_without = seen[0]
    assert n_settled > 10                      # the flags are set, and so the test can fail
    np.testing.assert_array_equal(kept, kept_without)
    monkeypatch.setattr(bpa.pivoting, "_stitch", lambda *a, settled=None: real(*a))
    plain = bpa.reconstruct(points, radii[:1], normals=normals, workers=workers)
    np.testing.assert_array_equal(with_flags.faces, plain.faces)


def test_a_cell_is_settled_only_when_its_failure_lasts_for_the_stitch():
    # three isolated groups, searched by "slab" 0 over every cell:
    #   a triangle with one corner given to slab 1: fails in slab 0, the stitch would find it;
    #   150 collinear points, each with more than SEED_MAX_NEIGHBOURS candidates: fails, but
    #   the stitch must look again (its nearest 100 may change);
    #   a lone pair: fails for good (the control: settled)
    from bpa import _kernels as K
    from bpa import _seam_kernels as S
    from bpa._config import SEED_MAX_NEIGHBOURS
    from bpa._front import new_front, run
    from bpa._grid import in_cell_order

    rho = 1.0
    # cells of side 2 from x = -1 (the cloud's lowest x, 0, less half a cell): the triangle's
    # apex lies in the cell beside its base's
    tri = np.array([[0.5, 0.0, 0.0], [0.9, 0.3, 0.0], [1.2, 0.0, 0.0]])
    line = np.c_[np.linspace(100.0, 100.5, SEED_MAX_NEIGHBOURS + 50), np.zeros((150, 2))]
    pair = np.array([[0.0, 100.0, 0.0], [0.4, 100.0, 0.0]])
    assert np.floor((tri[:, 0] + 1.0) / 2.0).tolist() == [0, 0, 1]
    points = np.vstack([tri, line, pair])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    owner_in = np.zeros(len(points), np.int8)
    owner_in[2] = 1                                   # the triangle's apex is slab 1's
    co = in_cell_order(points, normals, 2.0 * rho)
    owner = np.ascontiguousarray(owner_in[co.order])
    n = len(points)
    settled = np.zeros(len(co.grid.cell_start) - 1, np.bool_)
    f = new_front(np.full(n, -1, np.int32), np.zeros(n, np.bool_), n)._replace(settled=settled)
    f = run(f, co.points, co.rows, rho, co.grid, owner, 0, 0, len(settled), None)
    assert f.sc[K.SC_NFACES] == 0                     # slab 0 alone finds no seed anywhere
    cell_of = co.grid.point_cell                      # by sorted position
    position = np.argsort(co.order)
    assert not settled[cell_of[position[0]]]          # the triangle: a candidate was slab 1's
    assert not settled[cell_of[position[3]]]          # the line: too many candidates
    assert settled[cell_of[position[-1]]]             # the pair
    args = (co.points, co.rows, rho, co.grid, owner, f.v_used, 0, len(settled), f.nb_ids)
    np.testing.assert_array_equal(S.seed_cells(*args, settled), S.seed_cells(*args, K.NO_SETTLED))
