"""Side-by-side benchmarks of ``bpa.reconstruct`` against Open3D and MeshLab on the same clouds.

Used by ``benchmarks/bench_bpa.py`` (pytest-benchmark) and by ``bpa bench`` (a table on the
user's own machine). Every run of :func:`run_isolated` happens in a fresh process, so that peak
memory is the run's own and one implementation's caches cannot help another.

Cases
-----
``bunny``        the Stanford bunny sampled uniformly, one radius r = 2.5·d
``bunny-3radii`` the same cloud, three radii (1.5, 2.5, 4)·d
``five-scans``   five overlapping noisy samplings of the bunny (like merged range scans), one
                 radius 2.5·d of a single sampling
``two-cameras``  the union of two cameras' clouds before averaging: the same surface locations
                 seen twice with independent noise (σ = 0.3·d), one radius 2.5·d of one camera
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import bpa
from bpa.audit import edge_report, empty_ball_check
from bpa.samples import sample_cloud
from bpa.spacing import mean_spacing

CASES = ("bunny", "bunny-3radii", "five-scans", "two-cameras")
IMPLEMENTATIONS = ("bpa", "open3d", "meshlab")


@dataclass
class BenchResult:
    """One timed reconstruction."""

    impl: str
    case: str
    points: int
    workers: int
    seconds: float
    us_per_point: float
    peak_mb: float
    faces: int
    boundary_edges: int
    nonmanifold_edges: int
    empty_ball_violations: int   # among up to 2,000 sampled faces
    error: str = ""


def make_cloud(case: str, n: int, seed: int = 0):
    """The cloud of a benchmark case: points (n, 3), normals (n, 3), radii (tuple)."""
    if case not in CASES:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    if n < 100:
        raise ValueError(f"n must be at least 100, got {n}")
    rng = np.random.default_rng(seed)
    if case in ("bunny", "bunny-3radii"):
        points, normals = sample_cloud("bunny", n, seed=seed)
        d = mean_spacing(points)
        radii = (2.5 * d,) if case == "bunny" else (1.5 * d, 2.5 * d, 4.0 * d)
        return points, normals, radii
    if case == "five-scans":
        parts = [sample_cloud("bunny", n // 5 + (k < n % 5), seed=seed + k) for k in range(5)]
        d = mean_spacing(parts[0][0])
        points = np.concatenate([p + rng.normal(scale=0.1 * d, size=p.shape) for p, _ in parts])
        normals = np.concatenate([nrm for _, nrm in parts])
        return points, normals, (2.5 * d,)
    base, normals = sample_cloud("bunny", n // 2, seed=seed)
    d = mean_spacing(base)
    cams = [base + rng.normal(scale=0.3 * d, size=base.shape) for _ in range(2)]
    points = np.concatenate(cams)
    if len(points) < n:
        points = np.vstack([points, cams[0][: n - len(points)]])
    return points, np.concatenate([normals, normals])[: len(points)], (2.5 * d,)


def _ball_failures(points, faces, radii):
    """Sampled faces (2,000) with no empty ball of any of the radii, existing or not."""
    check = empty_ball_check(points, faces, tuple(radii), sample=2000)
    return check["violations"] + check["no_ball"]


def reconstruct_with(impl: str, points, normals, radii, workers=None):
    """Run one implementation; returns faces (m, 3) int64 indexing ``points``."""
    if impl == "bpa":
        return bpa.reconstruct(points, radii, normals=normals, workers=workers or None).faces
    if impl == "open3d":
        import open3d as o3d  # optional extra, loaded only when compared against

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        cloud.normals = o3d.utility.Vector3dVector(normals)
        mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
            cloud, o3d.utility.DoubleVector(list(radii)))
        # Open3D keeps the input points as vertices, in order
        return np.asarray(mesh.triangles, dtype=np.int64)
    if impl == "meshlab":
        import pymeshlab  # optional extra, loaded only when compared against

        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=points, v_normals_matrix=normals))
        for r in radii:  # MeshLab's own way to use several radii
            ms.generate_surface_reconstruction_ball_pivoting(
                ballradius=pymeshlab.PureValue(r), deletefaces=False)
        return np.asarray(ms.current_mesh().face_matrix(), dtype=np.int64)
    raise ValueError(f"impl must be one of {IMPLEMENTATIONS}, got {impl!r}")


def run_inline(impl, case, n, *, workers=None, cloud=None) -> BenchResult:
    """Time one reconstruction in this process (no peak-memory figure)."""
    points, normals, radii = cloud if cloud is not None else make_cloud(case, n)
    t = time.perf_counter()
    faces = reconstruct_with(impl, points, normals, radii, workers)
    seconds = time.perf_counter() - t
    edges = edge_report(faces)
    return BenchResult(impl, case, len(points), workers or 0, seconds, 1e6 * seconds / len(points),
                       float("nan"), len(faces), edges["boundary_edges"], edges["non_manifold_edges"],
                       _ball_failures(points, faces, radii))


def rss_mb() -> float:
    """This process's resident memory now, in MiB (``VmRSS``; NaN where /proc is missing)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _child(args):
    """Entry point of the measuring subprocess: load the cloud, run once, print JSON."""
    impl, case, path, workers = args[0], args[1], args[2], int(args[3])
    data = np.load(path)
    points, normals, radii = data["points"], data["normals"], tuple(data["radii"])
    if impl == "bpa":  # load the compiled kernels before the baseline is taken
        bpa.reconstruct(points[:500], radii[0] * 10, normals=normals[:500], workers=1)
    else:
        reconstruct_with(impl, points[:500], normals[:500], (radii[0] * 10,), workers)
    base = rss_mb()
    t = time.perf_counter()
    faces = reconstruct_with(impl, points, normals, radii, workers or None)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 - base
    edges = edge_report(faces)
    print(json.dumps(asdict(BenchResult(
        impl, case, len(points), workers, seconds, 1e6 * seconds / len(points), peak, len(faces),
        edges["boundary_edges"], edges["non_manifold_edges"],
        _ball_failures(points, faces, radii))), allow_nan=True))


def run_isolated(impl, case, n, *, workers=0, timeout=None, cloud=None) -> BenchResult:
    """Time one reconstruction in a fresh process, with its peak memory above the loaded cloud."""
    points, normals, radii = cloud if cloud is not None else make_cloud(case, n)
    with tempfile.TemporaryDirectory(prefix="bpa-bench-") as tmp:
        path = Path(tmp) / "cloud.npz"
        np.savez(path, points=points, normals=normals, radii=np.asarray(radii))
        cmd = [sys.executable, "-c", "import sys, bpa.app.benchmarking as b; b._child(sys.argv[1:])",
               impl, case, str(path), str(workers or 0)]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            return BenchResult(impl, case, len(points), workers, float("nan"), float("nan"),
                               float("nan"), 0, 0, 0, 0, error=f"did not finish in {timeout:g} s")
    if out.returncode != 0:
        tail = (out.stderr or out.stdout).strip().splitlines()[-1:] or ["no output"]
        return BenchResult(impl, case, len(points), workers, float("nan"), float("nan"),
                           float("nan"), 0, 0, 0, 0, error=tail[0])
    return BenchResult(**json.loads(out.stdout.strip().splitlines()[-1]))


def compile_times() -> dict:
    """First-call time of bpa.reconstruct in fresh processes: cold cache, then warm cache."""
    code = ("import time, numpy as np; t = time.perf_counter(); import bpa; "
            "g = np.stack(np.meshgrid(np.arange(6.0), np.arange(6.0), [0.0]), -1).reshape(-1, 3); "
            "bpa.reconstruct(g, 0.8, normals=np.tile([0, 0, 1.0], (36, 1))); "
            "print(time.perf_counter() - t)")
    out = {}
    with tempfile.TemporaryDirectory(prefix="bpa-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold_cache_s", "warm_cache_s"):
            res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 env=env, check=True)
            out[label] = float(res.stdout.strip().splitlines()[-1])
    return out


def format_table(results) -> str:
    """A plain-text table of :class:`BenchResult` rows, with speed-ups against bpa."""
    head = (f"{'case':<13}{'impl':<9}{'points':>10}{'thr':>4}{'seconds':>9}{'us/pt':>8}"
            f"{'peak MB':>9}{'faces':>10}{'boundary':>10}{'nonmf':>6}{'ball!':>6}{'x bpa':>7}")
    lines = [head, "-" * len(head)]
    ours = {}
    for r in results:
        if r.impl == "bpa" and not r.error:
            ours.setdefault((r.case, r.points), r.seconds)
    for r in results:
        if r.error:
            lines.append(f"{r.case:<13}{r.impl:<9}{r.points:>10}{r.workers:>4}  {r.error}")
            continue
        base = ours.get((r.case, r.points))
        ratio = f"{r.seconds / base:7.2f}" if base else "      -"
        lines.append(f"{r.case:<13}{r.impl:<9}{r.points:>10}{r.workers:>4}{r.seconds:>9.2f}"
                     f"{r.us_per_point:>8.2f}{r.peak_mb:>9.0f}{r.faces:>10}{r.boundary_edges:>10}"
                     f"{r.nonmanifold_edges:>6}{r.empty_ball_violations:>6}{ratio}")
    return "\n".join(lines)
