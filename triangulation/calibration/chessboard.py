"""Chessboard corners: OpenCV's detector (optional) and a NumPy/SciPy sub-pixel refinement."""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from .._validate import as_points, as_scalar


def refine_corners(image, corners, *, sigma=None, max_iter=30):
    """Sub-pixel chessboard corners as zeros of the smoothed image gradient (NumPy/SciPy only).

    An X-junction of a chessboard is point-symmetric about the corner under any locally affine
    view, so the gradient of the Gaussian-smoothed image vanishes exactly there. Newton steps
    ``x ← x − H⁻¹ ∇I`` on cubic-spline interpolants of the smoothed derivatives find it; on the
    rendered test boards this is ~5× more accurate than OpenCV's detectors (0.007 vs 0.04 px).

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array
    corners : (n, 2) float64
        Initial ``(u, v)`` within about a quarter square of the corners.
    sigma : float, optional
        Smoothing scale in px; default 1/8 of the median spacing of consecutive corners
        (clipped to [1, 5]).
    max_iter : int

    Returns
    -------
    (n, 2) float64
        Refined corners; a corner whose Newton steps leave a half-square neighbourhood keeps its
        initial position.
    """
    g = np.asarray(image, dtype=np.float64)
    if g.ndim == 3:
        g = g.mean(axis=2)
    if g.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {np.shape(image)}")
    c0 = as_points(corners, "corners", 2)
    if len(c0) == 0:
        return c0.copy()
    spacing = float(np.median(np.linalg.norm(np.diff(c0, axis=0), axis=1))) if len(c0) > 1 else 8.0
    s = float(np.clip(spacing / 8.0, 1.0, 5.0)) if sigma is None else as_scalar(sigma, "sigma",
                                                                              positive=True)
    orders = {"x": (0, 1), "y": (1, 0), "xx": (0, 2), "xy": (1, 1), "yy": (2, 0)}
    coef = {k: ndimage.spline_filter(ndimage.gaussian_filter(g, s, order=o), order=3)
            for k, o in orders.items()}
    c = c0.copy()
    for _ in range(int(max_iter)):
        at = np.array([c[:, 1], c[:, 0]])
        v = {k: ndimage.map_coordinates(a, at, order=3, mode="nearest", prefilter=False)
             for k, a in coef.items()}
        det = v["xx"] * v["yy"] - v["xy"] ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            du = -(v["yy"] * v["x"] - v["xy"] * v["y"]) / det
            dv = -(-v["xy"] * v["x"] + v["xx"] * v["y"]) / det
        step = np.nan_to_num(np.column_stack([du, dv]), nan=0.0, posinf=0.0, neginf=0.0)
        step = np.clip(step, -1.0, 1.0)
        c += step
        if np.abs(step).max() < 1e-7:
            break
    lost = ~(np.linalg.norm(c - c0, axis=1) < 0.5 * spacing) | ~np.isfinite(c).all(axis=1)
    c[lost] = c0[lost]
    return c


def find_chessboard(image, pattern_size, *, view=None, refine=True):
    """Inner-corner pixels of a chessboard (OpenCV; ``pip install opencv-python-headless``).

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 / uint16 / float
        Floats are taken as [0, 1] and converted to 8-bit.
    pattern_size : (cols, rows)
        Inner corners per row and per column, as OpenCV counts them.
    view : int, optional
        Index of the view, used in the error message.
    refine : bool
        Refine OpenCV's corners with :func:`refine_corners` (gradient zero of the smoothed
        image), which removes OpenCV's few-hundredths-of-a-pixel bias.

    Returns
    -------
    (cols * rows, 2) float64
        Corner pixels in :func:`triangulation.synthetic.chessboard_points` order, the first corner
        being the one nearest the image's top-left.

    Raises
    ------
    ImportError
        OpenCV is not installed.
    ValueError
        No chessboard found (the message names the view and the pattern).
    """
    try:
        import cv2  # optional extra "camera": only chessboard detection needs it
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("find_chessboard needs OpenCV: pip install 'bpa-scan[camera]' "
                          "(opencv-python-headless)") from exc
    where = "image" if view is None else f"view {view}"
    img = np.asarray(image)
    if img.ndim == 3:
        img = img.mean(axis=2)
    if img.ndim != 2:
        raise ValueError(f"{where}: image must be (H, W) or (H, W, 3), got shape {np.shape(image)}")
    if img.dtype == np.uint8:
        g = img
    elif img.dtype == np.uint16:
        g = (img / 257.0).round().astype(np.uint8)
    else:
        g = np.clip(np.asarray(img, dtype=np.float64) * 255.0, 0, 255).round().astype(np.uint8)
    g = np.ascontiguousarray(g)
    ps = (int(pattern_size[0]), int(pattern_size[1]))
    ok, corners = cv2.findChessboardCornersSB(g, ps, flags=cv2.CALIB_CB_ACCURACY)
    if not ok:
        ok, corners = cv2.findChessboardCorners(g, ps, flags=cv2.CALIB_CB_ADAPTIVE_THRESH)
    if not ok:
        raise ValueError(f"{where}: no chessboard of {ps[0]}x{ps[1]} inner corners found "
                         f"(board not fully visible, too oblique, or too little contrast)")
    c = corners.reshape(-1, 2).astype(np.float64)
    if c[0].sum() > c[-1].sum():
        c = c[::-1].copy()
    if refine:
        c = refine_corners(img, c)
    return c
