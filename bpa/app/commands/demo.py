"""``bpa demo``: the main job end to end: a virtual scan, averaging, Ball-Pivoting, a report."""
from __future__ import annotations

import sys

from bpa.app.errors import CommandError
from bpa.app.pipeline import DEFAULT_STEPS, scan_to_mesh


def configure(p) -> None:
    """The description, options and runner of ``bpa demo`` on its sub-parser ``p``."""
    p.description = (
        "Scan an object on the virtual two-camera rig (the built-in pencil holder by default), "
        "average the two cameras' clouds (Koyuncu & Kullu, Section 5), run Ball-Pivoting with the "
        "paper's radius r = c*d(P'), d(P') = 2*min d(P_i), and measure the mesh against the true "
        "surface. Writes to DIR: camera1.ply, camera2.ply, averaged.ply, mesh.ply, report.json, "
        "preview.png (and the scan's scan.json and frames/). A mesh that already stands on the "
        "platform (lowest point at y = 0, centred on the axis, 10..200 mm) is scanned where it is; "
        "any other is moved there, and scaled to 100 mm when its size is outside 10..200 (units "
        "unknown) unless --scale is given.")
    p.add_argument("--mesh", metavar="FILE",
                   help="object to scan: a mesh file, or a bundled sample (bunny, spot, fandisk); "
                        "default the built-in pencil holder")
    p.add_argument("--steps", "-n", type=int, default=DEFAULT_STEPS, metavar="N",
                   help=f"platform steps per turn (default {DEFAULT_STEPS}: about a minute of scanning)")
    p.add_argument("--out", "-o", default="demo", metavar="DIR", help="output folder (default ./demo)")
    p.add_argument("--force", action="store_true", help="overwrite a demo already in DIR")
    p.add_argument("--scale", type=float, default=None, metavar="S",
                   help="scale the mesh by S (e.g. 1000 for metres) instead of the automatic unit rule")
    p.add_argument("--c", type=float, default=2.5, metavar="C",
                   help="ball radius constant in r = c*d(P') (default 2.5, the paper's best)")
    p.add_argument("--measured-d", action="store_true",
                   help="take d(P') measured on the averaged cloud instead of the paper's 2*min d(P_i)")
    p.add_argument("--width", type=int, default=1280, help="image width in pixels (default 1280)")
    p.add_argument("--height", type=int, default=960, help="image height in pixels (default 960)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise and sampling seed (default 0)")
    p.add_argument("--no-preview", action="store_true", help="do not render preview.png")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``bpa demo`` with the parsed ``args``; returns the exit status."""
    if args.steps <= 0:
        raise CommandError(f"--steps must be > 0, got {args.steps}")
    if not args.c > 0:
        raise CommandError(f"--c must be > 0, got {args.c}")
    if args.scale is not None and not args.scale > 0:
        raise CommandError(f"--scale must be > 0, got {args.scale}")
    if args.width < 16 or args.height < 16:
        raise CommandError(f"--width and --height must be >= 16, got {args.width}x{args.height}")
    res = scan_to_mesh(args.mesh, steps=args.steps, out=args.out, c=args.c,
                       d="measured" if args.measured_d else "estimate", width=args.width,
                       height=args.height, seed=args.seed, scale=args.scale,
                       preview=not args.no_preview, progress=not args.quiet, force=args.force)
    if not args.quiet:
        _summary(res)
    if not res.report["mesh"]["acceptance"]["mesh_to_truth"]:
        print("bpa demo: the mesh misses the target (mesh->truth Hausdorff < 1 % of the object size, "
              "edge-manifold, consistently oriented); see report.json", file=sys.stderr)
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
