"""Per-point confidence: the predicted standard deviation of a triangulated point, in mm.

A stripe point's error comes from the error of its sub-pixel centre. For a Gaussian stripe of
width σ_w (pixels) and peak height A over white noise of std σ_n, the Cramér–Rao bound on the
centre is (Fisher information of the sampled profile; the centre decouples from amplitude,
width and offset by symmetry)

    σ_c = (σ_n / A) · sqrt(2 σ_w / √π)  pixels,

which the profiler's default ``"fit"`` estimator reaches (docs/triangulation.md); the other
estimators lie 1.3–2× above it. :class:`LaserLine` carries ``quality = A / σ_n`` and ``width =
σ_w`` per sample, so the bound needs nothing else. A floor ``pixel_floor`` (added in
quadrature) stands for what the bound cannot see: calibration residuals, speckle, a noise-free
image whose estimated noise is 0.

A shift of the centre by one pixel along the scan line moves the ray ``X(s) = C + s d(u)`` and
with it the intersection with the laser plane ``n·X = c``:

    dX/du = s · (dd/du − (n·dd/du) / (n·d) · d),   s = (c − n·C) / (n·d),

a displacement inside the laser plane, mostly along the camera ray, that grows without bound
as the ray grazes the plane (``n·d → 0``). ``dd/du`` comes from the lens model's Jacobian at the
undistorted coordinates, so distortion is accounted for. The point's sigma is
``|dX/du| · sqrt(σ_c² + pixel_floor²)``: the standard deviation of its position (in the units of
the calibration, mm for this project's rigs) along that direction.

The bound sees the noise across the stripe, not where along the stripe the light came from.
At the stripe's end (an occlusion or silhouette edge, a rim, a crease, the junction with the
platform) a scan line is lit only partly: the optics' blur brings it light from the surface a
row or two away, and its centre then belongs to a point of another scan line, displaced along
the stripe (across scan lines), which ``dX/du`` does not see. The evidence is the sample's peak
against the peaks of its neighbours on the stripe (:func:`edge_sigma`): a peak that falls to a
fraction ``f`` of theirs gives a standard deviation of ``DIMMING_ROWS · (1 − f)`` scan lines
along the stripe (noise allowed for), carried through ``|dX/dv|``, the movement of the
intersection per scan line, and added in quadrature:

    sigma = sqrt((|dX/du| · sqrt(σ_c² + floor²))² + (|dX/dv| · σ_edge)²).

The constants and the floor were fitted on the virtual rig (docs/confidence.md, "Sigma on the
virtual rig"); the grazing angle of the ray to the laser plane is in ``dX/du`` and ``dX/dv``.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._camera_kernels import _distort_jacobian
from ._config import NUMBA_FLAGS, PARALLEL_TOL
from ._types import LaserLine
from ._validate import as_scalar
from .camera import CameraModel
from .geometry import LaserPlane

__all__ = ["stripe_sigma", "edge_sigma", "depth_per_pixel", "point_sigma", "DEFAULT_PIXEL_FLOOR"]

#: Default floor of the stripe centre's standard deviation, in pixels, added in quadrature to
#: the Cramér–Rao bound: what the bound cannot see (the virtual rig's rendering leaves a
#: residual of about 0.02 px on clean stripes, docs/confidence.md), and a finite, positive sigma
#: for a noise-free image (estimated noise 0, ``quality`` infinite). Give 0 for the bound alone,
#: or a calibration's reprojection residual for a real rig.
DEFAULT_PIXEL_FLOOR = 0.02

#: Standard deviation along the stripe, in scan lines, of a sample that has none of its
#: neighbours' brightness (peak 0 against theirs); it falls linearly to 0 at their brightness.
#: Fitted on the virtual rig (1.5 px blur): samples at the stripe's end err by ~1.8 scan lines.
DIMMING_ROWS = 2.0
#: Scan lines either side whose samples' peaks, by their median, are a sample's reference.
DIMMING_REACH = 3
#: A peak below the reference by less than this many noise σ (``DIMMING_NOISE / quality`` as a
#: fraction) is noise, not dimming: the deficit is reduced by it in quadrature.
DIMMING_NOISE = 3.0

#: Stripe widths below this (pixels) are taken as this: below about one pixel the sampled
#: profile's bound depends on the sub-pixel phase and the closed form underestimates it.
_MIN_WIDTH = 1.0
_SQRT_PI = math.sqrt(math.pi)


_LINE_ARRAYS = ("rows", "cols", "width", "peak", "quality")


def _checked_line(line):
    """``line`` if it is a LaserLine whose five arrays are 1-D of one length (the kernels index
    them together)."""
    if not isinstance(line, LaserLine):
        raise TypeError(f"line must be a LaserLine, got {type(line).__name__}")
    rows = np.asarray(line.rows)
    if rows.ndim != 1:
        raise ValueError(f"line.rows must be 1-D, got shape {rows.shape}")
    if rows.dtype.kind not in "iu":
        raise TypeError(f"line.rows must hold integers (image rows), got dtype {rows.dtype}")
    k = rows.shape[0]
    for name in ("cols", "width", "peak", "quality"):
        values = np.asarray(getattr(line, name))
        if values.shape != (k,):
            raise ValueError(f"line.{name} must have shape ({k},) like line.rows, got "
                             f"{values.shape}")
        if values.dtype.kind not in "iuf":
            raise TypeError(f"line.{name} must hold real numbers, got dtype {values.dtype}")
    if all(isinstance(getattr(line, name), np.ndarray) for name in _LINE_ARRAYS):
        return line
    return line._replace(**{name: np.asarray(getattr(line, name)) for name in _LINE_ARRAYS})


@nb.njit(**NUMBA_FLAGS)
def _centre_sigma(width, quality, floor):
    """sqrt(σ_c² + floor²) of one stripe centre, σ_c = sqrt(2 max(width, 1) / √π) / quality
    (infinite when quality is not positive)."""
    if not quality > 0.0:
        return np.inf
    w = width if width > _MIN_WIDTH else _MIN_WIDTH   # NaN width -> the minimum too
    crlb = math.sqrt(2.0 * w / _SQRT_PI) / quality
    return math.hypot(crlb, floor)


@nb.njit(**NUMBA_FLAGS)
def _stripe_sigma_kernel(width, quality, floor, out):
    for i in range(width.shape[0]):
        out[i] = _centre_sigma(width[i], quality[i], floor)


def _checked_floor(pixel_floor):
    floor = as_scalar(pixel_floor, "pixel_floor")
    if floor < 0:
        raise ValueError(f"pixel_floor must be >= 0, got {floor}")
    return floor


def stripe_sigma(line, *, pixel_floor=DEFAULT_PIXEL_FLOOR):
    """Standard deviation of every stripe centre of ``line``, in pixels.

    Parameters
    ----------
    line : LaserLine
        From :func:`find_laser_line`.
    pixel_floor : float
        Added in quadrature (>= 0, pixels); see :data:`DEFAULT_PIXEL_FLOOR`.

    Returns
    -------
    (k,) float64
        ``sqrt(σ_c² + pixel_floor²)`` with ``σ_c = sqrt(2 max(width, 1) / √π) / quality``;
        infinite where ``quality`` is not positive (no evidence).

    Raises
    ------
    TypeError
        ``line`` not a LaserLine.
    ValueError
        ``pixel_floor`` negative or not finite; a ``line`` whose arrays differ in length.

    Examples
    --------
    >>> from triangulation import LaserLine
    >>> line = LaserLine(np.array([0]), np.array([10.0]), np.array([1.6]), np.array([50.0]),
    ...                  np.array([100.0]))
    >>> round(float(stripe_sigma(line, pixel_floor=0.0)[0]), 5)
    0.01344
    """
    line = _checked_line(line)
    floor = _checked_floor(pixel_floor)
    out = np.empty(len(line), dtype=np.float64)
    _stripe_sigma_kernel(np.ascontiguousarray(line.width, dtype=np.float64),
                         np.ascontiguousarray(line.quality, dtype=np.float64), floor, out)
    return out


@nb.njit(**NUMBA_FLAGS)
def _median_in_place(buf, m):
    """Median of buf[:m] (m >= 1), sorting it in place: insertion sort, no allocation (m is at
    most 2 DIMMING_REACH for a stripe's distinct rows, where np.median's copy dominated)."""
    for i in range(1, m):
        v = buf[i]
        j = i - 1
        while j >= 0 and buf[j] > v:
            buf[j + 1] = buf[j]
            j -= 1
        buf[j + 1] = v
    h = m // 2
    return buf[h] if m % 2 == 1 else 0.5 * (buf[h - 1] + buf[h])


@nb.njit(**NUMBA_FLAGS)
def _edge_kernel(rows, peak, quality, out):
    """σ_edge of every sample, in scan lines; ``rows`` (k,) sorted ascending (ties allowed),
    ``peak`` and ``quality`` in the same order."""
    k = rows.shape[0]
    near = np.empty(k)   # the neighbours' peaks (at most 2 DIMMING_REACH for distinct rows)
    for i in range(k):
        m = 0
        j = i - 1
        while j >= 0 and rows[i] - rows[j] <= DIMMING_REACH:
            near[m] = peak[j]
            m += 1
            j -= 1
        j = i + 1
        while j < k and rows[j] - rows[i] <= DIMMING_REACH:
            near[m] = peak[j]
            m += 1
            j += 1
        deficit = 1.0   # no neighbour on the stripe, or none with a positive peak: no support
        if m > 0:
            ref = _median_in_place(near, m)
            if ref > 0.0:
                f = peak[i] / ref
                deficit = min(max(1.0 - f, 0.0), 1.0) if math.isfinite(f) else 1.0
        allow = DIMMING_NOISE / quality[i] if quality[i] > 0.0 else 0.0
        if not quality[i] > 0.0:
            deficit = 1.0    # no evidence at all
        out[i] = DIMMING_ROWS * math.sqrt(max(deficit * deficit - allow * allow, 0.0))


def edge_sigma(line):
    """Standard deviation of every stripe sample's position along the stripe, in scan lines.

    A sample whose peak falls to a fraction ``f`` of the median peak of the samples within
    :data:`DIMMING_REACH` scan lines either side is lit partly, by its neighbours' light: the
    stripe ends there (an occlusion or silhouette edge, a rim, the platform junction). Its
    position along the stripe is then uncertain by ``DIMMING_ROWS · (1 − f)`` scan lines, the
    noise's share (``DIMMING_NOISE / quality``) taken off in quadrature; a sample with no
    neighbour gets the full :data:`DIMMING_ROWS`.

    Parameters
    ----------
    line : LaserLine

    Returns
    -------
    (k,) float64
        >= 0; 0 for a sample as bright as its neighbours (within the noise).

    Raises
    ------
    TypeError
        ``line`` not a LaserLine.
    ValueError
        A ``line`` whose arrays differ in length.

    Examples
    --------
    >>> from triangulation import LaserLine
    >>> peak = np.array([1.0, 1.0, 1.0, 1.0, 0.5])       # the stripe dims at its last row
    >>> line = LaserLine(np.arange(5), np.full(5, 10.0), np.ones(5), peak, np.full(5, 1e6))
    >>> edge_sigma(line).round(3).tolist()
    [0.0, 0.0, 0.0, 0.0, 1.0]
    """
    line = _checked_line(line)
    return _edge_sigma(line)


def _edge_sigma(line):
    """:func:`edge_sigma` on a checked line (any order of rows)."""
    out = np.empty(len(line), dtype=np.float64)
    if len(line) == 0:
        return out
    rows = np.ascontiguousarray(line.rows, dtype=np.int64)
    order = None if np.all(rows[1:] >= rows[:-1]) else np.argsort(rows, kind="stable")
    peak = np.ascontiguousarray(line.peak, dtype=np.float64)
    quality = np.ascontiguousarray(line.quality, dtype=np.float64)
    if order is None:
        _edge_kernel(rows, peak, quality, out)
        return out
    _edge_kernel(rows[order], peak[order], quality[order], out)
    unsorted = np.empty_like(out)
    unsorted[order] = out
    return unsorted


@nb.njit(**NUMBA_FLAGS)
def _plane_rate(rot, normal, d0, d1, d2, nd, s, dx, dy):
    """|dX| of the ray-plane intersection for a change (dx, dy) of the undistorted normalised
    coordinates: s · |e − (n·e / n·d) d| with the world direction change e = Rᵀ (dx, dy, 0)."""
    e0 = rot[0, 0] * dx + rot[1, 0] * dy
    e1 = rot[0, 1] * dx + rot[1, 1] * dy
    e2 = rot[0, 2] * dx + rot[1, 2] * dy
    r = (normal[0] * e0 + normal[1] * e1 + normal[2] * e2) / nd
    g0 = e0 - r * d0
    g1 = e1 - r * d1
    g2 = e2 - r * d2
    return s * math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)


@nb.njit(**NUMBA_FLAGS)
def _sigma_kernel(dirs, width, quality, edge, floor, with_stripe, fx, fy, dist, rot, center,
                  normal, offset, axis, out):
    """|dX/du| of the ray-plane intersection for every world ray direction ``dirs`` (n, 3)
    (``u`` along the scan line); with ``with_stripe`` the point's sigma instead: that times the
    centre's sigma, with |dX/dv| (``v`` across scan lines) times ``edge`` (scan lines) added in
    quadrature. NaN where the ray meets the plane behind the camera, runs parallel to it, or
    ``dirs`` is NaN (undistortion failed)."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    nc = normal[0] * center[0] + normal[1] * center[1] + normal[2] * center[2]
    for i in range(dirs.shape[0]):
        # undistorted normalised coordinates (x, y) = camera-frame direction R d over its z
        c0 = rot[0, 0] * dirs[i, 0] + rot[0, 1] * dirs[i, 1] + rot[0, 2] * dirs[i, 2]
        c1 = rot[1, 0] * dirs[i, 0] + rot[1, 1] * dirs[i, 1] + rot[1, 2] * dirs[i, 2]
        c2 = rot[2, 0] * dirs[i, 0] + rot[2, 1] * dirs[i, 1] + rot[2, 2] * dirs[i, 2]
        if not c2 > 0.0:
            out[i] = np.nan
            continue
        x = c0 / c2
        y = c1 / c2
        jxx, jxy, jyx, jyy = _distort_jacobian(x, y, k1, k2, p1, p2, k3)
        det = jxx * jyy - jxy * jyx
        if not (det != 0.0 and math.isfinite(det)):   # at the lens model's fold
            out[i] = np.nan
            continue
        # d(x, y)/du = J⁻¹ e_u / fx and d(x, y)/dv = J⁻¹ e_v / fy
        ux = jyy / det / fx
        uy = -jyx / det / fx
        vx = -jxy / det / fy
        vy = jxx / det / fy
        if axis == 1:      # the scan runs down image columns: along it is v, across it u
            ux, uy, vx, vy = vx, vy, ux, uy
        # world direction d = Rᵀ (x, y, 1)
        d0 = rot[0, 0] * x + rot[1, 0] * y + rot[2, 0]
        d1 = rot[0, 1] * x + rot[1, 1] * y + rot[2, 1]
        d2 = rot[0, 2] * x + rot[1, 2] * y + rot[2, 2]
        nd = normal[0] * d0 + normal[1] * d1 + normal[2] * d2
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if not abs(nd) > PARALLEL_TOL * length:
            out[i] = np.nan
            continue
        s = (offset - nc) / nd
        if not (s > 0.0 and math.isfinite(s)):
            out[i] = np.nan
            continue
        along_scan = _plane_rate(rot, normal, d0, d1, d2, nd, s, ux, uy)
        if not with_stripe:
            out[i] = along_scan
            continue
        out[i] = along_scan * _centre_sigma(width[i], quality[i], floor)
        if edge[i] > 0.0:
            across = _plane_rate(rot, normal, d0, d1, d2, nd, s, vx, vy) * edge[i]
            out[i] = math.hypot(out[i], across)


def _checked_geometry(line, camera, plane):
    line = _checked_line(line)
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
    if not isinstance(plane, LaserPlane):
        raise TypeError(f"plane must be a LaserPlane, got {type(plane).__name__}")
    return line


def _sigma_of_rays(line, camera, plane, dirs, floor, with_stripe=True):
    """The kernel on checked arguments and ``dirs = camera.pixel_rays(line.pixels)`` (which
    :func:`triangulate` has already computed)."""
    out = np.empty(len(line), dtype=np.float64)
    if len(line) == 0:
        return out
    edge = _edge_sigma(line) if with_stripe else np.zeros(len(line))
    _sigma_kernel(np.ascontiguousarray(dirs, dtype=np.float64),
                  np.ascontiguousarray(line.width, dtype=np.float64),
                  np.ascontiguousarray(line.quality, dtype=np.float64), edge, floor,
                  bool(with_stripe),
                  float(camera.fx), float(camera.fy),
                  np.ascontiguousarray(camera.distortion, dtype=np.float64),
                  np.ascontiguousarray(camera.rotation, dtype=np.float64),
                  np.ascontiguousarray(camera.center, dtype=np.float64),
                  np.ascontiguousarray(plane.normal, dtype=np.float64),
                  float(plane.offset), 1 if line.axis == "cols" else 0, out)
    return out


def depth_per_pixel(line, camera, plane):
    """How far each stripe point moves per pixel of error in its sub-pixel centre.

    Parameters
    ----------
    line : LaserLine
        The stripe, in ``camera``'s (distorted) pixel coordinates.
    camera : CameraModel
    plane : LaserPlane
        The laser plane in the world frame.

    Returns
    -------
    (k,) float64
        ``|dX/du|`` in world units per pixel (``u`` the sub-pixel coordinate along the scan
        line: the column for ``axis="rows"``, the row for ``axis="cols"``); NaN where the ray
        misses the plane (parallel, or behind the camera) or undistortion fails, the samples
        :func:`triangulate` drops.

    Raises
    ------
    TypeError
        Arguments of the wrong type.
    ValueError
        A ``line`` whose arrays differ in length.
    """
    line = _checked_geometry(line, camera, plane)
    dirs = camera.pixel_rays(line.pixels) if len(line) else np.empty((0, 3))
    return _sigma_of_rays(line, camera, plane, dirs, 0.0, with_stripe=False)


def point_sigma(line, camera, plane, *, pixel_floor=DEFAULT_PIXEL_FLOOR):
    """Predicted standard deviation of every stripe point's position, in world units (mm).

    ``sqrt((depth_per_pixel · stripe_sigma)² + (|dX/dv| · edge_sigma)²)``: the stripe centre's
    Cramér–Rao bound (plus the floor) carried through the ray-plane intersection, and the
    uncertainty along the stripe of a sample that dims against its neighbours (the stripe's end
    at an edge), carried through the intersection's movement per scan line. See the module
    docstring and docs/confidence.md.

    Parameters
    ----------
    line : LaserLine
    camera : CameraModel
    plane : LaserPlane
    pixel_floor : float
        See :func:`stripe_sigma`.

    Returns
    -------
    (k,) float64
        One value per stripe sample; NaN where :func:`triangulate` drops the sample.

    Raises
    ------
    TypeError
        Arguments of the wrong type.
    ValueError
        ``pixel_floor`` negative or not finite; a ``line`` whose arrays differ in length.

    Examples
    --------
    >>> from triangulation import CameraModel, LaserPlane, LaserLine
    >>> cam = CameraModel.look_at((200, 0, 400), (0, 0, 0), fx=1000, width=640, height=480)
    >>> peak = np.array([50.0, 50.0, 50.0, 50.0, 10.0])    # the last scan line dims: an edge
    >>> line = LaserLine(np.arange(236, 241), np.full(5, 320.0), np.full(5, 1.6), peak,
    ...                  peak / 0.5)
    >>> sig = point_sigma(line, cam, LaserPlane((1, 0, 0), 0.0))
    >>> bool(0.0 < sig[0] < 0.05), bool(sig[4] > 10 * sig[0])
    (True, True)
    """
    line = _checked_geometry(line, camera, plane)
    floor = _checked_floor(pixel_floor)
    dirs = camera.pixel_rays(line.pixels) if len(line) else np.empty((0, 3))
    return _sigma_of_rays(line, camera, plane, dirs, floor)
