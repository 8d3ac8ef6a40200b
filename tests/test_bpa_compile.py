"""Every kernel of the Ball-Pivoting core compiles once per process, whoever calls it.

Numba compiles a function again for every new combination of argument types: int32 against
int64 indices, and each literal constant (``-1``, ``0``) passed where a variable would do. The
kernels pass int64 vertex indices and non-literal constants to their helpers, so that a first
run compiles each once; this test counts the compiles of a fresh process on an empty cache.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter

import pytest

_CHILD = r"""
import json, sys
from numba.core import event
names = []
class Recorder(event.Listener):
    def on_start(self, ev):
        fn = ev.data["dispatcher"].py_func
        names.append((f"{fn.__module__}.{fn.__qualname__}", str(ev.data["args"])))
    def on_end(self, ev):
        pass
event.register("numba:compile", Recorder())
import bpa
from bpa.samples import sample_cloud
points, normals = sample_cloud("bunny", 110_000, seed=1)
mesh = bpa.reconstruct(points, normals=normals, workers=2)             # slab threads and seams
r = mesh.stats.radii[0]
bpa.reconstruct(points[:20_000], [r, 1.6 * r], normals=normals[:20_000], workers=1)  # reactivate
json.dump(names, open(sys.argv[1], "w"))
"""


@pytest.mark.slow
def test_each_core_kernel_compiles_once_on_a_fresh_cache(tmp_path):
    out = tmp_path / "compiles.json"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    res = subprocess.run([sys.executable, "-c", _CHILD, str(out)], env=env, capture_output=True,
                         text=True, timeout=900, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    compiles = json.loads(out.read_text())
    core = Counter(name for name, _ in compiles
                   if name.split(".")[1] in ("_kernels", "_grid", "pivoting", "_front", "_tiles"))
    assert "bpa._kernels._pivot" in core and "bpa._kernels.reactivate" in core
    again = {name: [sig for n, sig in compiles if n == name] for name, k in core.items() if k > 1}
    assert not again, f"compiled more than once: {again}"
