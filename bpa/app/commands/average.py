"""``bpa average``: fuse the cameras' clouds into one averaged cloud (the paper's Section 5)."""
from __future__ import annotations

import sys

import numpy as np

from averaging import average_clouds, ball_radius
from bpa.app.errors import CommandError
from bpa.io import check_output_path, read_points, write_points
from bpa.spacing import mean_spacing

def run(args) -> int:
    """Run ``bpa average`` with the parsed ``args``; returns the exit status."""
    if not str(args.output).lower().endswith(".ply"):
        raise CommandError(f"output {args.output!r} must be a .ply file (it carries per-cloud counts)")
    check_output_path(args.output, args.force)  # fail before the work, not after
    if args.c is not None and not args.c > 0:
        raise CommandError(f"--c must be > 0, got {args.c}")

    data = [read_points(path) for path in args.clouds]
    clouds = [d.points for d in data]
    normals = [d.normals for d in data]
    if not all(n is not None for n in normals):
        if any(n is not None for n in normals):
            print("bpa average: not every cloud has normals; writing the averaged cloud without normals",
                  file=sys.stderr)
        normals = None

    kw = {}
    if args.match_radius is not None:
        kw["match_radius"] = args.match_radius
    out = average_clouds(clouds, normals=normals, region_size=args.region_size, method=args.method, **kw)
    n_union = sum(map(len, clouds))
    d_union = mean_spacing(np.concatenate(clouds)) if n_union > 1 else 0.0

    for i, (path, pts, d) in enumerate(zip(args.clouds, clouds, out.d_clouds), start=1):
        print(f"d(P{i})  = {d:.6e}   ({len(pts)} points, {path})")
    print(f"d(P)   = {d_union:.6e}   (union, {n_union} points)")
    print(f"s      = {out.region_size:.6e}   (region size; method {out.method}, max shift {out.max_shift:.6e})")
    print(f"d(P')  = {out.d_measured:.6e}   (measured; paper's estimate 2*min d(P_i) = {out.d_estimate:.6e})")
    print(f"P'     : {len(out.points)} points, {int(np.count_nonzero(out.merged))} averaged from more than "
          f"one cloud")
    if out.d_measured > 0:
        print(f"r      = {ball_radius(args.c, out.d_measured):.6e}   (suggested ball radius c*d(P'), c = {args.c:g})")
    if out.d_estimate > 0:
        print(f"r_paper = {ball_radius(args.c, out.d_estimate):.6e}   (the paper's c*2*min d(P_i))")
    props = {f"count_{i}": out.counts[:, i].astype(np.int32) for i in range(out.counts.shape[1])}
    write_points(args.output, out.points, out.normals, props, force=args.force)
    print(f"wrote {args.output}")
    return 0
