"""Fixed return types of the profiler and the triangulator."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["LaserLine", "CameraPoints"]


def _make_fixed(cls, iterable):
    t = tuple(iterable)
    if tuple.__len__(t) != len(cls._fields):
        raise TypeError(f"Expected {len(cls._fields)} arguments, got {tuple.__len__(t)}")
    return tuple.__new__(cls, t)


class LaserLine(NamedTuple):
    """The laser stripe found in one image: one entry per scan line where a stripe was found.

    For the default ``axis="rows"`` (upright camera, stripe running top to bottom) ``rows`` are
    integer image rows and ``cols`` the sub-pixel column of the stripe centre on that row. For
    ``axis="cols"`` the scan runs over columns: ``rows`` then holds the integer image *column*
    and ``cols`` the sub-pixel image *row* (the dtypes stay fixed); :attr:`pixels` always gives
    ``(u, v)`` image coordinates. Rows without a stripe are absent (never NaN); a frame without a
    stripe gives empty arrays.

    Attributes
    ----------
    rows : (k,) int64
    cols : (k,) float64
    width : (k,) float64
        Stripe width as a Gaussian σ in pixels.
    peak : (k,) float64
        Peak height above the local baseline, in the image's units (after background subtraction).
    quality : (k,) float64
        Peak over the estimated noise σ of the scan line (a per-row SNR); larger is better.
    axis : str
        ``"rows"`` or ``"cols"``.
    """

    rows: np.ndarray
    cols: np.ndarray
    width: np.ndarray
    peak: np.ndarray
    quality: np.ndarray
    axis: str = "rows"

    def __len__(self):
        """Number of stripe samples (not the number of fields: ``len(line) == 0`` means no line)."""
        return int(self.rows.shape[0])

    @property
    def pixels(self):
        """(k, 2) float64 ``(u, v)`` = (column, row) image coordinates of the stripe centres."""
        if self.axis == "cols":
            return np.column_stack([self.rows.astype(np.float64), self.cols])
        return np.column_stack([self.cols, self.rows.astype(np.float64)])

    @classmethod
    def empty(cls, axis="rows"):
        z = np.empty(0, dtype=np.float64)
        return cls(np.empty(0, dtype=np.int64), z, z.copy(), z.copy(), z.copy(), axis)

    def select(self, mask):
        """The entries where ``mask`` (k,) bool is true."""
        m = np.asarray(mask, dtype=bool)
        return LaserLine(self.rows[m], self.cols[m], self.width[m], self.peak[m],
                         self.quality[m], self.axis)


class CameraPoints(NamedTuple):
    """Triangulated stripe points with their provenance and, optionally, colour and confidence.

    The first six fields are always arrays; the two colour fields are None for a cloud without
    colour (a grey camera, or a cloud built by a caller that has none) and ``sigma`` is None for
    a cloud without a confidence, so positional construction with the six geometric fields
    keeps working.

    Attributes
    ----------
    points : (n, 3) float64
        Object-frame coordinates (platform rotated back to angle 0).
    view_dirs : (n, 3) float64
        Unit vectors from each point toward the centre of the camera that saw it, object frame.
    camera : (n,) int64
        Camera index.
    frame : (n,) int64
        Frame (platform step) index.
    row : (n,) int64
        Image row of the stripe sample (the scan index of :class:`LaserLine`).
    col : (n,) float64
        Sub-pixel image column.
    colors : (n, 3) uint8 or None
        sRGB colour, RGB order, sampled in the laser-off frame at the stripe's sub-pixel
        position (:func:`triangulation.sample_colors`); None when the cloud has no colour.
    color_valid : (n,) bool or None
        False where no colour could be sampled (outside the image, a grey frame): such a point
        has no colour rather than a wrong one, and ``colors`` holds 0 there. None exactly when
        ``colors`` is None.
    sigma : (n,) float64 or None
        Predicted standard deviation of each point's position in mm, from the stripe centre's
        Cramér–Rao bound propagated through the ray-plane intersection and the stripe's
        dimming at an edge (:func:`triangulation.point_sigma`, docs/confidence.md); NaN where
        unknown (a part without sigma concatenated with parts that have it). None when the
        cloud has none.
    """

    points: np.ndarray
    view_dirs: np.ndarray
    camera: np.ndarray
    frame: np.ndarray
    row: np.ndarray
    col: np.ndarray
    colors: np.ndarray | None = None
    color_valid: np.ndarray | None = None
    sigma: np.ndarray | None = None

    def __len__(self):
        """Number of points (not the number of fields)."""
        return int(self.points.shape[0])

    @property
    def has_colors(self) -> bool:
        """Whether the cloud carries colour arrays (some entries may still be invalid)."""
        return self.colors is not None

    @classmethod
    def empty(cls):
        return cls(np.empty((0, 3)), np.empty((0, 3)), np.empty(0, np.int64),
                   np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0))

    def with_colors(self, colors, color_valid=None) -> "CameraPoints":
        """This cloud with ``colors`` ((n, 3) uint8) and ``color_valid`` ((n,) bool, default all
        true); None for both removes the colour.

        Raises
        ------
        ValueError
            Shapes that do not match the cloud, or ``color_valid`` without ``colors``.
        TypeError
            ``colors`` not uint8.
        """
        colors, color_valid = _checked_colors(colors, color_valid, len(self))
        return self._replace(colors=colors, color_valid=color_valid)

    @classmethod
    def concatenate(cls, parts):
        """Concatenate a sequence of :class:`CameraPoints` (an empty sequence gives empty arrays).

        Colour travels: when no part has colour the result has None; when some have, parts
        without colour contribute invalid entries (``colors`` 0, ``color_valid`` False).
        ``sigma`` likewise: None when no part has it, NaN for the points of parts without it.
        """
        parts = list(parts)
        for i, p in enumerate(parts):
            if not isinstance(p, CameraPoints):
                raise TypeError(f"parts[{i}] must be CameraPoints, got {type(p).__name__}")
        if not parts:
            return cls.empty()
        geometric = [np.concatenate([getattr(p, f) for p in parts]) for f in cls._fields[:6]]
        sigma = None
        if any(p.sigma is not None for p in parts):
            sigma = np.concatenate([p.sigma if p.sigma is not None else np.full(len(p), np.nan)
                                    for p in parts])
        if all(p.colors is None for p in parts):
            return cls(*geometric, sigma=sigma)
        colors = np.concatenate([p.colors if p.colors is not None else np.zeros((len(p), 3), np.uint8)
                                 for p in parts])
        valid = np.concatenate([p.color_valid if p.colors is not None else np.zeros(len(p), bool)
                                for p in parts])
        return cls(*geometric, colors, valid, sigma)

    def select(self, mask):
        """The points where ``mask`` ((n,) bool, or an index array) selects; colour and sigma
        travel."""
        m = np.asarray(mask)
        colors = None if self.colors is None else self.colors[m]
        valid = None if self.color_valid is None else self.color_valid[m]
        sigma = None if self.sigma is None else self.sigma[m]
        return CameraPoints(*(getattr(self, f)[m] for f in self._fields[:6]), colors, valid, sigma)


def _checked_colors(colors, color_valid, n: int):
    """``(colors, color_valid)`` checked against ``n`` points: (n, 3) uint8 and (n,) bool, or
    None and None (a cloud without colour)."""
    if colors is None:
        if color_valid is not None:
            raise ValueError("color_valid given without colors")
        return None, None
    c = np.asarray(colors)
    if c.dtype != np.uint8:
        raise TypeError(f"colors must be uint8 sRGB, got dtype {c.dtype}")
    if c.shape != (n, 3):
        raise ValueError(f"colors must be ({n}, 3) for {n} points, got shape {c.shape}")
    if color_valid is None:
        v = np.ones(n, dtype=bool)
    else:
        v = np.asarray(color_valid)
        if v.dtype != np.bool_ or v.shape != (n,):
            raise ValueError(f"color_valid must be ({n},) bool, got {v.dtype} {v.shape}")
    return np.ascontiguousarray(c), np.ascontiguousarray(v)


# NamedTuple's _make (used by _replace) checks len() of the new tuple, which __len__ above
# redefines; typing.NamedTuple forbids overriding it in the class body.
LaserLine._make = classmethod(_make_fixed)
CameraPoints._make = classmethod(_make_fixed)
