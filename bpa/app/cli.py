"""The ``bpa`` command line: one front door for every stage of the scan-to-mesh chain.

Each sub-command lives in its own module under :mod:`bpa.app.commands` and exposes
``register(subparsers)``; the heavy packages (``averaging``, ``triangulation``,
``hardware``) are imported only inside the command that needs them, so that
``bpa --help`` stays instant and the core never imports the front door.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# Order is the order shown by ``bpa --help``: the main job first, then the stages in the order
# data flows through them (scan -> average -> reconstruct), then the tools.
_COMMAND_MODULES = (
    "bpa.app.commands.demo",
    "bpa.app.commands.scan",
    "bpa.app.commands.average",
    "bpa.app.commands.reconstruct",
    "bpa.app.commands.experiment",
    "bpa.app.commands.devices",
    "bpa.app.commands.bench",
)


from bpa.app.errors import CommandError  # noqa: E402  (re-exported for the sub-commands)

__all__ = ["CommandError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    from bpa import __version__

    parser = argparse.ArgumentParser(
        prog="bpa",
        description="Laser-line turntable scanning to triangle meshes (Ball-Pivoting).",
        epilog="Start with 'bpa demo': a virtual scan of a pencil holder through to a mesh. "
               "'bpa COMMAND --help' explains each command.",
    )
    parser.add_argument("--version", action="version", version=f"bpa {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for name in _COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
