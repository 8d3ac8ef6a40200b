"""bpa.distributed from a memmap on a LocalCluster with worker memory limits.

CI: 200,000 points, once. Full (``BPA_BENCH_FULL=1``): 10 M and 100 M points, written once to a
(n, 6) float64 .npy memmap under $BPA_BENCH_DIR (default: the pytest tmp dir; 100 M points take
4.8 GB) and read by the workers chunk by chunk (``os.pread``, no mapping); 2 workers of one
thread with a 3 GiB memory limit each (``BPA_BENCH_MEMORY`` to change it), so that the split
pieces, 5.8 GB at 100 M, cannot all stay in worker memory: the run completes by spilling them to
disk. ``tile=None`` sizes the tiles from that limit. The faces are written tile by tile
(``reconstruct_to_folder``).

Reports wall time, points per second per worker and, per worker, sampled every 0.2 s by a thread
in the worker process: the peak RSS (VmHWM, which counts file pages too), the peak anonymous
memory (RssAnon: the worker's own memory), the most bytes Dask held spilled at once
(``SpillBuffer.spilled_total``) and the disk writes Dask counted (the ``disk-write`` metrics).
docs/distributed.md turns them into a model of the time on N machines.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
from benchconf import FULL, report, sizes

distributed = pytest.importorskip("distributed")

import bpa.distributed as bd  # noqa: E402
from bpa.samples import sample_cloud  # noqa: E402

_PIECE = 5_000_000
_MIB = 2**20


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


def _proc_status():
    out = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            key, _, value = line.partition(":")
            if key in ("VmHWM", "VmRSS", "RssAnon", "RssFile"):
                out[key] = int(value.split()[0]) * 1024
    return out


def _start_monitor(dask_worker, period=0.2):
    """Sample this worker's memory and spill state every ``period`` s in a daemon thread."""
    import threading

    peak = {"RssAnon": 0, "VmRSS": 0, "RssFile": 0, "spilled_memory": 0, "spilled_disk": 0}
    stop = threading.Event()

    def sample():
        st = _proc_status()
        for k in ("RssAnon", "VmRSS", "RssFile"):
            peak[k] = max(peak[k], st.get(k, 0))
        spilled = getattr(dask_worker.data, "spilled_total", None)
        if spilled is not None:
            peak["spilled_memory"] = max(peak["spilled_memory"], spilled.memory)
            peak["spilled_disk"] = max(peak["spilled_disk"], spilled.disk)

    def loop():
        while not stop.wait(period):
            sample()

    th = threading.Thread(target=loop, name="bpa-memory-monitor", daemon=True)
    th.start()
    dask_worker._bpa_monitor = (peak, stop, th, sample)
    return os.getpid()


def _stop_monitor(dask_worker):
    peak, stop, th, sample = dask_worker._bpa_monitor
    stop.set()
    th.join()
    sample()
    writes = {"count": 0, "bytes": 0}
    for key, value in dict(dask_worker.digests_total).items():
        if isinstance(key, tuple) and "disk-write" in key and key[-1] in writes:
            writes[key[-1]] += value
    return dict(peak, VmHWM=_proc_status()["VmHWM"], disk_write_count=int(writes["count"]),
                disk_write_bytes=int(writes["bytes"]),
                memory_limit=dask_worker.memory_manager.memory_limit)


@pytest.mark.parametrize("n", sizes([200_000], [10_000_000, 100_000_000]))
def test_distributed_reconstruct_from_memmap(benchmark, n, tmp_path_factory):
    folder = Path(os.environ.get("BPA_BENCH_DIR") or tmp_path_factory.mktemp("dist"))
    folder.mkdir(parents=True, exist_ok=True)
    mm = np.load(_memmap_cloud(n, folder), mmap_mode="r")
    workers = 2
    limit = os.environ.get("BPA_BENCH_MEMORY") or ("3GiB" if FULL else "2GiB")
    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       memory_limit=limit, dashboard_address=None,
                                       local_directory=str(folder / "dask-spill"))
    client = distributed.Client(cluster)
    try:
        client.run(_start_monitor)
        out = folder / f"tiles_{n}_{time.time_ns()}"
        t = time.perf_counter()
        res = benchmark.pedantic(bd.reconstruct_to_folder, args=(mm, out),
                                 kwargs=dict(client=client),
                                 rounds=1, iterations=1)
        wall = time.perf_counter() - t
        mem = list(client.run(_stop_monitor).values())
        tasks = res.manifest["tasks"]
        tile_s = sum(x["seconds"] for x in tasks if "tile" in x)
        seam_s = sum(x["seconds"] for x in tasks if "seam" in x)
        tiles = [x for x in tasks if "tile" in x]
        mib = lambda key: round(max(m[key] for m in mem) / _MIB, 1)  # noqa: E731
        report(benchmark, points=n, faces=res.n_faces, workers=workers, memory_limit=limit,
               wall_s=round(wall, 2), tiles=len(tiles),
               points_per_tile=round(np.mean([x["points"] for x in tiles])),
               tile_cpu_s=round(tile_s, 2), seam_cpu_s=round(seam_s, 2),
               sample_s=round(res.manifest["stats"]["timings"]["sample"], 2),
               peak_rss_anon_mib_per_worker=mib("RssAnon"), peak_rss_mib_per_worker=mib("VmRSS"),
               vm_hwm_mib_per_worker=mib("VmHWM"), peak_rss_file_mib_per_worker=mib("RssFile"),
               peak_spilled_mib_per_worker=[round(m["spilled_memory"] / _MIB, 1) for m in mem],
               disk_writes_per_worker=[m["disk_write_count"] for m in mem],
               disk_write_mib_per_worker=[round(m["disk_write_bytes"] / _MIB, 1) for m in mem],
               points_per_s_per_worker=round(n / wall / workers))
        assert res.n_faces > 1.8 * n
        for m in mem:
            assert m["VmHWM"] < m["memory_limit"]
        if FULL and n >= 100_000_000:
            assert all(m["disk_write_count"] > 0 for m in mem)  # it did spill
    finally:
        client.close()
        cluster.close()
