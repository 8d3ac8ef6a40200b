"""``bpa demo``: the main job end to end: a virtual scan, averaging, Ball-Pivoting, a report."""
from __future__ import annotations

import sys

from bpa.app._checks import cli_scan_sizes
from bpa.app.errors import CommandError
from bpa.app.pipeline import scan_to_mesh


#: Exit status of ``bpa demo`` when the mesh misses its acceptance target (without --warn-only).
ACCEPTANCE_FAILED = 3


def run(args) -> int:
    """Run ``bpa demo`` with the parsed ``args``; returns the exit status."""
    if not args.c > 0:
        raise CommandError(f"--c must be > 0, got {args.c}")
    if args.scale is not None and not args.scale > 0:
        raise CommandError(f"--scale must be > 0, got {args.scale}")
    cli_scan_sizes(args.steps, args.width, args.height)
    res = scan_to_mesh(args.mesh, steps=args.steps, out=args.out, c=args.c,
                       d="measured" if args.measured_d else "estimate", width=args.width,
                       height=args.height, seed=args.seed, scale=args.scale,
                       preview=not args.no_preview, progress=not args.quiet, force=args.force)
    if not args.quiet:
        _summary(res)
    if not res.report["mesh"]["acceptance"]["mesh_to_truth"]:
        print("bpa demo: the mesh misses the target (mesh->truth Hausdorff < 1 % of the object size, "
              "edge-manifold, consistently oriented); see report.json", file=sys.stderr)
        return 0 if args.warn_only else ACCEPTANCE_FAILED
    return 0


def _summary(res) -> None:
    r = res.report
    m, dist = r["mesh"], r["distance"]
    size = m["object_size_mm"]
    print(f"object  : {r['object']['source']} ({size:.1f} mm; {r['object']['rule']})")
    print(f"points  : {r['scan']['points']['camera1']} + {r['scan']['points']['camera2']} -> "
          f"{r['averaging']['points']} averaged")
    print(f"radius  : r = {res.radius:.4g} mm ({r['ball']['rule']}, c = {r['ball']['c']:g})")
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
    t = r["timings_s"]
    print("time    : " + ", ".join(f"{k} {t[k]:.1f} s" for k in
                                  ("scan", "average", "reconstruct", "audit", "write", "preview", "total")
                                  if k in t))
    print(f"wrote   : {', '.join(str(p) for p in res.paths.values())}")
