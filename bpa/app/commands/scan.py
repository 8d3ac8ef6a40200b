"""``bpa scan --out DIR``: scan an object on the virtual rig (default) or on a real rig."""
from __future__ import annotations

import json
from pathlib import Path

from bpa.app._checks import cli_positive, cli_scan_sizes, refuse_overwriting_inputs
from bpa.app.errors import CommandError
from bpa.app.poses import pose_folder, rest_pose_placement
from bpa.io import json_safe
from hardware import open_rig, pencil_holder, place_object, scan, sphere, virtual_rig


def _real_rig(args):
    if args.mesh:
        raise CommandError("--mesh is for the virtual rig; it cannot be combined with --port")
    try:
        return open_rig(args.port, firmware=args.firmware, cameras=args.camera,
                        calibration=args.calibration)
    except ImportError as exc:  # OpenCV missing: a message with the install line, not a traceback
        raise CommandError(str(exc)) from exc


def _scan_folder(args) -> Path:
    """Where the scan goes: ``--out``, or ``--out/poses/NAME`` with ``--pose NAME``."""
    return Path(args.out) if args.pose is None else pose_folder(args.out, args.pose)


def _virtual_object(args):
    """The virtual rig's object (a trimesh in mm, on the platform), in its ``--rest-pose``."""
    if args.rest_pose == 0:
        if args.mesh:
            return place_object(args.mesh, scale=args.mesh_scale).mesh
        return pencil_holder() if args.object == "pencil-holder" else sphere()
    source = args.mesh or (None if args.object == "pencil-holder" else sphere())
    return rest_pose_placement(source, args.rest_pose, scale=args.mesh_scale).mesh


def check(args) -> None:
    """Refuse bad options and outputs before any work: nothing is read, compiled or written.

    :func:`run` calls it first; the CLI may call it before it compiles kernels.
    """
    cli_scan_sizes(args.steps, args.width, args.height)
    cli_positive(args, "mesh_scale", "--mesh-scale")
    if not args.resume:  # a new scan replaces these files; a resumed one continues them
        out = _scan_folder(args)
        cameras = max(2, len(args.camera or ()))
        written = [("--out", out / name) for name in
                   ("scan.json",) + tuple(f"camera{i}.ply" for i in range(1, cameras + 1))]
        refuse_overwriting_inputs(written, [("--calibration", args.calibration), ("--mesh", args.mesh)])
    if (args.port is None) != (args.camera is None) and args.port is None:
        raise CommandError("--camera needs --port (the board that turns the platform)")


def run(args) -> int:
    """Run ``bpa scan`` with the parsed ``args``; returns the exit status."""
    check(args)
    if args.port:
        rig = _real_rig(args)
    else:
        rig = virtual_rig(_virtual_object(args), width=args.width, height=args.height,
                          seed=args.seed)
    try:
        result = scan(rig, steps=args.steps, out=args.out, pose=args.pose, resume=args.resume,
                      force=args.force, progress=not args.quiet, platform_deg=args.platform_deg,
                      color_pass=args.color_pass)
    finally:
        if args.port:
            rig.close()
    t = result.timings
    if args.json:
        print(json.dumps(json_safe({
            "out": str(result.out), "steps": result.steps, "steps_scanned": result.steps_scanned,
            "clouds": [{"path": str(p), "points": int(n)} for p, n in zip(result.paths, result.n_points)],
            "seconds": {"capture": t.capture_s, "profiling": t.profiling_s,
                        "triangulation": t.triangulation_s, "total": t.total_s}}),
            indent=1, allow_nan=False))
    elif not args.quiet:
        clouds = ", ".join(f"{p.name} {n} points" for p, n in zip(result.paths, result.n_points))
        print(f"{result.steps} steps ({result.steps_scanned} scanned now): {clouds}; "
              f"capture {t.capture_s:.1f} s, profiling {t.profiling_s:.1f} s, triangulation "
              f"{t.triangulation_s:.1f} s, total {t.total_s:.1f} s -> {result.out}")
    return 0
