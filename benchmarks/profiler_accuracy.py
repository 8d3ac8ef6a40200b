"""Stripe-centre accuracy of every estimator beside the Cramér–Rao lower bound.

Run ``python benchmarks/profiler_accuracy.py`` (add ``--rows N`` for more rows per condition);
prints the Markdown tables pasted into docs/triangulation.md. Deterministic (seeded).

Every condition renders ``rows`` independent image rows of width 64 with a known centre
(uniform sub-pixel phase, plus slant and curvature where named), peak amplitude ``A`` and white
Gaussian noise σ_n = A / SNR, and profiles them with :func:`triangulation.find_laser_line`.
Bias = mean error, RMS = root-mean-square error, both in pixels; CRLB = the Cramér–Rao bound on
the centre's std for that stripe and noise (``triangulation.synthetic.stripe_crlb``, unknown
amplitude, centre, width and offset). "lost" counts rows without a result; "pulled" rows whose
centre is more than 1 px from the truth.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from triangulation.profiler import find_laser_line  # (submodule import: works under a stale editable install too)
from triangulation.synthetic import stripe_crlb, stripe_image, to_dtype

METHODS = ["fit", "cog", "parabolic", "gaussian", "blais-rioux", "steger"]
W = 64


def _centres(rng, rows, slant=0.0, curve=0.0):
    r = np.arange(rows)
    base = W / 2 + rng.uniform(-0.5, 0.5, rows)
    return base + slant * ((r % 40) - 20) + curve * np.sin(r / 6.0)


def condition(name, rng, rows, *, sigma=1.6, snr=50.0, amp=100.0, slant=0.0, curve=0.0,
              pixel_integrated=False, ambient=0.0, blur=0.0, background=False, saturate=False,
              blob=False):
    c = _centres(rng, rows, slant, curve)
    noise = amp / snr
    extra = None
    if blob:
        x = np.arange(W)[None, :]
        side = np.where(rng.random((rows, 1)) < 0.5, -1.0, 1.0)
        extra = 1.6 * amp * np.exp(-0.5 * ((x - (W / 2 + side * 18.0)) / 5.0) ** 2)
    amb = 0.0
    if ambient:
        amb = ambient * amp * (1.0 + 0.5 * np.sin(np.arange(W) / 9.0))[None, :]
    img = stripe_image(rows, W, c, sigma=sigma, amplitude=amp, ambient=amb, noise=noise, rng=rng,
                       pixel_integrated=pixel_integrated, blur=blur, extra=extra)
    bg = None
    eff_noise = noise
    if background:
        bg = np.broadcast_to(amb, img.shape) + rng.normal(0.0, noise, img.shape)
        eff_noise = noise * np.sqrt(2.0)
    kw = {}
    if saturate:
        # 8-bit camera, stripe peak at 2.5x full scale: the core clips over several pixels
        scale = 255.0 / (0.4 * amp)
        img = to_dtype(img * scale, np.uint8)
        eff_noise = noise * scale
        amp_eff = amp * scale
    else:
        amp_eff = amp
    s_eff = float(np.hypot(sigma, blur))
    crlb = stripe_crlb(s_eff, amp_eff, eff_noise, pixel_integrated=pixel_integrated)
    out = []
    for m in METHODS:
        line = find_laser_line(img, background=bg, method=m, **kw)
        err = line.cols - c[line.rows]
        out.append(dict(method=m, bias=float(err.mean()) if len(err) else np.nan,
                        rms=float(np.sqrt(np.mean(err ** 2))) if len(err) else np.nan,
                        lost=rows - len(line), pulled=int(np.sum(np.abs(err) > 1.0))))
    return name, crlb, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=4000, help="rows per condition")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rows = args.rows
    print(f"### Gaussian stripes, straight, sampled profile ({rows} rows per cell)\n")
    print("| σ px | SNR | CRLB px | " + " | ".join(f"{m} bias / RMS" for m in METHODS)
          + " | fit RMS / CRLB |")
    print("|---|---|---|" + "---|" * len(METHODS) + "---|")
    for sigma in (1.0, 1.6, 2.0, 3.0):
        for snr in (20.0, 100.0):
            _, crlb, res = condition("", rng, rows, sigma=sigma, snr=snr)
            cells = " | ".join(f"{r['bias']:+.4f} / {r['rms']:.4f}" for r in res)
            print(f"| {sigma} | {snr:.0f} | {crlb:.4f} | {cells} | {res[0]['rms'] / crlb:.3f} |")
    print(f"\n### Harder stripes (σ = 1.6 px, SNR 50 unless named; {rows} rows per cell)\n")
    print("| condition | CRLB px | " + " | ".join(f"{m} bias / RMS" for m in METHODS)
          + " | pulled > 1 px (fit, cog, gaussian, steger) |")
    print("|---|---|" + "---|" * len(METHODS) + "---|")
    cases = [
        ("slanted 0.6 px/row", dict(slant=0.6)),
        ("curved (±4 px sine)", dict(curve=4.0)),
        ("pixel-integrated profile", dict(pixel_integrated=True)),
        ("ambient 30 % with gradient, no background", dict(ambient=0.3)),
        ("ambient 30 %, laser-off background subtracted", dict(ambient=0.3, background=True)),
        ("optical blur σ_b = 1.2 px", dict(blur=1.2)),
        ("saturated 8-bit core (2.5× full scale)", dict(saturate=True)),
        ("reflection blob 1.6× brighter, σ 5 px, 18 px away", dict(blob=True)),
        ("σ = 1.6, SNR 20, slanted + curved", dict(snr=20.0, slant=0.3, curve=3.0)),
    ]
    for name, kw in cases:
        _, crlb, res = condition(name, rng, rows, **kw)
        cells = " | ".join(f"{r['bias']:+.4f} / {r['rms']:.4f}" for r in res)
        pulled = ", ".join(str(r["pulled"] + r["lost"]) for r in res if r["method"] in
                           ("fit", "cog", "gaussian", "steger"))
        print(f"| {name} | {crlb:.4f} | {cells} | {pulled} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
