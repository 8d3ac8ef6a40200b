"""What of a threaded ``bpa.reconstruct`` runs on one core: CPU seconds of the main thread and of
each slab thread, per call, on the clouds of ``bpa bench``.

On a shared machine wall seconds of two threads say little (a thread that waits for a core
holds up the join), but CPU seconds per thread do: the main thread's CPU is the serial part of
the call (what it does while no slab thread runs, plus the joins' bookkeeping), the slab
threads' CPU the pivoting split in two. Their sum ``main + max(slab)`` bounds the wall time of
two threads on two free cores from below (it leaves out the grid's and the seed search's
threads, which run side by side for a few hundredths of a second).

    python benchmarks/bpa_serial.py 1000000 --cases bunny,five-scans --workers 2,1 --out runs.jsonl

One JSON line per call: case, workers, ``main`` (the main thread's CPU seconds), ``slabs`` (the
CPU seconds of each slab thread's kernel loop, the first radius's first, then those of any later
radius), ``cpu`` (the process's), ``wall``, the faces, the load average and ``stats.timings``.
Compare two commits by pointing ``PYTHONPATH`` at a worktree of each, alternating them.
"""
from __future__ import annotations

import argparse
import json
import os
import threading
import time

import bpa
import bpa.pivoting
from bpa.app.benchmarking import make_cloud


def _slab_clock(seconds):
    """Wrap ``bpa.pivoting.run`` (the kernel loop every thread drives) so that each call made
    outside the main thread adds its thread's CPU seconds to ``seconds``."""
    inner = bpa.pivoting.run

    def run(*args, **kwargs):
        start = time.thread_time()
        front = inner(*args, **kwargs)
        if threading.current_thread() is not threading.main_thread():
            seconds.append(time.thread_time() - start)
        return front

    bpa.pivoting.run = run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, help="points per cloud")
    ap.add_argument("--cases", default="bunny,five-scans,fandisk,fandisk-five-scans")
    ap.add_argument("--workers", default="2,1", help="thread counts, in the order run")
    ap.add_argument("--out", default=None, help="also append the JSON lines to this file")
    args = ap.parse_args(argv)
    slabs = []
    _slab_clock(slabs)
    warm = make_cloud("bunny", 20_000)   # compile (or load) the kernels before timing
    for w in (1, 2):
        bpa.reconstruct(warm[0], warm[2], normals=warm[1], workers=w)
    for case in args.cases.split(","):
        points, normals, radii = make_cloud(case, args.n, seed=0)
        for w in (int(x) for x in args.workers.split(",")):
            slabs.clear()
            t0, c0, s0 = time.thread_time(), time.process_time(), time.perf_counter()
            mesh = bpa.reconstruct(points, radii, normals=normals, workers=w)
            record = dict(case=case, workers=w, main=round(time.thread_time() - t0, 4),
                          slabs=[round(s, 3) for s in slabs],
                          cpu=round(time.process_time() - c0, 3),
                          wall=round(time.perf_counter() - s0, 3), faces=int(mesh.n_faces),
                          load=round(os.getloadavg()[0], 1),
                          timings={k: round(v, 3) for k, v in mesh.stats.timings.items()})
            print(json.dumps(record), flush=True)
            if args.out:
                with open(args.out, "a") as fh:
                    fh.write(json.dumps(record) + "\n")


if __name__ == "__main__":
    main()
