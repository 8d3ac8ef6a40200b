"""averaging.distributed.average_clouds ("match", the default) against averaging.average_clouds.

Two bunny samples of n points each with Gaussian noise of 0.3·d(P) per axis, on a LocalCluster of
2 worker processes of one thread. CI: n = 100,000, once (a smoke test). Full (``BPA_BENCH_FULL=1``):
n = 500,000 and 1,000,000 (1 M and 2 M points in all). Reports both wall times, the phases of the
distributed call, tiles, halo, retries and whole-cloud fallbacks, and asserts that the results
are identical (points, counts, inverse). docs/distributed.md quotes the numbers.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from benchconf import report, sizes

distributed = pytest.importorskip("distributed")

import averaging.distributed as dav  # noqa: E402
from averaging import average_clouds  # noqa: E402
from bpa import mean_spacing  # noqa: E402
from bpa.samples import sample_cloud  # noqa: E402


def _noisy_clouds(n):
    rng = np.random.default_rng(0)
    clouds = [sample_cloud("bunny", n, seed=s)[0] for s in (1, 2)]
    d = mean_spacing(clouds[0])
    return [p + rng.normal(scale=0.3 * d, size=p.shape) for p in clouds]


@pytest.mark.parametrize("n", sizes([100_000], [500_000, 1_000_000]))
def test_distributed_match_averaging(benchmark, n):
    clouds = _noisy_clouds(n)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    client = distributed.Client(cluster)
    try:
        # Compile (or load from Numba's cache) the kernels in both workers and here, untimed:
        # eight small tiles reach both workers.
        small = [c[::max(1, n // 20_000)] for c in clouds]
        dav._average_clouds(small, client=client, tiles=8)
        average_clouds(small)
        t = time.perf_counter()
        ref = average_clouds(clouds)
        single = time.perf_counter() - t
        t = time.perf_counter()
        got, info = benchmark.pedantic(dav._average_clouds, args=(clouds,),
                                       kwargs=dict(client=client), rounds=1, iterations=1)
        wall = time.perf_counter() - t
    finally:
        client.close()
        cluster.close()
    identical = (np.array_equal(got.points, ref.points) and np.array_equal(got.counts, ref.counts)
                 and all(np.array_equal(a, b) for a, b in zip(got.inverse, ref.inverse)))
    sec = info["seconds"]
    tasks = sec["tile_tasks"]
    report(benchmark, points=2 * n, outputs=len(ref.points), single_s=round(single, 2),
           distributed_s=round(wall, 2), tiles=info["tiles"],
           halo_match_radii=round(info["halo"] / got.max_shift, 1),
           points_with_halo=sum(v[0] for v in info["points"].values()),
           retries=sum(a - 1 for a in info["attempts"].values()), whole=len(info["whole"]),
           d_clouds_s=round(sec["d_clouds"], 2), tiles_s=round(sec["tiles"], 2),
           order_s=round(sec["order"], 2), d_measured_s=round(sec["d_measured"], 2),
           greedy_cpu_s=round(sum(x["greedy"] for x in tasks), 2),
           verify_cpu_s=round(sum(x["verify"] for x in tasks), 2),
           means_cpu_s=round(sum(x["means"] for x in tasks), 2), identical=identical)
    assert identical
