"""Sub-pixel laser-line profiler.

For each scan line (image row for an upright camera, ``axis="rows"``) the profiler

1. forms the profile: channel-weighted, minus the laser-off ``background`` when given;
2. estimates the line's noise σ from the mean absolute difference of neighbouring pixels
   (``σ = mean|Δ| · √π / 2`` for white noise; the stripe itself barely moves it) and the baseline
   as the row mean;
3. thresholds at ``baseline + max(noise_threshold·σ, relative_threshold·(max − baseline),
   min_peak)`` and splits the bright pixels into runs; runs narrower than ``min_width`` (hot
   pixels) or wider than ``max_width`` are rejected and the run with the largest
   ``energy / width²`` (energy above the threshold; for a Gaussian run ∝ peak / σ) wins, so a
   wide reflection blob of more total energy, even a brighter one, does not pull the centre
   (FreeLSS takes the largest-energy run, Horus the row's maximum: both jump to the blob);
4. finds the peak pixel of the run (the middle of a saturated plateau when the core is clipped)
   and applies the estimator on the un-thresholded profile around it.

Estimators (``method``):

``"fit"`` (default)
    Windowed least-squares fit of ``b + A exp(-(x-μ)²/2s²)`` (Levenberg–Marquardt, window
    ±3σ recentred on the estimate); saturated pixels are left out of the fit, so a clipped core
    does not bias it. This is the maximum-likelihood estimator for Gaussian noise and reaches the
    Cramér–Rao bound (see docs/triangulation.md). A fit that lost the stripe (amplitude under
    half the peak pixel's height, or width off the half-maximum width by more than 3×: a
    flat-topped noisy core misleads the 3-point start) is refitted from the half-maximum
    estimate with bounded steps, and the fit of lower residual is kept.
``"cog"``
    Centre of gravity of ``profile − baseline`` in the same ±3σ window (no thresholding).
``"parabolic"``, ``"gaussian"``
    Three-point parabola through the peak pixel and its neighbours, on the profile or on its
    logarithm (the classic Gaussian 3-point estimator). The issue's draft signature had
    ``method="gaussian"`` as default; the 3-point estimator is 1.3–2× above the Cramér–Rao bound,
    so the default is the fit and ``"gaussian"`` keeps its literature meaning.
``"blais-rioux"``
    Zero crossing of the 4th-order derivative filter ``p[i-2] + p[i-1] − p[i+1] − p[i+2]``.
``"steger"``
    Steger's ridge detector: Newton search for the zero of the Gaussian-derivative response at
    sub-pixel positions (``steger_sigma`` defaults to ``max(σ/√3, 1)``); gives the width from the
    second derivative.
"""
from __future__ import annotations

import numbers

import numpy as np

from . import _profiler_kernels as _k
from ._types import LaserLine
from ._validate import as_int, as_scalar

__all__ = ["find_laser_line", "METHODS"]

#: Estimator names accepted by :func:`find_laser_line`.
METHODS = {"cog": _k.COG, "parabolic": _k.PARABOLIC, "gaussian": _k.GAUSSIAN,
           "blais-rioux": _k.BLAIS_RIOUX, "steger": _k.STEGER, "fit": _k.FIT}
_DTYPES = (np.uint8, np.uint16, np.float32, np.float64)


def _as_image(a, name):
    if not isinstance(a, np.ndarray):
        try:
            a = np.asarray(a)
        except Exception as exc:  # pragma: no cover
            raise TypeError(f"{name} must be a numpy array") from exc
    if a.dtype.type not in _DTYPES:
        raise TypeError(f"{name} must be uint8, uint16, float32 or float64, got dtype {a.dtype}")
    if a.ndim == 2:
        a = a[:, :, None]
    elif a.ndim == 3:
        if a.shape[2] not in (1, 3, 4):
            raise ValueError(f"{name} must be (H, W) or (H, W, 3) (or 4 channels), got shape {a.shape}")
    else:
        raise ValueError(f"{name} must be (H, W) or (H, W, 3), got shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 3:
        raise ValueError(f"{name} is too small: shape {a.shape}")
    return a


def find_laser_line(image, *, background=None, method="fit", roi=None, axis="rows",
                    channel=None, min_peak=0.0, noise_threshold=6.0, relative_threshold=0.3,
                    min_width=2, max_width=40, window=None, saturation=None, steger_sigma=None,
                    baseline="auto"):
    """Find the laser stripe's sub-pixel centre on every scan line of an image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8, uint16, float32 or float64
        Laser-on image (a 4th channel, alpha, is allowed and weighted like the others).
    background : same shape and dtype as ``image``, optional
        Laser-off image, subtracted before profiling (ambient light, texture).
    method : {"fit", "cog", "parabolic", "gaussian", "blais-rioux", "steger"}
        Sub-pixel estimator, see the module docstring. Default ``"fit"``.
    roi : (row_start, row_stop, col_start, col_stop), optional
        Half-open window in image coordinates; only it is profiled. Returned rows and columns are
        in full-image coordinates.
    axis : {"rows", "cols"}
        ``"rows"``: one centre per image row (stripe running top to bottom). ``"cols"``: one centre
        per image column; see :class:`LaserLine` for how the fields read then.
    channel : None, int or sequence of float
        For colour images: None averages the channels, an int picks one (0, 1, 2 in the image's own
        order), a sequence gives per-channel weights.
    min_peak : float
        Minimum stripe height above the baseline in image units (after background subtraction).
    noise_threshold : float
        Stripe pixels must exceed the baseline by this many noise σ (estimated per line).
    relative_threshold : float
        ... and by this fraction of the line's maximum height (0 < value < 1).
    min_width, max_width : int
        Accepted run widths in pixels (above the threshold).
    window : int, optional
        Half-width of the estimator window in pixels (cog, fit); ±3σ of the stripe by default.
    saturation : float, optional
        Raw value at or above which a pixel is saturated; 255 for uint8, 65535 for uint16 (pass
        e.g. 4095 for 12-bit data in uint16), none for floats unless given.
    steger_sigma : float, optional
        Scale of Steger's Gaussian derivative filters.
    baseline : {"auto", "flat", "linear"}
        Local background under the stripe: "flat" is the mean of three pixels beyond each end of
        the window, "linear" a line through the two side means (and a slope term in the fit),
        which removes ambient gradients at a price in noise (the fit's RMS rises ≈ 10–18 %).
        "auto": flat when ``background`` is given (what remains after a laser-off subtraction is
        flat), linear otherwise.

    Returns
    -------
    LaserLine
        One entry per scan line with a stripe, in increasing order; empty arrays when there is no
        stripe (not an error).

    Raises
    ------
    TypeError
        ``image`` or ``background`` of an unsupported dtype, or dtypes that differ.
    ValueError
        Wrong shapes, a background of another shape, an unknown method, axis or channel, a bad roi.

    Examples
    --------
    >>> x = np.arange(64.0)
    >>> img = np.tile(200 * np.exp(-0.5 * ((x - 30.3) / 1.6) ** 2), (8, 1)).astype(np.float64)
    >>> line = find_laser_line(img)
    >>> bool(np.allclose(line.cols, 30.3, atol=1e-6)), line.rows.tolist()
    (True, [0, 1, 2, 3, 4, 5, 6, 7])
    """
    img = _as_image(image, "image")
    if background is not None:
        bg = _as_image(background, "background")
        if bg.shape != img.shape:
            raise ValueError(f"background must have the shape of image {np.shape(image)}, "
                             f"got {np.shape(background)}")
        if bg.dtype != img.dtype:
            raise TypeError(f"background must have the dtype of image ({img.dtype}), got {bg.dtype}")
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    if baseline not in ("auto", "flat", "linear"):
        raise ValueError(f"baseline must be 'auto', 'flat' or 'linear', got {baseline!r}")
    flat = baseline == "flat" or (baseline == "auto" and background is not None)
    if axis not in ("rows", "cols"):
        raise ValueError(f"axis must be 'rows' or 'cols', got {axis!r}")
    weights = _channel_weights(channel, img.shape[2])
    min_peak = as_scalar(min_peak, "min_peak")
    noise_threshold = as_scalar(noise_threshold, "noise_threshold")
    relative_threshold = as_scalar(relative_threshold, "relative_threshold")
    if not 0.0 <= relative_threshold < 1.0:
        raise ValueError(f"relative_threshold must be in [0, 1), got {relative_threshold}")
    min_width = as_int(min_width, "min_width", minimum=1)
    max_width = as_int(max_width, "max_width", minimum=min_width)
    window = 0 if window is None else as_int(window, "window", minimum=1)
    sg = 0.0 if steger_sigma is None else as_scalar(steger_sigma, "steger_sigma", positive=True)
    if saturation is None:
        sat_level = {np.uint8: 255.0, np.uint16: 65535.0}.get(img.dtype.type, np.inf)
    else:
        sat_level = as_scalar(saturation, "saturation")

    if axis == "cols":
        img = img.transpose(1, 0, 2)
        if background is not None:
            bg = bg.transpose(1, 0, 2)
    img = np.ascontiguousarray(img)
    bg = np.ascontiguousarray(bg) if background is not None else np.zeros((1, 1, 1), img.dtype)
    r0, r1, c0, c1 = _line_window(roi, axis, img.shape[0], img.shape[1], np.shape(image))
    k = r1 - r0
    found = np.zeros(k, dtype=np.bool_)
    centre = np.empty(k)
    width = np.empty(k)
    peak = np.empty(k)
    quality = np.empty(k)
    _k._profile_rows(img, bg, background is not None, weights, float(sat_level), r0, r1, c0, c1,
                     METHODS[method], min_peak, noise_threshold, relative_threshold, min_width,
                     max_width, window, sg, flat, img.dtype.kind == "f", found, centre, width, peak,
                     quality)
    idx = np.flatnonzero(found)
    return LaserLine((idx + r0).astype(np.int64), centre[idx], width[idx], peak[idx],
                     quality[idx], axis)


def _channel_weights(channel, n_ch):
    """(n_ch,) float64 weights of the image's channels; see :func:`find_laser_line`'s ``channel``."""
    if channel is None:
        return np.full(n_ch, 1.0 / n_ch)
    if isinstance(channel, (numbers.Integral, np.integer)) and not isinstance(channel, bool):
        if not 0 <= int(channel) < n_ch:
            raise ValueError(f"channel must be in [0, {n_ch}) for this image, got {channel}")
        weights = np.zeros(n_ch)
        weights[int(channel)] = 1.0
        return weights
    weights = np.asarray(channel, dtype=np.float64).ravel()
    if weights.shape != (n_ch,) or not np.all(np.isfinite(weights)):
        raise ValueError(f"channel weights must be {n_ch} finite numbers, got {channel!r}")
    return weights


def _line_window(roi, axis, n_lines, n_pos, image_shape):
    """``(r0, r1, c0, c1)``: the half-open window of scan lines and positions to profile.

    ``n_lines, n_pos`` are the (already transposed for ``axis="cols"``) image's sizes; ``roi`` is
    in image coordinates and swapped here for ``axis="cols"``.
    """
    if roi is None:
        return 0, n_lines, 0, n_pos
    try:
        rr = [as_int(v, "roi") for v in roi]
    except TypeError as exc:
        raise TypeError("roi must be four integers (row_start, row_stop, col_start, col_stop)") from exc
    if len(rr) != 4:
        raise ValueError("roi must be (row_start, row_stop, col_start, col_stop)")
    if axis == "cols":
        rr = [rr[2], rr[3], rr[0], rr[1]]
    r0, r1, c0, c1 = rr
    if not (0 <= r0 < r1 <= n_lines and 0 <= c0 < c1 <= n_pos) or c1 - c0 < 3:
        raise ValueError(f"roi {tuple(roi)} is empty or outside the image "
                         f"({image_shape[0]} rows, {image_shape[1]} cols)")
    return r0, r1, c0, c1
