"""``bpa fuse SCAN_DIR... -o OUT``: scans of several poses registered and fused into one mesh."""
from __future__ import annotations

import json
from pathlib import Path

from bpa.app._checks import check_outputs, cli_positive
from bpa.app.poses import find_pose_folders, fuse_poses, read_pose_scans, summary, write_model
from bpa.io import check_mesh_suffix, json_safe


def _report_path(args) -> Path:
    return Path(args.report) if args.report else Path(args.output).parent / "report.json"


def check(args) -> None:
    """Refuse bad options and outputs before any work: nothing is read, compiled or written.

    :func:`run` calls it first; the CLI may call it before it compiles kernels.
    """
    cli_positive(args, "radius_factor", "--radius-factor")
    check_mesh_suffix(args.output)
    folders = find_pose_folders(args.scans)
    inputs = [("SCAN_DIR", folder / name) for _, folder in folders
              for name in ("scan.json",) + tuple(p.name for p in folder.glob("camera*.ply"))]
    check_outputs([("-o", args.output, None), ("--report", _report_path(args), (".json",))],
                  inputs=inputs, force=args.force)


def run(args) -> int:
    """Run ``bpa fuse`` with the parsed ``args``; returns the exit status."""
    check(args)
    poses = read_pose_scans(args.scans)
    model = fuse_poses(poses, c=args.radius_factor, close_holes_max_edges=args.close_holes,
                       max_distance=args.max_distance, progress=not args.quiet)
    paths = write_model(model, args.output, report_path=_report_path(args), force=args.force)
    if args.json:
        print(json.dumps(json_safe({"report": model.report,
                                    "paths": {k: str(v) for k, v in paths.items()}}),
                         indent=1, allow_nan=False))
    elif not args.quiet:
        print("\n".join(summary(model.report)))
        print(f"wrote   : {', '.join(str(p) for p in paths.values())}")
    return 0
