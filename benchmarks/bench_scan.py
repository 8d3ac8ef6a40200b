"""The virtual scan: 400 steps × 2 cameras × 1280×960 with BPA_BENCH_FULL=1 (24 steps at 320×240 in CI).

Reports the time split into rendering (the virtual cameras' capture), profiling
(find_laser_line), triangulation, and the rest (frame files, normals, PLY), plus the set-up time
(rig construction, distortion maps, first Numba call) separately, as STYLE.md asks.
"""
from __future__ import annotations

import time

import pytest

from benchconf import report, sizes
from hardware.scan_loop import scan
from hardware.virtual import virtual_rig

CASES = sizes(small=[(24, 320, 240)], full=[(400, 1280, 960)])


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}steps-{c[1]}x{c[2]}")
def test_virtual_scan(benchmark, tmp_path, case):
    steps, width, height = case
    t0 = time.perf_counter()
    rig = virtual_rig(width=width, height=height)
    for on in (False, True):  # warm the kernels (Numba cache load) outside the timed scan
        (rig.lasers[0].on if on else rig.lasers[0].off)()
        for cam in rig.cameras:
            cam.capture()
    rig.lasers[0].off()
    setup_s = time.perf_counter() - t0
    runs = iter(range(1000))

    def run():
        return scan(rig, steps=steps, out=tmp_path / f"run{next(runs)}", progress=False)

    result = benchmark.pedantic(run, rounds=1, iterations=1)
    t = result.timings
    assert result.steps_scanned == steps and min(result.n_points) > 0
    report(benchmark, steps=steps, cameras=len(rig.cameras), frame=f"{width}x{height}",
           total_s=round(t.total_s, 2), capture_s=round(t.capture_s, 2),
           profiling_s=round(t.profiling_s, 2), triangulation_s=round(t.triangulation_s, 2),
           io_normals_s=round(t.io_s + t.normals_s, 2), setup_s=round(setup_s, 2),
           points=result.n_points,
           render_split={k: round(v, 2) for k, v in result.render_times.items()})
