"""Ball-Pivoting speed against ctsilva/bpa, Open3D and MeshLab, on the same clouds, in the same run.

CI: 20,000 points, each implementation once (``--benchmark-disable``). The full comparison
(100 k, 1 M and 5 M points; peak memory from a fresh process per run):

    BPA_BENCH_FULL=1 python -m pytest benchmarks/bench_bpa.py --benchmark-only -s

ctsilva/bpa is compared when ``BPA_BENCH_CTSILVA`` names its built driver (``build/bpa``), and
skipped, saying so, otherwise. ``bpa bench`` prints the same figures as a table; interleaved
repetitions with medians: ``python -m bpa.app.benchmarking compare --repeats 3 -- BENCH-OPTIONS``.
"""
from __future__ import annotations

import importlib.util

import pytest

from bpa.app.benchmarking import CTSILVA_ENV, compile_times, ctsilva_binary, make_cloud, run_inline, run_isolated
from benchconf import FULL, report, sizes

SIZES = sizes([20_000], [100_000, 1_000_000, 5_000_000])
MESHLAB_MAX = 100_000   # superlinear: 500 k did not finish in 10 minutes here
OPEN3D_MAX = 1_000_000  # 17.8 s at 1 M; at 5 M it runs for many minutes

_clouds = {}


def cloud(case, n):
    if (case, n) not in _clouds:
        _clouds.clear()  # one cloud in memory at a time
        _clouds[(case, n)] = make_cloud(case, n)
    return _clouds[(case, n)]


def _run(benchmark, impl, case, n, workers):
    if impl in ("open3d", "meshlab") and importlib.util.find_spec(
            {"open3d": "open3d", "meshlab": "pymeshlab"}[impl]) is None:
        pytest.skip(f"{impl} is not installed (extra 'compare')")
    if impl == "ctsilva" and ctsilva_binary() is None:
        pytest.skip(f"ctsilva/bpa: set {CTSILVA_ENV} to its built driver (build/bpa) to compare")
    data = cloud(case, n)
    runner = run_isolated if FULL else run_inline
    result = benchmark.pedantic(lambda: runner(impl, case, n, workers=workers, cloud=data),
                                rounds=1, iterations=1, warmup_rounds=0 if FULL else 1)
    if result is None:  # --benchmark-disable still runs the function, but returns nothing
        result = runner(impl, case, n, workers=workers, cloud=data)
    assert not result.error, result.error
    report(benchmark, seconds=round(result.seconds, 3), wall_s=round(result.wall_s, 3),
           us_per_point=round(result.us_per_point, 2),
           peak_mb=round(result.peak_mb, 1), faces=result.faces,
           boundary_edges=result.boundary_edges, nonmanifold=result.nonmanifold_edges,
           misoriented=result.misoriented_edges, empty_ball_violations=result.empty_ball_violations)
    return result


CASES = ["bunny", "bunny-3radii", "five-scans", "two-cameras", "fandisk", "fandisk-five-scans"]


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("workers", [1, 0], ids=["1-thread", "all-cores"])
def test_bpa(benchmark, case, n, workers):
    result = _run(benchmark, "bpa", case, n, workers)
    assert result.nonmanifold_edges == 0 and result.empty_ball_violations == 0


@pytest.mark.parametrize("n", [s for s in SIZES if s <= OPEN3D_MAX])
@pytest.mark.parametrize("case", CASES)
def test_open3d(benchmark, case, n):
    _run(benchmark, "open3d", case, n, 1)


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("case", CASES)
def test_ctsilva(benchmark, case, n):
    """Its own reported reconstruction time (``seconds``) and its whole process (``wall_s``)."""
    result = _run(benchmark, "ctsilva", case, n, 1)
    assert result.nonmanifold_edges == 0


@pytest.mark.parametrize("n", [s for s in SIZES if s <= MESHLAB_MAX])
@pytest.mark.parametrize("case", ["bunny", "five-scans"] if FULL else ["bunny"])
def test_meshlab(benchmark, case, n):
    _run(benchmark, "meshlab", case, n, 1)


@pytest.mark.skipif(not FULL, reason="a cold compile takes about a minute; full runs only")
def test_first_call_compile_time(benchmark):
    times = benchmark.pedantic(compile_times, rounds=1, iterations=1)
    report(benchmark, **{k: round(v, 2) for k, v in times.items()})
    assert times["warm_cache_s"] < times["cold_cache_s"]
