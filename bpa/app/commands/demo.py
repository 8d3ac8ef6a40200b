"""``bpa demo``: the main job end to end: a virtual scan, averaging, Ball-Pivoting, a report."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from bpa.app._checks import cli_positive, cli_scan_sizes, refuse_overwriting_inputs
from bpa.app.pipeline import DEMO_FILES, scan_to_mesh
from bpa.app.poses import DEMO_POSES_FILES, demo_poses, summary
from bpa.io import json_safe


#: Exit status of ``bpa demo`` when the mesh misses its acceptance target (without --warn-only).
ACCEPTANCE_FAILED = 3


def check(args) -> None:
    """Refuse bad options and outputs before any work: nothing is read, compiled or written.

    :func:`run` calls it first; the CLI may call it before it compiles kernels.
    """
    cli_positive(args, "radius_factor", "--radius-factor")
    cli_positive(args, "mesh_scale", "--mesh-scale")
    cli_scan_sizes(args.steps, args.width, args.height)
    out = Path(args.out)
    refuse_overwriting_inputs([("--out", out / name) for name in DEMO_FILES + ("scan.json",)],
                              [("--mesh", args.mesh)])
    if args.poses > 1 and args.mesh is not None and Path(args.mesh).is_file() \
            and Path(args.mesh).resolve().is_relative_to(out.resolve()):
        raise ValueError(f"--mesh {args.mesh!r} lies in --out {str(out)!r}, which --poses fills "
                         f"with its scans: give another folder")
    refuse_overwriting_inputs([("--out", out / name) for name in DEMO_POSES_FILES],
                              [("--mesh", args.mesh)])


def run(args) -> int:
    """Run ``bpa demo`` with the parsed ``args``; returns the exit status."""
    check(args)
    if args.poses > 1:
        return _run_poses(args)
    res = scan_to_mesh(args.mesh, steps=args.steps, out=args.out, c=args.radius_factor,
                       d="measured" if args.measured_d else "estimate", width=args.width,
                       height=args.height, seed=args.seed, scale=args.mesh_scale,
                       preview=not args.no_preview, progress=not args.quiet, force=args.force,
                       radius=args.radius, weights=args.weights, max_sigma=args.max_sigma,
                       color_pass=args.color_pass)
    if args.json:
        print(json.dumps(json_safe({"radius": res.radius, "report": res.report,
                                    "paths": {k: str(v) for k, v in res.paths.items()}}),
                         indent=1, allow_nan=False))
    elif not args.quiet:
        _summary(res)
    failed = False
    if not res.report["mesh"]["acceptance"]["mesh_to_truth"]:
        print("bpa demo: the mesh misses the target (mesh->truth Hausdorff < 1 % of the object size, "
              "edge-manifold, consistently oriented); see report.json", file=sys.stderr)
        failed = True
    resolution = (res.report.get("resolution") or {}).get("check") or {}
    if resolution.get("warning"):
        # accurate where it meshed, perhaps, but the laser lines lie farther apart than it reaches
        print(f"bpa demo: {resolution['warning']}", file=sys.stderr)
        failed = True
    return ACCEPTANCE_FAILED if failed and not args.warn_only else 0


def _summary(res) -> None:
    r = res.report
    m, dist = r["mesh"], r["distance"]
    size = m["object_size_mm"]
    print(f"object  : {r['object']['source']} ({size:.1f} mm; {r['object']['rule']})")
    av = r["averaging"]
    print(f"points  : {r['scan']['points']['camera1']} + {r['scan']['points']['camera2']} -> "
          f"{av['points']} averaged ({av['weights']} weights)")
    shift = av.get("weighting_shift")
    if shift and shift["merged_points"]:
        print(f"          weighting by sigma moved the {shift['merged_points']} merged points from their "
              f"equal-weight mean by {1e3 * shift['mean_mm']:.3g} µm on average, "
              f"{1e3 * shift['max_mm']:.3g} µm at most")
    if av["max_sigma"]["mm"] is not None:
        print(f"          {av['max_sigma']['left_out']} points with sigma above {av['max_sigma']['mm']:.3g} mm "
              f"left out of the mesh ({av['max_sigma']['rule']})")
    radii = res.radii or (res.radius,)  # several with the crease ball or radius="auto"
    print(f"radius  : r = {', '.join(f'{x:.4g}' for x in radii)} mm ({r['ball']['rule']}, "
          f"c = {r['ball']['c']:g})")
    print(f"mesh    : {m['faces']} faces, {m['boundary_edges']} boundary edges, {m['holes']} holes, "
          f"{m['non_manifold_edges']} non-manifold, {m['misoriented_edges']} misoriented edges")
    if "empty_ball" in m:
        eb = m["empty_ball"]
        print(f"          empty-ball check: {eb['violations']} of {eb['checked']} sampled faces hold a point "
              f"in their ball ({eb['no_ball']} have no ball of their radius)")
    if dist["mesh_to_truth"]:
        a, b = dist["mesh_to_truth"], dist["truth_to_mesh"]
        print(f"distance: mesh->truth mean {a['mean']:.3g}, RMS {a['rms']:.3g}, Hausdorff "
              f"{a['hausdorff']:.3g} mm ({100 * a['hausdorff'] / size:.2f} % of size)")
        print(f"          truth->mesh mean {b['mean']:.3g}, RMS {b['rms']:.3g}, Hausdorff "
              f"{b['hausdorff']:.3g} mm ({100 * b['hausdorff'] / size:.2f} %; surface no camera "
              f"saw counts here); {100 * dist['covered_fraction']:.1f} % of the true surface covered")
    v = r["vertices"]
    print(f"vertices: {100 * v['far_fraction']:.2f} % farther than {v['far_mm']:g} mm from the truth "
          f"({v['far']} of {v['judged']} sampled of {v['used']}), farthest {v['max_mm']:.3g} mm")
    for line in confidence_lines(r.get("confidence")):
        print(line)
    t = r["timings_s"]
    print("time    : " + ", ".join(f"{k} {t[k]:.1f} s" for k in
                                  ("scan", "average", "reconstruct", "audit", "write", "preview", "total")
                                  if k in t))
    print(f"wrote   : {', '.join(str(p) for p in res.paths.values())}")


def confidence_lines(confidence) -> list:
    """The summary's table of the error against the truth per sigma decile (none without sigma)."""
    if not confidence:
        return []
    lines = [f"sigma   : by decile of sigma, {confidence['points']} sampled vertices, µm "
             f"(ratio = RMS sigma / RMS error; far = share beyond {confidence['far_mm']:g} mm)",
             "          decile   RMS sigma   RMS error     p95     max   ratio    far"]
    for k, row in enumerate(confidence["rows"], start=1):
        ratio = "-" if row["ratio"] is None else f"{row['ratio']:.2f}"
        lines.append(f"          {k:>6} {1e3 * row['sigma_rms']:>11.1f} {1e3 * row['error_rms']:>11.1f} "
                     f"{1e3 * row['error_p95']:>7.1f} {1e3 * row['error_max']:>7.1f} {ratio:>7} "
                     f"{100 * row['far_fraction']:>5.1f} %")
    return lines


def _run_poses(args) -> int:
    """``bpa demo --poses N``: N resting poses scanned, registered, fused, measured."""
    res = demo_poses(args.mesh, poses=args.poses, steps=args.steps, out=args.out,
                     c=args.radius_factor, close_holes_max_edges=args.close_holes,
                     width=args.width, height=args.height, seed=args.seed, scale=args.mesh_scale,
                     preview=not args.no_preview, progress=not args.quiet, force=args.force,
                     choose=args.choose)
    report, truth = res.report, res.report["truth"]
    if args.json:
        paths = {k: str(v) for k, v in res.paths.items()}
        print(json.dumps(json_safe({"report": report, "paths": paths}), indent=1, allow_nan=False))
    elif not args.quiet:
        print("\n".join(summary(report)))
        size = truth["object_size_mm"]
        for k, pose in enumerate(truth["poses"]):
            error = "" if k == 0 else (f", registration error {pose['rotation_error_deg']:.3g} deg, "
                                       f"{pose['max_displacement_mm']:.3g} mm")
            print(f"truth   : pose {k} (turned {pose['turned_deg']:.1f} deg) alone covers "
                  f"{100 * pose['covered_fraction']:.1f} %{error}")
        print(f"truth   : the fused mesh covers {100 * truth['covered_fraction']:.1f} % of the true "
              f"surface (within {truth['cover_tol_mm']:g} mm); truth->mesh Hausdorff "
              f"{truth['truth_to_mesh']['hausdorff']:.3g} mm "
              f"({100 * truth['truth_to_mesh_hausdorff_relative']:.2f} % of {size:.1f} mm)")
        print(f"wrote   : {', '.join(str(p) for p in res.paths.values())}")
    if truth["covered_fraction"] < 0.99 or truth["truth_to_mesh_hausdorff_relative"] > 0.01:
        print("bpa demo: the fused mesh misses the target (>= 99 % of the true surface within "
              f"{truth['cover_tol_mm']:g} mm, truth->mesh Hausdorff <= 1 % of the object size); "
              "see report.json", file=sys.stderr)
        return 0 if args.warn_only else ACCEPTANCE_FAILED
    return 0
