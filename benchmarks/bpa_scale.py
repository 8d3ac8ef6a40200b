"""Scale check of bpa.reconstruct: time, µs/point and peak memory for one large cloud.

    python benchmarks/bpa_scale.py 20000000 --workers 2

Samples the bundled bunny uniformly (seeded), takes r = 2.5·d(P), and prints one line. Peak
memory is the process's peak RSS minus its RSS once the cloud is loaded and the kernels are
compiled, so it is what the reconstruction itself needs.
"""
from __future__ import annotations

import argparse
import resource
import time


def _rss_mb():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("points", type=int)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)

    import bpa
    from bpa.pivoting import mean_spacing
    from bpa.samples import sample_cloud

    t = time.perf_counter()
    points, normals = sample_cloud("bunny", args.points, seed=0)
    print(f"sampled {args.points} points in {time.perf_counter() - t:.1f} s", flush=True)
    radius = 2.5 * mean_spacing(points)
    bpa.reconstruct(points[:2000], radius * 20, normals=normals[:2000], workers=1)  # compile/load
    base = _rss_mb()
    t = time.perf_counter()
    mesh = bpa.reconstruct(points, radius, normals=normals, workers=args.workers)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 - base
    print(f"points={args.points} workers={mesh.stats.workers} seconds={seconds:.2f} "
          f"us_per_point={seconds / args.points * 1e6:.2f} faces={mesh.n_faces} "
          f"boundary_edges={mesh.stats.boundary_edges} peak_mb={peak:.0f} "
          f"bytes_per_point={peak * 2**20 / args.points:.0f} "
          f"timings={ {k: round(v, 2) for k, v in mesh.stats.timings.items()} }")


if __name__ == "__main__":
    main()
