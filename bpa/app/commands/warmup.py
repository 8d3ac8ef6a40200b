"""``bpa warmup``: compile every kernel once for this machine, and say where the cache is."""
from __future__ import annotations

import sys

from bpa.app.warmup import UNITS, announcement, cache_location, cold_units, free_cpus, idle_cpus, warm


def run(args) -> int:
    """Run ``bpa warmup`` with the parsed ``args`` (``quiet``); returns the exit status.

    Prints, on stdout, what was compiled and how long it took, and where the cache lives; with
    ``--quiet`` nothing. The line before the work (how many units, about how long) goes to stderr.
    """
    quiet = bool(getattr(args, "quiet", False))
    cold = cold_units(UNITS)
    idle = idle_cpus() if len(cold) > 1 else None  # one look at the CPUs, for the plan and the line
    processes = free_cpus(idle) if idle is not None else 1
    if cold and not quiet:
        print(f"bpa warmup: {', '.join(cold)}: {announcement(cold, processes, idle)} ...",
              file=sys.stderr, flush=True)
    result = warm(UNITS, processes=processes, stream=sys.stderr)
    if quiet:
        return 0
    if result.compiled:
        print(f"compiled: {result.kernels} kernel specialisations ({', '.join(result.compiled)}) in "
              f"{result.seconds:.1f} s, {result.processes} process{'es' if result.processes > 1 else ''} "
              f"side by side")
    else:
        print(f"compiled: nothing, every kernel was already cached (checked in {result.seconds:.2f} s)")
    location = cache_location()
    print(f"cache   : {location.describe()}")
    print("          set NUMBA_CACHE_DIR to keep it elsewhere; deleting it only costs one more warm-up")
    return 0
