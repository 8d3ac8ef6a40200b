"""The ``bpa`` command line: one front door for every stage of the scan-to-mesh chain.

The options of every sub-command are in :mod:`bpa.app.options` (argparse only, so that
``bpa --help`` and ``bpa COMMAND --help`` answer at once); what a command does is the ``run(args)``
of its module in :mod:`bpa.app.commands`, which this module imports only when that command runs.
That import, in :func:`main`, is the only function-local import of the project's own packages.

Before a command that runs Numba kernels starts its work, :func:`main` asks
:func:`bpa.app.warmup.prepare` to compile what the command needs when the kernel cache is cold
(one line on stderr says so, with the time to expect and where the cache is), so that no
progress bar counts compile time.
"""
from __future__ import annotations

import argparse
import importlib
import sys

import bpa
from bpa.app.errors import CommandError
from bpa.app.options import COMMANDS, add_commands

__all__ = ["COMMANDS", "COMPILING_COMMANDS", "CommandError", "build_parser", "main"]

#: Sub-commands that run Numba kernels: their kernels are compiled (when the cache is cold)
#: before their work starts. ``bpa warmup`` compiles everything itself.
COMPILING_COMMANDS = ("demo", "scan", "fuse", "average", "reconstruct", "experiment", "bench")


def build_parser() -> argparse.ArgumentParser:
    """The ``bpa`` parser with every sub-command and its options (loads no command module)."""
    parser = argparse.ArgumentParser(
        prog="bpa",
        description="Laser-line turntable scanning to triangle meshes (Ball-Pivoting).",
        epilog="Start with 'bpa demo': a virtual scan of a pencil holder through to a mesh. "
               "'bpa COMMAND --help' explains each command.",
    )
    parser.add_argument("--version", action="version", version=f"bpa {bpa.__version__}")
    add_commands(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``bpa`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 1
    # Lazy on purpose: a command's module loads the floors it needs (NumPy, Numba, ...).
    command = importlib.import_module(f"bpa.app.commands.{args.command}")
    try:
        check = getattr(command, "check", None)
        if check is not None:
            check(args)   # bad options and outputs are refused before any kernel is compiled
        if args.command in COMPILING_COMMANDS:
            warmup = importlib.import_module("bpa.app.warmup")
            warmup.prepare(args.command, quiet=bool(getattr(args, "quiet", False)))
        return int(command.run(args) or 0)
    except (CommandError, ValueError, FileNotFoundError, FileExistsError, OSError,
            ImportError) as exc:   # ImportError: an optional extra a file format needs
        # Only errors that describe bad input or a bad environment reach here as messages;
        # anything else is a bug and keeps its traceback.
        print(f"bpa: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bpa: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
