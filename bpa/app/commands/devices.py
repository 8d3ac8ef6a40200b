"""``bpa devices``: list the serial ports and cameras a rig could use."""
from __future__ import annotations

import json
from dataclasses import asdict

from bpa.app.errors import CommandError
from hardware.devices import list_cameras, list_serial_ports


def run(args) -> int:
    """Run ``bpa devices`` with the parsed ``args``; returns the exit status."""
    if args.max_cameras < 0:
        raise CommandError(f"--max-cameras must be >= 0, got {args.max_cameras}")
    ports = list_serial_ports()
    cameras, note = [], None
    if args.max_cameras:
        try:
            cameras = list_cameras(args.max_cameras)
        except ImportError as exc:
            note = str(exc)
    if args.json:
        print(json.dumps({"serial_ports": [asdict(p) for p in ports],
                          "cameras": [asdict(c) for c in cameras], "note": note}, indent=1))
        return 0
    print("serial ports:")
    for p in ports:
        print(f"  {p.device}  {p.description}  {p.hwid}".rstrip())
    if not ports:
        print("  (none)")
    print("cameras:")
    for c in cameras:
        print(f"  {c.index}  {c.width}x{c.height}")
    if note:
        print(f"  ({note})")
    elif not cameras:
        print("  (none)")
    return 0
