"""Colour arithmetic of the project: sRGB and linear light, CIE Lab and CIEDE2000.

Colours everywhere in the project are sRGB in RGB order, 8 bits per channel (``uint8``), as
cameras and mesh files hold them. Arithmetic on colours (the mean of two cameras' samples of one
point, shading) is done in linear light, the physical intensity, never on the sRGB codes: the
mean of sRGB 0 and 255 is linear 0.5, sRGB 188, not 128.

* :func:`srgb_to_linear` and :func:`linear_to_srgb`: the exact piecewise transfer curve of
  IEC 61966-2-1 (a linear toe below sRGB 0.04045, a 2.4 power above it).
* :func:`srgb_to_lab` and :func:`linear_to_lab`: CIE 1976 L*a*b* under the D65 white of sRGB
  (the standard's matrix; the white is its row sums, so that sRGB white is exactly L* = 100,
  a* = b* = 0).
* :func:`delta_e_2000`: the CIEDE2000 colour difference (CIE 142-2001) as written out by Sharma,
  Wu and Dalal, "The CIEDE2000 color-difference formula: implementation notes, supplementary
  test data, and mathematical observations", Color Research & Application 30(1), 2005; its 34
  test pairs are in the project's tests. A difference of 1 is about the smallest a viewer sees
  side by side; 2 is the project's target for the mean error of a scanned colour.

Pure NumPy, vectorised over any leading shape; inputs are validated and never modified.
"""
from __future__ import annotations

import numpy as np

__all__ = ["srgb_to_linear", "linear_to_srgb", "srgb_to_lab", "linear_to_lab", "delta_e_2000"]

# IEC 61966-2-1 transfer curve.
_DECODE_KNEE = 0.04045      # sRGB value where the linear toe meets the power curve
_ENCODE_KNEE = 0.0031308    # the same knee in linear light
_TOE_SLOPE = 12.92
_OFFSET = 0.055
_GAMMA = 2.4

#: Linear sRGB (R, G, B) to CIE XYZ, IEC 61966-2-1 (rows X, Y, Z).
SRGB_TO_XYZ = np.array([[0.4124, 0.3576, 0.1805],
                        [0.2126, 0.7152, 0.0722],
                        [0.0193, 0.1192, 0.9505]])
#: The D65 white of sRGB in XYZ: the matrix's row sums (0.9505, 1.0, 1.089).
D65_WHITE = SRGB_TO_XYZ.sum(axis=1)

_LAB_DELTA = 6.0 / 29.0


def _as_float_array(values, name: str) -> np.ndarray:
    """``values`` as float64 (a new array), refusing what is not a finite real number."""
    try:
        array = np.asarray(values)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"{name} must be an array of numbers ({exc})") from None
    if array.dtype == np.bool_ or not (np.issubdtype(array.dtype, np.integer)
                                       or np.issubdtype(array.dtype, np.floating)):
        raise TypeError(f"{name} must hold integers or floats, got dtype {array.dtype}")
    array = np.array(array, dtype=np.float64)
    if not np.isfinite(array).all():
        raise ValueError(f"{name} holds NaN or infinite values")
    return array


def _srgb_unit(srgb, name: str) -> np.ndarray:
    """sRGB codes as float64 in [0, 1]: integers (0..255) divided by 255, floats in [0, 1]."""
    try:
        array = np.asarray(srgb)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"{name} must be an array of numbers ({exc})") from None
    if np.issubdtype(array.dtype, np.integer):
        if array.dtype != np.uint8 and array.size and (array.min() < 0 or array.max() > 255):
            raise ValueError(f"{name} as integers must lie in 0..255, got values from "
                             f"{array.min()} to {array.max()}")
        return array.astype(np.float64) / 255.0
    unit = _as_float_array(array, name)
    if unit.size and (unit.min() < 0.0 or unit.max() > 1.0):
        raise ValueError(f"{name} as floats must lie in [0, 1], got values from "
                         f"{unit.min():g} to {unit.max():g}")
    return unit


def _last_axis_three(array: np.ndarray, name: str) -> None:
    if array.ndim == 0 or array.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {array.shape}")


def srgb_to_linear(srgb, *, name: str = "srgb") -> np.ndarray:
    """sRGB codes to linear light, by the exact piecewise curve of IEC 61966-2-1.

    Parameters
    ----------
    srgb : array_like, any shape, integers (uint8, 0..255) or floats (0..1)
        sRGB values, channel by channel: integers are 8-bit codes, floats fractions of full
        scale. Not modified.
    name : str
        The argument's name in error messages (for callers that check their own arguments).

    Returns
    -------
    ndarray, same shape, float64 in [0, 1]
        ``c / 12.92`` for ``c <= 0.04045``, else ``((c + 0.055) / 1.055) ** 2.4``.

    Raises
    ------
    TypeError
        Neither integers nor floats (strings, booleans, complex, objects).
    ValueError
        Integers outside 0..255, floats outside [0, 1], NaN or infinite.

    Examples
    --------
    >>> float(srgb_to_linear(np.uint8(188)))  # doctest: +ELLIPSIS
    0.50...
    """
    unit = _srgb_unit(srgb, name)
    return np.where(unit <= _DECODE_KNEE, unit / _TOE_SLOPE,
                    ((unit + _OFFSET) / (1.0 + _OFFSET)) ** _GAMMA)


def linear_to_srgb(linear, *, dtype=np.float64) -> np.ndarray:
    """Linear light to sRGB, the inverse of :func:`srgb_to_linear`.

    Parameters
    ----------
    linear : array_like, any shape, float
        Linear intensities; values outside [0, 1] are clipped to it first (as a sensor
        saturates). Not modified.
    dtype : {numpy.float64, numpy.uint8}
        float64 gives sRGB in [0, 1]; uint8 gives 8-bit codes, rounded to nearest.

    Returns
    -------
    ndarray, same shape, float64 or uint8
        ``12.92 l`` for ``l <= 0.0031308``, else ``1.055 l ** (1 / 2.4) - 0.055``.

    Raises
    ------
    TypeError
        ``linear`` holds no real numbers, or ``dtype`` is neither float64 nor uint8.
    ValueError
        NaN or infinite values.
    """
    dtype = np.dtype(dtype)
    if dtype not in (np.dtype(np.float64), np.dtype(np.uint8)):
        raise TypeError(f"dtype must be numpy.float64 or numpy.uint8, got {dtype}")
    values = np.clip(_as_float_array(linear, "linear"), 0.0, 1.0)
    encoded = np.where(values <= _ENCODE_KNEE, values * _TOE_SLOPE,
                       (1.0 + _OFFSET) * values ** (1.0 / _GAMMA) - _OFFSET)
    encoded = np.clip(encoded, 0.0, 1.0)
    if dtype == np.uint8:
        return np.rint(encoded * 255.0).astype(np.uint8)
    return encoded


def linear_to_lab(linear) -> np.ndarray:
    """Linear sRGB to CIE L*a*b* (D65).

    Parameters
    ----------
    linear : array_like (..., 3) float
        Linear RGB, nominally in [0, 1] (not clipped: a value above 1 is a colour brighter
        than the white). Not modified.

    Returns
    -------
    (..., 3) float64
        ``L*`` in [0, 100] for colours within the gamut, ``a*``, ``b*``.

    Raises
    ------
    TypeError
        ``linear`` holds no real numbers.
    ValueError
        The last axis is not 3 long, or a value is NaN or infinite.
    """
    values = _as_float_array(linear, "linear")
    _last_axis_three(values, "linear")
    xyz = values @ SRGB_TO_XYZ.T / D65_WHITE
    f = np.where(xyz > _LAB_DELTA ** 3, np.cbrt(xyz),
                 xyz / (3.0 * _LAB_DELTA ** 2) + 4.0 / 29.0)
    lab = np.empty_like(f)
    lab[..., 0] = 116.0 * f[..., 1] - 16.0
    lab[..., 1] = 500.0 * (f[..., 0] - f[..., 1])
    lab[..., 2] = 200.0 * (f[..., 1] - f[..., 2])
    return lab


def srgb_to_lab(srgb) -> np.ndarray:
    """sRGB codes to CIE L*a*b* (D65): :func:`srgb_to_linear`, then :func:`linear_to_lab`.

    Parameters
    ----------
    srgb : array_like (..., 3), integers (uint8, 0..255) or floats (0..1)
        Not modified.

    Returns
    -------
    (..., 3) float64
        ``L*`` in [0, 100], ``a*``, ``b*``. White (255, 255, 255) is (100, 0, 0).

    Raises
    ------
    TypeError, ValueError
        As :func:`srgb_to_linear`; also ValueError when the last axis is not 3 long.

    Examples
    --------
    >>> np.round(srgb_to_lab(np.array([255, 0, 0], np.uint8)), 2)
    array([53.23, 80.11, 67.22])
    """
    array = np.asarray(srgb)
    _last_axis_three(array, "srgb")
    return linear_to_lab(srgb_to_linear(array))


def delta_e_2000(lab1, lab2) -> np.ndarray:
    """The CIEDE2000 colour difference between two arrays of CIE Lab colours.

    The formula of CIE 142-2001 with the parametric factors kL = kC = kH = 1, following the
    implementation notes of Sharma, Wu and Dalal (2005): hue angles in [0, 360) degrees, the
    hue of a neutral colour (a' = b' = 0) taken as 0, and the mean hue and hue difference of a
    pair with a neutral member taken as the plain sum and zero.

    Parameters
    ----------
    lab1, lab2 : array_like (..., 3) float
        L*, a*, b*; the two shapes broadcast against each other. Not modified.

    Returns
    -------
    (...) float64
        ΔE00 per pair, >= 0; symmetric in its arguments.

    Raises
    ------
    TypeError
        An argument holds no real numbers.
    ValueError
        A last axis that is not 3 long, shapes that do not broadcast, NaN or infinite values.

    Examples
    --------
    >>> round(float(delta_e_2000([50, 2.6772, -79.7751], [50, 0, -82.7485])), 4)
    2.0425
    """
    first = _as_float_array(lab1, "lab1")
    second = _as_float_array(lab2, "lab2")
    _last_axis_three(first, "lab1")
    _last_axis_three(second, "lab2")
    try:
        first, second = np.broadcast_arrays(first, second)
    except ValueError:
        raise ValueError(f"lab1 {first.shape} and lab2 {second.shape} do not broadcast "
                         "against each other") from None
    l1, a1, b1 = np.moveaxis(first, -1, 0)
    l2, a2, b2 = np.moveaxis(second, -1, 0)

    chroma_mean = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2.0
    g = 0.5 * (1.0 - np.sqrt(chroma_mean ** 7 / (chroma_mean ** 7 + 25.0 ** 7)))
    a1p, a2p = (1.0 + g) * a1, (1.0 + g) * a2
    c1p, c2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1p = np.where((a1p == 0) & (b1 == 0), 0.0, np.degrees(np.arctan2(b1, a1p)) % 360.0)
    h2p = np.where((a2p == 0) & (b2 == 0), 0.0, np.degrees(np.arctan2(b2, a2p)) % 360.0)
    neutral = (c1p * c2p) == 0

    delta_l = l2 - l1
    delta_c = c2p - c1p
    hue_step = h2p - h1p
    hue_step = np.where(hue_step > 180.0, hue_step - 360.0,
                        np.where(hue_step < -180.0, hue_step + 360.0, hue_step))
    hue_step = np.where(neutral, 0.0, hue_step)
    delta_h = 2.0 * np.sqrt(c1p * c2p) * np.sin(np.radians(hue_step) / 2.0)

    l_mean = (l1 + l2) / 2.0
    c_mean = (c1p + c2p) / 2.0
    hue_sum = h1p + h2p
    far = np.abs(h1p - h2p) > 180.0
    h_mean = np.where(far, np.where(hue_sum < 360.0, (hue_sum + 360.0) / 2.0,
                                    (hue_sum - 360.0) / 2.0), hue_sum / 2.0)
    h_mean = np.where(neutral, hue_sum, h_mean)

    t = (1.0 - 0.17 * np.cos(np.radians(h_mean - 30.0))
         + 0.24 * np.cos(np.radians(2.0 * h_mean))
         + 0.32 * np.cos(np.radians(3.0 * h_mean + 6.0))
         - 0.20 * np.cos(np.radians(4.0 * h_mean - 63.0)))
    delta_theta = 30.0 * np.exp(-(((h_mean - 275.0) / 25.0) ** 2))
    r_c = 2.0 * np.sqrt(c_mean ** 7 / (c_mean ** 7 + 25.0 ** 7))
    s_l = 1.0 + 0.015 * (l_mean - 50.0) ** 2 / np.sqrt(20.0 + (l_mean - 50.0) ** 2)
    s_c = 1.0 + 0.045 * c_mean
    s_h = 1.0 + 0.015 * c_mean * t
    r_t = -np.sin(np.radians(2.0 * delta_theta)) * r_c

    term_l, term_c, term_h = delta_l / s_l, delta_c / s_c, delta_h / s_h
    squared = term_l ** 2 + term_c ** 2 + term_h ** 2 + r_t * term_c * term_h
    return np.sqrt(np.maximum(squared, 0.0))
