"""``bpa reconstruct IN -o OUT``: a point file (or a built-in sample) to a mesh file."""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import bpa
import bpa.distributed
from bpa.app.errors import CommandError
from bpa.io import check_output_path, read_points
from bpa.samples import sample_cloud


def configure(p) -> None:
    """The description, options and runner of ``bpa reconstruct`` on its sub-parser ``p``."""
    p.description = ("Reconstruct a mesh from a point cloud with the Ball-Pivoting Algorithm. "
                     "Input: PLY (with or without normals), XYZ text (3 or 6 columns) or the "
                     "vertices of a mesh file. Output: PLY, OBJ, STL or OFF by suffix.")
    p.add_argument("input", nargs="?", help="point file; omit it and pass --sample to use a built-in cloud")
    p.add_argument("-o", "--output", required=True, help="mesh file to write (.ply, .obj, .stl, .off)")
    p.add_argument("--radius", "-r", type=float, action="append", metavar="R",
                   help="ball radius; repeat for several passes in increasing order "
                        "(default: r = c * d(P), the paper's rule)")
    p.add_argument("--radius-factor", "-c", type=float, default=2.5, metavar="C",
                   help="c in r = c * d(P) when no --radius is given (default 2.5)")
    p.add_argument("--estimate-normals", action="store_true",
                   help="ignore normals in the file and estimate them (PCA + MST orientation)")
    p.add_argument("--sample", choices=["bunny", "spot", "fandisk"],
                   help="use a built-in cloud sampled from a bundled mesh instead of INPUT")
    p.add_argument("--sample-points", type=int, default=100_000, metavar="N",
                   help="points to sample with --sample (default 100000)")
    p.add_argument("--stats", metavar="JSON", help="also write the reconstruction statistics as JSON")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    p.add_argument("--max-memory", type=_size, metavar="SIZE",
                   help="memory the reconstruction may use beyond the cloud, e.g. 8G or 500M "
                        "(default: 80%% of what is available); below what the cloud needs in "
                        "memory (~500 bytes a point) it is swept in slabs")
    p.add_argument("--distributed", action="store_true",
                   help="run on Dask in tiles (bpa.distributed; needs the 'distributed' extra); "
                        "normals missing from the input are estimated tile by tile")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --distributed: a Dask scheduler to attach to (default: a local cluster)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="with --distributed and no --scheduler: worker processes (default: all cores)")
    p.set_defaults(func=run)


_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def _size(text: str) -> float:
    """Bytes from '8G', '500M', '1.5T', '2e9' (binary units, an optional trailing B)."""
    m = re.fullmatch(r"\s*([0-9.]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:i?B)?\s*", text, re.I)
    if m is None:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (examples: 8G, 500M, 2e9)")
    value = float(m.group(1)) * _UNITS[m.group(2).upper()]
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return value


def run(args) -> int:
    """Run ``bpa reconstruct`` with the parsed ``args``; returns the exit status."""
    if (args.input is None) == (args.sample is None):
        raise CommandError("give exactly one of INPUT or --sample")
    out = check_output_path(args.output, args.force)
    if args.stats:
        check_output_path(args.stats, args.force)
    if args.sample:
        points, normals = sample_cloud(args.sample, args.sample_points, seed=0)
    else:
        data = read_points(args.input)
        points, normals = data.points, data.normals
    if args.estimate_normals:
        normals = None
    radii = sorted(args.radius) if args.radius else None
    if args.distributed:
        mesh = _run_distributed(args, points, normals, radii)
    else:
        mesh = bpa.reconstruct(points, radii, normals=normals, radius_factor=args.radius_factor,
                               max_memory=args.max_memory,
                               progress=not args.quiet and len(points) >= 50_000)
    mesh.save(out, force=args.force)
    if args.stats:
        Path(args.stats).write_text(json.dumps(mesh.stats.as_dict(), indent=2))
    if not args.quiet:
        s = mesh.stats
        print(f"{len(points)} points -> {mesh.n_faces} faces, {s.boundary_edge_count} boundary edges, "
              f"radii {', '.join(f'{r:.6g}' for r in s.radii)} ({s.radius_rule}), "
              f"{s.timings['total']:.2f} s -> {out}", file=sys.stderr)
        if s.reason:
            print(f"note: {s.reason}", file=sys.stderr)
    return 0


def _run_distributed(args, points, normals, radii):
    try:
        from distributed import Client  # optional extra: the command runs without it
    except ImportError:
        raise CommandError("--distributed needs dask: pip install 'bpa-scan[distributed]'") from None
    client = Client(args.scheduler) if args.scheduler else None
    try:
        return bpa.distributed.reconstruct(points, radii, normals=normals, client=client,
                                           workers=args.workers, radius_factor=args.radius_factor,
                                           progress=not args.quiet)
    finally:
        if client is not None:
            client.close()
