"""``bpa reconstruct IN -o OUT``: a point file (or a built-in sample) to a mesh file."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import bpa
import bpa.distributed
from bpa.app._checks import check_outputs, cli_positive
from bpa.app.errors import CommandError
from bpa.io import PointData, check_mesh_suffix, json_safe, read_points
from bpa.samples import sample_cloud


def check(args) -> None:
    """Refuse bad options and outputs before any work: nothing is read, compiled or written.

    :func:`run` calls it first; the CLI may call it before it compiles kernels.
    """
    if (args.input is None) == (args.sample is None):
        raise CommandError("give exactly one of INPUT or --sample")
    if args.columns and args.sample:
        raise CommandError("--columns describes the columns of INPUT; --sample has none")
    cli_positive(args, "radius_factor", "--radius-factor")
    _check_outputs(args)


def run(args) -> int:
    """Run ``bpa reconstruct`` with the parsed ``args``; returns the exit status."""
    check(args)
    out, stats_path = Path(args.output), (Path(args.stats) if args.stats else None)
    for path in (out, stats_path):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
    colors, sigma_kw = None, {}
    if args.sample:
        points, normals = sample_cloud(args.sample, args.sample_points, seed=0)
    else:
        data = read_points(args.input, columns=args.columns)
        points, normals, colors = data.points, data.normals, data.colors
        if args.max_sigma is not None:
            sigma_kw = {"sigma": _input_sigma(args.input, data), "max_sigma": args.max_sigma}
    if args.estimate_normals:
        normals = None
    # a coloured input keeps its colours (Mesh.colors, written by Mesh.save); the faces are
    # those of the same points without colour
    cloud = points if colors is None else PointData(points, colors=colors)
    if args.radius == ["auto"]:
        radii = "auto"
    else:
        radii = sorted(args.radius) if args.radius else None
    progress = not args.quiet  # a bar whatever the size: a cold or large run can take minutes
    if args.distributed:
        mesh = _run_distributed(args, cloud, normals, radii)
    else:
        mesh = bpa.reconstruct(cloud, radii, normals=normals, radius_factor=args.radius_factor,
                               max_memory=args.max_memory, progress=progress, **sigma_kw)
    mesh.save(out, force=args.force)
    stats = mesh.stats.as_dict()
    if stats_path is not None:
        stats_path.write_text(json.dumps(json_safe(stats), indent=2, allow_nan=False))
    if args.json:
        result = {"input": args.input if args.sample is None else f"sample:{args.sample}",
                  "points": len(points), "faces": int(mesh.n_faces), "output": str(out),
                  "unit": args.unit, "stats": stats}
        print(json.dumps(json_safe(result), indent=1, allow_nan=False))
    elif not args.quiet:
        s = mesh.stats
        took = f"{s.timings['total']:.2f} s " if "total" in s.timings else ""  # none on an early exit
        print(f"{len(points)} points -> {mesh.n_faces} faces, {s.boundary_edge_count} boundary edges, "
              f"radii {', '.join(f'{r:.6g}' for r in s.radii)} {args.unit} ({s.radius_rule}), "
              f"{took}-> {out}")
        if sigma_kw:
            print(f"{s.low_confidence} points with sigma above {args.max_sigma:g} {args.unit} left out")
    if mesh.stats.reason and not args.quiet:
        print(f"bpa reconstruct: note: {mesh.stats.reason}", file=sys.stderr)
    return 0


def _input_sigma(path, data):
    """INPUT's per-point ``sigma`` for ``--max-sigma``: refused when the file has none or holds
    values that are not finite and > 0 (a CommandError naming the file, before any meshing)."""
    # read here, not through bpa.app.pipeline.sigma_property: that module brings the rig and
    # the averaging, which meshing a file does not need
    sigma = data.properties.get("sigma")
    if sigma is None:
        raise CommandError(f"--max-sigma needs a 'sigma' property in INPUT {str(path)!r} (the camera "
                           f"and averaged PLYs of bpa scan, bpa demo and bpa average carry one)")
    sigma = np.asarray(sigma)
    if sigma.dtype.kind not in "iuf" or not (np.isfinite(sigma).all() and (sigma > 0).all()):
        raise CommandError(f"INPUT {str(path)!r}: its 'sigma' property must be finite and > 0 "
                           f"for --max-sigma")
    return sigma.astype(np.float64)


def _check_outputs(args) -> None:
    """Refuse a mesh suffix that cannot be written, an output that exists (without --force), is
    a folder or a dangling link, is the input, or is the other output."""
    check_mesh_suffix(args.output)
    outputs = [("-o", args.output, None)]
    if args.stats:
        outputs.append(("--stats", args.stats, None))
    check_outputs(outputs, inputs=[("INPUT", args.input)], force=args.force)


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
