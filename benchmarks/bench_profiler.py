"""find_laser_line on camera-sized frames (1920×1080 with BPA_BENCH_FULL=1, 640×480 in CI).

Reports ms per frame and the first-call time (compilation, or loading the on-disk Numba cache)
separately, as STYLE.md asks.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from benchconf import report, sizes
from triangulation.profiler import find_laser_line  # (submodule import: works under a stale editable install too)
from triangulation.camera import CameraModel
from triangulation.confidence import DEFAULT_PIXEL_FLOOR, _sigma_of_rays
from triangulation.geometry import LaserPlane
from triangulation.synthetic import stripe_image, to_dtype

FRAMES = sizes(small=[(480, 640)], full=[(480, 640), (1080, 1920)])


def _frame(h, w, seed=0):
    rng = np.random.default_rng(seed)
    r = np.arange(h)
    c = 0.47 * w + 0.15 * (r - h / 2) + 0.01 * w * np.sin(r / 150.0)
    img = stripe_image(h, w, c, sigma=1.6, amplitude=180.0, ambient=15.0, noise=4.0, rng=rng)
    return to_dtype(img, np.uint8), c


@pytest.mark.parametrize("method", ["fit", "gaussian", "steger"])
@pytest.mark.parametrize("shape", FRAMES, ids=lambda s: f"{s[1]}x{s[0]}")
def test_find_laser_line(benchmark, shape, method):
    img, c = _frame(*shape)
    t0 = time.perf_counter()
    find_laser_line(img, method=method)
    first_ms = 1e3 * (time.perf_counter() - t0)
    line = benchmark(find_laser_line, img, method=method)
    assert len(line) == shape[0]
    rms = float(np.sqrt(np.mean((line.cols - c[line.rows]) ** 2)))
    assert rms < 0.1
    stats = getattr(benchmark, "stats", None)
    per_frame = stats.stats.median * 1e3 if stats is not None else float("nan")
    report(benchmark, frame=f"{shape[1]}x{shape[0]}", method=method, ms_per_frame=round(per_frame, 3),
           first_call_ms=round(first_ms, 1), rms_px=round(rms, 4))


@pytest.mark.parametrize("shape", FRAMES, ids=lambda s: f"{s[1]}x{s[0]}")
def test_point_sigma(benchmark, shape):
    """Sigma of every stripe point of a frame (the centre's bound and the stripe-end term),
    on rays already built, as triangulate computes it."""
    img, _ = _frame(*shape)
    line = find_laser_line(img)
    cam = CameraModel.look_at((200, 0, 400), (0, 0, 0), fx=1000, width=shape[1], height=shape[0])
    plane = LaserPlane((1, 0, 0), 0.0)
    dirs = cam.pixel_rays(line.pixels)
    sigma = benchmark(_sigma_of_rays, line, cam, plane, dirs, DEFAULT_PIXEL_FLOOR)
    assert np.all(np.isfinite(sigma) & (sigma > 0))
    stats = getattr(benchmark, "stats", None)
    per_frame = stats.stats.median * 1e3 if stats is not None else float("nan")
    report(benchmark, frame=f"{shape[1]}x{shape[0]}", points=len(line),
           ms_per_frame=round(per_frame, 4))
