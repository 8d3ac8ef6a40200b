"""Colour capture: CameraPoints' colour fields and triangulation.sample_colors at the image edges."""
from __future__ import annotations

import math

import numpy as np
import pytest

from triangulation import CameraPoints, sample_colors


def naive_bilinear(img, r, c):
    """Per-point bilinear of an (h, w, 3) uint8 image, None outside [0, h-1] x [0, w-1]."""
    h, w = img.shape[:2]
    if not (math.isfinite(r) and math.isfinite(c)) or r < 0 or c < 0 or r > h - 1 or c > w - 1:
        return None
    out = np.zeros(3)
    for rr in range(h):
        for cc in range(w):
            wr = max(0.0, 1.0 - abs(r - rr))
            wc = max(0.0, 1.0 - abs(c - cc))
            out += wr * wc * img[rr, cc, :3].astype(np.float64)
    return np.floor(out + 0.5).astype(np.uint8)


def cloud(n, start=0):
    return CameraPoints(np.arange(3 * n, dtype=np.float64).reshape(n, 3), np.ones((n, 3)),
                        np.zeros(n, np.int64), np.full(n, start, np.int64),
                        np.arange(n, dtype=np.int64), np.zeros(n))


def test_camera_points_six_fields_still_construct_without_colour():
    a = cloud(3)
    assert a.colors is None and a.color_valid is None and not a.has_colors
    assert len(a) == 3 and len(a._replace(row=a.row + 1)) == 3
    assert CameraPoints.concatenate([a, a]).colors is None
    assert a.select(np.array([True, False, True])).colors is None


def test_concatenate_and_select_carry_colour_and_mark_missing_parts_invalid():
    grey = cloud(2)
    red = cloud(3, start=1).with_colors(np.tile(np.array([[200, 10, 10]], np.uint8), (3, 1)),
                                        np.array([True, False, True]))
    both = CameraPoints.concatenate([grey, red, grey])
    assert both.colors.shape == (7, 3) and both.colors.dtype == np.uint8
    assert both.color_valid.tolist() == [False, False, True, False, True, False, False]
    assert both.colors[2].tolist() == [200, 10, 10] and both.colors[0].tolist() == [0, 0, 0]
    picked = both.select(both.color_valid)
    assert len(picked) == 2 and picked.frame.tolist() == [1, 1]
    assert picked.colors.tolist() == [[200, 10, 10]] * 2 and picked.color_valid.all()
    assert both.select(np.array([2, 0])).color_valid.tolist() == [True, False]


def test_with_colors_validates():
    a = cloud(2)
    with pytest.raises(TypeError, match="colors must be uint8"):
        a.with_colors(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"colors must be \(2, 3\)"):
        a.with_colors(np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="color_valid must be"):
        a.with_colors(np.zeros((2, 3), np.uint8), np.ones(2, np.int64))
    with pytest.raises(ValueError, match="color_valid given without colors"):
        a.with_colors(None, np.ones(2, bool))
    assert a.with_colors(np.zeros((2, 3), np.uint8)).color_valid.tolist() == [True, True]


def test_sample_colors_matches_naive_bilinear():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, size=(7, 9, 3), dtype=np.uint8)
    rows = np.concatenate([rng.uniform(-0.6, 6.6, 200), [0.0, 6.0, 6.0, 3.0, np.nan]])
    cols = np.concatenate([rng.uniform(-0.6, 8.6, 200), [0.0, 8.0, 4.0, np.inf, 2.0]])
    colors, valid = sample_colors(img, rows, cols)
    for i in range(len(rows)):
        ref = naive_bilinear(img, rows[i], cols[i])
        if ref is None:
            assert not valid[i] and colors[i].tolist() == [0, 0, 0]
        else:
            assert valid[i], (rows[i], cols[i])
            assert np.abs(colors[i].astype(int) - ref.astype(int)).max() <= 1   # rounding at .5
    assert valid[200:203].all() and not valid[203:].any()


def test_sample_colors_last_row_and_column_and_border():
    img = np.zeros((4, 5, 3), np.uint8)
    img[3, :] = (10, 20, 30)          # last row
    img[:, 4] = (200, 100, 50)        # last column (wins at the corner)
    colors, valid = sample_colors(img, [3.0, 1.0, 3.0, 3.2, 1.0, -0.01], [1.5, 4.0, 4.0, 1.0, 4.3, 2.0])
    assert valid.tolist() == [True, True, True, False, False, False]
    assert colors[0].tolist() == [10, 20, 30]
    assert colors[1].tolist() == [200, 100, 50] and colors[2].tolist() == [200, 100, 50]


def test_sample_colors_one_pixel_wide_image_and_grey_frame():
    img = np.full((6, 1, 3), 77, np.uint8)
    colors, valid = sample_colors(img, [0.0, 2.5, 5.0, 2.0], [0.0, 0.0, 0.0, 0.2])
    assert valid.tolist() == [True, True, True, False]
    assert colors[:3].tolist() == [[77, 77, 77]] * 3
    colors, valid = sample_colors(np.full((6, 8), 99, np.uint8), [1.0, 2.0], [1.0, 2.0])
    assert not valid.any() and not colors.any() and colors.shape == (2, 3)
    colors, valid = sample_colors(np.zeros((3, 3, 3), np.uint8), [], [])
    assert colors.shape == (0, 3) and valid.shape == (0,)


def test_sample_colors_ignores_alpha_and_does_not_touch_input():
    img = np.zeros((2, 2, 4), np.uint8)
    img[..., :3] = (1, 2, 3)
    img[..., 3] = 255
    keep = img.copy()
    colors, valid = sample_colors(img, np.array([0.5]), np.array([0.5]))
    assert colors.tolist() == [[1, 2, 3]] and valid.tolist() == [True]
    assert np.array_equal(img, keep)


def test_sample_colors_bad_input():
    img = np.zeros((3, 3, 3), np.uint8)
    with pytest.raises(TypeError, match="frame must be uint8"):
        sample_colors(img.astype(np.float32), [0.0], [0.0])
    with pytest.raises(ValueError, match=r"frame must be \(h, w\)"):
        sample_colors(np.zeros((3, 3, 2), np.uint8), [0.0], [0.0])
    with pytest.raises(ValueError, match="same length"):
        sample_colors(img, [0.0, 1.0], [0.0])
    with pytest.raises(ValueError, match="rows must be a 1-D"):
        sample_colors(img, [[0.0]], [0.0])
    with pytest.raises(TypeError, match="cols must hold numbers"):
        sample_colors(img, [0.0], ["a"])
