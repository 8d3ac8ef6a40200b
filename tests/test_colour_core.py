"""bpa.colour: the sRGB curve, CIE Lab and CIEDE2000 against published data and naive references."""
from __future__ import annotations

import doctest

import numpy as np
import pytest

import bpa.colour
from bpa.colour import delta_e_2000, linear_to_lab, linear_to_srgb, srgb_to_lab, srgb_to_linear
from naive_colour import naive_delta_e_2000, naive_lab, naive_srgb_to_linear

# Sharma, Wu and Dalal, "The CIEDE2000 color-difference formula: implementation notes,
# supplementary test data, and mathematical observations", Color Research & Application 30(1),
# 2005, Table 1: L1 a1 b1, L2 a2 b2, ΔE00 (34 pairs).
SHARMA_TABLE = """
50.0000 2.6772 -79.7751 50.0000 0.0000 -82.7485 2.0425
50.0000 3.1571 -77.2803 50.0000 0.0000 -82.7485 2.8615
50.0000 2.8361 -74.0200 50.0000 0.0000 -82.7485 3.4412
50.0000 -1.3802 -84.2814 50.0000 0.0000 -82.7485 1.0000
50.0000 -1.1848 -84.8006 50.0000 0.0000 -82.7485 1.0000
50.0000 -0.9009 -85.5211 50.0000 0.0000 -82.7485 1.0000
50.0000 0.0000 0.0000 50.0000 -1.0000 2.0000 2.3669
50.0000 -1.0000 2.0000 50.0000 0.0000 0.0000 2.3669
50.0000 2.4900 -0.0010 50.0000 -2.4900 0.0009 7.1792
50.0000 2.4900 -0.0010 50.0000 -2.4900 0.0010 7.1792
50.0000 2.4900 -0.0010 50.0000 -2.4900 0.0011 7.2195
50.0000 2.4900 -0.0010 50.0000 -2.4900 0.0012 7.2195
50.0000 -0.0010 2.4900 50.0000 0.0009 -2.4900 4.8045
50.0000 -0.0010 2.4900 50.0000 0.0010 -2.4900 4.8045
50.0000 -0.0010 2.4900 50.0000 0.0011 -2.4900 4.7461
50.0000 2.5000 0.0000 50.0000 0.0000 -2.5000 4.3065
50.0000 2.5000 0.0000 73.0000 25.0000 -18.0000 27.1492
50.0000 2.5000 0.0000 61.0000 -5.0000 29.0000 22.8977
50.0000 2.5000 0.0000 56.0000 -27.0000 -3.0000 31.9030
50.0000 2.5000 0.0000 58.0000 24.0000 15.0000 19.4535
50.0000 2.5000 0.0000 50.0000 3.1736 0.5854 1.0000
50.0000 2.5000 0.0000 50.0000 3.2972 0.0000 1.0000
50.0000 2.5000 0.0000 50.0000 1.8634 0.5757 1.0000
50.0000 2.5000 0.0000 50.0000 3.2592 0.3350 1.0000
60.2574 -34.0099 36.2677 60.4626 -34.1751 39.4387 1.2644
63.0109 -31.0961 -5.8663 62.8187 -29.7946 -4.0864 1.2630
61.2901 3.7196 -5.3901 61.4292 2.2480 -4.9620 1.8731
35.0831 -44.1164 3.7933 35.0232 -40.0716 1.5901 1.8645
22.7233 20.0904 -46.6940 23.0331 14.9730 -42.5619 2.0373
36.4612 47.8580 18.3852 36.2715 50.5065 21.2231 1.4146
90.8027 -2.0831 1.4410 91.1528 -1.6435 0.0447 1.4441
90.9257 -0.5406 -0.9208 88.6381 -0.8985 -0.7239 1.5381
6.7747 -0.2908 -2.4247 5.8714 -0.0985 -2.2286 0.6377
2.0776 0.0795 -1.1350 0.9033 -0.0636 -0.5514 0.9082
"""


def sharma_pairs():
    rows = np.array([[float(x) for x in line.split()]
                     for line in SHARMA_TABLE.strip().splitlines()])
    return rows[:, 0:3], rows[:, 3:6], rows[:, 6]


# ---------------------------------------------------------------------------------------- CIEDE2000


def test_delta_e_matches_every_published_pair_to_four_decimals():
    lab1, lab2, expected = sharma_pairs()
    assert len(expected) == 34
    got = delta_e_2000(lab1, lab2)
    assert got.shape == (34,)
    np.testing.assert_array_equal(np.round(got, 4), expected)
    # The formula is symmetric: the table's pairs swapped give the same differences.
    np.testing.assert_array_equal(np.round(delta_e_2000(lab2, lab1), 4), expected)


def test_delta_e_matches_the_naive_scalar_formula_on_random_colours():
    rng = np.random.default_rng(15)
    lab1 = np.column_stack([rng.uniform(0, 100, 500), rng.uniform(-110, 110, (500, 2))])
    lab2 = lab1 + rng.normal(0, 8, (500, 3))
    lab2[:50, 1:] = 0.0                       # neutral colours: the hue rules of a zero chroma
    lab2[50:100] = lab1[50:100]                # identical pairs
    got = delta_e_2000(lab1, lab2)
    expected = np.array([naive_delta_e_2000(p, q) for p, q in zip(lab1, lab2)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    assert np.all(got[50:100] == 0.0)


def test_delta_e_broadcasts_and_keeps_leading_shape():
    lab1, lab2, expected = sharma_pairs()
    grid = delta_e_2000(lab1.reshape(2, 17, 3), lab2.reshape(2, 17, 3))
    assert grid.shape == (2, 17)
    np.testing.assert_array_equal(np.round(grid.ravel(), 4), expected)
    against_one = delta_e_2000(lab1, lab2[0])
    assert against_one.shape == (34,)
    assert round(float(against_one[0]), 4) == expected[0]


def test_delta_e_does_not_modify_its_arguments():
    lab1, lab2, _ = sharma_pairs()
    before1, before2 = lab1.copy(), lab2.copy()
    delta_e_2000(lab1, lab2)
    np.testing.assert_array_equal(lab1, before1)
    np.testing.assert_array_equal(lab2, before2)


@pytest.mark.parametrize("lab1, lab2, error, match", [
    (np.zeros((4, 2)), np.zeros((4, 3)), ValueError, r"lab1 must have shape \(\.\.\., 3\)"),
    (np.zeros((4, 3)), np.zeros(3 * 5).reshape(5, 3)[:, :2], ValueError, r"lab2 must have shape"),
    (np.zeros((4, 3)), np.zeros((5, 3)), ValueError, r"do not broadcast"),
    ([[50, np.nan, 0]], [[50, 0, 0]], ValueError, r"lab1 holds NaN or infinite"),
    ([["a", "b", "c"]], [[50, 0, 0]], TypeError, r"lab1 must hold integers or floats"),
    ([[50, 0, 0]], [[True, False, True]], TypeError, r"lab2 must hold integers or floats"),
])
def test_delta_e_refuses_bad_input(lab1, lab2, error, match):
    with pytest.raises(error, match=match):
        delta_e_2000(lab1, lab2)


# ------------------------------------------------------------------------------------ sRGB curve


def test_srgb_to_linear_matches_the_standard_on_every_code():
    codes = np.arange(256, dtype=np.uint8)
    expected = np.array([naive_srgb_to_linear(int(c)) for c in codes])
    np.testing.assert_allclose(srgb_to_linear(codes), expected, rtol=1e-15, atol=0)
    # The same values given as floats in [0, 1] and as plain Python integers.
    np.testing.assert_allclose(srgb_to_linear(codes / 255.0), expected, rtol=1e-15)
    np.testing.assert_allclose(srgb_to_linear(codes.astype(int).tolist()), expected, rtol=1e-15)


def test_the_curve_is_continuous_at_its_knee_and_monotonic():
    knee = np.array([0.04045 - 1e-12, 0.04045, 0.04045 + 1e-12])
    values = srgb_to_linear(knee)
    assert np.all(np.diff(values) >= 0)
    # The standard's rounded constants leave a step of 2.3e-9 at the knee, no more.
    assert values[2] - values[0] < 3e-9
    assert np.all(np.diff(srgb_to_linear(np.arange(256, dtype=np.uint8))) > 0)


def test_linear_to_srgb_inverts_the_curve():
    codes = np.arange(256, dtype=np.uint8)
    linear = srgb_to_linear(codes)
    np.testing.assert_array_equal(linear_to_srgb(linear, dtype=np.uint8), codes)
    np.testing.assert_allclose(linear_to_srgb(linear), codes / 255.0, atol=1e-12)
    assert linear_to_srgb(linear, dtype=np.uint8).dtype == np.uint8
    assert linear_to_srgb(linear).dtype == np.float64


def test_the_linear_mean_of_black_and_white_is_not_grey_128():
    mean = srgb_to_linear(np.array([0, 255], np.uint8)).mean()
    assert int(linear_to_srgb(mean, dtype=np.uint8)) == 188


def test_linear_to_srgb_clips_what_lies_outside_the_gamut():
    out = linear_to_srgb(np.array([-0.2, 1.7]), dtype=np.uint8)
    np.testing.assert_array_equal(out, [0, 255])


@pytest.mark.parametrize("value, error, match", [
    (np.array([0.5, 1.5]), ValueError, r"srgb as floats must lie in \[0, 1\].*1\.5"),
    (np.array([-1, 3]), ValueError, r"srgb as integers must lie in 0\.\.255"),
    (np.array([300], np.int32), ValueError, r"srgb as integers must lie in 0\.\.255"),
    (np.array([np.nan]), ValueError, r"srgb holds NaN"),
    (np.array([True]), TypeError, r"srgb must hold integers or floats"),
    (np.array(["x"]), TypeError, r"srgb must hold integers or floats"),
])
def test_srgb_to_linear_refuses_bad_input(value, error, match):
    with pytest.raises(error, match=match):
        srgb_to_linear(value)


def test_linear_to_srgb_refuses_bad_input():
    with pytest.raises(ValueError, match="linear holds NaN"):
        linear_to_srgb([0.1, np.inf])
    with pytest.raises(TypeError, match="dtype must be numpy.float64 or numpy.uint8"):
        linear_to_srgb([0.1], dtype=np.int16)


# -------------------------------------------------------------------------------------- CIE Lab


def test_srgb_to_lab_matches_a_naive_conversion():
    rng = np.random.default_rng(7)
    codes = rng.integers(0, 256, (300, 3)).astype(np.uint8)
    codes[:3] = [[0, 0, 0], [1, 2, 3], [255, 255, 255]]
    expected = np.array([naive_lab(c) for c in codes])
    np.testing.assert_allclose(srgb_to_lab(codes), expected, rtol=1e-12, atol=1e-10)


def test_lab_of_white_black_and_greys():
    lab = srgb_to_lab(np.array([[255, 255, 255], [0, 0, 0], [119, 119, 119]], np.uint8))
    np.testing.assert_allclose(lab[0], [100, 0, 0], atol=1e-12)
    np.testing.assert_allclose(lab[1], [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(lab[2, 1:], [0, 0], atol=1e-10)     # greys are neutral
    assert 49.0 < lab[2, 0] < 51.0                                   # sRGB 119 is about L* 50


def test_linear_to_lab_agrees_with_srgb_to_lab():
    codes = np.random.default_rng(3).integers(0, 256, (50, 4, 3)).astype(np.uint8)
    np.testing.assert_allclose(linear_to_lab(srgb_to_linear(codes)), srgb_to_lab(codes),
                               rtol=0, atol=0)
    assert srgb_to_lab(codes).shape == (50, 4, 3)


def test_lab_refuses_a_last_axis_other_than_three():
    with pytest.raises(ValueError, match=r"srgb must have shape \(\.\.\., 3\), got \(4,\)"):
        srgb_to_lab(np.zeros(4, np.uint8))
    with pytest.raises(ValueError, match=r"linear must have shape \(\.\.\., 3\)"):
        linear_to_lab(np.zeros((2, 4)))


def test_colour_functions_leave_the_callers_arrays_alone():
    codes = np.array([[10, 200, 30]], np.uint8)
    floats = np.array([[0.2, 0.4, 0.6]])
    srgb_to_lab(codes)
    srgb_to_linear(floats)
    linear_to_srgb(floats)
    np.testing.assert_array_equal(codes, [[10, 200, 30]])
    np.testing.assert_array_equal(floats, [[0.2, 0.4, 0.6]])


def test_the_docstring_examples_run():
    result = doctest.testmod(bpa.colour, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted >= 3
