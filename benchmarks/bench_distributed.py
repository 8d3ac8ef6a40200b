"""bpa.distributed from a memmap on a LocalCluster with worker memory limits.

CI: 200,000 points, once. Full (``BPA_BENCH_FULL=1``): 10 M and 100 M points, written once to a
(n, 6) float64 .npy memmap under $BPA_BENCH_DIR (default: the pytest tmp dir; 100 M points take
4.8 GB) and read by the workers chunk by chunk; 2 workers of one thread with a 5 GiB memory
limit each, so that the run completes by spilling to disk rather than by holding the cloud; the
faces are written tile by tile (``reconstruct_to_folder``). Reports wall time, peak RSS per worker and
points per second per worker; docs/distributed.md turns them into a model of the time on N
machines.
"""
from __future__ import annotations

import os
import resource
import time
from pathlib import Path

import numpy as np
import pytest
from benchconf import FULL, report, sizes

distributed = pytest.importorskip("distributed")

import bpa.distributed as bd  # noqa: E402
from bpa.samples import sample_cloud  # noqa: E402

_PIECE = 5_000_000


def _memmap_cloud(n, folder: Path) -> Path:
    path = folder / f"bunny_{n}.npy"
    if path.exists():
        return path
    mm = np.lib.format.open_memmap(path, mode="w+", dtype=np.float64, shape=(n, 6))
    for i, a in enumerate(range(0, n, _PIECE)):
        b = min(a + _PIECE, n)
        p, nrm = sample_cloud("bunny", b - a, seed=i)
        mm[a:b, :3] = p
        mm[a:b, 3:] = nrm
    mm.flush()
    del mm
    return path


def _peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@pytest.mark.parametrize("n", sizes([200_000], [10_000_000, 100_000_000]))
def test_distributed_reconstruct_from_memmap(benchmark, n, tmp_path_factory):
    folder = Path(os.environ.get("BPA_BENCH_DIR") or tmp_path_factory.mktemp("dist"))
    folder.mkdir(parents=True, exist_ok=True)
    mm = np.load(_memmap_cloud(n, folder), mmap_mode="r")
    workers = 2
    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       memory_limit="5GiB" if FULL else "2GiB",
                                       dashboard_address=None,
                                       local_directory=str(folder / "dask-spill"))
    client = distributed.Client(cluster)
    try:
        out = folder / f"tiles_{n}_{time.time_ns()}"
        t = time.perf_counter()
        res = benchmark.pedantic(bd.reconstruct_to_folder, args=(mm, out),
                                 kwargs=dict(client=client),
                                 rounds=1, iterations=1)
        wall = time.perf_counter() - t
        rss = client.run(_peak_rss_mib)
        tasks = res.manifest["tasks"]
        tile_s = sum(x["seconds"] for x in tasks if "tile" in x)
        seam_s = sum(x["seconds"] for x in tasks if "seam" in x)
        report(benchmark, points=n, faces=res.n_faces, workers=workers, wall_s=round(wall, 2),
               tiles=sum(1 for x in tasks if "tile" in x), tile_cpu_s=round(tile_s, 2),
               seam_cpu_s=round(seam_s, 2), sample_s=round(res.manifest["stats"]["timings"]["sample"], 2),
               peak_rss_mib_per_worker=round(max(rss.values()), 1),
               points_per_s_per_worker=round(n / wall / workers))
        assert res.n_faces > 1.8 * n
    finally:
        client.close()
        cluster.close()
