"""averaging.distributed.average_clouds on a LocalCluster of 2 worker processes: bit-for-bit
identical to averaging.average_clouds, through retries, ties and degenerate input."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

distributed = pytest.importorskip("distributed")

import averaging.distributed as dav  # noqa: E402
from averaging import average_clouds  # noqa: E402
from averaging._certainty import _uncertainty  # noqa: E402
from bpa import mean_spacing  # noqa: E402
from bpa.samples import sample_cloud  # noqa: E402


@pytest.fixture(scope="module")
def noisy():
    """Three bunny samples with Gaussian noise of 0.3·d(P) per axis, and their normals."""
    rng = np.random.default_rng(0)
    clouds, normals = [], []
    for seed, n in ((1, 40_000), (2, 30_000), (3, 35_000)):
        p, q = sample_cloud("bunny", n, seed=seed)
        clouds.append(p)
        normals.append(q)
    d = mean_spacing(clouds[0])
    return [p + rng.normal(scale=0.3 * d, size=p.shape) for p in clouds], normals


def _assert_identical(got, ref):
    np.testing.assert_array_equal(got.points, ref.points)
    np.testing.assert_array_equal(got.counts, ref.counts)
    if ref.normals is None:
        assert got.normals is None
    else:
        np.testing.assert_array_equal(got.normals, ref.normals)
    assert len(got.inverse) == len(ref.inverse)
    for gi, ri in zip(got.inverse, ref.inverse):
        np.testing.assert_array_equal(gi, ri)
    assert (got.method, got.region_size, got.max_shift, got.d_clouds, got.d_estimate,
            got.d_measured) == (ref.method, ref.region_size, ref.max_shift, ref.d_clouds,
                                ref.d_estimate, ref.d_measured)


def _naive_invariants(clouds, out):
    """Brute force, independent of both implementations: every output is the mean of its members,
    which are at most one per cloud and pairwise within max_shift."""
    members = {}
    for i, (c, inv) in enumerate(zip(clouds, out.inverse)):
        for j, o in enumerate(inv):
            members.setdefault(int(o), []).append((i, c[j]))
    assert sorted(members) == list(range(len(out.points)))
    for o, ms in members.items():
        assert len({i for i, _ in ms}) == len(ms)
        p = np.array([q for _, q in ms])
        assert np.abs(out.points[o] - p.mean(axis=0)).max() <= 1e-12
        assert np.sqrt(((p[:, None] - p[None]) ** 2).sum(-1)).max() <= out.max_shift


@pytest.mark.parametrize("method", ["match", "pairs"])
def test_identical_to_the_single_machine_call_on_two_and_three_noisy_clouds(client, noisy, method):
    clouds, normals = noisy
    for k, nrm in ((2, normals[:2]), (3, None)):
        ref = average_clouds(clouds[:k], normals=nrm, method=method)
        got, info = dav._average_clouds(clouds[:k], normals=nrm, method=method, client=client,
                                        tiles=5)
        _assert_identical(got, ref)
        # The tiles did the work: nothing went to the whole-cloud task.
        assert info["tiles"] == 5 and info["whole"] == []
    sub = [c[c[:, 0] < c[:, 0].min() + 0.01] for c in clouds[:2]]
    _naive_invariants(sub, dav.average_clouds(sub, method=method, client=client, tiles=3))


def test_a_million_points_identical_to_the_single_machine_call(client):
    """The issue's CI size: two noisy clouds of 500 k points, the default method and halo."""
    rng = np.random.default_rng(7)
    clouds = [sample_cloud("bunny", 500_000, seed=s)[0] for s in (11, 12)]
    d = mean_spacing(clouds[0])
    clouds = [p + rng.normal(scale=0.3 * d, size=p.shape) for p in clouds]
    ref = average_clouds(clouds)
    got, info = dav._average_clouds(clouds, client=client, tiles=4)
    _assert_identical(got, ref)
    assert info["whole"] == [] and len(got.points) > 600_000


def test_a_tiny_halo_forces_retries_and_the_result_stays_identical(client, noisy):
    clouds, normals = noisy
    ref = average_clouds(clouds[:2], normals=normals[:2])
    # One match radius (< 2): every tile's home points next to a cut start uncertain.
    got, info = dav._average_clouds(clouds[:2], normals=normals[:2], client=client, tiles=4,
                                    halo=1.0)
    _assert_identical(got, ref)
    assert all(s[0] == "boundary" for s in info["status"].values())
    assert all(s[-1] == "ok" for s in info["status"].values()) and info["whole"] == []
    assert max(info["attempts"].values()) > 1
    # No retries allowed: every tile goes to the whole-cloud task, still identical.
    got, info = dav._average_clouds(clouds[:2], normals=normals[:2], client=client, tiles=4,
                                    halo=1.0, retries=0)
    _assert_identical(got, ref)
    assert sorted(info["whole"]) == [0, 1, 2, 3]


def test_exact_ties_go_to_the_whole_cloud_task_and_stay_identical(client):
    # A lattice and its copy shifted by half a spacing: every nearest neighbour is tied, and a
    # tile's KD-tree may break the ties differently from the global one.
    g = np.stack(np.meshgrid(np.arange(60.0), np.arange(8.0), np.arange(4.0), indexing="ij"),
                 axis=-1).reshape(-1, 3)
    for method in ("match", "pairs"):
        clouds = [g, g + [0.5, 0.0, 0.0]]
        ref = average_clouds(clouds, method=method, region_size=1.0)
        got, info = dav._average_clouds(clouds, method=method, region_size=1.0, client=client,
                                        tiles=3)
        _assert_identical(got, ref)
        assert sorted(info["whole"]) == [0, 1, 2]
        assert all(s == ["tie"] for s in info["status"].values())


class _Now:
    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


def _value(x):
    if isinstance(x, _Now):
        return x.value
    return [_value(v) for v in x] if isinstance(x, list) else x


class _InProcess:
    """Runs every task at once in this process: enough of a Client for the driver's logic, so
    that hypothesis can try many inputs (the tests above cover the real cluster)."""

    def scatter(self, data, hash=True):
        return [_Now(v) for v in data]

    def submit(self, fn, *args, pure=None):
        return _Now(fn(*[_value(a) for a in args]))

    def map(self, fn, futures, pure=None):
        return [_Now(fn(f.value)) for f in futures]

    def gather(self, futures):
        return [f.result() for f in futures]

    def scheduler_info(self):
        return {"workers": {"a": None, "b": None}}


@settings(deadline=None, max_examples=60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 3), st.sampled_from(["match", "pairs"]),
       st.sampled_from([None, 4.0, 10.0]), st.integers(1, 6), st.sampled_from([0.5, 1.0, 8.0]),
       st.integers(0, 3))
def test_identical_on_random_clouds_with_exact_ties(seed, k, method, grid, tiles, halo, retries):
    """Random clouds, optionally on a coarse lattice (exact distance ties everywhere) and with
    duplicated points, cut into up to 6 tiles with halos down to half a match radius."""
    rng = np.random.default_rng(seed)
    clouds = []
    for _ in range(k):
        p = rng.random((int(rng.integers(1, 600)), 3)) * [4.0, 1.0, 1.0]
        if grid is not None:
            p = np.round(p * grid) / grid
        if len(p) > 3 and rng.random() < 0.3:
            p[: len(p) // 3] = p[len(p) // 3: 2 * (len(p) // 3)]
        clouds.append(p)
    kw = {"region_size": 0.1, "match_radius": float(rng.choice([0.1, 0.25, 0.4]))}
    ref = average_clouds(clouds, method=method, **kw)
    got, _ = dav._average_clouds(clouds, method=method, client=_InProcess(), tiles=tiles,
                                 halo=halo, retries=retries, **kw)
    _assert_identical(got, ref)


def test_a_tile_flags_lattice_ties_unless_it_holds_the_whole_clouds():
    """In-process, one tile: the lattice's ties are flagged; without the flags the tile would
    claim certainty for clusters that the tile's KD-tree may have formed differently."""
    g = np.stack(np.meshgrid(np.arange(16.0), np.arange(12.0), np.arange(6.0), indexing="ij"),
                 axis=-1).reshape(-1, 3)
    parts = [g, g + [0.5, 0.0, 0.0]]
    gids = [np.arange(len(g)), len(g) + np.arange(len(g))]
    homes = [np.ones(len(g), bool)] * 2
    r = dav._match_tile_task(parts, None, gids, homes, (-np.inf, np.inf), 2.0, 1.0, "pairs", 2,
                             False)
    assert r["info"]["status"] == "tie"
    r = dav._match_tile_task(parts, None, gids, homes, (-np.inf, np.inf), 2.0, 1.0, "pairs", 2,
                             True)
    assert r["info"]["status"] == "ok" and len(r["members"]) == 2 * len(g)


def test_the_replay_checks_itself():
    pts = np.array([[0.0, 0, 0], [0.1, 0, 0], [5.0, 0, 0]])
    cloud = np.array([0, 1, 1], np.int32)
    eu, ev = np.array([0]), np.array([1])
    empty = np.zeros(0, np.int64)
    unc, same = _uncertainty(pts, cloud, eu, ev, np.array([0, 0, 2]), np.zeros(3, np.uint8),
                                 empty, empty, 1.0)
    assert same and unc.tolist() == [0, 0, 0]
    # A label that the edges cannot produce is caught.
    _, same = _uncertainty(pts, cloud, eu, ev, np.array([0, 1, 0]), np.zeros(3, np.uint8),
                               empty, empty, 1.0)
    assert not same
    # Uncertainty crosses an edge that the certain side could accept, not one it must reject.
    unc, _ = _uncertainty(pts, cloud, np.array([0, 0]), np.array([1, 2]), np.array([0, 1, 2]),
                              np.array([1, 0, 0], np.uint8), empty, empty, 1.0)
    assert unc.tolist() == [1, 1, 0]


def test_degenerate_inputs(client, noisy):
    clouds, _ = noisy
    a = clouds[0][:3000]
    b = clouds[1][:2500]
    dup = a.copy()
    dup[::5] = dup[1::5]                      # coincident points within one cloud
    flat = a.copy()
    flat[:, 0] = 0.25                         # every point at one x: a single tile
    cases = [
        ([a, a[:1] + 1e-4], {}),               # a cloud with one point
        ([a[:1], b[:1]], {"region_size": 0.01}),
        ([a, b], {"tiles": 1}),                # all points in one tile
        ([flat, flat + [0, 1e-4, 0]], {}),
        ([dup, b], {}),
        ([a, a], {}),                          # identical clouds: coincident across clouds
    ]
    for clouds_, kw in cases:
        tiles = kw.pop("tiles", 4)
        for method in ("match", "pairs"):
            ref = average_clouds(clouds_, method=method, **kw)
            got = dav.average_clouds(clouds_, method=method, client=client, tiles=tiles, **kw)
            _assert_identical(got, ref)


def test_grid_is_still_offered_and_match_is_the_default(client, noisy):
    clouds, _ = noisy
    a, b = clouds[0][:5000], clouds[1][:5000]
    _assert_identical(dav.average_clouds([a, b], client=client, tiles=2), average_clouds([a, b]))
    _assert_identical(dav.average_clouds([a, b], method="grid", client=client, tiles=3),
                      average_clouds([a, b], method="grid"))


@pytest.mark.parametrize("kwargs, match", [
    ({"method": "nearest"}, "method must be one of"),
    ({"method": "grid", "match_radius": 0.1}, "match_radius applies to"),
    ({"origin": (0, 0, 0)}, "origin applies to method='grid' only"),
    ({"match_radius": -1.0}, "match_radius"),
    ({"region_size": 0.0}, "region_size"),
    ({"tiles": 0}, "tiles must be a positive integer"),
    ({"tiles": 2.5}, "tiles must be a positive integer"),
    ({"workers": 0}, "workers must be a positive integer"),
    ({"clouds": []}, "clouds is empty"),
    ({"clouds": [np.zeros((4, 2))]}, "clouds\\[0\\]"),
    ({"normals": [np.zeros((3, 3))]}, "normals"),
])
def test_validation(client, kwargs, match):
    kw = dict(kwargs)
    clouds = kw.pop("clouds", [np.random.default_rng(0).random((50, 3))])
    with pytest.raises(ValueError, match=match):
        dav.average_clouds(clouds, client=client, **kw)


def test_grid_averaging_is_identical_to_the_single_machine_call(client):
    a, na = sample_cloud("bunny", 120_000, seed=4)
    b, nb = sample_cloud("bunny", 90_000, seed=5)
    b = b + np.random.default_rng(0).normal(scale=2e-4, size=b.shape)
    for kw in ({}, {"region_size": 0.003, "origin": (0.001, -0.002, 0.0)}):
        ref = average_clouds([a, b], normals=[na, nb], method="grid", **kw)
        got = dav.average_clouds([a, b], normals=[na, nb], method="grid", client=client, tiles=7, **kw)
        np.testing.assert_array_equal(got.points, ref.points)
        np.testing.assert_array_equal(got.normals, ref.normals)
        np.testing.assert_array_equal(got.counts, ref.counts)
        for gi, ri in zip(got.inverse, ref.inverse):
            np.testing.assert_array_equal(gi, ri)
        assert (got.region_size, got.max_shift, got.d_clouds, got.d_estimate, got.d_measured) == \
            (ref.region_size, ref.max_shift, ref.d_clouds, ref.d_estimate, ref.d_measured)


def test_unknown_method_is_refused(client):
    p, _ = sample_cloud("bunny", 1_000, seed=0)
    with pytest.raises(ValueError, match="method must be one of"):
        dav.average_clouds([p], method="nearest", client=client)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_grid_refuses_cells_out_of_bounds_on_any_axis_before_any_tile(client, monkeypatch, axis):
    rng = np.random.default_rng(4)
    a = rng.random((300, 3))
    a[0, axis] = 1e17

    def no_tiles(*args, **kwargs):
        raise AssertionError("a tile was submitted")

    monkeypatch.setattr(client, "submit", no_tiles)
    with pytest.raises(ValueError, match=rf"region_size 0.01 is too small .*{'xyz'[axis]} reaches "
                                         r"1e\+19 cells"):
        dav.average_clouds([a, a + 1e-3], method="grid", region_size=0.01, client=client)


def test_match_refuses_more_coincident_copies_than_it_can_search(client):
    b = np.concatenate([np.random.default_rng(5).random((100, 3)), np.tile([0.5, 0.5, 0.5], (40_000, 1))])
    with pytest.raises(ValueError, match=r"clouds\[1\] holds 40,000 copies of the point \(0.5, 0.5, 0.5\)"):
        dav.average_clouds([b[:100], b], region_size=0.01, client=client)


@pytest.mark.parametrize("method", ["match", "grid"])
def test_inverse_variance_weights_are_identical_to_the_single_machine_call(client, noisy, method):
    clouds, normals = noisy
    rng = np.random.default_rng(5)
    sigma = [rng.uniform(0.01, 0.2, size=len(c)) for c in clouds[:2]]
    ref = average_clouds(clouds[:2], normals=normals[:2], sigma=sigma, method=method)
    got = dav.average_clouds(clouds[:2], normals=normals[:2], sigma=sigma, method=method,
                             client=client, tiles=4)
    _assert_identical(got, ref)
    np.testing.assert_array_equal(got.sigma, ref.sigma)
    plain = average_clouds(clouds[:2], normals=normals[:2], method=method)
    # The weights moved the merged points (and only those): the test can fail.
    assert not np.array_equal(plain.points, ref.points)
    np.testing.assert_array_equal(plain.counts, ref.counts)
