"""Scale check of bpa.reconstruct: time, µs/point and peak memory for one large cloud.

    python benchmarks/bpa_scale.py 20000000 --workers 2
    python benchmarks/bpa_scale.py 20000000 --workers 2 --max-memory 4e9   # the slab sweep
    python benchmarks/bpa_scale.py 1000000 --case five-scans --workers 1 --candidates

Samples the bundled bunny uniformly (seeded; ``--case`` takes any case of ``bpa bench``, e.g.
``five-scans``, five overlapping noisy samplings, or ``bunny-3radii``), takes the case's radii
(r = 2.5·d(P); (1.5, 2.5, 4)·d(P) for ``bunny-3radii``), and prints one line. Peak
memory is the process's peak RSS minus its RSS once the cloud is loaded and the kernels are
compiled, so it is what the reconstruction itself needs. ``cpu_seconds`` is the CPU time of the
whole process during the call (all threads): on a machine shared with other jobs it moves far
less than the wall time.

``--candidates`` also prints what a pivot scans, averaged over the three edges of 20,000 faces
of the result (seeded): the non-empty cells among the 27 around the edge's midpoint, the points
in them, those within reach (r_γ + ρ of the midpoint), those within ρ of the plane of the
ball centre's circle γ, and those whose ρ-sphere meets γ (the ones that need the angle).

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
import math
import resource
import time

import numba as nb
import numpy as np

from bpa import _kernels as K
from bpa._grid import in_cell_order


@nb.njit(cache=True)
def _candidate_counts(points, rho, g, edges, out):
    """Per directed edge (a, b) of face (a, b, o), into ``out`` (m, 5) int64: cells, points in
    them, within reach, within ρ of the plane of γ, touching γ (see the module docstring)."""
    center = np.empty(3)
    cells = np.empty(27, np.int64)
    rho2 = rho * rho
    for t in range(edges.shape[0]):
        a, b, o = edges[t, 0], edges[t, 1], edges[t, 2]
        if not K._ball_center(points, a, b, o, rho2, 1e-9, center):
            continue
        m = 0.5 * (points[a] + points[b])
        e = points[b] - points[a]
        e /= math.sqrt(np.sum(e * e))
        u = center - m
        u -= np.sum(u * e) * e
        rg = math.sqrt(np.sum(u * u))
        reach2 = (rg + rho) ** 2
        ncell = K._cells_around(m[0], m[1], m[2], np.int64(g.point_cell[a]),
                                np.int64(g.point_cell[b]), g, cells)
        out[t, 0] = ncell
        for c in range(ncell):
            for s in range(g.cell_start[cells[c]], g.cell_start[cells[c] + 1]):
                x = points[s] - m
                d2 = np.sum(x * x)
                out[t, 1] += 1
                if d2 > reach2:
                    continue
                out[t, 2] += 1
                xe = np.sum(x * e)
                if xe * xe > rho2:
                    continue
                out[t, 3] += 1
                r2 = d2 - xe * xe                      # squared distance from the edge's line
                kk = (rg * rg + d2 - rho2) / (2.0 * rg)
                if kk * kk <= r2:
                    out[t, 4] += 1


def candidate_counts(points, normals, radius, faces, sample=20_000, seed=0):
    """Mean (5,) of :func:`_candidate_counts` over the edges of ``sample`` faces of a result."""
    sorted_cloud = in_cell_order(points, normals, 2.0 * radius)
    inv = np.empty(len(points), np.int64)
    inv[sorted_cloud.order] = np.arange(len(points))
    grid = sorted_cloud.grid
    rng = np.random.default_rng(seed)
    f = inv[faces[rng.choice(len(faces), min(sample, len(faces)), replace=False)]]
    edges = np.ascontiguousarray(np.concatenate([f, f[:, [1, 2, 0]], f[:, [2, 0, 1]]]))
    out = np.zeros((len(edges), 5), np.int64)
    _candidate_counts(grid.points, radius, grid, edges, out)
    return out.mean(axis=0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("points", type=int)
    ap.add_argument("--case", default="bunny", help="a case of bpa bench (default: bunny)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--max-memory", type=float, default=None,
                    help="bytes for bpa.reconstruct(max_memory=...); below ~500 B/point: slab sweep")
    ap.add_argument("--settle", type=float, default=0.0,
                    help="seconds to wait before the timed call (see the module docstring)")
    ap.add_argument("--candidates", action="store_true",
                    help="also print what a pivot scans (see the module docstring)")
    args = ap.parse_args(argv)

    import bpa
    from bpa.app.benchmarking import make_cloud, rss_mb

    t = time.perf_counter()
    points, normals, radii = make_cloud(args.case, args.points, seed=0)
    print(f"sampled {args.points} points ({args.case}) in {time.perf_counter() - t:.1f} s", flush=True)
    radius = radii[0]
    bpa.reconstruct(points[:2000], radius * 20, normals=normals[:2000], workers=1)  # compile/load
    time.sleep(args.settle)
    base = rss_mb()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    t = time.perf_counter()
    mesh = bpa.reconstruct(points, radii, normals=normals, workers=args.workers,
                           max_memory=args.max_memory)
    seconds = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_SELF)
    cpu = after.ru_utime + after.ru_stime - usage.ru_utime - usage.ru_stime
    faults = after.ru_minflt - usage.ru_minflt
    peak = after.ru_maxrss / 1024.0 - base
    print(f"points={args.points} case={args.case} workers={mesh.stats.workers} "
          f"slabs={mesh.stats.slabs} settle={args.settle:g} seconds={seconds:.2f} "
          f"cpu_seconds={cpu:.2f} us_per_point={seconds / args.points * 1e6:.2f} "
          f"faces={mesh.n_faces} boundary_edge_count={mesh.stats.boundary_edge_count} "
          f"peak_mb={peak:.0f} bytes_per_point={peak * 2**20 / args.points:.0f} "
          f"minor_faults={faults} pivots={mesh.stats.pivots} "
          f"rejections={mesh.stats.rejections} "
          f"timings={ {k: round(v, 2) for k, v in mesh.stats.timings.items()} }")
    if args.candidates:
        names = ("cells", "points_in_cells", "within_reach", "within_rho_of_plane", "touching")
        means = candidate_counts(points, normals, radius, mesh.faces)
        print("per pivot: " + " ".join(f"{k}={v:.1f}" for k, v in zip(names, means)))


if __name__ == "__main__":
    main()
