"""``bpa bench``: time bpa.reconstruct beside Open3D and MeshLab on this machine."""
from __future__ import annotations

import importlib.util
import json
from dataclasses import asdict

from bpa.app.benchmarking import (CASES, IMPLEMENTATIONS, compile_times, format_table,
                                  make_cloud, run_isolated)
from bpa.io import check_output_path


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
