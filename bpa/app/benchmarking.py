"""Side-by-side benchmarks of ``bpa.reconstruct`` against ctsilva/bpa, Open3D and MeshLab on the
same clouds.

Used by ``benchmarks/bench_bpa.py`` (pytest-benchmark) and by ``bpa bench`` (a table on the
user's own machine). Every run of :func:`run_isolated` happens in a fresh process, so that peak
memory is the run's own and one implementation's caches cannot help another;
:func:`run_interleaved` repeats every implementation in turn on the same cloud and
:func:`summarize` takes the medians.

ctsilva/bpa (the C++ implementation by a co-author of the 1999 paper) is not a Python package:
build its driver yourself and point ``BPA_BENCH_CTSILVA`` at it (:func:`ctsilva_binary`). It is
given the same points, normals and radii as a ``.xyz`` text file written with every digit, and
its own figure for the reconstruction (``time: T s``, reading and writing excluded) is the one
compared; the wall time of its whole process is shown beside it.

Cases
-----
``bunny``        the Stanford bunny sampled uniformly, one radius r = 2.5·d
``bunny-3radii`` the same cloud, three radii (1.5, 2.5, 4)·d
``five-scans``   five overlapping noisy samplings of the bunny (like merged range scans), one
                 radius 2.5·d of a single sampling
``two-cameras``  the union of two cameras' clouds before averaging: the same surface locations
                 seen twice with independent noise (σ = 0.3·d), one radius 2.5·d of one camera
``fandisk``, ``fandisk-five-scans``
                 the same as ``bunny`` and ``five-scans`` on the fandisk (a CAD part: flat
                 faces, sharp edges)

First runs
----------
:func:`compile_profile` runs one ``bpa`` command in a fresh process and records, through
Numba's event API (``numba:compile``), every kernel it compiles and for how long;
:func:`first_run_times` times a command on a fresh kernel cache and again on the cache it left,
round after round. From the shell::

    python -m bpa.app.benchmarking compile -- demo --steps 60 --out /tmp/demo --force
    python -m bpa.app.benchmarking first-run --rounds 3 -- demo --steps 60 --out /tmp/demo --force
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numba.core import event as numba_event

import bpa
from bpa.app import cli
from bpa.audit import edge_report, empty_ball_check
from bpa.samples import sample_cloud
from bpa.spacing import mean_spacing

CASES = ("bunny", "bunny-3radii", "five-scans", "two-cameras", "fandisk", "fandisk-five-scans")
IMPLEMENTATIONS = ("bpa", "ctsilva", "open3d", "meshlab")

#: The environment variable that names the built ctsilva/bpa driver.
CTSILVA_ENV = "BPA_BENCH_CTSILVA"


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
    wall_s: float = float("nan")  # whole process, reading and writing included (ctsilva only)
    misoriented_edges: int = 0


def make_cloud(case: str, n: int, seed: int = 0):
    """The cloud of a benchmark case: points (n, 3), normals (n, 3), radii (tuple)."""
    if case not in CASES:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    if n < 100:
        raise ValueError(f"n must be at least 100, got {n}")
    rng = np.random.default_rng(seed)
    mesh = "fandisk" if case.startswith("fandisk") else "bunny"
    if case in ("bunny", "bunny-3radii", "fandisk"):
        points, normals = sample_cloud(mesh, n, seed=seed)
        d = mean_spacing(points)
        radii = (1.5 * d, 2.5 * d, 4.0 * d) if case == "bunny-3radii" else (2.5 * d,)
        return points, normals, radii
    if case in ("five-scans", "fandisk-five-scans"):
        parts = [sample_cloud(mesh, n // 5 + (k < n % 5), seed=seed + k) for k in range(5)]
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


_CTSILVA_REPORT = re.compile(r"(\d+) points, (\d+) triangles, time: ([-+0-9.eE]+|inf|nan) s")


def ctsilva_binary(path=None) -> Path | None:
    """The ctsilva/bpa driver to compare against, or None when none is named.

    Parameters
    ----------
    path : str or Path, optional
        The driver; default: the ``BPA_BENCH_CTSILVA`` environment variable (unset or empty:
        None).

    Returns
    -------
    Path or None

    Raises
    ------
    FileNotFoundError
        The path names no file.
    PermissionError
        The file is not executable.
    """
    raw = os.environ.get(CTSILVA_ENV, "") if path is None else str(path)
    if not raw:
        return None
    binary = Path(raw).expanduser()
    if not binary.is_file():
        raise FileNotFoundError(f"{CTSILVA_ENV}: {raw!r} is not a file (build ctsilva/bpa and name "
                                f"its driver, build/bpa)")
    if not os.access(binary, os.X_OK):
        raise PermissionError(f"{CTSILVA_ENV}: {raw!r} is not executable")
    return binary


def write_xyz(path, points, normals) -> None:
    """Write ``x y z nx ny nz`` per line with the shortest digits that read back to the same doubles."""
    rows = np.hstack([np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64)])
    with open(path, "w") as fh:
        fh.writelines(" ".join(map(repr, row)) + "\n" for row in rows.tolist())


def read_off_faces(path, n_points: int) -> np.ndarray:
    """The faces of an OFF file whose vertices are the input points in their order: (m, 3) int64."""
    with open(path) as fh:
        if fh.readline().strip() != "OFF":
            raise ValueError(f"{path}: not an OFF file")
        nv, nf = (int(v) for v in fh.readline().split()[:2])
        if nv != n_points:
            raise ValueError(f"{path}: {nv} vertices, expected the {n_points} input points")
        for _ in range(nv):
            fh.readline()
        faces = np.loadtxt(fh, dtype=np.int64, ndmin=2) if nf else np.zeros((0, 4), np.int64)
    if faces.shape != (nf, 4) or (nf and not (faces[:, 0] == 3).all()):
        raise ValueError(f"{path}: expected {nf} triangles '3 a b c', got shape {faces.shape}")
    return np.ascontiguousarray(faces[:, 1:])


def _peak_rss_mb(pid: int) -> float:
    """Peak resident memory of a running process so far (``VmHWM``), in MiB; NaN when unknown."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _run_measured(cmd, timeout):
    """Run ``cmd``; returns (returncode, stdout, stderr, wall seconds, peak RSS in MiB).

    The peak is the program's own high-water mark (``VmHWM``, reset by ``exec``), read every
    10 ms while it runs: the last reading before it exits."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        peak = float("nan")
        while proc.poll() is None:
            if timeout is not None and time.perf_counter() - t > timeout:
                proc.kill()
                proc.wait()
                raise subprocess.TimeoutExpired(cmd, timeout)
            now = _peak_rss_mb(proc.pid)
            peak = now if now == now else peak
            time.sleep(0.01)
        wall = time.perf_counter() - t
        out.seek(0)
        err.seek(0)
        return proc.returncode, out.read(), err.read(), wall, peak


def run_ctsilva(binary, xyz_path, points, radii, *, case: str = "", timeout=None) -> BenchResult:
    """Run the ctsilva/bpa driver on ``xyz_path`` (the cloud ``points`` written by :func:`write_xyz`).

    Parameters
    ----------
    binary : str or Path
        Its driver (``build/bpa``), usage ``bpa <points.xyz> <r1,r2,...> <mesh.off>``.
    xyz_path : str or Path
    points : (n, 3) float64
        The same points, to audit its mesh against.
    radii : sequence of float
        Passed with every digit (``repr``), so that both implementations use the same radii.
    case : str
    timeout : float, optional
        Seconds before its process is stopped (an error row).

    Returns
    -------
    BenchResult
        ``seconds``: its own reported reconstruction time; ``wall_s``: its whole process;
        ``peak_mb``: the process's peak resident memory, the loaded cloud included (sampled
        every 10 ms; NaN for a run too short to sample).
    """
    n = len(points)

    def failed(message):
        return BenchResult("ctsilva", case, n, 1, float("nan"), float("nan"), float("nan"), 0, 0, 0, 0,
                           error=message)

    with tempfile.TemporaryDirectory(prefix="bpa-bench-ctsilva-") as tmp:
        mesh = Path(tmp) / "mesh.off"
        cmd = [str(binary), str(xyz_path), ",".join(repr(float(r)) for r in radii), str(mesh)]
        try:
            code, out, err, wall, peak = _run_measured(cmd, timeout)
        except subprocess.TimeoutExpired:
            return failed(f"did not finish in {timeout:g} s")
        except OSError as exc:
            return failed(f"could not run {binary}: {exc}")
        found = _CTSILVA_REPORT.search(out)
        if code != 0 or found is None:
            tail = (err or out).strip().splitlines()[-1:] or ["no output"]
            return failed(f"exit status {code}: {tail[0]}" if code else f"no 'time: T s' in its output: {tail[0]}")
        if int(found.group(1)) != n:
            return failed(f"it read {found.group(1)} points of {n}")
        try:
            faces = read_off_faces(mesh, n)
        except (OSError, ValueError) as exc:
            return failed(str(exc))
    if len(faces) != int(found.group(2)):
        return failed(f"it reported {found.group(2)} triangles but wrote {len(faces)}")
    seconds = float(found.group(3))
    edges = edge_report(faces)
    return BenchResult("ctsilva", case, n, 1, seconds, 1e6 * seconds / n, peak, len(faces),
                       edges["boundary_edges"], edges["non_manifold_edges"],
                       _ball_failures(points, faces, radii), wall_s=wall,
                       misoriented_edges=edges["misoriented_edges"])


def reconstruct_with(impl: str, points, normals, radii, workers=None):
    """Run one in-process implementation (bpa, open3d, meshlab); returns faces (m, 3) int64
    indexing ``points``."""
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
    if impl == "ctsilva":
        raise ValueError("impl 'ctsilva' is a separate program: run it with run_ctsilva (or "
                         "run_inline / run_isolated, which write its input file)")
    raise ValueError(f"impl must be one of {IMPLEMENTATIONS}, got {impl!r}")


def _cloud_file(workdir, suffix: str, points, normals, radii) -> Path:
    """``workdir/cloud.npz`` or ``workdir/cloud.xyz``, written the first time it is asked for.

    One cloud per ``workdir``: repeated runs on the same cloud read the same file."""
    path = Path(workdir) / f"cloud{suffix}"
    if not path.exists():
        if suffix == ".xyz":
            write_xyz(path, points, normals)
        else:
            np.savez(path, points=points, normals=normals, radii=np.asarray(radii))
    return path


def _ctsilva_or_error(case, n):
    """The ctsilva driver, or an error row saying how to name it."""
    binary = ctsilva_binary()
    if binary is None:
        return None, BenchResult("ctsilva", case, n, 1, float("nan"), float("nan"), float("nan"),
                                 0, 0, 0, 0, error=f"{CTSILVA_ENV} is not set")
    return binary, None


def run_inline(impl, case, n, *, workers=None, cloud=None, timeout=None) -> BenchResult:
    """Time one reconstruction in this process (no peak-memory figure); ctsilva runs as its
    own process (its own reported time, with its peak memory)."""
    points, normals, radii = cloud if cloud is not None else make_cloud(case, n)
    if impl == "ctsilva":
        return run_isolated(impl, case, n, cloud=(points, normals, radii), timeout=timeout)
    t = time.perf_counter()
    faces = reconstruct_with(impl, points, normals, radii, workers)
    seconds = time.perf_counter() - t
    edges = edge_report(faces)
    return BenchResult(impl, case, len(points), workers or 0, seconds, 1e6 * seconds / len(points),
                       float("nan"), len(faces), edges["boundary_edges"], edges["non_manifold_edges"],
                       _ball_failures(points, faces, radii),
                       misoriented_edges=edges["misoriented_edges"])


def rss_mb() -> float:
    """This process's resident memory now, in MiB (``VmRSS``; NaN where /proc is missing)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


#: Points a thread of the warm-up call of :func:`_warm_up_bpa`: enough that it takes the path
#: of the timed call (slab threads, the grid's and the seam stitch's threads need 50,000 to
#: 100,000 points a thread).
WARM_UP_POINTS_PER_THREAD = 120_000


def _warm_up_bpa(points, normals, radii, workers):
    """Load the kernels that the timed ``bpa.reconstruct`` call will run, by the same call on
    an even subsample of the cloud (radii scaled to its spacing). With ``workers`` threads
    the kernels of the slab threads and of the seam stitch are other kernels than one
    thread's: a warm-up of 500 points on one thread left four of them (the seam stitch's
    ``to_absolute``, ``frozen_rows``, ``queue_rows``, ``seed_cells``) to be loaded from the
    cache inside the timed two-thread call (2026-12-16, commit 6f2d1ed)."""
    threads = workers or (os.cpu_count() or 1)
    m = min(len(points), WARM_UP_POINTS_PER_THREAD * threads)
    step = max(1, len(points) // m)
    scale = 1.1 * math.sqrt(step)     # a surface sampled 1 in ``step``: spacing * sqrt(step)
    bpa.reconstruct(points[::step], tuple(r * scale for r in radii), normals=normals[::step],
                    workers=threads)


def _child(args):
    """Entry point of the measuring subprocess: load the cloud, run once, print JSON."""
    impl, case, path, workers = args[0], args[1], args[2], int(args[3])
    data = np.load(path)
    points, normals, radii = data["points"], data["normals"], tuple(data["radii"])
    if impl == "bpa":  # load the compiled kernels before the baseline is taken
        _warm_up_bpa(points, normals, radii, workers)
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
        _ball_failures(points, faces, radii), misoriented_edges=edges["misoriented_edges"])),
        allow_nan=True))


def run_isolated(impl, case, n, *, workers=0, timeout=None, cloud=None, workdir=None) -> BenchResult:
    """Time one reconstruction in a fresh process, with its peak memory above the loaded cloud.

    Parameters
    ----------
    impl, case : str
    n : int
        Points of ``make_cloud(case, n)`` when ``cloud`` is not given.
    workers : int
        Threads for bpa (0: all cores); the others run on one.
    timeout : float, optional
        Seconds before the run is stopped (an error row).
    cloud : (points, normals, radii), optional
    workdir : str or Path, optional
        A folder that holds the input files of this one cloud, kept between calls so that
        repeated runs do not write them again. Default: a temporary folder per call.

    Returns
    -------
    BenchResult
        With ``error`` set instead of raising when the run fails or times out.
    """
    points, normals, radii = cloud if cloud is not None else make_cloud(case, n)
    binary = None
    if impl == "ctsilva":
        binary, missing = _ctsilva_or_error(case, len(points))
        if missing is not None:
            return missing
    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="bpa-bench-") as tmp:
            return run_isolated(impl, case, n, workers=workers, timeout=timeout,
                                cloud=(points, normals, radii), workdir=tmp)
    if impl == "ctsilva":
        xyz = _cloud_file(workdir, ".xyz", points, normals, radii)
        return run_ctsilva(binary, xyz, points, radii, case=case, timeout=timeout)
    path = _cloud_file(workdir, ".npz", points, normals, radii)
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


def run_interleaved(cases, sizes, runs, *, repeats: int = 3, timeout=None, on_result=None) -> list:
    """Every run of ``runs`` in turn, ``repeats`` times, on the same cloud of each case and size.

    Parameters
    ----------
    cases : sequence of str
    sizes : sequence of int
    runs : sequence of (impl, workers)
        E.g. ``[("bpa", 1), ("bpa", 2), ("ctsilva", 1)]``. Round k runs each once, in this order,
        before round k + 1 starts, so that a change of load on a shared machine reaches all of
        them alike.
    repeats : int
    timeout : float, optional
        Seconds per run.
    on_result : callable, optional
        Called with each :class:`BenchResult` as it finishes.

    Returns
    -------
    list of BenchResult
        Every run; :func:`summarize` takes the medians.
    """
    if not isinstance(repeats, int) or isinstance(repeats, bool) or repeats < 1:
        raise ValueError(f"repeats must be a positive integer, got {repeats!r}")
    rows = []
    for case in cases:
        for n in sizes:
            cloud = make_cloud(case, n)
            with tempfile.TemporaryDirectory(prefix="bpa-bench-") as workdir:
                for _ in range(repeats):
                    for impl, workers in runs:
                        row = run_isolated(impl, case, n, workers=workers, timeout=timeout,
                                           cloud=cloud, workdir=workdir)
                        rows.append(row)
                        if on_result is not None:
                            on_result(row)
    return rows


@dataclass
class BenchSummary:
    """The runs of one implementation and thread count on one cloud (:func:`summarize`).

    Attributes
    ----------
    impl, case : str
    points, workers : int
    runs : int
        Runs that finished (``errors`` did not).
    median_s, min_s, max_s : float
        Reconstruction seconds (for ctsilva its own figure).
    median_wall_s : float
        ctsilva: its whole process, reading and writing included; NaN for the others.
    faces, boundary_edges, nonmanifold_edges, misoriented_edges, empty_ball_violations : int
        Of the first finished run (every run of a deterministic implementation gives the same).
    peak_mb : float
        Median peak memory.
    errors : list of str
    """

    impl: str
    case: str
    points: int
    workers: int
    runs: int
    median_s: float
    min_s: float
    max_s: float
    median_wall_s: float
    faces: int
    boundary_edges: int
    nonmanifold_edges: int
    misoriented_edges: int
    empty_ball_violations: int
    peak_mb: float
    errors: list = field(default_factory=list)


def summarize(rows) -> list:
    """Medians of :class:`BenchResult` rows, one :class:`BenchSummary` per (case, points, impl,
    workers), in the order they first appear."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r.case, r.points, r.impl, r.workers), []).append(r)
    out = []
    nan = float("nan")
    for (case, points, impl, workers), group in groups.items():
        ok = [r for r in group if not r.error]
        secs = [r.seconds for r in ok]
        first = ok[0] if ok else None
        out.append(BenchSummary(
            impl, case, points, workers, len(ok),
            statistics.median(secs) if ok else nan, min(secs) if ok else nan,
            max(secs) if ok else nan,
            statistics.median([r.wall_s for r in ok]) if ok else nan,
            first.faces if first else 0, first.boundary_edges if first else 0,
            first.nonmanifold_edges if first else 0, first.misoriented_edges if first else 0,
            first.empty_ball_violations if first else 0,
            statistics.median([r.peak_mb for r in ok]) if ok else nan,
            [r.error for r in group if r.error]))
    return out


def format_summary(summaries) -> str:
    """A plain-text table of :class:`BenchSummary` rows: medians (min-max), faces, the audit of
    each mesh, and how many times the median of bpa on one thread each median is."""
    head = (f"{'case':<19}{'impl':<9}{'points':>9}{'thr':>4}{'runs':>5}{'median s':>9}{'min-max s':>14}"
            f"{'wall s':>8}{'faces':>10}{'bound':>8}{'nonmf':>6}{'misor':>6}{'ball!':>6}{'/ bpa-1':>8}")
    lines = [head, "-" * len(head)]
    ours = {(s.case, s.points): s.median_s for s in summaries
            if s.impl == "bpa" and s.workers == 1 and s.runs}
    for s in summaries:
        if not s.runs:
            lines.append(f"{s.case:<19}{s.impl:<9}{s.points:>9}{s.workers:>4}    0  {s.errors[0]}")
            continue
        base = ours.get((s.case, s.points))
        ratio = f"{s.median_s / base:8.2f}" if base else "       -"
        wall = f"{s.median_wall_s:8.2f}" if s.median_wall_s == s.median_wall_s else "       -"
        spread = f"{s.min_s:.2f}-{s.max_s:.2f}"
        lines.append(f"{s.case:<19}{s.impl:<9}{s.points:>9}{s.workers:>4}{s.runs:>5}{s.median_s:>9.2f}"
                     f"{spread:>14}{wall}{s.faces:>10}{s.boundary_edges:>8}{s.nonmanifold_edges:>6}"
                     f"{s.misoriented_edges:>6}{s.empty_ball_violations:>6}{ratio}")
        if s.errors:
            lines.append(f"{'':<19}{'':<9}  {len(s.errors)} failed: {s.errors[0]}")
    return "\n".join(lines)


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
    head = (f"{'case':<19}{'impl':<9}{'points':>10}{'thr':>4}{'seconds':>9}{'us/pt':>8}"
            f"{'peak MB':>9}{'faces':>10}{'boundary':>10}{'nonmf':>6}{'ball!':>6}{'x bpa':>7}")
    lines = [head, "-" * len(head)]
    ours = {}
    for r in results:
        if r.impl == "bpa" and not r.error:
            ours.setdefault((r.case, r.points), r.seconds)
    for r in results:
        if r.error:
            lines.append(f"{r.case:<19}{r.impl:<9}{r.points:>10}{r.workers:>4}  {r.error}")
            continue
        base = ours.get((r.case, r.points))
        ratio = f"{r.seconds / base:7.2f}" if base else "      -"
        lines.append(f"{r.case:<19}{r.impl:<9}{r.points:>10}{r.workers:>4}{r.seconds:>9.2f}"
                     f"{r.us_per_point:>8.2f}{r.peak_mb:>9.0f}{r.faces:>10}{r.boundary_edges:>10}"
                     f"{r.nonmanifold_edges:>6}{r.empty_ball_violations:>6}{ratio}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# first runs: what a command compiles, and how long it takes cold and warm

@dataclass
class KernelCompile:
    """One kernel specialisation compiled by Numba.

    Attributes
    ----------
    kernel : str
        ``module.qualname``.
    signature : str
        The argument types it was compiled for.
    self_s : float
        Seconds of its own compile, less the kernels it called that compiled inside it.
    inclusive_s : float
        Seconds from the start to the end of its compile event.
    depth : int
        0 for a kernel called from Python, 1 for one compiled inside another, ...
    """

    kernel: str
    signature: str
    self_s: float
    inclusive_s: float
    depth: int


@dataclass
class CompileProfile:
    """One run of a ``bpa`` command in a fresh process (:func:`compile_profile`).

    Attributes
    ----------
    argv : list of str
    returncode : int
    wall_s : float
        Seconds of the whole process, interpreter start and imports included.
    compile_s : float
        Seconds spent compiling: the sum of the outermost compile events.
    kernels : list of KernelCompile
        In the order their compiles ended.
    """

    argv: list
    returncode: int
    wall_s: float
    compile_s: float
    kernels: list = field(default_factory=list)


def _compile_child(out_path: str, warm_first: str, argv) -> int:
    """Entry point of the profiled process: run ``bpa argv`` and record every compile event.

    With ``warm_first == "0"`` the command's ``run`` is called without the CLI's warm-up, so
    that its own compiles are recorded (and not those of separate warm-up processes)."""
    class _Recorder(numba_event.Listener):
        def __init__(self):
            self.stack, self.rows = [], []

        def on_start(self, ev):
            fn = ev.data["dispatcher"].py_func
            self.stack.append([f"{fn.__module__}.{fn.__qualname__}", str(ev.data["args"]),
                               time.perf_counter(), 0.0])

        def on_end(self, ev):
            name, sig, t0, inner = self.stack.pop()
            took = time.perf_counter() - t0
            if self.stack:
                self.stack[-1][3] += took
            self.rows.append(asdict(KernelCompile(name, sig, took - inner, took, len(self.stack))))

    recorder = _Recorder()
    numba_event.register("numba:compile", recorder)
    try:
        if warm_first == "1":
            code = cli.main(list(argv))  # the command line itself, exactly as a user runs it
        else:
            args = cli.build_parser().parse_args(list(argv))
            code = importlib.import_module(f"bpa.app.commands.{args.command}").run(args)
    finally:
        numba_event.unregister("numba:compile", recorder)
        Path(out_path).write_text(json.dumps(recorder.rows))
    return int(code or 0)


def compile_profile(argv, *, cache_dir=None, warm_first: bool = False, timeout=None) -> CompileProfile:
    """Run ``bpa argv`` in a fresh process and record what Numba compiles.

    Parameters
    ----------
    argv : sequence of str
        The command line after ``bpa``, e.g. ``["demo", "--steps", "60", "--out", "d", "--force"]``.
    cache_dir : str or Path, optional
        ``NUMBA_CACHE_DIR`` of the run. Default: a fresh, empty folder (a first run on a new
        machine), removed afterwards.
    warm_first : bool
        Run through the CLI, whose warm-up compiles the command's kernels in separate
        processes first (what a user gets). Default False: the command's own compiles, each
        recorded in this profile.
    timeout : float, optional
        Seconds before the run is stopped (``subprocess.TimeoutExpired``).

    Returns
    -------
    CompileProfile
    """
    argv = [str(a) for a in argv]
    with tempfile.TemporaryDirectory(prefix="bpa-compile-") as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir if cache_dir is not None else Path(tmp) / "cache"))
        rows_path = Path(tmp) / "compiles.json"
        cmd = [sys.executable, "-c",
               "import sys, bpa.app.benchmarking as b; sys.exit(b._compile_child(sys.argv[1], sys.argv[2], sys.argv[3:]))",
               str(rows_path), "1" if warm_first else "0", *argv]
        t = time.perf_counter()
        res = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             timeout=timeout, check=False)
        wall = time.perf_counter() - t
        if not rows_path.exists():
            tail = res.stderr.strip().splitlines()[-1:] or ["no output"]
            raise RuntimeError(f"bpa {' '.join(argv)} failed before it finished: {tail[0]}")
        rows = [KernelCompile(**r) for r in json.loads(rows_path.read_text())]
    return CompileProfile(argv, res.returncode, wall, sum(r.inclusive_s for r in rows if r.depth == 0), rows)


def first_run_times(argv, *, rounds: int = 3, timeout=None) -> list:
    """Time ``bpa argv`` on a fresh kernel cache (cold) and then on the cache it left (warm).

    Parameters
    ----------
    argv : sequence of str
    rounds : int
        Cold/warm pairs, one after the other (interleaved, so that a noisy machine affects both).
    timeout : float, optional

    Returns
    -------
    list of dict
        Per round: ``cold_s``, ``warm_s`` (whole-process seconds, the CLI's warm-up included),
        ``cold_compile_s``, ``warm_compile_s`` (seconds the command itself spent in Numba
        compiles after the warm-up: 0 when the warm-up covered it), ``ratio`` (cold / warm).
    """
    if not isinstance(rounds, int) or rounds < 1:
        raise ValueError(f"rounds must be a positive integer, got {rounds!r}")
    out = []
    for _ in range(rounds):
        with tempfile.TemporaryDirectory(prefix="bpa-numba-cache-") as cache:
            cold = compile_profile(argv, cache_dir=cache, warm_first=True, timeout=timeout)
            warm = compile_profile(argv, cache_dir=cache, warm_first=True, timeout=timeout)
        out.append({"cold_s": cold.wall_s, "warm_s": warm.wall_s, "cold_compile_s": cold.compile_s,
                    "warm_compile_s": warm.compile_s, "ratio": cold.wall_s / warm.wall_s})
    return out


def format_compile_table(profile: CompileProfile, top: int = 25) -> str:
    """The slowest compiles of a :class:`CompileProfile`, and totals per module."""
    per_module: dict = {}
    for r in profile.kernels:
        module = r.kernel.rsplit(".", 1)[0] if r.kernel.split(".")[0] in ("bpa", "averaging", "triangulation",
                                                                          "hardware") else "numba (library)"
        per_module[module] = per_module.get(module, 0.0) + r.self_s
    lines = [f"bpa {' '.join(profile.argv)}: {profile.wall_s:.1f} s, of which {profile.compile_s:.1f} s "
             f"compiling {len(profile.kernels)} specialisations", "", f"{'self s':>7} {'incl s':>7}  kernel"]
    for r in sorted(profile.kernels, key=lambda r: -r.self_s)[:top]:
        lines.append(f"{r.self_s:7.2f} {r.inclusive_s:7.2f}  {'  ' * r.depth}{r.kernel}")
    lines += ["", f"{'self s':>7}  module"]
    lines += [f"{v:7.2f}  {k}" for k, v in sorted(per_module.items(), key=lambda kv: -kv[1])]
    repeated = repeated_compiles(profile)
    if repeated:
        lines += ["", "compiled more than once (one specialisation per argument type list):"]
        for name, sigs in repeated.items():
            lines.append(f"{len(sigs):>3} x  {name}")
            lines += [f"         {sig}" for sig in sigs]
    return "\n".join(lines)


def repeated_compiles(profile: CompileProfile) -> dict:
    """Our kernels that a :class:`CompileProfile` compiled for more than one argument type list.

    Returns
    -------
    dict
        ``module.qualname`` -> the signatures, in the order they were compiled. Each is a
        candidate for one type at the call sites (an int64 where a literal or an int32 crept in).
    """
    sigs: dict = {}
    for r in profile.kernels:
        if r.kernel.split(".")[0] in ("bpa", "averaging", "triangulation", "hardware"):
            sigs.setdefault(r.kernel, []).append(r.signature)
    return {k: v for k, v in sigs.items() if len(v) > 1}


def _compare(repeats: int, bench_argv) -> int:
    """``bpa bench BENCH-ARGV`` with every run repeated ``repeats`` times, interleaved."""
    args = cli.build_parser().parse_args(["bench", *bench_argv])
    args.repeats = repeats
    command = importlib.import_module("bpa.app.commands.bench")
    try:
        command.check(args)
        importlib.import_module("bpa.app.warmup").prepare("bench", quiet=bool(args.quiet))
        return int(command.run(args) or 0)
    except (ValueError, OSError) as exc:
        print(f"bpa bench: error: {exc}", file=sys.stderr)
        return 2


def main(argv=None) -> int:
    """``python -m bpa.app.benchmarking {compile,first-run,compare} [--rounds N] [--repeats N] -- ARGS...``."""
    parser = argparse.ArgumentParser(
        prog="python -m bpa.app.benchmarking",
        description="What a bpa command compiles, and its cold and warm times; or bpa bench with "
                    "interleaved repetitions and medians (compare).")
    parser.add_argument("what", choices=("compile", "first-run", "compare"))
    parser.add_argument("--rounds", type=int, default=3, help="cold/warm pairs for first-run (default 3)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="compare: runs of each implementation, interleaved (default 3)")
    parser.epilog = ("After --: the bpa command line (compile, first-run) or the options of "
                     "bpa bench (compare).")
    argv = list(sys.argv[1:] if argv is None else argv)
    # everything after the first -- belongs to bpa (argparse.REMAINDER would also swallow
    # --rounds and --repeats when they follow the positional argument)
    cut = argv.index("--") if "--" in argv else len(argv)
    args = parser.parse_args(argv[:cut])
    bpa_args = argv[cut + 1:]
    if args.what == "compare":
        return _compare(args.repeats, bpa_args)
    if not bpa_args:
        parser.error("give the bpa command line after --, e.g. -- demo --steps 60")
    if args.what == "compile":
        print(format_compile_table(compile_profile(bpa_args)))
        return 0
    rows = first_run_times(bpa_args, rounds=args.rounds)
    print(f"{'round':>5} {'cold s':>8} {'warm s':>8} {'cold/warm':>9} {'compile s (cold)':>17}")
    for i, r in enumerate(rows):
        print(f"{i + 1:>5} {r['cold_s']:8.1f} {r['warm_s']:8.1f} {r['ratio']:9.2f} {r['cold_compile_s']:17.1f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
