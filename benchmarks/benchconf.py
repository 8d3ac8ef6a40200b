"""Benchmark conventions, importable as ``benchconf`` (a ``conftest`` import would be ambiguous
when tests/ and benchmarks/ run in one pytest session).

CI runs every benchmark once as a smoke test on small inputs (``--benchmark-disable``). The full
comparison, at the sizes the issues name, is ``BPA_BENCH_FULL=1 python -m pytest benchmarks
--benchmark-only``. Each benchmark picks its sizes through :func:`sizes`.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

FULL = os.environ.get("BPA_BENCH_FULL", "") not in ("", "0")
MESHES = Path(__file__).resolve().parent.parent / "bpa" / "data" / "meshes"


def sizes(small, full):
    """The parameter list to benchmark: ``small`` in CI, ``full`` when BPA_BENCH_FULL=1."""
    return list(full if FULL else small)


def report(benchmark, **values):
    """Attach measured quantities (faces, µs/point, peak memory ...) to the benchmark's JSON."""
    benchmark.extra_info.update(values)
    line = " ".join(f"{k}={v}" for k, v in values.items())
    print(f"\n[{benchmark.name}] {line}", file=sys.stderr)
