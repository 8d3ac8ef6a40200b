"""Numba kernels of the laser-line profiler: one scan line (image row) per loop iteration.

Contiguous 3-D images ``(H, W, C)`` of one dtype (uint8, uint16, float32, float64), optional
background of the same shape and dtype. The per-line work (:func:`_process_line`) sees only a
float64 profile, so it compiles once; the outer loop compiles per image dtype.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._config import NUMBA_FLAGS

COG, PARABOLIC, GAUSSIAN, BLAIS_RIOUX, STEGER, FIT = 0, 1, 2, 3, 4, 5
FIT_SLOPE_WINDOW = 4.5
#: A fit whose amplitude is below this fraction of the peak pixel's height, or whose width is
#: off the half-maximum width by more than FIT_WIDTH_STEP either way, has lost the stripe and
#: is refitted from the half-maximum estimate with bounded steps (see :func:`_gauss_fit`).
FIT_MIN_AMPLITUDE = 0.5
FIT_WIDTH_STEP = 3.0
_SQRT_PI_2 = math.sqrt(math.pi) / 2.0
_FWHM_TO_SIGMA = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))


@nb.njit(**NUMBA_FLAGS)
def _solve4(a, b, n):
    """Solve the n x n (n <= 5) system a x = b in place by Gaussian elimination; False if singular."""
    for k in range(n):
        piv = k
        best = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > best:
                best = abs(a[i, k])
                piv = i
        if best == 0.0 or not np.isfinite(best):
            return False
        if piv != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[piv, j]
                a[piv, j] = tmp
            tmp = b[k]
            b[k] = b[piv]
            b[piv] = tmp
        for i in range(k + 1, n):
            f = a[i, k] / a[k, k]
            for j in range(k, n):
                a[i, j] -= f * a[k, j]
            b[i] -= f * b[k]
    for k in range(n - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, n):
            s -= a[k, j] * b[j]
        b[k] = s / a[k, k]
    return True


@nb.njit(**NUMBA_FLAGS)
def _fit_cost(p, sat, lo, hi, q, npar, xref, ebuf):
    """Sum of squared residuals; leaves exp(-(x-mu)²/2s²) of each pixel in ebuf[i - lo]."""
    c = 0.0
    inv = 1.0 / (2.0 * q[2] * q[2])
    slope = q[4] if npar == 5 else 0.0
    d0 = lo - q[1]
    d1 = hi - 1 - q[1]
    if max(d0 * d0, d1 * d1) * inv < 600.0:
        # exp(-(d+1)² k) = exp(-d² k) · exp(-(2d+1) k): two exps per window instead of one per
        # pixel (relative rounding grows by ~1e-16 per pixel over a window of < 40)
        e = math.exp(-d0 * d0 * inv)
        ratio = math.exp(-(2.0 * d0 + 1.0) * inv)
        step = math.exp(-2.0 * inv)
        for i in range(lo, hi):
            ebuf[i - lo] = e
            if not sat[i]:
                r = p[i] - (q[3] + slope * (i - xref) + q[0] * e)
                c += r * r
            e *= ratio
            ratio *= step
        return c
    for i in range(lo, hi):
        d = i - q[1]
        e = math.exp(-d * d * inv)
        ebuf[i - lo] = e
        if sat[i]:
            continue
        r = p[i] - (q[3] + slope * (i - xref) + q[0] * e)
        c += r * r
    return c


@nb.njit(**NUMBA_FLAGS)
def _gauss_fit(p, sat, lo, hi, mu0, s0, a0, b0, npar, bounded, out, wk, ebuf, etry):
    """Levenberg-Marquardt fit of ``b + c (x - xref) + A exp(-(x-mu)^2 / 2 s^2)`` to p[lo:hi].

    ``npar`` = 4 fits (A, mu, s, b) (flat residual background, after a laser-off subtraction);
    5 adds the slope c (ambient gradients). Saturated pixels are left out. out <- (A, mu, s, b,
    rms); wk is a (14, 5) float64 work array, ebuf and etry hold the Gaussian's values over the
    window at the current and the trial parameters (no allocation, one exp per pixel and step).
    With ``bounded`` a step that changes the width by more than a factor
    :data:`FIT_WIDTH_STEP` or makes the amplitude non-positive counts as a failed step (more
    damping): from a poor start the undamped steps can swap the stripe for a spike on one pixel
    or a near-flat Gaussian, local minima far above the noise. Returns False when the fit fails
    or leaves the window.
    """
    n_used = 0
    for i in range(lo, hi):
        if not sat[i]:
            n_used += 1
    if n_used < npar + 1:
        return False
    xref = 0.5 * (lo + hi - 1)
    prm = wk[0]
    jtr = wk[1]
    trial = wk[2]
    jtj = wk[3:8]
    a_ = wk[8:13]
    b_ = wk[13]
    prm[0] = a0
    prm[1] = mu0
    prm[2] = s0
    prm[3] = b0
    prm[4] = 0.0
    trial[4] = 0.0
    lam = 1e-3
    c_old = _fit_cost(p, sat, lo, hi, prm, npar, xref, ebuf)
    step = 0.0
    rel = 0.0
    for _ in range(40):
        amp = prm[0]
        mu = prm[1]
        s = prm[2]
        slope = prm[4] if npar == 5 else 0.0
        use_slope = 1.0 if npar == 5 else 0.0
        inv_s2 = 1.0 / (s * s)
        # normal equations in scalars (array accumulators with a runtime index were 5x slower)
        a00 = a01 = a02 = a03 = a04 = a11 = a12 = a13 = a14 = 0.0
        a22 = a23 = a24 = a33 = a34 = a44 = 0.0
        g0 = g1 = g2 = g3 = g4 = 0.0
        for i in range(lo, hi):
            if sat[i]:
                continue
            d = i - mu
            e = ebuf[i - lo]
            xi = (i - xref) * use_slope
            res = p[i] - (prm[3] + slope * xi + amp * e)
            j0 = e
            j1 = amp * e * d * inv_s2
            j2 = j1 * d / s
            a00 += j0 * j0
            a01 += j0 * j1
            a02 += j0 * j2
            a03 += j0
            a04 += j0 * xi
            a11 += j1 * j1
            a12 += j1 * j2
            a13 += j1
            a14 += j1 * xi
            a22 += j2 * j2
            a23 += j2
            a24 += j2 * xi
            a33 += 1.0
            a34 += xi
            a44 += xi * xi
            g0 += j0 * res
            g1 += j1 * res
            g2 += j2 * res
            g3 += res
            g4 += xi * res
        jtj[0, 0] = a00
        jtj[0, 1] = jtj[1, 0] = a01
        jtj[0, 2] = jtj[2, 0] = a02
        jtj[0, 3] = jtj[3, 0] = a03
        jtj[0, 4] = jtj[4, 0] = a04
        jtj[1, 1] = a11
        jtj[1, 2] = jtj[2, 1] = a12
        jtj[1, 3] = jtj[3, 1] = a13
        jtj[1, 4] = jtj[4, 1] = a14
        jtj[2, 2] = a22
        jtj[2, 3] = jtj[3, 2] = a23
        jtj[2, 4] = jtj[4, 2] = a24
        jtj[3, 3] = a33
        jtj[3, 4] = jtj[4, 3] = a34
        jtj[4, 4] = a44
        jtr[0] = g0
        jtr[1] = g1
        jtr[2] = g2
        jtr[3] = g3
        jtr[4] = g4
        improved = False
        for _try in range(4):
            for r_ in range(npar):
                b_[r_] = jtr[r_]
                for c_ in range(npar):
                    a_[r_, c_] = jtj[r_, c_]
                a_[r_, r_] *= 1.0 + lam
            if not _solve4(a_, b_, npar):
                lam *= 10.0
                continue
            for r_ in range(npar):
                trial[r_] = prm[r_] + b_[r_]
            if trial[2] <= 0.05 or not np.isfinite(trial[1]) or (bounded and (
                    trial[0] <= 0.0 or trial[2] > FIT_WIDTH_STEP * prm[2]
                    or FIT_WIDTH_STEP * trial[2] < prm[2])):
                lam *= 10.0
                continue
            c_new = _fit_cost(p, sat, lo, hi, trial, npar, xref, etry)
            if c_new <= c_old:
                for i in range(hi - lo):
                    ebuf[i] = etry[i]
                step = max(abs(trial[1] - prm[1]), abs(trial[2] - prm[2]))
                for r_ in range(npar):
                    prm[r_] = trial[r_]
                rel = (c_old - c_new) / (c_old + 1e-300)
                c_old = c_new
                lam = max(lam * 0.3, 1e-9)
                improved = True
                break
            lam *= 10.0
        if not improved:
            break
        if step < 1e-6 or rel < 1e-10:
            break
    if not (prm[1] >= lo - 0.5 and prm[1] <= hi - 0.5) or prm[0] <= 0.0:
        return False
    out[0] = prm[0]
    out[1] = prm[1]
    out[2] = prm[2]
    out[3] = prm[3]
    out[4] = math.sqrt(c_old / max(n_used - npar, 1))
    return True


@nb.njit(**NUMBA_FLAGS)
def _fit_recentred(p, sat, n, mu0, s0, a0, b0, hwf, npar, bounded, fr, wk, ebuf, etry):
    """:func:`_gauss_fit` in the window ±hwf around the estimate, refitted (at most twice) in
    a window recentred on the new centre when the centre moved to another pixel; fr <- the
    last fit. False when a fit fails."""
    mc = int(math.floor(mu0 + 0.5))
    for _pass in range(3):
        lo = max(0, mc - hwf)
        hi = min(n, mc + hwf + 1)
        if not _gauss_fit(p, sat, lo, hi, mu0, s0, a0, b0, npar, bounded, fr, wk, ebuf, etry):
            return False
        new_c = int(math.floor(fr[1] + 0.5))
        mu0 = fr[1]
        s0 = fr[2]
        a0 = fr[0]
        b0 = fr[3]
        if new_c == mc:
            break
        mc = new_c
    return True


@nb.njit(**NUMBA_FLAGS)
def _steger(p, n, m, sig, out):
    """Newton search for the zero of the Gaussian-derivative response near m; out <- (x, width)."""
    half = int(math.ceil(4.0 * sig))
    inv2 = 1.0 / (sig * sig)
    norm = 1.0 / (math.sqrt(2.0 * math.pi) * sig)
    x = float(m)
    r0 = 0.0
    r2 = 0.0
    for _ in range(30):
        lo = max(0, int(math.floor(x)) - half)
        hi = min(n, int(math.floor(x)) + half + 2)
        r0 = 0.0
        r1 = 0.0
        r2 = 0.0
        for i in range(lo, hi):
            t = x - i
            g = norm * math.exp(-0.5 * t * t * inv2)
            r0 += p[i] * g
            r1 += p[i] * (-t * inv2) * g
            r2 += p[i] * (t * t * inv2 * inv2 - inv2) * g
        if not r2 < 0.0:
            return False
        step = -r1 / r2
        if step > 1.0:
            step = 1.0
        elif step < -1.0:
            step = -1.0
        x += step
        if abs(step) < 1e-10:
            break
    if abs(x - m) > 2.0 * sig + 2.0:
        return False
    w2 = -r0 / r2 - sig * sig
    out[0] = x
    out[1] = math.sqrt(w2) if w2 > 0 else 0.0
    return True


_BLOCK = 16


@nb.njit(**NUMBA_FLAGS)
def _line_stats(p, n, bmax):
    """(sum, sum |p[j+1] - p[j]|, max) of p[:n], and bmax[b] = max of block b of 16 pixels.

    Four independent accumulators break the add-latency chain without fastmath (the order of the
    additions is fixed, so results are deterministic).
    """
    t0 = t1 = t2 = t3 = 0.0
    d0 = d1 = d2 = d3 = 0.0
    vmax = -np.inf
    nb_full = (n - 1) // _BLOCK
    for blk in range(nb_full):
        j0 = blk * _BLOCK
        m0 = m1 = m2 = m3 = -np.inf
        for j in range(j0, j0 + _BLOCK, 4):
            a = p[j]
            b = p[j + 1]
            c = p[j + 2]
            d = p[j + 3]
            e = p[j + 4]
            t0 += a
            t1 += b
            t2 += c
            t3 += d
            d0 += abs(b - a)
            d1 += abs(c - b)
            d2 += abs(d - c)
            d3 += abs(e - d)
            m0 = max(m0, a)
            m1 = max(m1, b)
            m2 = max(m2, c)
            m3 = max(m3, d)
        bm = max(max(m0, m1), max(m2, m3))
        bmax[blk] = bm
        vmax = max(vmax, bm)
    total = (t0 + t1) + (t2 + t3)
    diff = (d0 + d1) + (d2 + d3)
    j = nb_full * _BLOCK
    bm = -np.inf
    while j < n:
        total += p[j]
        if j + 1 < n:
            diff += abs(p[j + 1] - p[j])
        bm = max(bm, p[j])
        j += 1
    bmax[nb_full] = bm
    vmax = max(vmax, bm)
    return total, diff, vmax


@nb.njit(**NUMBA_FLAGS)
def _robust_level(p, n, base0, noise0):
    """Baseline and noise σ re-estimated without the stripe and blobs.

    Pixel steps larger than 4 × the first noise estimate (edges of the stripe, of reflections) are
    left out of the noise; pixels above ``base0 + 2 noise0`` are left out of the baseline. Both
    first estimates are inflated by bright structure, so this only ever removes it.
    """
    lim_d = 4.0 * noise0
    lim_p = base0 + 2.0 * noise0
    # branch-free with two interleaved accumulator sets (this pass runs on every line)
    sd0 = sd1 = sp0 = sp1 = 0.0
    nd0 = nd1 = np0 = np1 = 0.0
    j = 0
    while j + 2 < n:
        a = p[j]
        b = p[j + 1]
        c = p[j + 2]
        d0 = abs(b - a)
        d1 = abs(c - b)
        k0 = 1.0 if d0 < lim_d else 0.0
        k1 = 1.0 if d1 < lim_d else 0.0
        q0 = 1.0 if a < lim_p else 0.0
        q1 = 1.0 if b < lim_p else 0.0
        sd0 += k0 * d0
        sd1 += k1 * d1
        nd0 += k0
        nd1 += k1
        sp0 += q0 * a
        sp1 += q1 * b
        np0 += q0
        np1 += q1
        j += 2
    sd = sd0 + sd1
    nd = nd0 + nd1
    sp = sp0 + sp1
    np_ = np0 + np1
    noise = sd / nd * _SQRT_PI_2 if nd > 0 else noise0
    base = sp / np_ if np_ > 0 else base0
    return base, noise


@nb.njit(**NUMBA_FLAGS)
def _process_line(p, sat, bmax, work, ewk, n, method, min_peak, noise_k, rel_k, min_width,
                  max_width, window, steger_sigma, flat, res):
    """Find and measure the stripe on one profile p[:n]; res <- (x, width, peak, quality).

    Compiled once (float64 profile), whatever the image dtype. Returns False when the line has
    no stripe.
    """
    if n < 3:
        return False
    total, diff, vmax = _line_stats(p, n, bmax)
    base = total / n
    # mean |x_i - x_{i+1}| = 2 s / sqrt(pi) for white noise of std s
    noise = diff / (n - 1) * _SQRT_PI_2
    base, noise = _robust_level(p, n, base, noise)
    height = vmax - base
    floor_ = max(noise_k * noise, min_peak)
    if not height > floor_:
        return False
    thr = base + max(floor_, rel_k * height)
    # --- choose the run of bright pixels: width gate, then energy / width²
    # only blocks whose maximum exceeds the threshold can start a run
    best = -1.0
    ba = -1
    bb = -1
    n_blocks = (n - 1) // _BLOCK + 1
    j = 0
    for blk in range(n_blocks):
        if not bmax[blk] > thr:
            continue
        j = max(j, blk * _BLOCK)
        stop = min(n, (blk + 1) * _BLOCK)
        while j < stop:
            if p[j] > thr:
                a = j
                e = 0.0
                while j < n and p[j] > thr:
                    e += p[j] - thr
                    j += 1
                w = j - a
                if w >= min_width and w <= max_width:
                    score = e / (w * w)
                    if score > best:
                        best = score
                        ba = a
                        bb = j
            else:
                j += 1
    if ba < 0:
        return False
    # --- peak pixel in the run (centre of a saturated plateau when there is one)
    m = ba
    for i in range(ba, bb):
        if p[i] > p[m]:
            m = i
    plateau_lo = m
    plateau_hi = m
    if sat[m]:
        while plateau_lo > ba and sat[plateau_lo - 1]:
            plateau_lo -= 1
        while plateau_hi < bb - 1 and sat[plateau_hi + 1]:
            plateau_hi += 1
    saturated = plateau_hi > plateau_lo
    mid = 0.5 * (plateau_lo + plateau_hi)
    m = int(math.floor(mid + 0.5)) if saturated else m
    pk = p[m] - base
    # --- rough width from the half-maximum crossings
    half = base + 0.5 * (p[m] - base)
    left = float(m)
    i = m
    while i > 0 and p[i] > half:
        i -= 1
    if p[i] <= half and p[i + 1] > half:
        left = i + (half - p[i]) / (p[i + 1] - p[i])
    right = float(m)
    i = m
    while i < n - 1 and p[i] > half:
        i += 1
    if p[i] <= half and p[i - 1] > half:
        right = i - (half - p[i]) / (p[i - 1] - p[i])
    sig0 = max((right - left) * _FWHM_TO_SIGMA, 0.5)
    hw = window if window > 0 else max(2, int(math.ceil(3.0 * sig0)))
    # local baseline: a line through the means of three pixels beyond each end of the window
    # (the row mean is raised by the stripe itself and by ambient light elsewhere on the row)
    ls = 0.0
    lx = 0.0
    ln = 0
    for i in range(max(0, m - hw - 3), max(0, m - hw)):
        ls += p[i]
        lx += i
        ln += 1
    rs = 0.0
    rx = 0.0
    rn = 0
    for i in range(min(n, m + hw + 1), min(n, m + hw + 4)):
        rs += p[i]
        rx += i
        rn += 1
    slope = 0.0
    if flat and ln + rn > 0:
        base = (ls + rs) / (ln + rn)          # after a laser-off subtraction: flat, average it
    elif ln > 0 and rn > 0:
        base = ls / ln
        slope = (rs / rn - base) / (rx / rn - lx / ln)
        base += slope * (m - lx / ln)        # baseline value at m
    elif ln > 0:
        base = ls / ln
    elif rn > 0:
        base = rs / rn
    pk = p[m] - base
    x = np.nan
    wid = sig0
    amp = pk
    if method == COG:
        lo = max(0, m - hw)
        hi = min(n, m + hw + 1)
        s0 = 0.0
        s1 = 0.0
        for i in range(lo, hi):
            q = p[i] - (base + slope * (i - m))
            s0 += q
            s1 += q * i
        if s0 > 0:
            x = s1 / s0
    elif method == PARABOLIC or method == GAUSSIAN:
        if saturated:
            x = mid
        elif m >= 1 and m <= n - 2:
            a_ = p[m - 1] - (base - slope)
            b_ = p[m] - base
            c_ = p[m + 1] - (base + slope)
            if method == GAUSSIAN and a_ > 0 and b_ > 0 and c_ > 0:
                la = math.log(a_)
                lb = math.log(b_)
                lc = math.log(c_)
                den = la - 2.0 * lb + lc
                if den < 0:
                    x = m + 0.5 * (la - lc) / den
                    wid = math.sqrt(-1.0 / den)
            else:
                den = a_ - 2.0 * b_ + c_
                if den < 0:
                    x = m + 0.5 * (a_ - c_) / den
    elif method == BLAIS_RIOUX:
        if m >= 3 and m <= n - 4:
            # g(i) = p[i+1] + p[i+2] - p[i-2] - p[i-1]: > 0 rising, < 0 falling
            g0 = p[m + 1] + p[m + 2] - p[m - 2] - p[m - 1]
            if g0 >= 0:
                g1 = p[m + 2] + p[m + 3] - p[m - 1] - p[m]
                if g1 < 0:
                    x = m + g0 / (g0 - g1)
                else:
                    x = float(m)
            else:
                gm = p[m] + p[m + 1] - p[m - 3] - p[m - 2]
                if gm >= 0:
                    x = m - 1 + gm / (gm - g0)
                else:
                    x = float(m)
    elif method == STEGER:
        sg = steger_sigma if steger_sigma > 0 else max(sig0 / math.sqrt(3.0), 1.0)
        q = np.empty(n)
        for i in range(n):
            q[i] = p[i] - (base + slope * (i - m))
        sr = np.empty(2)
        if _steger(q, n, m, sg, sr):
            x = sr[0]
            wid = sr[1]
    else:  # FIT
        npar = 4 if flat else 5
        fr = work[0, :5]
        wk = work[1:15, :5]
        ebuf = ewk[0]
        etry = ewk[1]
        mu0 = mid if saturated else float(m)
        # window from the robust half-maximum width; with a slope term a wider one pins the
        # baseline down (less coupling between slope and centre)
        hwf = hw if flat or window > 0 else max(hw, int(math.ceil(FIT_SLOPE_WINDOW * sig0)))
        a0 = max(p[m] - base, 1e-12)
        sig_hm = sig0
        b0 = base
        if not saturated and m >= 1 and m <= n - 2:
            # start from the Gaussian 3-point estimate: the fit then converges in a few steps
            qa = p[m - 1] - (base - slope)
            qb = p[m] - base
            qc = p[m + 1] - (base + slope)
            if qa > 0 and qb > 0 and qc > 0:
                den = math.log(qa) - 2.0 * math.log(qb) + math.log(qc)
                if den < 0:
                    d3 = 0.5 * (math.log(qa) - math.log(qc)) / den
                    if abs(d3) < 1.0:
                        mu0 = m + d3
                        sig0 = min(max(math.sqrt(-1.0 / den), 0.5), 3.0 * sig0)
        # np.bool_: a literal False / True would compile the fit twice (Literal[bool] types)
        ok = _fit_recentred(p, sat, n, mu0, sig0, a0, b0, hwf, npar, np.bool_(False), fr, wk,
                            ebuf, etry)
        if ok and (fr[0] < FIT_MIN_AMPLITUDE * pk or FIT_WIDTH_STEP * fr[2] < sig_hm
                   or fr[2] > FIT_WIDTH_STEP * sig_hm):
            # lost the stripe (a flat-topped noisy core gives the 3-point start a width far too
            # large): refit from the half-maximum estimate and keep the closer fit
            retry = work[15, :5]
            if (_fit_recentred(p, sat, n, mid if saturated else float(m), sig_hm,
                               max(pk, 1e-12), base, hwf, npar, np.bool_(True), retry, wk, ebuf,
                               etry)
                    and retry[4] < fr[4]):
                for slot in range(5):   # a slice assignment would compile a shape check
                    fr[slot] = retry[slot]
        if ok:
            x = fr[1]
            wid = fr[2]
            amp = fr[0]
    if not np.isfinite(x) or x < -0.5 or x > n - 0.5:
        return False
    res[0] = x
    res[1] = wid
    res[2] = amp
    res[3] = amp / noise if noise > 0 else np.inf
    return True


@nb.njit(**NUMBA_FLAGS)
def _bridge_missing(p, n, miss, n_miss):
    """Replace the missing samples p[miss[:n_miss]] (sorted, fewer than n) by the straight line
    between the nearest present samples on either side (the nearest one at the ends)."""
    i = 0
    while i < n_miss:
        a = miss[i]
        b = a
        while i + 1 < n_miss and miss[i + 1] == b + 1:
            i += 1
            b += 1
        left = a - 1
        right = b + 1
        for j in range(a, b + 1):
            if left < 0:
                p[j] = p[right]
            elif right >= n:
                p[j] = p[left]
            else:
                p[j] = p[left] + (p[right] - p[left]) * (j - left) / (right - left)
        i += 1


@nb.njit(**NUMBA_FLAGS)
def _reach(wid, window):
    """Pixels either side of a stripe of width ``wid`` that its measurement may read: the fit
    window (``window``, or FIT_SLOPE_WINDOW widths) and the three baseline pixels beyond it."""
    hw = window if window > 0 else int(math.ceil(max(3.0, FIT_SLOPE_WINDOW) * max(wid, 0.5)))
    return hw + 4.0


@nb.njit(**NUMBA_FLAGS)
def _profile_rows(img, bg, has_bg, weights, sat_level, r0, r1, c0, c1, method, min_peak,
                  noise_k, rel_k, min_width, max_width, window, steger_sigma, flat, check_finite,
                  found, centre, width, peak, quality):
    """Profile rows r0..r1-1 over columns c0..c1-1; outputs are indexed by row - r0.

    With ``check_finite`` (float images) a non-finite sample is missing: it is bridged by
    :func:`_bridge_missing` before the line is measured, and the line is dropped when a missing
    sample lies within the reach of the stripe's measurement (:func:`_reach`).

    Serial on purpose: on a shared 2-core machine a prange over rows measured 5-7x slower than
    this loop (thread wake-up dominates a ~1 µs row).
    """
    n_ch = img.shape[2]
    n = c1 - c0
    p = np.empty(max(n, 1))
    sat = np.zeros(max(n, 1), dtype=np.bool_)
    res = np.empty(4)
    bmax = np.empty(max(n, 1) // _BLOCK + 2)
    work = np.empty((16, 5))
    ewk = np.empty((2, max(n, 1)))
    miss = np.empty(max(n, 1) if check_finite else 1, dtype=np.int64)
    check_sat = sat_level < np.inf
    mono = n_ch == 1 and not has_bg
    for rr in range(r1 - r0):
        r = r0 + rr
        found[rr] = False
        if mono:
            for j in range(n):
                raw = float(img[r, c0 + j, 0])
                p[j] = raw
                sat[j] = raw >= sat_level
        else:
            for j in range(n):
                c = c0 + j
                v = 0.0
                s_ = False
                for ch in range(n_ch):
                    raw = float(img[r, c, ch])
                    if check_sat and raw >= sat_level:
                        s_ = True
                    if has_bg:
                        v += weights[ch] * (raw - float(bg[r, c, ch]))
                    else:
                        v += weights[ch] * raw
                p[j] = v
                sat[j] = s_
        # an int64 from the start: a literal 0 here made Numba compile _bridge_missing a second
        # time, for the argument type Literal[int](0), before it settled on int64
        n_miss = np.int64(0)
        if check_finite:
            for j in range(n):
                if not math.isfinite(p[j]):
                    miss[n_miss] = j
                    n_miss += 1
                    sat[j] = False
            if n_miss > 0:
                if n_miss == n:
                    continue
                _bridge_missing(p, n, miss, n_miss)
        if _process_line(p, sat, bmax, work, ewk, n, method, min_peak, noise_k, rel_k, min_width, max_width,
                         window, steger_sigma, flat, res):
            if n_miss > 0:
                reach = _reach(res[1], window)
                hit = False
                for i in range(n_miss):
                    if abs(miss[i] - res[0]) <= reach:
                        hit = True
                if hit:
                    continue
            found[rr] = True
            centre[rr] = res[0] + c0
            width[rr] = res[1]
            peak[rr] = res[2]
            quality[rr] = res[3]
