"""``bpa reconstruct IN -o OUT``: a point file (or a built-in sample) to a mesh file."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import bpa
import bpa.distributed
from bpa.app.errors import CommandError
from bpa.io import check_mesh_suffix, check_output_path, read_points
from bpa.samples import sample_cloud


def run(args) -> int:
    """Run ``bpa reconstruct`` with the parsed ``args``; returns the exit status."""
    if (args.input is None) == (args.sample is None):
        raise CommandError("give exactly one of INPUT or --sample")
    _check_outputs(args)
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
        took = f"{s.timings['total']:.2f} s " if "total" in s.timings else ""  # none on an early exit
        print(f"{len(points)} points -> {mesh.n_faces} faces, {s.boundary_edge_count} boundary edges, "
              f"radii {', '.join(f'{r:.6g}' for r in s.radii)} ({s.radius_rule}), "
              f"{took}-> {out}", file=sys.stderr)
        if s.reason:
            print(f"note: {s.reason}", file=sys.stderr)
    return 0


def _check_outputs(args) -> None:
    """Refuse, before any work, a mesh suffix that cannot be written and ``--stats`` naming the
    mesh file itself (directly, through a link, or as a hard link)."""
    try:
        check_mesh_suffix(args.output)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.stats:
        mesh_path, stats_path = Path(args.output), Path(args.stats)
        same = mesh_path.resolve() == stats_path.resolve()
        if not same and mesh_path.exists() and stats_path.exists():
            same = mesh_path.samefile(stats_path)
        if same:
            raise CommandError(f"--stats and -o name the same file {str(args.output)!r}: give two paths")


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
