"""The ``bpa`` command line: one front door for every stage of the scan-to-mesh chain.

Each sub-command lives in its own module under :mod:`bpa.app.commands` and exposes
``configure(parser)`` (its description, options and the function that runs it). This module
knows only the commands' names and one-line help, and imports a command's module when that
command is asked for, so that ``bpa --help`` does not load NumPy, Numba or the other floors.
These imports inside :func:`build_parser` are the only function-local imports of the
project's own packages.
"""
from __future__ import annotations

import argparse
import importlib
import sys

import bpa
from bpa.app.errors import CommandError

__all__ = ["COMMANDS", "CommandError", "build_parser", "main"]

#: Sub-command name -> (module, one-line help). Order is the order shown by ``bpa --help``: the
#: main job first, then the stages in the order data flows through them (scan -> average ->
#: reconstruct), then the tools.
COMMANDS = {
    "demo": ("bpa.app.commands.demo",
             "scan an object on the virtual rig and turn it into a mesh, with a report and a picture"),
    "scan": ("bpa.app.commands.scan",
             "scan an object: virtual rig by default, real rig with --port/--camera"),
    "average": ("bpa.app.commands.average",
                "average the cameras' point clouds into one reduced cloud P'"),
    "reconstruct": ("bpa.app.commands.reconstruct", "point cloud -> triangle mesh (Ball-Pivoting)"),
    "experiment": ("bpa.app.commands.experiment",
                   "the paper's ball-radius experiment: sets (a) and (b), c = 1 ... 4, on one scan"),
    "devices": ("bpa.app.commands.devices", "list serial ports and cameras"),
    "bench": ("bpa.app.commands.bench",
              "benchmark Ball-Pivoting against Open3D and MeshLab on this machine"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``bpa`` parser, with the options of ``command`` (a key of :data:`COMMANDS`).

    Every command is listed with its help line; only ``command``'s module is imported and its
    options added (``None``: none, enough for ``bpa --help``).
    """
    parser = argparse.ArgumentParser(
        prog="bpa",
        description="Laser-line turntable scanning to triangle meshes (Ball-Pivoting).",
        epilog="Start with 'bpa demo': a virtual scan of a pencil holder through to a mesh. "
               "'bpa COMMAND --help' explains each command.",
    )
    parser.add_argument("--version", action="version", version=f"bpa {bpa.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for name, (module, help_line) in COMMANDS.items():
        p = sub.add_parser(name, help=help_line)
        if name == command:
            # Lazy on purpose: a command's module loads the floors it needs (NumPy, Numba, ...).
            importlib.import_module(module).configure(p)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The sub-command named in ``argv``: its first word that is not an option (the top-level
    options, ``--help`` and ``--version``, take no value)."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def main(argv: list[str] | None = None) -> int:
    """Run ``bpa`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_in(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except (CommandError, ValueError, FileNotFoundError, FileExistsError, OSError) as exc:
        # Only errors that describe bad input or a bad environment reach here as messages;
        # anything else is a bug and keeps its traceback.
        print(f"bpa: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bpa: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
