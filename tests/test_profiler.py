"""Laser-line profiler: exactness, Cramér–Rao efficiency, robustness, dtypes and errors."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from naive_triangulation import naive_three_point
from triangulation import LaserLine, METHODS, find_laser_line
from triangulation.synthetic import stripe_crlb, stripe_image, to_dtype


def centres_for(h, w, rng, slope=0.13, curve=6.0):
    r = np.arange(h)
    return w / 2 + slope * (r - h / 2) + curve * np.sin(r / 17.0) + rng.uniform(-0.5, 0.5)


@pytest.fixture(scope="module")
def clean():
    rng = np.random.default_rng(10)
    h, w = 120, 96
    c = centres_for(h, w, rng)
    return stripe_image(h, w, c, sigma=1.6, amplitude=180.0, ambient=12.0), c


@pytest.mark.parametrize("method, tol", [("parabolic", 1e-9), ("gaussian", 2e-3)])
def test_three_point_matches_naive(clean, method, tol):
    img, _ = clean
    line = find_laser_line(img, method=method, baseline="flat")
    # the log-parabola depends on the baseline: the naive one gets the true ambient level, the
    # profiler estimates it from pixels beyond the window (tails of the stripe make the difference)
    rows, cols = naive_three_point(img, method, baseline=12.0)
    np.testing.assert_array_equal(line.rows, rows)
    np.testing.assert_allclose(line.cols, cols, atol=tol)


@pytest.mark.parametrize("method, tol", [("fit", 1e-6), ("gaussian", 5e-4), ("steger", 5e-4),
                                         ("cog", 0.01), ("blais-rioux", 0.05), ("parabolic", 0.05)])
def test_noise_free_accuracy(method, tol):
    rng = np.random.default_rng(11)
    h, w = 80, 80
    c = centres_for(h, w, rng)
    img = stripe_image(h, w, c, sigma=1.6, amplitude=100.0)
    line = find_laser_line(img, method=method)
    assert line.rows.tolist() == list(range(h))
    assert np.abs(line.cols - c).max() < tol
    if method in ("fit", "steger"):
        np.testing.assert_allclose(line.width, 1.6, atol=0.02)
    if method == "fit":
        np.testing.assert_allclose(line.peak, 100.0, rtol=1e-6)


@pytest.mark.parametrize("snr", [20.0, 100.0])
def test_default_fit_reaches_cramer_rao(snr):
    rng = np.random.default_rng(12)
    h, w, sigma, amp = 3000, 48, 1.6, 100.0
    c = 24.0 + rng.uniform(-0.5, 0.5, h)
    img = stripe_image(h, w, c, sigma=sigma, amplitude=amp, noise=amp / snr, rng=rng)
    line = find_laser_line(img)
    assert len(line) == h
    err = line.cols - c[line.rows]
    crlb = stripe_crlb(sigma, amp, amp / snr)
    rms = float(np.sqrt(np.mean(err ** 2)))
    assert rms < 1.25 * crlb, (rms, crlb)
    assert rms > 0.8 * crlb  # a bound is a bound: far below it means the test is broken
    assert abs(err.mean()) < 0.01
    # the 3-point Gaussian estimator does not get there (the reason the default is the fit)
    g = find_laser_line(img, method="gaussian")
    rms_g = float(np.sqrt(np.mean((g.cols - c[g.rows]) ** 2)))
    assert rms_g > 1.25 * crlb


def test_reflection_blob_does_not_pull_rows():
    rng = np.random.default_rng(13)
    h, w = 100, 160
    c = np.full(h, 50.3)
    x = np.arange(w)[None, :]
    y = np.arange(h)[:, None]
    blob = 260.0 * np.exp(-0.5 * (((x - 115) / 9.0) ** 2 + ((y - 50) / 25.0) ** 2))
    img = stripe_image(h, w, c, sigma=1.6, amplitude=150.0, extra=blob, noise=2.0, rng=rng)
    for method in METHODS:
        line = find_laser_line(img, method=method)
        assert len(line) == h, method
        assert np.abs(line.cols - 50.3).max() < 0.5, method


def test_narrow_secondary_line_loses_to_the_brighter_one():
    h, w = 20, 100
    img = stripe_image(h, w, np.full(h, 30.0), sigma=1.6, amplitude=200.0) \
        + stripe_image(h, w, np.full(h, 70.0), sigma=1.6, amplitude=90.0)
    line = find_laser_line(img)
    np.testing.assert_allclose(line.cols, 30.0, atol=1e-3)


def test_hot_pixel_ignored():
    img = stripe_image(10, 64, np.full(10, 20.4), sigma=1.8, amplitude=100.0)
    img[:, 50] += 400.0  # single-pixel defects, brighter than the stripe
    line = find_laser_line(img)
    np.testing.assert_allclose(line.cols, 20.4, atol=1e-6)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_saturated_core(dtype):
    rng = np.random.default_rng(14)
    h, w = 400, 64
    c = 30 + rng.uniform(-0.5, 0.5, h)
    top = float(np.iinfo(dtype).max)
    img = to_dtype(stripe_image(h, w, c, sigma=2.0, amplitude=3.0 * top,
                                noise=0.004 * top, rng=rng, ambient=0.02 * top), dtype)
    assert (img == top).sum(axis=1).min() >= 3  # the core really is clipped
    fit = find_laser_line(img)
    err = fit.cols - c[fit.rows]
    assert len(fit) == h and abs(err.mean()) < 0.01 and np.sqrt(np.mean(err ** 2)) < 0.05
    # telling a uint16 12-bit camera's level works the same way
    if dtype == np.uint16:
        img12 = np.minimum(img // 16, 4095).astype(np.uint16)
        fit12 = find_laser_line(img12, saturation=4095)
        assert np.sqrt(np.mean((fit12.cols - c[fit12.rows]) ** 2)) < 0.06


def test_background_subtraction_and_colour():
    rng = np.random.default_rng(15)
    h, w = 60, 90
    c = centres_for(h, w, rng, curve=3.0)
    texture = 60.0 + 50.0 * (np.indices((h, w)).sum(axis=0) // 7 % 2)
    off = to_dtype(np.dstack([texture, 0.5 * texture, 0.2 * texture]), np.uint8)
    stripe = stripe_image(h, w, c, sigma=1.7, amplitude=120.0)
    on = to_dtype(off.astype(float) + np.dstack([stripe, 0.1 * stripe, 0.1 * stripe]), np.uint8)
    line = find_laser_line(on, background=off, channel=0)
    assert len(line) == h
    assert np.abs(line.cols - c).max() < 0.1
    # channel weights and the default average still find the stripe
    line_w = find_laser_line(on, background=off, channel=(1.0, 0.0, 0.0))
    np.testing.assert_array_equal(line_w.cols, line.cols)
    assert len(find_laser_line(on, background=off)) == h


def test_float32_uint16_agree_with_float64(clean):
    img, _ = clean
    ref = find_laser_line(img)
    for dt in (np.float32, np.uint16):
        other = find_laser_line(img.astype(dt) if dt == np.float32 else to_dtype(img * 100, dt))
        assert np.abs(other.cols - ref.cols).max() < 1e-3


def test_axis_cols_is_the_transpose(clean):
    img, c = clean
    t = np.ascontiguousarray(img.T)
    a = find_laser_line(img)
    b = find_laser_line(t, axis="cols")
    np.testing.assert_array_equal(a.rows, b.rows)
    np.testing.assert_allclose(a.cols, b.cols, atol=1e-12)
    np.testing.assert_allclose(b.pixels, np.column_stack([b.rows, b.cols]))
    np.testing.assert_allclose(a.pixels, np.column_stack([a.cols, a.rows]))
    assert b.axis == "cols"


def test_roi(clean):
    img, c = clean
    full = find_laser_line(img)
    part = find_laser_line(img, roi=(20, 70, 10, 90))
    assert part.rows.tolist() == list(range(20, 70))
    np.testing.assert_allclose(part.cols, full.cols[20:70], atol=1e-6)


def test_no_line_gives_empty_result():
    rng = np.random.default_rng(16)
    img = to_dtype(20 + rng.normal(0, 3, (50, 70)), np.uint8)
    line = find_laser_line(img)
    assert isinstance(line, LaserLine) and len(line) == 0
    assert line.rows.dtype == np.int64 and line.cols.dtype == np.float64
    assert len(find_laser_line(np.zeros((5, 5), np.uint8))) == 0


def test_caller_image_untouched(clean):
    img, _ = clean
    before = img.copy()
    find_laser_line(img, background=np.zeros_like(img))
    np.testing.assert_array_equal(img, before)


@settings(max_examples=30, deadline=None)
@given(centre=st.floats(8.0, 40.0), sigma=st.floats(1.0, 3.0), amp=st.floats(5.0, 5000.0))
@example(centre=24.5, sigma=1.0, amp=5.0)
def test_fit_exact_on_any_clean_stripe(centre, sigma, amp):
    img = stripe_image(3, 48, np.full(3, centre), sigma=sigma, amplitude=amp)
    line = find_laser_line(img)
    assert len(line) == 3
    assert np.abs(line.cols - centre).max() < 1e-6


@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(image=np.zeros((4, 4, 4, 4))), ValueError, r"image must be \(H, W\)"),
    (dict(image=np.zeros((4, 8, 2))), ValueError, "image must be"),
    (dict(image=np.zeros((4, 8), np.int32)), TypeError, "image must be uint8, uint16"),
    (dict(image=np.zeros((4, 8)), background=np.zeros((4, 9))), ValueError,
     "background must have the shape of image"),
    (dict(image=np.zeros((4, 8)), background=np.zeros((4, 8), np.float32)), TypeError,
     "background must have the dtype of image"),
    (dict(image=np.zeros((4, 8)), method="centroid"), ValueError, "method must be one of"),
    (dict(image=np.zeros((4, 8)), axis=0), ValueError, "axis must be 'rows' or 'cols'"),
    (dict(image=np.zeros((4, 8)), roi=(0, 5, 0, 8)), ValueError, "outside the image"),
    (dict(image=np.zeros((4, 8, 3)), channel=3), ValueError, "channel must be in"),
    (dict(image=np.zeros((4, 8)), relative_threshold=1.5), ValueError, "relative_threshold"),
])
def test_bad_input(kwargs, exc, match):
    image = kwargs.pop("image")
    with pytest.raises(exc, match=match):
        find_laser_line(image, **kwargs)


def test_ambient_gradient_without_background():
    rng = np.random.default_rng(17)
    h, w, amp = 2000, 64, 100.0
    c = 32 + rng.uniform(-0.5, 0.5, h)
    amb = 30.0 * (1.0 + 0.5 * np.sin(np.arange(w) / 9.0))[None, :]
    img = stripe_image(h, w, c, sigma=1.6, amplitude=amp, ambient=amb, noise=2.0, rng=rng)
    err = find_laser_line(img).cols - c
    assert abs(err.mean()) < 0.01 and np.sqrt(np.mean(err ** 2)) < 1.25 * 1.25 * stripe_crlb(1.6, amp, 2.0)
    # a flat baseline cannot follow the gradient: the reason "auto" is linear without background
    err_flat = find_laser_line(img, baseline="flat").cols - c
    assert abs(err_flat.mean()) > 0.03
    with pytest.raises(ValueError, match="baseline must be"):
        find_laser_line(img, baseline="none")


_ONE_COMPILE = r'''
import sys
import numpy as np
from numba.core import event
import triangulation._profiler_kernels as k
from triangulation import find_laser_line
from triangulation.synthetic import stripe_image
seen = []
class Listener(event.Listener):
    def on_start(self, ev):
        fn = ev.data["dispatcher"].py_func
        if fn.__module__ == k.__name__:
            seen.append((fn.__name__, str(ev.data["args"])))
    def on_end(self, ev):
        pass
event.register("numba:compile", Listener())
img = stripe_image(6, 40, np.full(6, 20.3), sigma=1.6, amplitude=100.0)
img[2, 3] = np.nan                      # a missing sample: the bridging path runs
find_laser_line(img)
for name, sig in seen:
    print(name, sig)
'''


def test_each_profiler_kernel_compiles_once_per_image_dtype(tmp_path):
    """One call compiles each kernel once: no second specialisation for a literal argument
    (``_bridge_missing`` was compiled for ``Literal[int](0)`` as well as int64)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", _ONE_COMPILE], capture_output=True, text=True,
                         env=env, check=True, timeout=600).stdout.splitlines()
    names = [line.split(" ", 1)[0] for line in out]
    assert "_bridge_missing" in names and "_gauss_fit" in names
    repeated = sorted({n for n in names if names.count(n) > 1})
    assert repeated == [], "\n".join(line for line in out if line.split(" ", 1)[0] in repeated)
