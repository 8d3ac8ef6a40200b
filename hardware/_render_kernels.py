"""Numba kernels of the virtual rig's renderer (private; see :mod:`hardware.virtual`).

Every kernel takes contiguous arrays and scalars only, allocates nothing it does not return,
and never writes to its inputs except the output buffers it is given.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._config import NUMBA_FLAGS


@nb.njit(**NUMBA_FLAGS)
def _slice_plane(verts, faces, normal, offset, out_a, out_b, out_face):
    """Intersect every triangle with the plane ``normal · X = offset``.

    verts (n, 3) f8, faces (m, 3) i4, out_a/out_b (m, 3) f8, out_face (m,) i4.
    A vertex exactly on the plane counts as on the positive side, so a segment is produced only
    by triangles with vertices strictly on both sides or touching from the negative side (no
    segment is emitted twice). Returns the number of segments written.
    """
    k = 0
    d = np.empty(3)
    for f in range(faces.shape[0]):
        for j in range(3):
            v = faces[f, j]
            d[j] = (verts[v, 0] * normal[0] + verts[v, 1] * normal[1] + verts[v, 2] * normal[2]
                    - offset)
        s0 = d[0] >= 0.0
        s1 = d[1] >= 0.0
        s2 = d[2] >= 0.0
        if s0 == s1 and s1 == s2:
            continue
        found = 0
        for e in range(3):
            p = e
            q = (e + 1) % 3
            if (d[p] >= 0.0) != (d[q] >= 0.0):
                t = d[p] / (d[p] - d[q])
                vp = faces[f, p]
                vq = faces[f, q]
                for c in range(3):
                    x = verts[vp, c] + t * (verts[vq, c] - verts[vp, c])
                    if found == 0:
                        out_a[k, c] = x
                    else:
                        out_b[k, c] = x
                found += 1
        if found == 2:
            out_face[k] = f
            k += 1
    return k



@nb.njit(**NUMBA_FLAGS)
def _bin_range(wraps, lo, hi, tmin, width, nbins):
    """First and last angular bin a segment spans (all of them when it wraps round)."""
    if wraps:
        return 0, nbins - 1
    b0 = min(max(int((lo - tmin) / width), 0), nbins - 1)
    b1 = min(max(int((hi - tmin) / width), 0), nbins - 1)
    return b0, b1

@nb.njit(**NUMBA_FLAGS)
def _laser_lit(a2, b2, samples2, sample_seg, nbins, tol_rel, fan_half, lit):
    """In-plane occlusion test from the laser source (the 2-D origin).

    a2, b2 (k, 2) f8: segment ends in the plane's 2-D frame (origin = source, x = fan centre).
    samples2 (s, 2) f8, sample_seg (s,) i4: sample points on those segments.
    A sample is lit when it lies inside the fan (|angle| <= fan_half) and no other segment crosses
    the open ray from the source to it. Writes lit (s,) bool.
    """
    k = a2.shape[0]
    s = samples2.shape[0]
    if k == 0 or s == 0:
        return
    lo = np.empty(k)
    hi = np.empty(k)
    wrap = np.zeros(k, dtype=np.bool_)
    tmin = np.inf
    tmax = -np.inf
    for j in range(k):
        ta = math.atan2(a2[j, 1], a2[j, 0])
        tb = math.atan2(b2[j, 1], b2[j, 0])
        if ta > tb:
            ta, tb = tb, ta
        if tb - ta > math.pi:  # straddles the direction behind the source
            wrap[j] = True
        lo[j] = ta
        hi[j] = tb
        if not wrap[j]:
            tmin = min(tmin, ta)
            tmax = max(tmax, tb)
    if not tmax > tmin:
        tmin = -math.pi
        tmax = math.pi
    width = (tmax - tmin) / nbins
    counts = np.zeros(nbins + 1, dtype=np.int64)
    for j in range(k):
        b0, b1 = _bin_range(wrap[j], lo[j], hi[j], tmin, width, nbins)
        for b in range(b0, b1 + 1):
            counts[b + 1] += 1
    for b in range(nbins):
        counts[b + 1] += counts[b]
    fill = counts[:-1].copy()
    index = np.empty(counts[nbins], dtype=np.int32)
    for j in range(k):
        b0, b1 = _bin_range(wrap[j], lo[j], hi[j], tmin, width, nbins)
        for b in range(b0, b1 + 1):
            index[fill[b]] = j
            fill[b] += 1
    for i in range(s):
        px = samples2[i, 0]
        py = samples2[i, 1]
        r = math.sqrt(px * px + py * py)
        if r == 0.0:
            lit[i] = False
            continue
        th = math.atan2(py, px)
        if abs(th) > fan_half:
            lit[i] = False
            continue
        ux = px / r
        uy = py / r
        b = min(max(int((th - tmin) / width), 0), nbins - 1)
        own = sample_seg[i]
        limit = r - tol_rel * r
        ok = True
        for q in range(counts[b], counts[b + 1]):
            j = index[q]
            if j == own:
                continue
            ex = b2[j, 0] - a2[j, 0]
            ey = b2[j, 1] - a2[j, 1]
            den = ux * ey - uy * ex
            if den == 0.0:
                continue
            t = (a2[j, 0] * ey - a2[j, 1] * ex) / den
            w = (a2[j, 0] * uy - a2[j, 1] * ux) / den
            if t > tol_rel * r and t < limit and w >= 0.0 and w <= 1.0:
                ok = False
                break
        lit[i] = ok


@nb.njit(**NUMBA_FLAGS)
def _project_pinhole(points, rot, trans, fx, fy, cx, cy, mx, my, uv, depth):
    """Undistorted pinhole projection into the z-buffer's frame (shifted by margins mx, my)."""
    for i in range(points.shape[0]):
        x = rot[0, 0] * points[i, 0] + rot[0, 1] * points[i, 1] + rot[0, 2] * points[i, 2] + trans[0]
        y = rot[1, 0] * points[i, 0] + rot[1, 1] * points[i, 1] + rot[1, 2] * points[i, 2] + trans[1]
        z = rot[2, 0] * points[i, 0] + rot[2, 1] * points[i, 1] + rot[2, 2] * points[i, 2] + trans[2]
        depth[i] = z
        if z > 0.0:
            uv[i, 0] = fx * x / z + cx + mx
            uv[i, 1] = fy * y / z + cy + my
        else:
            uv[i, 0] = np.nan
            uv[i, 1] = np.nan


@nb.njit(**NUMBA_FLAGS)
def _rasterize(uv, depth, faces, near, cull, ibuf, fid):
    """Inverse-depth buffer rasterisation of triangles at pixel centres (perspective-correct).

    uv (n, 2) f8 buffer pixel coordinates, depth (n,) f8, faces (m, 3) i4; ibuf (H, W) f4 holds
    1/depth, filled with 0 by the caller, and fid (H, W) i4 the face drawn, filled with -1.
    ``cull`` drops faces turned away from the camera (correct for closed, outward-oriented
    meshes seen from outside; open meshes must be drawn from both sides).
    """
    H, W = ibuf.shape
    for f in range(faces.shape[0]):
        i0 = faces[f, 0]
        i1 = faces[f, 1]
        i2 = faces[f, 2]
        z0 = depth[i0]
        z1 = depth[i1]
        z2 = depth[i2]
        if not (z0 > near and z1 > near and z2 > near):
            continue
        x0 = uv[i0, 0]
        y0 = uv[i0, 1]
        x1 = uv[i1, 0]
        y1 = uv[i1, 1]
        x2 = uv[i2, 0]
        y2 = uv[i2, 1]
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if area == 0.0 or not math.isfinite(area):
            continue
        if cull and area > 0.0:  # outward normal away from the camera (checked on a sphere)
            continue
        xa = max(int(math.ceil(min(x0, min(x1, x2)))), 0)
        xb = min(int(math.floor(max(x0, max(x1, x2)))), W - 1)
        ya = max(int(math.ceil(min(y0, min(y1, y2)))), 0)
        yb = min(int(math.floor(max(y0, max(y1, y2)))), H - 1)
        if xa > xb or ya > yb:
            continue
        inv = 1.0 / area
        # Barycentric weights are affine in (px, py): w = a + b px + c py.
        a0 = (-(x2 - x1) * y1 + (y2 - y1) * x1) * inv
        b0 = -(y2 - y1) * inv
        c0 = (x2 - x1) * inv
        a1 = (-(x0 - x2) * y2 + (y0 - y2) * x2) * inv
        b1 = -(y0 - y2) * inv
        c1 = (x0 - x2) * inv
        iz0 = 1.0 / z0
        iz1 = 1.0 / z1
        iz2 = 1.0 / z2
        for py in range(ya, yb + 1):
            r0 = a0 + c0 * py
            r1 = a1 + c1 * py
            for px in range(xa, xb + 1):
                w0 = r0 + b0 * px
                w1 = r1 + b1 * px
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                iz = w0 * iz0 + w1 * iz1 + w2 * iz2
                if iz > ibuf[py, px]:
                    ibuf[py, px] = iz
                    fid[py, px] = f


@nb.njit(**NUMBA_FLAGS)
def _visible_from_camera(uv, depth, sample_face, face_cos, fx, ibuf, fid, tol_mm, tan_max, tol_px,
                         visible):
    """Camera visibility of lit samples against the z-buffer.

    uv (s, 2), depth (s,) from :func:`_project_pinhole`; sample_face (s,) i4; face_cos (m,) f8 =
    |cos| between each face normal and the viewing direction. A sample is visible when the face
    drawn at its nearest pixel is its own, or when it is no deeper than the buffer there by more
    than the slope-aware tolerance. ibuf (H, W) f4 is the inverse-depth buffer of
    :func:`_rasterize`. Writes visible (s,) bool.
    """
    H, W = ibuf.shape
    for i in range(uv.shape[0]):
        z = depth[i]
        u = uv[i, 0]
        v = uv[i, 1]
        if not (z > 0.0) or not math.isfinite(u) or not math.isfinite(v):
            visible[i] = False
            continue
        iu = int(math.floor(u + 0.5))
        iv = int(math.floor(v + 0.5))
        if iu < 0 or iv < 0 or iu >= W or iv >= H:
            visible[i] = False
            continue
        f = sample_face[i]
        if fid[iv, iu] == f:
            visible[i] = True
            continue
        c = face_cos[f]
        tan = tan_max
        if c > 0.0:
            tan = min(math.sqrt(max(1.0 - c * c, 0.0)) / c, tan_max)
        tol = tol_mm + tan * tol_px * z / fx
        ib = ibuf[iv, iu]
        visible[i] = ib <= 0.0 or z <= 1.0 / ib + tol


@nb.njit(**NUMBA_FLAGS)
def _splat(uv, weight, sigma, nsig, img):
    """Add a 2-D Gaussian of σ = ``sigma`` px and integral ``weight`` at each sample into img.

    uv (s, 2) f8 distorted pixel coordinates (NaN rows skipped), weight (s,) f8, img (h, w) f4.
    """
    h, w = img.shape
    rad = int(math.ceil(nsig * sigma))
    inv2s2 = 1.0 / (2.0 * sigma * sigma)
    norm = 1.0 / (2.0 * math.pi * sigma * sigma)
    gx = np.empty(2 * rad + 2)
    gy = np.empty(2 * rad + 2)
    for i in range(uv.shape[0]):
        u = uv[i, 0]
        v = uv[i, 1]
        if not math.isfinite(u) or not math.isfinite(v):
            continue
        cu = int(math.floor(u))
        cv = int(math.floor(v))
        u0 = cu - rad
        v0 = cv - rad
        n = 2 * rad + 2
        if u0 + n <= 0 or v0 + n <= 0 or u0 >= w or v0 >= h:
            continue
        for a in range(n):
            du = u0 + a - u
            gx[a] = math.exp(-du * du * inv2s2)
            dv = v0 + a - v
            gy[a] = math.exp(-dv * dv * inv2s2)
        amp = weight[i] * norm
        for b in range(n):
            py = v0 + b
            if py < 0 or py >= h:
                continue
            ry = amp * gy[b]
            for a in range(n):
                px = u0 + a
                if px < 0 or px >= w:
                    continue
                img[py, px] += ry * gx[a]


@nb.njit(**NUMBA_FLAGS)
def _splat_rows(uv, sigma, nsig, width, lo, hi):
    """The columns :func:`_splat` (same ``uv``, ``sigma``, ``nsig``) may write in each row of an
    image ``width`` wide: ``lo[r]..hi[r]`` inclusive, lo > hi where it writes nothing.

    lo, hi (h,) i4 are written. Everything outside these spans stays exactly 0 in the stripe
    image, so a pass over the stripe can skip it.
    """
    h = lo.shape[0]
    for r in range(h):
        lo[r] = width
        hi[r] = -1
    rad = int(math.ceil(nsig * sigma))
    n = 2 * rad + 2
    for i in range(uv.shape[0]):
        u = uv[i, 0]
        v = uv[i, 1]
        if not math.isfinite(u) or not math.isfinite(v):
            continue
        u0 = int(math.floor(u)) - rad
        v0 = int(math.floor(v)) - rad
        a = max(u0, 0)
        b = min(u0 + n - 1, width - 1)
        if a > b:
            continue
        for py in range(max(v0, 0), min(v0 + n, h)):
            if a < lo[py]:
                lo[py] = a
            if b > hi[py]:
                hi[py] = b


@nb.njit(**NUMBA_FLAGS)
def _ambient(remap, fid_flat, face_shade, background, out):
    """Noise-free ambient image through the distortion remap.

    remap (h*w,) i4: flat index into the z-buffer per output pixel, -1 outside it;
    fid_flat (H*W,) i4 face drawn per buffer pixel (-1: none); face_shade (m,) f4 brightness per
    face (DN); background (DN) where no face is drawn. Writes out (h, w) f4.
    """
    h, w = out.shape
    for r in range(h):
        for c in range(w):
            j = remap[r * w + c]
            val = background
            if j >= 0:
                f = fid_flat[j]
                if f >= 0:
                    val = face_shade[f]
            out[r, c] = val


@nb.njit(**NUMBA_FLAGS)
def _compose(ambient, stripe, use_stripe, noise, offset, sd_lut, full_scale, out):
    """Final frame: ambient + stripe + sensor noise, saturated and rounded to uint8.

    ambient (h, w) f4 from :func:`_ambient`; stripe (h, w) f4 (DN, read only when use_stripe);
    noise (L,) f4 standard normals, L a power of two; offset i8 where this frame starts reading
    them; sd_lut (k,) f4 noise σ for a signal of i DN (read + shot noise, clamped at k - 1);
    full_scale: saturation level (255). Writes out (h, w) u1.
    """
    h, w = out.shape
    mask = noise.shape[0] - 1
    top = sd_lut.shape[0] - 1
    for r in range(h):
        for c in range(w):
            val = ambient[r, c]
            if use_stripe:
                val += stripe[r, c]
            level = int(val)
            if level > top:
                level = top
            elif level < 0:
                level = 0
            val += sd_lut[level] * noise[(offset + r * w + c) & mask]
            if val < 0.0:
                val = 0.0
            elif val > full_scale:
                val = full_scale
            out[r, c] = np.uint8(int(val + np.float32(0.5)))


@nb.njit(**NUMBA_FLAGS)
def _face_shading(verts, faces, normals, light, eye, floor, top, shade, face_cos):
    """Per face: ambient brightness ``floor + (top - floor) max(0, n·light)`` (DN) into shade (m,)
    f4, and |cos| between the normal and the direction to ``eye`` into face_cos (m,) f8."""
    for f in range(faces.shape[0]):
        nx = normals[f, 0]
        ny = normals[f, 1]
        nz = normals[f, 2]
        d = nx * light[0] + ny * light[1] + nz * light[2]
        shade[f] = floor + (top - floor) * max(d, 0.0)
        cx = 0.0
        cy = 0.0
        cz = 0.0
        for j in range(3):
            v = faces[f, j]
            cx += verts[v, 0]
            cy += verts[v, 1]
            cz += verts[v, 2]
        vx = eye[0] - cx / 3.0
        vy = eye[1] - cy / 3.0
        vz = eye[2] - cz / 3.0
        ln = math.sqrt(vx * vx + vy * vy + vz * vz)
        face_cos[f] = abs(nx * vx + ny * vy + nz * vz) / ln if ln > 0.0 else 1.0


@nb.njit(**NUMBA_FLAGS)
def _span_block(span_lo, span_hi, a, b):
    """First and one past the last index i with ``span_hi[i] >= a`` and ``span_lo[i] <= b``
    (NaN spans never qualify); (0, 0) when none does."""
    first = -1
    last = -1
    for i in range(span_lo.shape[0]):
        if span_hi[i] >= a and span_lo[i] <= b:
            if first < 0:
                first = i
            last = i
    if first < 0:
        return 0, 0
    return first, last + 1


@nb.njit(**NUMBA_FLAGS)
def _object_window(uv, depth, near, row_lo, row_hi, col_lo, col_hi, out):
    """The block of output pixels outside which none can show the object (see
    ``VirtualScene._object_window``): out (4,) i8 ``row0, row1, col0, col1``, half-open.

    uv (n, 2) f8 vertex projections into the z-buffer, depth (n,) f8; the vertices in front
    (depth > near, finite uv) span a box, one pixel wider each side; row_lo, row_hi (h,) f8 the
    span of buffer rows each output row reaches, col_lo, col_hi (w,) f8 that of buffer columns
    each output column reaches (NaN: none). All zero when no vertex is in front.
    """
    u_lo = np.inf
    u_hi = -np.inf
    v_lo = np.inf
    v_hi = -np.inf
    for i in range(uv.shape[0]):
        u = uv[i, 0]
        v = uv[i, 1]
        if depth[i] > near and math.isfinite(u) and math.isfinite(v):
            u_lo = min(u_lo, u)
            u_hi = max(u_hi, u)
            v_lo = min(v_lo, v)
            v_hi = max(v_hi, v)
    if u_lo > u_hi:
        out[:] = 0
        return
    out[0], out[1] = _span_block(row_lo, row_hi, v_lo - 1.0, v_hi + 1.0)
    out[2], out[3] = _span_block(col_lo, col_hi, u_lo - 1.0, u_hi + 1.0)


@nb.njit(**NUMBA_FLAGS)
def _encode_lut(lut, lin):
    """sRGB code value (0..255, float) of linear ``lin`` from ``lut`` (L + 1 entries over 0..1),
    linearly interpolated; saturates at 1."""
    n = lut.shape[0] - 1
    if not lin > 0.0:
        return lut[0]
    if lin >= 1.0:
        return lut[n]
    x = lin * n
    k = int(x)
    t = x - k
    return lut[k] + t * (lut[k + 1] - lut[k])


@nb.njit(**NUMBA_FLAGS)
def _object_rgb(remap, fid_flat, bu, bv, uv, inv_depth, faces, albedo, face_light, lut, code_sd,
                sd_lut, face_area, window, width, pixels, level, sd):
    """Noise-free colour of the output pixels that show the object, and its sensor noise σ.

    Per-vertex albedo, interpolated perspective-correctly at each pixel's exact undistorted
    position, times its face's light, sRGB-encoded. remap (h*w,) i4 flat z-buffer index per
    output pixel (-1 outside); fid_flat (H*W,) i4 face drawn per buffer pixel (-1: none); bu, bv
    (h*w,) f8 the exact undistorted buffer position of each output pixel; uv (n, 2) f8 vertex
    projections into the buffer, inv_depth (n,) f8 their 1 / depth; faces (m, 3) i4; albedo (n,
    3) f8 linear RGB; face_light (m,) f8 linear light factor; lut: :func:`_encode_lut`'s table,
    which encodes the red channel (the laser's: the profiler reads it, so it is encoded as
    finely as the geometry asks); code_sd (N + 1, 2) f4: the green and blue channels' table,
    the code value and its noise σ of linear ``(i + 0.5) / N`` in row i (within 0.03 code
    values of the exact curve for N = 65536, one look-up where the red takes an interpolation
    and a second look-up for σ); sd_lut (L,) f4 noise σ for a signal of i DN (clamped at
    L - 1); face_area (m, 2) f8 scratch
    (each face's doubled signed area in the buffer and its inverse, once per face rather than
    once per pixel); window (4,) i8 ``row0, row1, col0, col1``: the half-open block of output
    pixels (of an image ``width`` wide) outside which no pixel can show the object (the rest
    are not looked at).

    Writes, for the ``k`` object pixels in increasing order (``k`` is returned): pixels (>= k,)
    i4 their flat output index, level (>= k, 3) f4 code values, sd (>= k, 3) f4 σ. Background
    pixels are not touched: they are the background level (:func:`_compose_rgb`). Barycentric
    weights are clamped at 0 (a position a hair outside the face drawn at its nearest buffer
    pixel takes the face's edge). The σ is looked up here, once per camera position, because
    the laser-off and the laser-on frame of that position both need it.
    """
    top = sd_lut.shape[0] - 1
    n_codes = np.float64(code_sd.shape[0] - 1)
    for f in range(faces.shape[0]):
        i0 = faces[f, 0]
        i1 = faces[f, 1]
        i2 = faces[f, 2]
        area = (uv[i1, 0] - uv[i0, 0]) * (uv[i2, 1] - uv[i0, 1]) \
            - (uv[i1, 1] - uv[i0, 1]) * (uv[i2, 0] - uv[i0, 0])
        face_area[f, 0] = area
        face_area[f, 1] = 1.0 / area if area != 0.0 else 0.0
    k = 0
    for r in range(window[0], window[1]):
        for p in range(r * width + window[2], r * width + window[3]):
            j = remap[p]
            if j < 0:
                continue
            f = fid_flat[j]
            if f < 0:
                continue
            i0 = faces[f, 0]
            i1 = faces[f, 1]
            i2 = faces[f, 2]
            x = bu[p]
            y = bv[p]
            x0 = uv[i0, 0]
            y0 = uv[i0, 1]
            x1 = uv[i1, 0]
            y1 = uv[i1, 1]
            x2 = uv[i2, 0]
            y2 = uv[i2, 1]
            w0 = 1.0 / 3.0
            w1 = 1.0 / 3.0
            if face_area[f, 0] != 0.0:
                inv_area = face_area[f, 1]
                w0 = ((x1 - x) * (y2 - y) - (y1 - y) * (x2 - x)) * inv_area
                w1 = ((x2 - x) * (y0 - y) - (y2 - y) * (x0 - x)) * inv_area
            w2 = 1.0 - w0 - w1
            q0 = max(w0, 0.0) * inv_depth[i0]
            q1 = max(w1, 0.0) * inv_depth[i1]
            q2 = max(w2, 0.0) * inv_depth[i2]
            e = face_light[f] / (q0 + q1 + q2)
            pixels[k] = p
            a = q0 * albedo[i0, 0] + q1 * albedo[i1, 0] + q2 * albedo[i2, 0]
            v = np.float32(_encode_lut(lut, a * e))
            level[k, 0] = v
            sd[k, 0] = sd_lut[min(max(int(v), 0), top)]
            for ch in range(1, 3):
                a = q0 * albedo[i0, ch] + q1 * albedo[i1, ch] + q2 * albedo[i2, ch]
                x = a * e * n_codes
                # `not x > 0` also catches NaN, which int() would turn into a huge negative index
                row = 0 if not x > 0.0 else int(min(x, n_codes))
                level[k, ch] = code_sd[row, 0]
                sd[k, ch] = code_sd[row, 1]
            k += 1
    return k


@nb.njit(**NUMBA_FLAGS)
def _to_code(val, full_scale):
    """A noisy float32 signal saturated at 0 and ``full_scale`` and rounded to uint8 (the
    rounding in float64, as :func:`_compose` does it)."""
    v = min(max(np.float64(val), 0.0), full_scale)
    return np.uint8(int(v + 0.5))


# The two loops below differ in their stride alone, and it is written into each as a literal:
# with a stride passed as an argument LLVM does not vectorise them, and they took 5 times
# (stride 1) and 3 times (stride 3) as long (1280 x 960 x 3 values: 9.1 ms against 1.8 ms,
# 2026-12-16, commit a7ec836 against fd1f58e, `-k render_steps` of benchmarks/bench_scan.py).

@nb.njit(**NUMBA_FLAGS)
def _noisy_constant(value, sd, noise, full_scale, out):
    """out[t] = ``value`` plus ``sd`` times noise[t], saturated and rounded (a plain loop over
    one straight run of the noise table, so that it is vectorised)."""
    for t in range(out.shape[0]):
        out[t] = _to_code(value + sd * noise[t], full_scale)


@nb.njit(**NUMBA_FLAGS)
def _noisy_constant_every_third(value, sd, noise, full_scale, out):
    """:func:`_noisy_constant` reading every third noise value, noise[3 t] (the red channel's
    noise of consecutive pixels)."""
    for t in range(out.shape[0]):
        out[t] = _to_code(value + sd * noise[3 * t], full_scale)


@nb.njit(**NUMBA_FLAGS)
def _compose_rgb(background, pixels, level, sd, stripe, stripe_lo, stripe_hi, use_stripe, noise,
                 offset, sd_lut, full_scale, channels, out):
    """Colour frame: the ambient image + the stripe in the red channel (when use_stripe) +
    sensor noise per channel, saturated and rounded to uint8.

    background: code value where no object is seen; pixels (k,) i4 (increasing), level, sd (k,
    3) f4 from :func:`_object_rgb`; stripe (h, w) f4 (DN, read only when use_stripe) and
    stripe_lo, stripe_hi (h,) i4 the columns of each row where it may be non-zero
    (:func:`_splat_rows`); noise, offset, sd_lut, full_scale as :func:`_compose`, the noise of
    channel ``ch`` of pixel ``p`` read at ``offset + 3 p + ch``. ``channels`` 3 writes out (h *
    w * 3,) u1, the (h, w, 3) frame flattened; 1 writes out (h * w,) u1, its red channel alone
    (the same values, the same noise).

    Three passes give every value exactly what one per-value loop would: the whole frame as
    background (a vectorised loop: most of the frame is background), the object's pixels over
    it, then the red values the stripe touches (where the level, and so the noise σ, differ).
    """
    size = noise.shape[0]
    mask = size - 1
    top = sd_lut.shape[0] - 1
    fs = np.float64(full_scale)
    bg = np.float32(background)
    sd_bg = sd_lut[min(max(int(bg), 0), top)]
    n = out.shape[0] * (3 // channels)      # noise values the frame spans
    i = 0
    while i < n:
        j = (offset + i) & mask
        run = min(n - i, size - j)
        if channels == 3:
            _noisy_constant(bg, sd_bg, noise[j:j + run], fs, out[i:i + run])
        else:                                 # the red values: every third noise value
            first = (i + 2) // 3              # the first pixel whose red noise lies in this run
            last = (i + run + 2) // 3
            start = j + 3 * first - i
            _noisy_constant_every_third(bg, sd_bg, noise[start:], fs, out[first:last])
        i += run
    for k in range(pixels.shape[0]):
        p = pixels[k]
        for ch in range(channels):
            out[channels * p + ch] = _to_code(
                level[k, ch] + sd[k, ch] * noise[(offset + 3 * p + ch) & mask], fs)
    if use_stripe:
        w = stripe.shape[1]
        k = pixels.shape[0]
        for r in range(stripe.shape[0]):
            if stripe_lo[r] > stripe_hi[r]:
                continue
            q = np.searchsorted(pixels, r * w + stripe_lo[r])   # then walk along the row
            for c in range(stripe_lo[r], stripe_hi[r] + 1):
                s = stripe[r, c]
                if s == 0.0:
                    continue
                p = r * w + c
                while q < k and pixels[q] < p:
                    q += 1
                val = level[q, 0] if q < k and pixels[q] == p else bg
                val += s
                lv = int(val)
                if lv > top:
                    lv = top
                elif lv < 0:
                    lv = 0
                val += sd_lut[lv] * noise[(offset + 3 * p) & mask]
                out[channels * p] = _to_code(val, fs)


@nb.njit(**NUMBA_FLAGS)
def _copy_channel(frame, channel, out):
    """out (h, w) = frame (h, w, c)[:, :, channel]: a plain loop, which beats NumPy's copy of
    the strided view (``benchmarks/bench_scan.py::test_render_steps`` times the copy)."""
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = frame[r, c, channel]
