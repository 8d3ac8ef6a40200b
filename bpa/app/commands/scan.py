"""``bpa scan --out DIR``: scan an object on the virtual rig (default) or on a real rig."""
from __future__ import annotations

import sys

from bpa.app.errors import CommandError
from hardware import open_rig, pencil_holder, place_object, scan, sphere, virtual_rig


def configure(p) -> None:
    """The description, options and runner of ``bpa scan`` on its sub-parser ``p``."""
    p.description = (
        "Turn the platform through a full turn in --steps steps; at each step every camera takes "
        "a laser-off and a laser-on frame, the stripe is profiled and triangulated, and the step "
        "is written to DIR/frames/. At the end DIR/camera1.ply, DIR/camera2.ply ... hold one "
        "cloud per camera (normals and per-point camera, frame, row, col). Without --port the "
        "virtual rig renders the built-in pencil holder (or --mesh FILE, placed on the platform "
        "by the same rule as in `bpa demo`).")
    p.add_argument("--out", "-o", required=True, metavar="DIR", help="output folder")
    p.add_argument("--steps", "-n", type=int, default=400, metavar="N",
                   help="platform steps per turn (default 400)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted scan in DIR")
    p.add_argument("--force", action="store_true", help="overwrite a scan already in DIR")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    v = p.add_argument_group("virtual rig")
    v.add_argument("--mesh", metavar="FILE",
                   help="object to scan: a mesh file trimesh reads, or a bundled sample (bunny, spot, "
                        "fandisk)")
    v.add_argument("--object", choices=["pencil-holder", "sphere"], default="pencil-holder",
                   help="built-in object when no --mesh is given (default pencil-holder)")
    v.add_argument("--mesh-scale", type=float, default=None, metavar="S",
                   help="scale factor for --mesh (e.g. 1000 for a mesh in metres); default the "
                        "automatic unit rule of `bpa demo` (10..200 mm as it is, else scaled to 100 mm)")
    v.add_argument("--width", type=int, default=1280, help="image width in pixels (default 1280)")
    v.add_argument("--height", type=int, default=960, help="image height in pixels (default 960)")
    v.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    r = p.add_argument_group("real rig")
    r.add_argument("--port", metavar="P", help="serial port of the turntable/laser board")
    r.add_argument("--firmware", choices=["horus", "fabscan"], default="horus",
                   help="board firmware (default horus)")
    r.add_argument("--camera", type=int, action="append", metavar="I",
                   help="OpenCV camera index; repeat for each camera, in calibration order")
    r.add_argument("--calibration", metavar="JSON",
                   help="rig calibration (cameras, planes, turntable), e.g. a previous scan.json")
    p.set_defaults(func=run)


def _real_rig(args):
    if args.mesh:
        raise CommandError("--mesh is for the virtual rig; it cannot be combined with --port")
    try:
        return open_rig(args.port, firmware=args.firmware, cameras=args.camera,
                        calibration=args.calibration)
    except ImportError as exc:  # OpenCV missing: a message with the install line, not a traceback
        raise CommandError(str(exc)) from exc


def run(args) -> int:
    """Run ``bpa scan`` with the parsed ``args``; returns the exit status."""
    if args.steps <= 0:
        raise CommandError(f"--steps must be > 0, got {args.steps}")
    if (args.port is None) != (args.camera is None) and args.port is None:
        raise CommandError("--camera needs --port (the board that turns the platform)")
    if args.port:
        rig = _real_rig(args)
    else:
        if args.mesh:
            mesh = place_object(args.mesh, scale=args.mesh_scale).mesh
        else:
            mesh = pencil_holder() if args.object == "pencil-holder" else sphere()
        if args.width < 16 or args.height < 16:
            raise CommandError(f"--width and --height must be >= 16, got {args.width}x{args.height}")
        rig = virtual_rig(mesh, width=args.width, height=args.height, seed=args.seed)
    try:
        result = scan(rig, steps=args.steps, out=args.out, resume=args.resume, force=args.force,
                      progress=not args.quiet)
    finally:
        if args.port:
            rig.close()
    if not args.quiet:
        t = result.timings
        clouds = ", ".join(f"{p.name} {n} points" for p, n in zip(result.paths, result.n_points))
        print(f"{result.steps} steps ({result.steps_scanned} scanned now): {clouds}; "
              f"capture {t.capture_s:.1f} s, profiling {t.profiling_s:.1f} s, triangulation "
              f"{t.triangulation_s:.1f} s, total {t.total_s:.1f} s -> {result.out}", file=sys.stderr)
    return 0
