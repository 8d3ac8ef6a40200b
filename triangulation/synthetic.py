"""Synthetic images with known ground truth: stripe profiles, chessboards, laser on a board or a sphere.

Used by the tests, the accuracy benchmark and the calibration examples; the virtual rig in
``hardware`` may reuse the ray helpers. Everything is NumPy, deterministic given ``rng``/``seed``.

Renderers return float64 images in "radiance" units (0 = black); quantise with
:func:`to_dtype`. Pixel values are averages over a ``supersample × supersample`` grid of rays per
pixel (box filter over the pixel's area), centred on the integer pixel coordinates.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import erf

from ._validate import as_int, as_scalar, as_vector, rows_at
from .camera import CameraModel
from .geometry import LaserPlane

__all__ = ["stripe_image", "stripe_crlb", "to_dtype", "pixel_rays_grid", "chessboard_points",
           "render_chessboard", "render_stripe_on_board", "render_stripe_on_sphere",
           "ray_sphere", "ray_plane"]


# ---------------------------------------------------------------------------- 1-D stripe profiles
def _profile(x, centre, sigma, pixel_integrated):
    if pixel_integrated:
        s2 = sigma * math.sqrt(2.0)
        return 0.5 * (erf((x + 0.5 - centre) / s2) - erf((x - 0.5 - centre) / s2)) \
            * (sigma * math.sqrt(2 * math.pi))  # peak ≈ 1 for wide stripes, like the sampled one
    return np.exp(-0.5 * ((x - centre) / sigma) ** 2)


def stripe_image(height, width, centres, *, sigma=1.6, amplitude=1.0, ambient=0.0, noise=0.0,
                 rng=None, pixel_integrated=False, blur=0.0, extra=None):
    """An image with one Gaussian stripe per row at known sub-pixel columns.

    Parameters
    ----------
    height, width : int
    centres : (height,) float64
        Stripe centre column on each row; NaN for rows without stripe.
    sigma : float or (height,) float64
        Stripe σ in pixels.
    amplitude : float or (height,) float64
        Peak height (of the sampled Gaussian).
    ambient : float or (height, width) float64
        Added light (a constant or an image).
    noise : float
        σ of additive white Gaussian noise (needs ``rng``).
    rng : numpy.random.Generator, optional
    pixel_integrated : bool
        Integrate the Gaussian over each pixel's width instead of sampling it at the centre.
    blur : float
        Extra Gaussian blur σ in pixels (optics); the profile stays Gaussian with
        ``σ_total = hypot(sigma, blur)``.
    extra : (height, width) float64, optional
        Added before the noise (e.g. a reflection blob).

    Returns
    -------
    (height, width) float64
    """
    height = as_int(height, "height", minimum=1)
    width = as_int(width, "width", minimum=3)
    c = np.asarray(centres, dtype=np.float64).reshape(-1)
    if c.shape != (height,):
        raise ValueError(f"centres must have shape ({height},), got {c.shape}")
    sig = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (height,))
    amp = np.broadcast_to(np.asarray(amplitude, dtype=np.float64), (height,))
    sig = np.hypot(sig, blur)
    x = np.arange(width, dtype=np.float64)[None, :]
    img = np.zeros((height, width))
    ok = np.isfinite(c)
    prof = _profile(x, c[ok, None], sig[ok, None], pixel_integrated)
    img[ok] = amp[ok, None] * prof
    img = img + ambient
    if extra is not None:
        img = img + extra
    if noise:
        if rng is None:
            raise ValueError("rng is required when noise > 0")
        img = img + rng.normal(0.0, noise, img.shape)
    return img


def stripe_crlb(sigma, amplitude, noise, *, centre=0.5, width=64, pixel_integrated=False,
                with_offset=True):
    """Cramér–Rao lower bound on the std of the stripe-centre estimate (pixels).

    Fisher information of the sampled (or pixel-integrated) Gaussian profile with unknown
    amplitude, centre, σ (and offset when ``with_offset``), white Gaussian noise of std ``noise``
    on each pixel. The bound is evaluated at the given sub-pixel phase ``centre``; for σ ≥ 1 px it
    hardly depends on it (≈ ``(noise / amplitude) · sqrt(2σ / √π)``).

    Returns
    -------
    float
    """
    sigma = as_scalar(sigma, "sigma", positive=True)
    amplitude = as_scalar(amplitude, "amplitude", positive=True)
    noise = as_scalar(noise, "noise", positive=True)
    x = np.arange(width, dtype=np.float64) - width // 2
    mu = float(centre)
    h = 1e-6

    def model(a, m, s, b):
        return a * _profile(x, m, s, pixel_integrated) + b

    p0 = np.array([amplitude, mu, sigma, 0.0])
    cols = []
    n_par = 4 if with_offset else 3
    for k in range(n_par):
        dp = np.zeros(4)
        dp[k] = h * max(1.0, abs(p0[k]))
        cols.append((model(*(p0 + dp)) - model(*(p0 - dp))) / (2 * dp[k]))
    J = np.column_stack(cols)
    fisher = J.T @ J / noise ** 2
    return float(math.sqrt(np.linalg.inv(fisher)[1, 1]))


def to_dtype(img, dtype, *, scale=1.0):
    """Quantise a float image: ``round(img * scale)`` clipped to the dtype's range (saturation)."""
    dt = np.dtype(dtype)
    v = np.asarray(img, dtype=np.float64) * scale
    if dt.kind == "u":
        info = np.iinfo(dt)
        return np.clip(np.rint(v), 0, info.max).astype(dt)
    return v.astype(dt)


# ---------------------------------------------------------------------------- ray tracing helpers
def pixel_rays_grid(camera, supersample=1, *, rows=None):
    """World ray directions of a ``supersample²`` grid of sub-pixel samples for every pixel.

    Parameters
    ----------
    camera : CameraModel
    supersample : int
    rows : (r0, r1), optional
        Only these image rows.

    Returns
    -------
    origin : (3,) float64, the camera centre.
    dirs : (h, w, s*s, 3) float64 unit directions.
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
    s = as_int(supersample, "supersample", minimum=1)
    r0, r1 = (0, camera.height) if rows is None else rows
    off = (np.arange(s) + 0.5) / s - 0.5
    v = np.arange(r0, r1, dtype=np.float64)[:, None, None, None] + off[None, None, :, None]
    u = np.arange(camera.width, dtype=np.float64)[None, :, None, None] + off[None, None, None, :]
    uu, vv = np.broadcast_arrays(u, v)
    px = np.column_stack([uu.ravel(), vv.ravel()])
    d = camera.pixel_rays(px)
    return camera.center, d.reshape(r1 - r0, camera.width, s * s, 3)


def ray_plane(origin, dirs, normal, offset):
    """Ray parameter ``t`` of the hit with plane ``n·X = offset`` (inf where missed or behind)."""
    n = np.asarray(normal, dtype=np.float64)
    den = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (offset - n @ origin) / den
    return np.where((t > 0) & np.isfinite(t), t, np.inf)


def ray_sphere(origin, dirs, center, radius):
    """Ray parameter ``t`` of the first hit with a sphere (inf where missed)."""
    oc = origin - np.asarray(center, dtype=np.float64)
    b = dirs @ oc
    c = oc @ oc - radius * radius
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(disc)
    t = -b - sq
    t = np.where(t > 0, t, -b + sq)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


# ---------------------------------------------------------------------------- chessboard
def chessboard_points(pattern_size, square):
    """(n, 3) float64 inner-corner coordinates in the board frame, OpenCV order.

    ``pattern_size = (cols, rows)`` of inner corners; corner ``(i, j)`` is at
    ``(i * square, j * square, 0)``, listed row by row (``j`` outer, ``i`` inner).
    """
    cols, rows = (as_int(v, "pattern_size", minimum=2) for v in pattern_size)
    square = as_scalar(square, "square", positive=True)
    jj, ii = np.mgrid[0:rows, 0:cols]
    return np.column_stack([ii.ravel() * square, jj.ravel() * square,
                            np.zeros(rows * cols)]).astype(np.float64)


def _board_hits(camera, rotation, translation, supersample):
    """Board-frame (x, y) of each sub-pixel ray's hit with the board plane z_board = 0."""
    r = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    origin, d = pixel_rays_grid(camera, supersample)
    normal = r[:, 2]
    tt = ray_plane(origin, d, normal, float(normal @ t))
    hit = origin + tt[..., None] * d
    local = rows_at(hit - t, r)  # Rᵀ (X - t)
    return local, np.isfinite(tt), tt, d


def _tri(x):
    """Antiderivative of the square wave sign(sin(πx)): a triangle wave with slope ±1."""
    return np.abs(np.mod(x + 1.0, 2.0) - 1.0)


def _box_square_wave(x, h):
    """Box filter of width 2h of sign(sin(πx)), exact."""
    return (_tri(x + h) - _tri(x - h)) / (2.0 * h)


def _box_interval(x, h, lo, hi):
    """Box filter of width 2h of the indicator of [lo, hi), exact."""
    return np.clip((x - lo + h) / (2 * h), 0, 1) - np.clip((x - hi + h) / (2 * h), 0, 1)


def render_chessboard(camera, rotation, translation, pattern_size=(9, 6), square=10.0, *,
                      supersample=1, white=0.9, black=0.1, background=0.45, margin=None):
    """Render a chessboard plane through ``camera``, anti-aliased analytically.

    The board frame has the inner corners of :func:`chessboard_points`; ``X_world =
    rotation @ X_board + translation``. Squares run one square beyond the inner corners on every
    side (plus ``margin`` of white border, default one square).

    Each pixel is the box filter of the pattern over the pixel's footprint on the board, computed
    in closed form from the footprint's extent along the board axes (the local Jacobian of the
    pixel-to-board map). Point sampling or a few supersamples quantise edge positions and bias
    chessboard corner detectors by several hundredths of a pixel; this filter keeps every corner's
    neighbourhood point-symmetric, so corners stay where :meth:`CameraModel.project` puts them.
    ``supersample`` > 1 averages several such filtered samples per pixel.

    Returns
    -------
    (height, width) float64 image in [0, 1].
    """
    cols, rows = pattern_size
    margin = square if margin is None else margin
    ss = as_int(supersample, "supersample", minimum=1)
    local, hit, _, _ = _board_hits(camera, rotation, translation, ss)
    x = local[..., 0] / square                      # (h, w, s*s)
    y = local[..., 1] / square
    # footprint of one (sub-)pixel on the board, from neighbouring pixel centres
    xc = x.mean(axis=2)
    yc = y.mean(axis=2)
    gx_v, gx_u = np.gradient(xc)
    gy_v, gy_u = np.gradient(yc)
    hx = (0.5 / ss) * (np.abs(gx_u) + np.abs(gx_v))[..., None] + 1e-9
    hy = (0.5 / ss) * (np.abs(gy_u) + np.abs(gy_v))[..., None] + 1e-9
    checker = _box_square_wave(x, hx) * _box_square_wave(y, hy)   # +1 on "black" squares
    in_sq = _box_interval(x, hx, -1.0, cols) * _box_interval(y, hy, -1.0, rows)
    m = margin / square
    on_board = _box_interval(x, hx, -1.0 - m, cols + m) * _box_interval(y, hy, -1.0 - m, rows + m)
    on_board = np.where(hit, on_board, 0.0)
    mid, half = 0.5 * (white + black), 0.5 * (white - black)
    board_val = in_sq * (mid - half * checker) + (1.0 - in_sq) * white
    val = on_board * np.where(hit, board_val, 0.0) + (1.0 - on_board) * background
    return val.mean(axis=2)


def render_stripe_on_board(camera, rotation, translation, laser, *, thickness, pattern_size=(9, 6),
                           square=10.0, amplitude=1.0, supersample=3, margin=None):
    """The laser-on minus laser-off image of a laser plane crossing a (uniformly white) board.

    Intensity ``amplitude · exp(-d² / 2 thickness²)`` where ``d`` is the hit point's distance
    from the laser plane, zero off the board. Returns (height, width) float64.
    """
    if not isinstance(laser, LaserPlane):
        raise TypeError(f"laser must be a LaserPlane, got {type(laser).__name__}")
    cols, rows = pattern_size
    margin = square if margin is None else margin
    local, hit, tt, d = _board_hits(camera, rotation, translation, supersample)
    x = local[..., 0]
    y = local[..., 1]
    on_board = hit & (x >= -square - margin) & (x < cols * square + margin) \
        & (y >= -square - margin) & (y < rows * square + margin)
    world = camera.center + np.where(np.isfinite(tt), tt, 0.0)[..., None] * d
    dist = world @ laser.normal - laser.offset
    val = np.where(on_board, amplitude * np.exp(-0.5 * (dist / thickness) ** 2), 0.0)
    return val.mean(axis=2)


def render_stripe_on_sphere(camera, center, radius, laser, *, thickness, laser_origin,
                            amplitude=1.0, supersample=2, albedo=1.0, lambertian=False):
    """The laser-on minus laser-off image of a sphere cut by the laser plane.

    A surface point is lit when the laser source at ``laser_origin`` sees it (the sphere's
    laser-facing hemisphere); intensity ``amplitude · exp(-d² / 2 thickness²)`` with ``d`` the
    distance from the laser plane, times ``cos`` of the incidence angle when ``lambertian``.

    Returns
    -------
    (height, width) float64
    """
    if not isinstance(laser, LaserPlane):
        raise TypeError(f"laser must be a LaserPlane, got {type(laser).__name__}")
    center = as_vector(center, "center", 3)
    radius = as_scalar(radius, "radius", positive=True)
    lo = as_vector(laser_origin, "laser_origin", 3)
    origin, d = pixel_rays_grid(camera, supersample)
    t = ray_sphere(origin, d, center, radius)
    hit = np.isfinite(t)
    x = origin + np.where(hit, t, 0.0)[..., None] * d
    nrm = (x - center) / radius
    to_laser = lo - x
    to_laser /= np.linalg.norm(to_laser, axis=-1, keepdims=True)
    cos_i = np.einsum("...k,...k->...", nrm, to_laser)
    lit = hit & (cos_i > 0)
    dist = x @ laser.normal - laser.offset
    val = amplitude * albedo * np.exp(-0.5 * (dist / thickness) ** 2)
    if lambertian:
        val = val * np.clip(cos_i, 0, None)
    return np.where(lit, val, 0.0).mean(axis=2)
