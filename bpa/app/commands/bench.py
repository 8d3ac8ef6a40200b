"""``bpa bench``: time bpa.reconstruct beside ctsilva/bpa, Open3D and MeshLab on this machine.

The table (or, with ``--json``, one JSON object) goes to stdout when every run is done; the rows
as they finish, skipped implementations and the compile time go to stderr as progress. With
``repeats`` above 1 (``python -m bpa.app.benchmarking compare --repeats N -- BENCH-ARGS``) every
implementation runs in turn, round after round, on the same cloud, and a table of medians
follows the runs.
"""
from __future__ import annotations

import importlib.util
import json
import sys
from dataclasses import asdict
from pathlib import Path

from bpa.app._checks import check_outputs
from bpa.app.benchmarking import (CASES, CTSILVA_ENV, IMPLEMENTATIONS, compile_times, ctsilva_binary,
                                  format_summary, format_table, run_interleaved, summarize)
from bpa.io import json_safe


def _progress(args, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _repeats(args) -> int:
    repeats = getattr(args, "repeats", 1)
    if not isinstance(repeats, int) or isinstance(repeats, bool) or repeats < 1:
        raise ValueError(f"--repeats: must be a whole number >= 1, got {repeats!r}")
    return repeats


def check(args) -> None:
    """Refuse bad options and outputs before any work: nothing is read, compiled or written.

    :func:`run` calls it first; the CLI may call it before it compiles kernels. A
    ``BPA_BENCH_CTSILVA`` that names no executable file is refused when ctsilva is asked for.
    """
    for c in args.cases:
        if c not in CASES:
            raise ValueError(f"--cases: unknown case {c!r}; choose from {', '.join(CASES)}")
    for i in args.impl:
        if i not in IMPLEMENTATIONS:
            raise ValueError(f"--impl: unknown implementation {i!r}; choose from {', '.join(IMPLEMENTATIONS)}")
    _repeats(args)
    if "ctsilva" in args.impl:
        ctsilva_binary()   # raises when the variable is set but names no executable
    if args.output:
        check_outputs([("-o", args.output, (".json",))], force=args.force)


def _available(args) -> dict:
    """Implementation -> None when it can run, else why it is skipped."""
    why = {"bpa": None, "ctsilva": None, "open3d": None, "meshlab": None}
    if importlib.util.find_spec("open3d") is None:
        why["open3d"] = "not installed (pip install 'bpa-scan[compare]')"
    if importlib.util.find_spec("pymeshlab") is None:
        why["meshlab"] = "not installed (pip install 'bpa-scan[compare]')"
    if "ctsilva" in args.impl and ctsilva_binary() is None:
        why["ctsilva"] = (f"{CTSILVA_ENV} is not set: build ctsilva/bpa (cmake, Release) and set "
                          f"{CTSILVA_ENV} to its driver, build/bpa")
    return why


def run(args) -> int:
    """Run ``bpa bench`` with the parsed ``args``; returns the exit status."""
    check(args)
    repeats = _repeats(args)
    output = None
    if args.output:
        output = Path(args.output)
        output.parent.mkdir(parents=True, exist_ok=True)
    skipped = _available(args)
    for impl in args.impl:
        if skipped[impl]:
            _progress(args, f"skipping {impl}: {skipped[impl]}")
    ct = {}
    if not args.no_compile_time:
        ct = compile_times()
        _progress(args, f"bpa first call: {ct['cold_cache_s']:.1f} s with a cold Numba cache "
                        f"(compiling), {ct['warm_cache_s']:.2f} s with the cache from a previous process")
    rows = []
    for case in args.cases:
        for n in args.sizes:
            runs = [(impl, w) for impl in args.impl if not skipped[impl]
                    and not (impl == "meshlab" and n > args.meshlab_max)
                    for w in (args.workers if impl == "bpa" else [1])]
            rows += run_interleaved([case], [n], runs, repeats=repeats, timeout=args.timeout,
                                    on_result=lambda row: _progress(args, format_table([row]).splitlines()[-1]))
    summaries = summarize(rows)
    result = {"compile": ct, "rows": [asdict(r) for r in rows]}
    if repeats > 1:
        result["summary"] = [asdict(s) for s in summaries]
    if output is not None:
        output.write_text(json.dumps(json_safe(result), indent=2, allow_nan=False) + "\n")
    if args.json:
        print(json.dumps(json_safe(result), indent=1, allow_nan=False))
    elif not args.quiet:
        if ct:
            print(f"bpa first call: {ct['cold_cache_s']:.1f} s cold cache, "
                  f"{ct['warm_cache_s']:.2f} s warm cache")
        print(format_table(rows))
        if repeats > 1:
            print(f"\nmedians of {repeats} interleaved runs; seconds: the reconstruction alone "
                  f"(ctsilva: its own figure; wall s: its whole process)")
            print(format_summary(summaries))
    return 0
