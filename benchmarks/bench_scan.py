"""The virtual scan: 400 steps × 2 cameras × 1280×960 with BPA_BENCH_FULL=1 (24 steps at 320×240 in CI).

Reports the time split into rendering (the virtual cameras' capture), profiling
(find_laser_line), triangulation, colour sampling, and the rest (frame files, normals, PLY),
plus the set-up time (rig construction, distortion maps, first Numba call) separately, as
STYLE.md asks.

``test_colour_against_grey`` scans the same object with grey and with colour cameras, the two
interleaved in one run (medians of three with BPA_BENCH_FULL=1, one each in CI), and reports the
cost of colour two ways: the whole scan, where the virtual cameras render three channels instead
of one, and the scan loop's own work (everything but the capture: what colour costs on a real
rig, whose camera delivers colour anyway). The target is at most 15 % more for the latter.
"""
from __future__ import annotations

import statistics
import time

import pytest

from benchconf import FULL, report, sizes
from hardware.scan_loop import scan
from hardware.virtual import virtual_rig

CASES = sizes(small=[(24, 320, 240)], full=[(400, 1280, 960)])
ROUNDS = 3 if FULL else 1


def _warm_rig(width, height, color):
    """A rig whose kernels are loaded (Numba cache) and whose frames were rendered once."""
    rig = virtual_rig(width=width, height=height, color=color)
    for on in (False, True):
        (rig.lasers[0].on if on else rig.lasers[0].off)()
        for cam in rig.cameras:
            cam.capture()
    rig.lasers[0].off()
    return rig


@pytest.mark.parametrize("color", [False, True], ids=["grey", "colour"])
@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}steps-{c[1]}x{c[2]}")
def test_virtual_scan(benchmark, tmp_path, case, color):
    steps, width, height = case
    t0 = time.perf_counter()
    rig = _warm_rig(width, height, color)
    setup_s = time.perf_counter() - t0
    runs = iter(range(1000))

    def run():
        return scan(rig, steps=steps, out=tmp_path / f"run{next(runs)}", progress=False)

    result = benchmark.pedantic(run, rounds=1, iterations=1)
    t = result.timings
    assert result.steps_scanned == steps and min(result.n_points) > 0
    assert all((c.colors is not None) == color for c in result.clouds)
    report(benchmark, steps=steps, cameras=len(rig.cameras), frame=f"{width}x{height}",
           color=color, total_s=round(t.total_s, 2), capture_s=round(t.capture_s, 2),
           profiling_s=round(t.profiling_s, 2), triangulation_s=round(t.triangulation_s, 2),
           color_s=round(t.color_s, 3), io_normals_s=round(t.io_s + t.normals_s, 2),
           setup_s=round(setup_s, 2), points=result.n_points,
           points_without_color=result.points_without_color,
           render_split={k: round(v, 2) for k, v in result.render_times.items()})


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}steps-{c[1]}x{c[2]}")
def test_colour_against_grey(benchmark, tmp_path, case):
    steps, width, height = case
    rigs = {False: _warm_rig(width, height, False), True: _warm_rig(width, height, True)}
    runs = iter(range(1000))
    totals, loops = {False: [], True: []}, {False: [], True: []}

    def interleaved():
        for _ in range(ROUNDS):
            for color in (False, True):
                r = scan(rigs[color], steps=steps, out=tmp_path / f"run{next(runs)}", progress=False)
                totals[color].append(r.timings.total_s)
                loops[color].append(r.timings.total_s - r.timings.capture_s)
        return r

    result = benchmark.pedantic(interleaved, rounds=1, iterations=1)
    assert result.clouds[0].colors is not None
    med = {k: {c: statistics.median(v[c]) for c in v} for k, v in (("total", totals), ("loop", loops))}
    report(benchmark, steps=steps, frame=f"{width}x{height}", rounds=ROUNDS,
           grey_total_s=round(med["total"][False], 2), colour_total_s=round(med["total"][True], 2),
           total_more_pct=round(100 * (med["total"][True] / med["total"][False] - 1), 1),
           grey_loop_s=round(med["loop"][False], 2), colour_loop_s=round(med["loop"][True], 2),
           loop_more_pct=round(100 * (med["loop"][True] / med["loop"][False] - 1), 1))
