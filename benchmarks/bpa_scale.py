"""Scale check of bpa.reconstruct: time, µs/point and peak memory for one large cloud.

    python benchmarks/bpa_scale.py 20000000 --workers 2
    python benchmarks/bpa_scale.py 20000000 --workers 2 --max-memory 4e9   # the slab sweep

Samples the bundled bunny uniformly (seeded), takes r = 2.5·d(P), and prints one line. Peak
memory is the process's peak RSS minus its RSS once the cloud is loaded and the kernels are
compiled, so it is what the reconstruction itself needs.

``--settle S`` waits S seconds before the timed call. On a virtual machine with a balloon
device that reports free pages to the host (this project's CI machines), memory the guest freed
goes back to the host within seconds, and touching it again costs a host page fault: measured
0.3-0.5 GB/s for fresh memory against 4 GB/s for memory just freed. A large run needs more
fresh memory than a small one had just freed, so comparisons of µs/point across sizes should
give every size the same start (``--settle 30``: all memory cold). ``minor_faults`` counts the
page faults of the timed call.
"""
from __future__ import annotations

import argparse
import resource
import time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("points", type=int)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--max-memory", type=float, default=None,
                    help="bytes for bpa.reconstruct(max_memory=...); below ~500 B/point: slab sweep")
    ap.add_argument("--settle", type=float, default=0.0,
                    help="seconds to wait before the timed call (see the module docstring)")
    args = ap.parse_args(argv)

    import bpa
    from bpa.app.benchmarking import rss_mb
    from bpa import mean_spacing
    from bpa.samples import sample_cloud

    t = time.perf_counter()
    points, normals = sample_cloud("bunny", args.points, seed=0)
    print(f"sampled {args.points} points in {time.perf_counter() - t:.1f} s", flush=True)
    radius = 2.5 * mean_spacing(points)
    bpa.reconstruct(points[:2000], radius * 20, normals=normals[:2000], workers=1)  # compile/load
    time.sleep(args.settle)
    base = rss_mb()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t = time.perf_counter()
    mesh = bpa.reconstruct(points, radius, normals=normals, workers=args.workers,
                           max_memory=args.max_memory)
    seconds = time.perf_counter() - t
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 - base
    print(f"points={args.points} workers={mesh.stats.workers} slabs={mesh.stats.slabs} "
          f"settle={args.settle:g} seconds={seconds:.2f} "
          f"us_per_point={seconds / args.points * 1e6:.2f} faces={mesh.n_faces} "
          f"boundary_edge_count={mesh.stats.boundary_edge_count} peak_mb={peak:.0f} "
          f"bytes_per_point={peak * 2**20 / args.points:.0f} minor_faults={faults} "
          f"timings={ {k: round(v, 2) for k, v in mesh.stats.timings.items()} }")


if __name__ == "__main__":
    main()
