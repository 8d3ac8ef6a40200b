"""Colour of stripe points: bilinear samples of the laser-off frame at the stripe's sub-pixel position.

The stripe is found, and its colour is taken, in the same (distorted) pixel coordinates of the
camera's own image: no undistortion or reprojection lies between the two, so the colour cannot
come from a neighbouring pixel because of the lens. Pixel centres are at integer coordinates
(OpenCV's convention, as everywhere in :mod:`triangulation`); a position is inside the image
when ``0 <= row <= h - 1`` and ``0 <= col <= w - 1``. Outside (the last half pixel at each
border included), or on a grey frame, a point gets no colour (``valid`` False) rather than a
clamped, wrong one.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._config import NUMBA_FLAGS

__all__ = ["sample_colors"]


@nb.njit(**NUMBA_FLAGS)
def _bilinear(rgb, r, c, colors, valid):
    """Bilinear sRGB samples of rgb (h, w, >= 3) u1 at (r[i], c[i]) f8, rounded, into colors
    (k, 3) u1 where valid (k,) b1 (written: inside ``[0, h-1] x [0, w-1]``, NaN outside)."""
    h, w = rgb.shape[0], rgb.shape[1]
    for i in range(r.shape[0]):
        ri = r[i]
        ci = c[i]
        if not (ri >= 0.0 and ri <= h - 1 and ci >= 0.0 and ci <= w - 1):
            valid[i] = False
            continue
        valid[i] = True
        r0 = min(int(math.floor(ri)), h - 1)
        c0 = min(int(math.floor(ci)), w - 1)
        r1 = min(r0 + 1, h - 1)
        c1 = min(c0 + 1, w - 1)
        fr = ri - r0
        fc = ci - c0
        for ch in range(3):
            top = rgb[r0, c0, ch] * (1.0 - fc) + rgb[r0, c1, ch] * fc
            bottom = rgb[r1, c0, ch] * (1.0 - fc) + rgb[r1, c1, ch] * fc
            value = math.floor(top * (1.0 - fr) + bottom * fr + 0.5)
            colors[i, ch] = np.uint8(min(max(value, 0.0), 255.0))


def _positions(name, values):
    a = np.asarray(values)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of pixel coordinates, got shape {a.shape}")
    if a.dtype == np.bool_ or not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise TypeError(f"{name} must hold numbers (pixel coordinates), got dtype {a.dtype}")
    return a.astype(np.float64)


def sample_colors(frame, rows, cols):
    """The frame's colour at sub-pixel positions, bilinear, never outside the image.

    Parameters
    ----------
    frame : (h, w, 3) or (h, w, 4) uint8
        RGB (sRGB, the order :class:`hardware.protocols.Camera` delivers; a 4th channel is
        ignored). A grey ``(h, w)`` frame is accepted and gives no colour (all invalid).
    rows, cols : (k,) float64 or int
        Image row (y, down) and column (x, right) of each sample, pixel centres at integers.
        For a :class:`triangulation.CameraPoints` of the default ``axis="rows"`` profile these
        are ``points.row`` and ``points.col``.

    Returns
    -------
    colors : (k, 3) uint8
        Bilinear interpolation of the four neighbouring pixels in sRGB values, rounded; 0
        where not ``valid``.
    valid : (k,) bool
        False where the position is not finite or lies outside ``[0, h-1] x [0, w-1]``, and
        everywhere for a grey frame.

    Raises
    ------
    TypeError
        ``frame`` not uint8, positions that are not numbers.
    ValueError
        ``frame`` not (h, w), (h, w, 3) or (h, w, 4); ``rows`` and ``cols`` not 1-D or of
        different lengths.

    Examples
    --------
    >>> img = np.zeros((2, 2, 3), np.uint8); img[:, 1] = 200
    >>> sample_colors(img, [0.0, 0.5], [0.5, 2.0])
    (array([[100, 100, 100],
           [  0,   0,   0]], dtype=uint8), array([ True, False]))
    """
    img = np.asarray(frame)
    if img.dtype != np.uint8:
        raise TypeError(f"frame must be uint8, got dtype {img.dtype}")
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
        raise ValueError(f"frame must be (h, w), (h, w, 3) or (h, w, 4), got shape {img.shape}")
    r, c = _positions("rows", rows), _positions("cols", cols)
    if r.shape != c.shape:
        raise ValueError(f"rows and cols must have the same length, got {r.shape[0]} and {c.shape[0]}")
    k = r.shape[0]
    colors = np.zeros((k, 3), dtype=np.uint8)
    if img.ndim == 2 or k == 0 or img.shape[0] == 0 or img.shape[1] == 0:
        return colors, np.zeros(k, dtype=bool)
    valid = np.zeros(k, dtype=bool)
    # the frame as given (a camera's strided or BGR-flipped view too): the kernel reads a few
    # pixels per point, and a contiguous copy of the whole frame would cost more than the sampling
    _bilinear(img, np.ascontiguousarray(r), np.ascontiguousarray(c), colors, valid)
    return colors, valid
