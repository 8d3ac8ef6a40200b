"""Benchmarks of the averaging package: d(P) and average_clouds at 1 M and 10 M points.

CI: ``python -m pytest benchmarks/bench_averaging.py --benchmark-disable`` (10 k points, a smoke
test). Full: ``BPA_BENCH_FULL=1 python -m pytest benchmarks/bench_averaging.py --benchmark-only``.
"""
from __future__ import annotations

import numpy as np
import pytest

from benchconf import report, sizes  # benchmarks/ is on sys.path (rootdir conftest, prepend mode)

from averaging import average_clouds, average_minimum_distance

SIZES = sizes(small=[10_000], full=[1_000_000, 10_000_000])


def _two_cameras(n, seed=0):
    """Two noisy scans of one sphere, n points in all, each camera missing a different tenth."""
    rng = np.random.default_rng(seed)
    m = int(n / 1.8)  # each camera sees 90 % of m locations: 1.8 m points in all
    i = np.arange(m) + 0.5
    phi = np.arccos(1 - 2 * i / m)
    theta = np.pi * (1 + 5 ** 0.5) * i
    loc = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    spacing = np.sqrt(4 * np.pi / m)
    perm = rng.permutation(m)
    keep_a = np.ones(m, bool)
    keep_a[perm[: m // 10]] = False
    keep_b = np.ones(m, bool)
    keep_b[perm[m // 10: m // 5]] = False
    sigma = 0.25 * spacing
    return [loc[k] + rng.normal(0, sigma, (int(k.sum()), 3)) for k in (keep_a, keep_b)]


@pytest.fixture(scope="module", params=SIZES, ids=lambda n: f"n={n}")
def cams(request):
    return _two_cameras(request.param)


@pytest.fixture(scope="module", autouse=True)
def warm():
    """Compile (or load from cache) the Numba kernels outside the timed region."""
    small = _two_cameras(200)
    for method in ("match", "pairs", "grid"):
        average_clouds(small, method=method)


def test_average_minimum_distance(benchmark, cams):
    pts = np.concatenate(cams)
    d = benchmark.pedantic(average_minimum_distance, args=(pts,), rounds=1, iterations=1)
    assert d > 0
    report(benchmark, points=len(pts), d=d)


@pytest.mark.parametrize("method", ["match", "pairs", "grid"])
def test_average_clouds(benchmark, cams, method):
    out = benchmark.pedantic(average_clouds, args=(cams,), kwargs={"method": method}, rounds=1, iterations=1)
    n = sum(map(len, cams))
    assert out.counts.sum() == n
    report(benchmark, points=n, outputs=len(out.points), merged=int(out.merged.sum()),
           d_measured=out.d_measured)
