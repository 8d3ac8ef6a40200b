"""Hostile clouds for the Ball-Pivoting core: far-apart parts, coincident points, duplicates.

Cases that once corrupted the heap run in a subprocess, so that a crash fails the test instead
of taking the test run down with it.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import bpa
from naive import edge_report
from surfaces import fibonacci_sphere


def run_isolated(code: str, timeout: float = 240.0) -> str:
    """Run ``code`` in a fresh interpreter; fail on a crash, return its stdout."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert "free(" not in proc.stderr and "corruption" not in proc.stderr, proc.stderr[-2000:]
    return proc.stdout


_SPHERES = """
import numpy as np, bpa
rng = np.random.default_rng(0)
p = rng.normal(size=(3000, 3)); p /= np.linalg.norm(p, axis=1, keepdims=True)
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_two_spheres_far_apart_along_one_axis_keep_both_meshes(workers):
    # 5e8 / (2 * 0.1) = 2.5e9 cells along x: more than an int32 cell coordinate holds
    out = run_isolated(_SPHERES + f"""
one = bpa.reconstruct(p, 0.1, normals=p, workers=1)
m = bpa.reconstruct(np.vstack([p, p + [5e8, 0, 0]]), 0.1, normals=np.vstack([p, p]),
                    workers={workers})
far = (m.faces >= 3000).all(axis=1).sum()
near = (m.faces < 3000).all(axis=1).sum()
print(len(one.faces), near, far, len(m.faces))
""")
    single, near, far, total = map(int, out.split())
    assert near + far == total
    assert near >= 0.99 * single and far >= 0.99 * single


def test_stray_point_far_from_a_small_patch_does_not_hide_the_patch():
    out = run_isolated(_SPHERES + """
pts = np.vstack([[0.0, 0.0, 0.0], 0.1 * p + [4.3e8, 0, 0]])
nrm = np.vstack([[1.0, 0.0, 0.0], p])
alone = bpa.reconstruct(0.1 * p + [4.3e8, 0, 0], 0.01, normals=p, workers=1)
m = bpa.reconstruct(pts, 0.01, normals=nrm, workers=4)
print(len(alone.faces), len(m.faces))
""")
    alone, got = map(int, out.split())
    assert alone > 5000 and got >= 0.99 * alone


def test_a_grid_of_more_than_2_62_cells_is_refused_with_the_extent():
    p, n = fibonacci_sphere(200)
    far = np.vstack([p, [[1e15, 1e15, 1e15]], [[-1e15, 2e15, -3e15]]])
    nrm = np.vstack([n, [[1.0, 0, 0]], [[1.0, 0, 0]]])
    with pytest.raises(ValueError, match=r"the cloud spans 1e\+16 cells along x, .* along z \(cells of side 2 \* radius = 0.2"):
        bpa.reconstruct(far, 0.1, normals=nrm)


def test_an_extent_beyond_int64_cells_along_one_axis_is_refused_not_wrapped():
    # 1e18 / 2e-9 = 5e26 cells along x: an int64 count would wrap to a one-cell grid
    p, n = fibonacci_sphere(200)
    far = np.vstack([p, [[1e18, 0.0, 0.0]]])
    with pytest.raises(ValueError, match=r"the cloud spans 5e\+26 cells along x, "):
        bpa.reconstruct(far, 1e-9, normals=np.vstack([n, [[1.0, 0, 0]]]))
