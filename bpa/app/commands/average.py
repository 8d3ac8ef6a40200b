"""``bpa average``: fuse the cameras' clouds into one averaged cloud (the paper's Section 5)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from averaging import average_clouds, ball_radius
from bpa.app._checks import check_outputs, cli_positive
from bpa.app.pipeline import point_colors, sigma_property, write_averaged
from bpa.io import json_safe, read_points
from bpa.spacing import mean_spacing


def check(args) -> None:
    """Refuse bad options and outputs before any work: nothing is read, compiled or written.

    :func:`run` calls it first; the CLI may call it before it compiles kernels.
    """
    cli_positive(args, "radius_factor", "--radius-factor")
    inputs = [(f"CLOUD {i + 1}", path) for i, path in enumerate(args.clouds)]
    if not str(args.output).lower().endswith(".ply"):
        raise ValueError(f"-o {str(args.output)!r} must be a .ply file (it carries per-cloud counts)")
    check_outputs([("-o", args.output, (".ply",))], inputs=inputs, force=args.force)


def run(args) -> int:
    """Run ``bpa average`` with the parsed ``args``; returns the exit status."""
    check(args)
    output = Path(args.output)

    data = [read_points(path, columns=args.columns) for path in args.clouds]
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
    pairs = [point_colors(d) for d in data]
    if any(c is not None for c, _ in pairs):   # coloured clouds: the colours are averaged too
        kw.update(colors=[c for c, _ in pairs], color_valid=[v for _, v in pairs])
    sigma = [sigma_property(d) for d in data] if args.weights == "sigma" else [None]
    if all(x is not None for x in sigma):      # inverse-variance means where every cloud has sigma
        kw["sigma"] = sigma
    elif any(x is not None for x in sigma):
        print("bpa average: not every cloud has a sigma property; averaging with equal weights",
              file=sys.stderr)
    out = average_clouds(clouds, normals=normals, region_size=args.region_size, method=args.method, **kw)
    n_union = sum(map(len, clouds))
    d_union = float(mean_spacing(np.concatenate(clouds))) if n_union > 1 else 0.0
    write_averaged(output, out, force=args.force)

    c = args.radius_factor
    result = {
        "unit": args.unit,
        "clouds": [{"path": str(path), "points": len(pts), "d": float(d)}
                   for path, pts, d in zip(args.clouds, clouds, out.d_clouds)],
        "d_union": d_union, "points_union": n_union,
        "region_size": float(out.region_size), "method": out.method, "max_shift": float(out.max_shift),
        "d_measured": float(out.d_measured), "d_estimate": float(out.d_estimate),
        "points": int(len(out.points)), "merged": int(np.count_nonzero(out.merged)),
        "radius_factor": c,
        "radius": float(ball_radius(c, out.d_measured)) if out.d_measured > 0 else None,
        "radius_paper": float(ball_radius(c, out.d_estimate)) if out.d_estimate > 0 else None,
        "output": str(output),
    }
    if out.colors is not None:   # only for coloured clouds: the output of others is as before
        result["colored"] = int(np.count_nonzero(out.color_valid))
    if out.sigma is not None:    # likewise only for clouds with sigma
        result["weights"] = "sigma"
        result["sigma_median"] = float(np.median(out.sigma)) if len(out.sigma) else None
    if args.json:
        print(json.dumps(json_safe(result), indent=1, allow_nan=False))
    elif not args.quiet:
        for line in summary_lines(result):
            print(line)
    return 0


def summary_lines(result: dict) -> list:
    """The text summary of ``bpa average``: one ``name = value unit (what)`` line each."""
    u = result["unit"]
    lines = [f"d(P{i})  = {c['d']:.6e} {u}   ({c['points']} points, {c['path']})"
             for i, c in enumerate(result["clouds"], start=1)]
    lines.append(f"d(P)   = {result['d_union']:.6e} {u}   (union, {result['points_union']} points)")
    lines.append(f"s      = {result['region_size']:.6e} {u}   (region size; method {result['method']}, "
                 f"max shift {result['max_shift']:.6e} {u})")
    lines.append(f"d(P')  = {result['d_measured']:.6e} {u}   (measured; paper's estimate "
                 f"2*min d(P_i) = {result['d_estimate']:.6e} {u})")
    lines.append(f"P'     : {result['points']} points, {result['merged']} averaged from more than one cloud")
    if result.get("colored") is not None:
        lines.append(f"colour : {result['colored']} of {result['points']} points coloured "
                     f"(averaged in linear light), {result['points'] - result['colored']} without colour")
    if result.get("weights") == "sigma":
        median = result["sigma_median"]
        lines.append(f"sigma  : merged by inverse variance (1/sigma^2); median merged sigma "
                     + ("-" if median is None else f"{median:.6e} {u}"))
    c = result["radius_factor"]
    if result["radius"] is not None:
        lines.append(f"r      = {result['radius']:.6e} {u}   (suggested ball radius c*d(P'), c = {c:g})")
    if result["radius_paper"] is not None:
        lines.append(f"r_paper = {result['radius_paper']:.6e} {u}   (the paper's c*2*min d(P_i))")
    lines.append(f"wrote {result['output']}")
    return lines
