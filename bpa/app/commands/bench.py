"""``bpa bench``: time bpa.reconstruct beside Open3D and MeshLab on this machine."""
from __future__ import annotations

import importlib.util
import json
from dataclasses import asdict

from bpa.app.benchmarking import (CASES, IMPLEMENTATIONS, compile_times, format_table,
                                  make_cloud, run_isolated)
from bpa.io import check_output_path


def configure(p) -> None:
    """The description, options and runner of ``bpa bench`` on its sub-parser ``p``."""
    p.description = ("Runs each implementation in a fresh process on the same cloud and prints "
                     "time, microseconds per point, peak memory, faces, boundary edges, "
                     "non-manifold edges and empty-ball violations (sampled).")
    p.add_argument("--sizes", default="100000,1000000", help="comma-separated point counts")
    p.add_argument("--cases", default="bunny,five-scans",
                   help="comma-separated cases: bunny, bunny-3radii, five-scans, two-cameras")
    p.add_argument("--impl", default="bpa,open3d,meshlab", help="comma-separated implementations")
    p.add_argument("--workers", default="1,0", help="thread counts for bpa (0: all cores)")
    p.add_argument("--meshlab-max", type=int, default=200_000,
                   help="skip MeshLab above this many points (it is superlinear)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per run before giving up")
    p.add_argument("--no-compile-time", action="store_true",
                   help="skip measuring the first-call compile time (about a minute)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.add_argument("--force", action="store_true", help="overwrite the JSON file")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``bpa bench`` with the parsed ``args``; returns the exit status."""
    sizes = [int(s) for s in args.sizes.split(",") if s]
    cases = [c for c in args.cases.split(",") if c]
    impls = [i for i in args.impl.split(",") if i]
    workers = [int(w) for w in args.workers.split(",") if w]
    for c in cases:
        if c not in CASES:
            raise ValueError(f"--cases: unknown case {c!r}; choose from {', '.join(CASES)}")
    for i in impls:
        if i not in IMPLEMENTATIONS:
            raise ValueError(f"--impl: unknown implementation {i!r}; choose from {', '.join(IMPLEMENTATIONS)}")
    if args.json:
        check_output_path(args.json, args.force)
    available = {"bpa": True, "open3d": importlib.util.find_spec("open3d") is not None,
                 "meshlab": importlib.util.find_spec("pymeshlab") is not None}
    ct = {}
    if not args.no_compile_time:
        ct = compile_times()
        print(f"bpa first call: {ct['cold_cache_s']:.1f} s with a cold Numba cache (compiling), "
              f"{ct['warm_cache_s']:.2f} s with the cache from a previous process", flush=True)
    rows = []
    for case in cases:
        for n in sizes:
            cloud = make_cloud(case, n)
            for impl in impls:
                if not available[impl]:
                    print(f"skipping {impl}: not installed (pip install 'bpa-scan[compare]')")
                    continue
                if impl == "meshlab" and n > args.meshlab_max:
                    continue
                for w in (workers if impl == "bpa" else [1]):
                    row = run_isolated(impl, case, n, workers=w, timeout=args.timeout, cloud=cloud)
                    rows.append(row)
                    print(format_table([row]).splitlines()[-1], flush=True)
    print()
    print(format_table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"compile": ct, "rows": [asdict(r) for r in rows]}, fh, indent=2)
    return 0
