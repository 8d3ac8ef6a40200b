"""The slab threads' regions stay in place: a front in several row ranges, and the kernels on it."""
from __future__ import annotations

import numpy as np
import pytest

import bpa
import bpa.pivoting
from bpa import _kernels as K
from bpa import _seam_kernels as S


@pytest.fixture(scope="module")
def cloud(slab_cloud):
    return slab_cloud


def _random_rows(rng, ranges, size):
    """Half-edge rows (size, 5) int32 whose live ``ranges`` link (HE_NEXT) only to live rows."""
    he = rng.integers(0, 1000, size=(size, 5)).astype(np.int32)
    live = np.concatenate([np.arange(lo, hi) for lo, hi in ranges])
    he[:, K.HE_NEXT] = -1
    links = rng.random(len(live)) < 0.7
    he[live[links], K.HE_NEXT] = rng.choice(live, size=int(links.sum()))
    he[:, K.HE_STATE] = rng.integers(0, 4, size=size)
    return he, live


def test_compact_copies_the_ranges_in_order_and_renumbers_every_link():
    rng = np.random.default_rng(0)
    ranges = [(40, 70), (0, 25), (90, 100)]      # in pass order, not in row order
    he, live = _random_rows(rng, ranges, 120)
    faces = rng.integers(0, 1000, size=(60, 3)).astype(np.int32)
    face_ranges = [(30, 40), (0, 12), (50, 55)]
    v_head = np.full(30, -1, np.int32)
    v_head[::2] = rng.choice(live, size=15)
    new_of = {int(e): t for t, e in enumerate(live)}   # the naive renumbering
    expect_he = he[live].copy()
    nxt = expect_he[:, K.HE_NEXT]
    expect_he[nxt >= 0, K.HE_NEXT] = [new_of[int(e)] for e in nxt[nxt >= 0]]
    expect_heads = np.array([new_of[int(e)] if e >= 0 else -1 for e in v_head], np.int32)
    he_out = np.full((len(live) + 5, 5), -7, np.int32)
    faces_out = np.full((30, 3), -7, np.int32)
    lo, hi = (np.array(x, np.int64) for x in zip(*ranges))
    flo, fhi = (np.array(x, np.int64) for x in zip(*face_ranges))
    before = he.copy()
    S.compact(he, faces, v_head, lo, hi, flo, fhi, he_out, faces_out)
    np.testing.assert_array_equal(he_out[:len(live)], expect_he)
    assert (he_out[len(live):] == -7).all()
    np.testing.assert_array_equal(v_head, expect_heads)
    np.testing.assert_array_equal(faces_out[:27],
                                  np.concatenate([faces[a:b] for a, b in face_ranges]))
    np.testing.assert_array_equal(he, before)    # the source is left as it was


def test_caller_faces_against_numpy():
    rng = np.random.default_rng(1)
    faces = rng.integers(0, 50, size=(40, 3)).astype(np.int32)
    order = rng.permutation(50).astype(np.int64)
    lo, hi = np.array([20, 0, 35], np.int64), np.array([30, 5, 35], np.int64)
    got = np.full((16, 3), -1, np.int64)
    S.caller_faces(faces, lo, hi, order, got[1:])
    np.testing.assert_array_equal(got[1:], order[np.concatenate([faces[20:30], faces[0:5]])])
    assert (got[0] == -1).all()


def test_to_absolute_shifts_the_links_and_the_heads_of_its_own_vertices_only():
    he = np.array([[0, 1, -1, 1, 2], [1, 2, 0, 3, 0], [2, 0, 1, 3, 1]], np.int32)
    v_head = np.array([5, 1, -1, 2, 0], np.int32)
    frozen = S.to_absolute(he, 2, 100, v_head, 1, 3, 1)
    np.testing.assert_array_equal(he[:, K.HE_NEXT], [-1, 100, 1])   # the third row is not its
    np.testing.assert_array_equal(v_head, [5, 101, -1, 2, 0])
    np.testing.assert_array_equal(frozen, [101])                     # nor is its FROZEN row


@pytest.mark.parametrize("offset", [0, 37])
@pytest.mark.parametrize("bound", [0, 1, 1000])
def test_to_absolute_finds_the_frozen_rows_of_its_region_against_numpy(offset, bound):
    # a bound short of the frozen rows (0, 1) still finds them all
    rng = np.random.default_rng(offset + bound)
    he, _ = _random_rows(rng, [(0, 60)], 60)
    he[rng.choice(60, 25, replace=False), K.HE_STATE] = K.FROZEN
    links = he[:, K.HE_NEXT].copy()
    v_head = rng.integers(-1, 60, size=20).astype(np.int32)
    heads = v_head.copy()
    got = S.to_absolute(he, 50, offset, v_head, 5, 15, bound)
    np.testing.assert_array_equal(got, offset + np.flatnonzero(he[:50, K.HE_STATE] == K.FROZEN))
    moved = links[:50] + np.where(links[:50] >= 0, offset, 0)
    np.testing.assert_array_equal(he[:50, K.HE_NEXT], moved)
    np.testing.assert_array_equal(he[50:, K.HE_NEXT], links[50:])
    expect = heads.copy()
    expect[5:15] += np.where(heads[5:15] >= 0, offset, 0).astype(np.int32)
    np.testing.assert_array_equal(v_head, expect)


def _front(he, queue_len=8):
    n = int(he[:, :2].max()) + 1
    return K.Front(faces=np.zeros((1, 3), np.int32), he=he, queue=np.empty(queue_len, np.int32),
                   v_head=np.full(n, -1, np.int32), v_used=np.zeros(n, np.bool_),
                   sc=np.zeros(K.NSC, np.int64), counters=np.zeros(K.NCOUNTERS, np.int64),
                   nb_ids=np.empty(8, np.int64), nb_d2=np.empty(8, np.float64))


def test_a_pass_over_ranges_queues_as_one_pass_over_the_rows_closed_up():
    rng = np.random.default_rng(2)
    ranges = [(50, 80), (0, 20), (100, 140)]
    he, live = _random_rows(rng, ranges, 150)
    f = _front(he.copy())
    f.sc[K.SC_QHEAD] = 6          # a ring buffer that wraps, and too short: it must grow
    f = bpa.pivoting._on_ranges(f, ranges, K.thaw)
    queued = f.queue[(f.sc[K.SC_QHEAD] + np.arange(f.sc[K.SC_QCOUNT])) % len(f.queue)]
    closed = _front(he[live].copy(), queue_len=len(live))
    closed.sc[K.SC_NHE] = len(live)
    K.thaw(closed)
    assert closed.sc[K.SC_QCOUNT] > 10
    np.testing.assert_array_equal(queued, live[closed.queue[:closed.sc[K.SC_QCOUNT]]])
    np.testing.assert_array_equal(f.he[live], closed.he)
    gaps = np.setdiff1d(np.arange(150), live)
    np.testing.assert_array_equal(f.he[gaps], he[gaps])   # rows between the ranges untouched


def _poisoned(in_place):
    """``_in_place`` that first fills every row of the shared arrays that no thread wrote with
    FROZEN half-edges 0→1 and faces (0, 1, 2): anything that reads those rows changes the mesh."""

    def poisoned(fronts, frozen, regions):
        faces_all, he_all, face_off = regions
        for w, f in enumerate(fronts):
            a, b = int(face_off[w]), int(face_off[w + 1])
            he_all[3 * a + int(f.sc[K.SC_NHE]):3 * b] = (0, 1, -1, K.FROZEN, 2)
            faces_all[a + int(f.sc[K.SC_NFACES]):b] = (0, 1, 2)
        return in_place(fronts, frozen, regions)

    return poisoned


@pytest.mark.parametrize("workers", [2, 3])
def test_rows_between_the_regions_are_never_read(cloud, small_slabs, monkeypatch, workers):
    points, normals, radii = cloud
    radii = (0.6 * radii[0], radii[0], radii[1])   # later passes append to the regions too
    ref = bpa.reconstruct(points, radii, normals=normals, workers=workers)
    monkeypatch.setattr(bpa.pivoting, "_in_place", _poisoned(bpa.pivoting._in_place))
    got = bpa.reconstruct(points, radii, normals=normals, workers=workers)
    np.testing.assert_array_equal(got.faces, ref.faces)
    np.testing.assert_array_equal(got.face_radius, ref.face_radius)
    assert got.stats.boundary_edge_count == ref.stats.boundary_edge_count
    # a poisoned edge that was pivoted or re-opened would show in the counters
    assert got.stats.rejections == ref.stats.rejections
    assert (got.stats.pivots, got.stats.reactivated) == (ref.stats.pivots, ref.stats.reactivated)


def test_later_passes_in_place_give_the_mesh_of_compacted_rows(cloud, small_slabs, monkeypatch):
    # asking for more room than the regions have left compacts the rows into new arrays
    # before each later pass; with room enough for every thread, the mesh is the same
    points, normals, radii = cloud
    radii = (0.6 * radii[0], radii[0], radii[1])
    compactions = []
    compact = bpa.pivoting.S.compact
    ref = bpa.reconstruct(points, radii, normals=normals, workers=2)
    monkeypatch.setattr(bpa.pivoting, "_LATER_FACES_PER_POINT", 2.0)
    monkeypatch.setattr(bpa.pivoting.S, "compact",
                        lambda *a: compactions.append(1) or compact(*a))
    got = bpa.reconstruct(points, radii, normals=normals, workers=2)
    assert compactions == [1, 1]
    np.testing.assert_array_equal(got.faces, ref.faces)
    np.testing.assert_array_equal(got.face_radius, ref.face_radius)
    assert got.stats.boundary_edge_count == ref.stats.boundary_edge_count


def _plane_with_triangles_across_the_cut():
    """A 200 x 120 grid plane (spacing 1, normals +z) and, above it, 48 lone triangles (side
    0.9) at x from 94 to 106 in steps of 0.25: whatever the cut of two slabs, some triangles
    have vertices on both sides, and only the stitch can seed them."""
    gx, gy = np.meshgrid(np.arange(200.0), np.arange(120.0), indexing="ij")
    plane = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    shape = np.array([[0.0, 0.0, 0.0], [0.9, 0.0, 0.0], [0.45, 0.8, 0.0]])
    lone = [shape + (94.0 + 0.25 * i, 10.0 * (i % 8), 10.0 + 10.0 * (i // 8)) for i in range(48)]
    points = np.concatenate([plane] + lone)
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    return points, normals, (1.0,)


def test_the_stitch_searches_only_the_cells_that_can_seed_and_finds_the_same(monkeypatch):
    points, normals, radii = _plane_with_triangles_across_the_cut()
    monkeypatch.setattr(bpa.pivoting, "_MIN_POINTS_PER_WORKER", 5_000)
    searched = []
    seed_cells = bpa.pivoting.S.seed_cells
    monkeypatch.setattr(bpa.pivoting.S, "seed_cells",
                        lambda *a: searched.append(seed_cells(*a)) or searched[-1])
    got = bpa.reconstruct(points, radii, normals=normals, workers=2)

    def every_cell(f, pts, nrm, rho, grid, owner, threads, progress, settled=None):   # before
        return bpa.pivoting.run(f, pts, nrm, rho, grid, owner, -1, 0, len(grid.cell_start) - 1,
                                progress)

    monkeypatch.setattr(bpa.pivoting, "_stitch", every_cell)
    ref = bpa.reconstruct(points, radii, normals=normals, workers=2)
    lone = np.arange(24_000, len(points))
    assert got.stats.workers == 2
    # every lone triangle is a face: those across the cut were seeded by the stitch, in the
    # few cells it searched (no thread can seed them)
    assert np.isin(got.faces, lone).any(axis=1).sum() == 48
    assert 0 < sum(len(c) for c in searched) < 48
    np.testing.assert_array_equal(got.faces, ref.faces)
    assert got.stats.seeds == ref.stats.seeds


@pytest.mark.parametrize("parts", [1, 2, 3, 7])
def test_split_cuts_ranges_into_parts_of_about_equal_rows_in_order(parts):
    ranges = [(500_000, 640_000), (0, 300_000), (900_000, 900_000), (700_000, 760_000)]
    got = bpa.pivoting._split(ranges, parts)
    assert len(got) == min(parts, 5)               # 500,000 rows: parts of 100,000 at least
    rows = np.concatenate([np.arange(lo, hi) for part in got for lo, hi in part])
    np.testing.assert_array_equal(rows, np.concatenate([np.arange(lo, hi) for lo, hi in ranges]))
    sizes = [sum(hi - lo for lo, hi in part) for part in got]
    assert max(sizes) - min(sizes) <= 1


def test_faces_gathered_by_several_threads_are_those_of_one(cloud, small_slabs, monkeypatch):
    points, normals, radii = cloud
    calls = []
    gather = bpa.pivoting.S.caller_faces
    monkeypatch.setattr(bpa.pivoting.S, "caller_faces", lambda *a: calls.append(1) or gather(*a))
    one = bpa.reconstruct(points, radii, normals=normals, workers=3)
    assert calls == [1]                            # 120,000 faces: one part
    monkeypatch.setattr(bpa.pivoting, "_split", lambda ranges, parts: _split_small(ranges, parts))
    several = bpa.reconstruct(points, radii, normals=normals, workers=3)
    assert len(calls) == 4
    np.testing.assert_array_equal(several.faces, one.faces)
    assert several.stats.boundary_edge_count == one.stats.boundary_edge_count


def _split_small(ranges, parts):
    """``bpa.pivoting._split`` without its least part size: rows cut into ``parts`` parts."""
    total = sum(hi - lo for lo, hi in ranges)
    bounds = [total * w // parts for w in range(parts + 1)]
    flat = np.concatenate([np.arange(lo, hi) for lo, hi in ranges])
    out = []
    for w in range(parts):
        rows = flat[bounds[w]:bounds[w + 1]]
        breaks = np.flatnonzero(np.diff(rows) != 1) + 1
        out.append([(int(r[0]), int(r[-1]) + 1) for r in np.split(rows, breaks) if len(r)])
    return out


def test_a_pass_over_ranges_in_small_pieces_queues_the_same(monkeypatch):
    rng = np.random.default_rng(3)
    ranges = [(50, 80), (0, 20), (100, 140)]
    he, _ = _random_rows(rng, ranges, 150)
    whole = bpa.pivoting._on_ranges(_front(he.copy(), queue_len=200), ranges, K.thaw)
    monkeypatch.setattr(bpa.pivoting, "_RANGE_PIECE", 7)
    pieces = bpa.pivoting._on_ranges(_front(he.copy(), queue_len=200), ranges, K.thaw)
    count = int(whole.sc[K.SC_QCOUNT])
    assert count > 10 and pieces.sc[K.SC_QCOUNT] == count
    np.testing.assert_array_equal(pieces.queue[:count], whole.queue[:count])
    np.testing.assert_array_equal(pieces.he, whole.he)
