"""``bpa scan --out DIR``: scan an object on the virtual rig (default) or on a real rig."""
from __future__ import annotations

import sys

from bpa.app._checks import cli_scan_sizes
from bpa.app.errors import CommandError
from hardware import open_rig, pencil_holder, place_object, scan, sphere, virtual_rig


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
    cli_scan_sizes(args.steps, args.width, args.height)
    if (args.port is None) != (args.camera is None) and args.port is None:
        raise CommandError("--camera needs --port (the board that turns the platform)")
    if args.port:
        rig = _real_rig(args)
    else:
        if args.mesh:
            mesh = place_object(args.mesh, scale=args.mesh_scale).mesh
        else:
            mesh = pencil_holder() if args.object == "pencil-holder" else sphere()
        rig = virtual_rig(mesh, width=args.width, height=args.height, seed=args.seed)
    try:
        result = scan(rig, steps=args.steps, out=args.out, resume=args.resume, force=args.force,
                      progress=not args.quiet, platform_deg=args.platform_deg)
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
