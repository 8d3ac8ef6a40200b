"""The virtual scan: 400 steps × 2 cameras × 1280×960 with BPA_BENCH_FULL=1 (24 steps at 320×240 in CI).

Reports the time split into rendering (the virtual cameras' capture), profiling
(find_laser_line), triangulation, colour sampling, and the rest (frame files, normals, PLY),
plus the set-up time (rig construction, distortion maps, first Numba call) separately, as
STYLE.md asks.

``test_render_steps`` gives the CPU time of each stage of one step (geometry, z-buffer and
ambient image, the laser-off and laser-on frames, the laser channel, the profiler, the colour
sampling), grey against colour cameras.

``test_colour_against_grey`` scans the same object with grey and with colour cameras, the two
interleaved in one run (medians of three with BPA_BENCH_FULL=1, one each in CI), and reports the
cost of colour, side by side: the whole scan in wall seconds and in CPU seconds of this process
(the fairer figure on a shared machine), and the scan loop's own work (everything but the
capture: what colour costs on a real rig, whose camera delivers colour anyway). The target is
at most 15 % more for the whole scan.
"""
from __future__ import annotations

import math
import statistics
import time

import pytest

from benchconf import FULL, report, sizes
from hardware.scan_loop import LASER_CHANNEL, _channel, scan
from hardware.virtual import virtual_rig
from triangulation import find_laser_line, sample_colors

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
    kinds = ("total", "cpu", "loop")
    seconds = {k: {False: [], True: []} for k in kinds}
    renders = {False: {}, True: {}}

    def interleaved():
        for _ in range(ROUNDS):
            for color in (False, True):
                cpu0 = time.process_time()
                r = scan(rigs[color], steps=steps, out=tmp_path / f"run{next(runs)}", progress=False)
                seconds["cpu"][color].append(time.process_time() - cpu0)
                seconds["total"][color].append(r.timings.total_s)
                seconds["loop"][color].append(r.timings.total_s - r.timings.capture_s)
                for part, s in r.render_times.items():
                    renders[color].setdefault(part, []).append(s)
        return r

    result = benchmark.pedantic(interleaved, rounds=1, iterations=1)
    assert result.clouds[0].colors is not None
    med = {k: {c: statistics.median(v[c]) for c in v} for k, v in seconds.items()}
    more = {k: round(100 * (med[k][True] / med[k][False] - 1), 1) for k in kinds}
    report(benchmark, steps=steps, frame=f"{width}x{height}", rounds=ROUNDS,
           grey_total_s=round(med["total"][False], 2), colour_total_s=round(med["total"][True], 2),
           total_more_pct=more["total"],
           grey_cpu_s=round(med["cpu"][False], 2), colour_cpu_s=round(med["cpu"][True], 2),
           cpu_more_pct=more["cpu"],
           grey_loop_s=round(med["loop"][False], 2), colour_loop_s=round(med["loop"][True], 2),
           loop_more_pct=more["loop"],
           render_split_s={("colour" if c else "grey"): {k: round(statistics.median(v), 2)
                                                         for k, v in renders[c].items()}
                           for c in (False, True)})


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}steps-{c[1]}x{c[2]}")
def test_render_steps(benchmark, case):
    """CPU milliseconds per camera and step of each stage of one step, grey against colour
    cameras (medians over ``min(steps, 10)`` steps, interleaved): what the scan's capture and
    profiling cost, stage by stage."""
    steps, width, height = case
    rigs = {c: _warm_rig(width, height, c) for c in (False, True)}
    times = {}

    def add(name, color, seconds):
        times.setdefault(("colour" if color else "grey", name), []).append(1e3 * seconds)

    def measure():
        clock = time.process_time
        for k in range(min(steps, 10)):
            angle = 2 * math.pi * k / steps + 0.3
            for color in (False, True):
                scene = rigs[color].scene
                t = clock()
                state = scene._prepare(angle)
                add("geometry (per step, both cameras)", color, clock() - t)
                for i in range(len(scene.cameras)):
                    t = clock()
                    scene._camera_state(i, state)
                    add("z-buffer + ambient", color, clock() - t)
                    t = clock()
                    off = scene.render(i, angle, False)
                    add("laser-off frame", color, clock() - t)
                    t = clock()
                    on = scene.render(i, angle, True)
                    add("laser-on frame (stripe included)", color, clock() - t)
                    t = clock()
                    background = _channel(off, LASER_CHANNEL) if off.ndim == 3 else off
                    add("laser channel", color, clock() - t)
                    t = clock()
                    line = find_laser_line(on, background=background)
                    add("profiler", color, clock() - t)
                    if color:
                        t = clock()
                        sample_colors(off, line.rows.astype(float), line.cols)
                        add("colour sampling", color, clock() - t)

    benchmark.pedantic(measure, rounds=1, iterations=1)
    ms = {f"{kind}: {name}": round(statistics.median(v), 2) for (kind, name), v in times.items()}
    per_camera = {kind: round(sum(v for k, v in ms.items() if k.startswith(kind)
                                  and "per step" not in k), 2) for kind in ("grey", "colour")}
    assert per_camera["colour"] > 0
    report(benchmark, frame=f"{width}x{height}", ms_per_camera_and_step=ms, sum_per_camera=per_camera)
