"""``bpa experiment``: the paper's experiment sets (a) and (b) on one scan, as a results page."""
from __future__ import annotations

import sys

_DEFAULT_STEPS = 400  # bpa.pipeline.DEFAULT_STEPS (not imported: --help stays cheap)
_TILE = (210, 250)  # width, height of one picture in the grid


def register(sub) -> None:
    p = sub.add_parser(
        "experiment", help="the paper's ball-radius experiment: sets (a) and (b), c = 1 ... 4, on one scan",
        description="Scan the pencil holder on the virtual rig (or reuse a scan with --scan), then run "
                    "Ball-Pivoting for the paper's sets (a) r = c*d(P') on the averaged cloud and "
                    "(b) r = c*d(P) on the plain union, c = 1, 1.5, ..., 4 (Koyuncu & Kullu, "
                    "Section 6, Table 1, Figures 11 and 12). Measures faces, covered area and the "
                    "distance to the true surface of every mesh, and writes a results page "
                    "(default docs/experiment.md) with a picture grid beside it, and DIR/results.json.")
    p.add_argument("--steps", "-n", type=int, default=_DEFAULT_STEPS, metavar="N",
                   help=f"platform steps per turn (default {_DEFAULT_STEPS})")
    p.add_argument("--out", "-o", default="experiment", metavar="DIR",
                   help="folder for the scan and results.json (default ./experiment)")
    p.add_argument("--scan", metavar="DIR",
                   help="reuse the finished scan in DIR (camera1.ply, camera2.ply, e.g. a `bpa demo` "
                        "folder) instead of scanning")
    p.add_argument("--mesh", metavar="FILE",
                   help="the object (a mesh file or bundled sample; default the pencil holder, the "
                        "paper's object); with --scan, the object that scan was taken of")
    p.add_argument("--page", default="docs/experiment.md", metavar="MD",
                   help="results page to write (default docs/experiment.md); the grid goes next to "
                        "it as <name>-grid.png")
    p.add_argument("--measured-d", action="store_true",
                   help="set (a) with d(P') measured on P' instead of the paper's 2*min d(P_i)")
    p.add_argument("--width", type=int, default=1280, help="image width in pixels (default 1280)")
    p.add_argument("--height", type=int, default=960, help="image height in pixels (default 960)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise and sampling seed (default 0)")
    p.add_argument("--samples", type=int, default=10_000, metavar="K",
                   help="surface samples per direction for the distances (default 10000)")
    p.add_argument("--force", action="store_true",
                   help="overwrite the page, the grid, results.json and a scan in DIR")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress display")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import json
    import time
    from pathlib import Path

    import numpy as np

    from bpa.app.errors import CommandError
    from bpa.io import check_output_path

    if args.steps <= 0:
        raise CommandError(f"--steps must be > 0, got {args.steps}")
    if args.samples < 100:
        raise CommandError(f"--samples must be >= 100, got {args.samples}")
    if args.width < 16 or args.height < 16:
        raise CommandError(f"--width and --height must be >= 16, got {args.width}x{args.height}")
    page = Path(args.page)
    if page.suffix.lower() != ".md":
        raise CommandError(f"--page {str(page)!r} must be a .md file")
    grid_path = page.with_name(page.stem + "-grid.png")
    out = Path(args.out)
    results_path = out / "results.json"
    for path in (page, grid_path, results_path):  # refuse before the work, not after
        check_output_path(path, args.force)

    from bpa.app import pipeline as P

    progress = not args.quiet
    t0 = time.perf_counter()
    placement = P.place_object(args.mesh)
    if args.scan:
        from bpa.io import read_points

        folder = Path(args.scan)
        files = [folder / "camera1.ply", folder / "camera2.ply"]
        missing = [str(f) for f in files if not f.exists()]
        if missing:
            raise CommandError(f"--scan {str(folder)!r} is not a finished scan: {', '.join(missing)} missing")
        data = [read_points(f) for f in files]
        if any(x.normals is None for x in data):
            raise CommandError(f"--scan {str(folder)!r}: the camera clouds carry no normals")
        clouds, normals = [x.points for x in data], [x.normals for x in data]
        settings = {"scan": str(folder)}
        try:
            meta = json.loads((folder / "scan.json").read_text())
            settings.update(steps=meta["settings"]["steps"])
            geo = meta.get("rig_info", {}).get("geometry", {})
            settings.update(width=geo.get("width"), height=geo.get("height"))
        except (OSError, ValueError, KeyError):
            pass
    else:
        P._say(progress, f"scan: {placement.source}, {args.steps} steps, {args.width}x{args.height}")
        vs = P.virtual_scan(placement, steps=args.steps, out=out, width=args.width, height=args.height,
                            seed=args.seed, progress=progress, force=args.force)
        clouds, normals = vs.clouds, vs.normals
        settings = dict(vs.settings)
    t_scan = time.perf_counter() - t0
    res = P.radius_experiment(clouds, normals, placement.mesh, d="measured" if args.measured_d else "estimate",
                              samples=args.samples, seed=args.seed, keep_meshes=True, progress=progress)
    rows = res["rows"]
    best = _best(rows, placement.size)

    P._say(progress, f"rendering {len(rows)} meshes")
    grid = _grid(rows, placement)
    _save_png(grid, grid_path)

    out.mkdir(parents=True, exist_ok=True)
    table = [{k: v for k, v in r.items() if k != "mesh"} for r in rows]
    results = {"format": "bpa-experiment/1", "object": placement.as_dict(), "settings": settings,
               "d": res["d"], "points": res["points"], "region_size": res["region_size"],
               "rows": table, "best_a": best and {k: v for k, v in best.items() if k != "mesh"},
               "seconds": {"scan": t_scan, "total": time.perf_counter() - t0}}
    results_path.write_text(json.dumps(P.json_safe(results), indent=1, allow_nan=False) + "\n")
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(_page(results, rows, best, grid_path, page, args))
    if not args.quiet:
        for line in _table(rows, placement.size):
            print(line)
        if best:
            print(f"best c of set (a): {best['c']:g} (r = {best['r']:.4g} mm, "
                  f"{100 * best['area_fraction']:.1f} % of the true area covered, mesh->truth Hausdorff "
                  f"{best['distance']['mesh_to_truth']['hausdorff']:.3g} mm)")
        print(f"wrote {page}, {grid_path}, {results_path}")
    return 0


def _best(rows, size):
    """Set (a)'s best c: the largest covered area (mesh area / true area) among the meshes whose
    mesh->truth Hausdorff distance is under 1 % of the object size (an accurate surface); areas
    within 0.1 percentage point of each other count as equal, and then the smaller c wins."""
    ok = [r for r in rows if r["set"] == "a" and r["acceptance"]["mesh_to_truth"]]
    if not ok:
        return None
    return max(ok, key=lambda r: (round(r["area_fraction"], 3), -r["c"]))


def _fmt(x, digits=3):
    if x is None:
        return "–"
    if x == float("inf"):
        return "∞"
    return f"{x:.{digits}g}"


def _table(rows, size):
    head = ("| set | c | r (mm) | faces | covered area (% of true) | truth within 0.5 % (%) | mesh→truth "
            "mean / RMS / Hausdorff (mm) | truth→mesh Hausdorff (mm) | boundary loops | empty-ball violations | BPA (s) |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        dist = r["distance"]
        m2t = dist["mesh_to_truth"]
        m2t_s = (f"{_fmt(m2t['mean'])} / {_fmt(m2t['rms'])} / {_fmt(m2t['hausdorff'])}" if m2t else "–")
        lines.append(f"| ({r['set']}) | {r['c']:g} | {r['r']:.4g} | {r['faces']} | "
                     f"{100 * r['area_fraction']:.1f} | {100 * dist['covered_fraction']:.1f} | {m2t_s} | "
                     f"{_fmt(dist['truth_to_mesh']['hausdorff'])} | {r['holes']} | "
                     f"{r['empty_ball']['violations']} / {r['empty_ball']['checked']} | {r['seconds']:.2f} |")
    return lines


def _grid(rows, placement):
    import numpy as np

    from bpa.app.preview import render, tile

    bounds = placement.mesh.bounds
    w, h = _TILE
    images, captions = [], []
    for r in rows:
        m = r["mesh"]
        images.append(render(m.vertices, m.faces, normals=m.normals, width=w, height=h, bounds=bounds,
                             azimuth=30.0, elevation=25.0))
        captions.append(f"c = {r['c']:g}, r = {r['r']:.3g} mm, area {100 * r['area_fraction']:.1f} %")
    cols = len([r for r in rows if r["set"] == "a"])
    labels = ["(a) P'\nr = c d(P')", "(b) P\nr = c d(P)"]
    return tile(images, cols, captions=captions, row_labels=labels, label_width=96)


def _save_png(image, path):
    from PIL import Image

    # 128 colours keep the grid small (< 500 KB) and look the same on shaded grey surfaces
    Image.fromarray(image).quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def _page(results, rows, best, grid_path, page, args):
    import os
    import time

    from averaging import paper_table_1

    d, pts = results["d"], results["points"]
    size = results["object"]["size_mm"]
    a = [r for r in rows if r["set"] == "a"]
    b = [r for r in rows if r["set"] == "b"]
    cov = lambda r: r["distance"]["covered_fraction"]  # noqa: E731
    paper = paper_table_1()
    s = results["settings"]
    if args.scan:
        cmd = f"bpa experiment --scan {args.scan}" + (f" --mesh {args.mesh}" if args.mesh else "")
    else:
        cmd = f"bpa experiment --steps {s['steps']}"
        if (s.get("width"), s.get("height")) != (1280, 960):
            cmd += f" --width {s['width']} --height {s['height']}"
        if args.mesh:
            cmd += f" --mesh {args.mesh}"
    if args.measured_d:
        cmd += " --measured-d"
    # --out only says where the scan and results.json go; the numbers do not depend on it
    if args.page != "docs/experiment.md":
        cmd += f" --page {args.page}"
    grid_rel = os.path.relpath(grid_path, page.parent)
    L = []
    L.append("# The paper's experiment, reproduced: which ball radius gives the best surface")
    L.append("")
    L.append(f"*This page is written by `{cmd}` (generated {time.strftime('%Y-%m-%d %H:%M')}, "
             f"{results['seconds']['total']:.0f} s on this machine). Do not edit it by hand: rerun "
             f"the command with `--force`.*")
    L.append("")
    L.append("Koyuncu & Küllü (Section 6, Table 1, Figures 11 and 12) scan a pencil holder with two "
             "cameras and run Ball-Pivoting with r = c·d for c = 1, 1.5, …, 4 in two sets: "
             "**(a)** on the averaged cloud P′ with r = c·d(P′), and **(b)** on the plain union "
             "P = P1 ∪ P2 with r = c·d(P). They find that set (a) with c = 2.5 gives the best surface "
             "and that set (b) reconstructs very little. We run both sets on one virtual scan and "
             "measure every mesh against the true surface (see [paper.md](paper.md) for how we read "
             "the paper, [averaging.md](averaging.md) for the averaging).")
    L.append("")
    L.append("## The scan")
    L.append("")
    scan_desc = (f"reused from `{s['scan']}`" if "scan" in s else
                 f"{s.get('steps')} steps × 2 cameras × {s.get('width')}×{s.get('height')}, seed {s.get('seed')}")
    L.append(f"Object: {results['object']['source']}, {size:.0f} mm, true area "
             f"{results['object']['true_area_mm2']:.0f} mm² ({results['object']['rule']}). Scan: {scan_desc}.")
    L.append("")
    L.append("| quantity | ours | paper |")
    L.append("|---|---|---|")
    L.append(f"| points in P1, P2, P | {pts['P1']}, {pts['P2']}, {pts['P']} | 34447, 33593, 68040 |")
    L.append(f"| d(P1), d(P2) (mm) | {d['P1']:.6g}, {d['P2']:.6g} | 4.62789e-2, 4.80166e-2 |")
    L.append(f"| d(P) of the union (mm) | {d['P']:.6g} | 4.49917e-2 |")
    L.append(f"| region size s = min d(P_i) (mm) | {results['region_size']:.6g} | (equation lost) |")
    L.append(f"| points in P′ | {pts['P_prime']} | (not reported) |")
    L.append(f"| d(P′) = 2·min d(P_i), the paper's estimate (mm) | {d['P_prime_estimate']:.6g} | 9.25578e-2 |")
    L.append(f"| d(P′) measured on P′ (mm) | {d['P_prime_measured']:.6g} | (not reported) |")
    L.append("")
    uses = "the paper's estimate 2·min d(P_i)" if d["set_a_uses"] == "estimate" else "d(P′) measured on P′"
    L.append(f"Set (a) uses {uses} (`--measured-d` switches). The measured d(P′) is about half the "
             f"estimate: along one laser line the points are {d['P1']:.3g} mm apart, and averaging "
             f"merges the two cameras' copies of a point without thinning the line; so set (a) with "
             f"the measured d and constant 2c is set (a) with the estimate and constant c. The paper's "
             f"Table 1 radii, for scale: set (a) {paper.r_reduced[0]:.4g} … {paper.r_reduced[-1]:.4g}, "
             f"set (b) {paper.r_union[0]:.4g} … {paper.r_union[-1]:.4g} (paper's units).")
    L.append("")
    L.append("## Results")
    L.append("")
    L.append(f"\"Covered area\" is the mesh's area over the true surface's area. \"Truth within 0.5 %\" is "
             f"the share of {results['rows'][0]['distance']['samples']} seeded samples of the true surface "
             f"that lie within {rows[0]['distance']['cover_tol_mm']:.2g} mm (0.5 % of the object size) of "
             f"the mesh; it over-counts a mesh of thin strips (a strip covers the samples beside it too), "
             f"so the area is the measure we rank by. The true surface includes the underside and most of "
             f"the inside of the cup, which no camera sees, so no mesh can cover 100 %. Distances are "
             f"sampled (mesh→truth: points on the mesh to the true surface; truth→mesh: the reverse); "
             f"\"–\" and \"∞\" mark an empty mesh.")
    L.append("")
    L.extend(_table(rows, size))
    L.append("")
    L.append(f"![sets (a) and (b), c = 1 … 4]({grid_rel})")
    L.append("")
    L.append("*Like the paper's Figures 11 (set a) and 12 (set b): each mesh from the same view; grey is the "
             "outside of the surface, orange its back side, seen through holes.*")
    L.append("")
    L.append("## Findings")
    L.append("")
    area = lambda r: r["area_fraction"]  # noqa: E731
    if best:
        bd = best["distance"]
        L.append(f"- **Best c of set (a): c = {best['c']:g}** (r = {best['r']:.4g} mm): "
                 f"{100 * area(best):.1f} % of the true area covered ({100 * cov(best):.1f} % of the true "
                 f"surface within {bd['cover_tol_mm']:.2g} mm of the mesh), {best['faces']} faces, "
                 f"{best['holes']} boundary loops, mesh→truth mean {bd['mesh_to_truth']['mean']:.3g} mm, RMS "
                 f"{bd['mesh_to_truth']['rms']:.3g} mm, Hausdorff {bd['mesh_to_truth']['hausdorff']:.3g} mm "
                 f"({100 * bd['mesh_to_truth']['hausdorff'] / size:.2f} % of the object size). Rule, fixed "
                 f"before the run: the largest covered area among the meshes of set (a) whose mesh→truth "
                 f"Hausdorff distance is under 1 % of the object size; areas within 0.1 percentage point "
                 f"are equal and the smaller c wins.")
        lo_a, hi_a = min(area(r) for r in a), max(area(r) for r in a)
        rms = [r["distance"]["mesh_to_truth"]["rms"] for r in a if r["distance"]["mesh_to_truth"]]
        loops = {r["c"]: r["holes"] for r in a}
        fewest = min(loops, key=lambda c: (loops[c], c))
        L.append(f"- Across set (a) the covered area ranges from {100 * lo_a:.1f} % to {100 * hi_a:.1f} %, "
                 f"the RMS distance to the surface from {min(rms):.3g} to {max(rms):.3g} mm, the boundary "
                 f"loops from {min(loops.values())} (c = {fewest:g}) to {max(loops.values())}.")
        if hi_a - lo_a < 0.02:
            L.append(f"  The covered area is flat across c (within {100 * (hi_a - lo_a):.1f} percentage "
                     f"points): on this scan every c of the range bridges the laser lines (see the last "
                     f"findings), so the best c wins by a small margin and the choice hardly matters here.")
        paper_row = next((r for r in a if r["c"] == 2.5), None)
        if best["c"] == 2.5:
            L.append("  The best c is the paper's c = 2.5.")
        elif paper_row:
            L.append(f"  The paper's c = 2.5: {100 * area(paper_row):.1f} % covered, {paper_row['holes']} "
                     f"boundary loops, RMS {paper_row['distance']['mesh_to_truth']['rms']:.3g} mm, Hausdorff "
                     f"{paper_row['distance']['mesh_to_truth']['hausdorff']:.3g} mm.")
    else:
        L.append("- No mesh of set (a) meets the accuracy rule (mesh→truth Hausdorff < 1 % of the object size).")
    pairs = [(ra, rb) for ra in a for rb in b if ra["c"] == rb["c"]]
    per_c = "; ".join(f"c = {ra['c']:g}: {100 * area(ra):.1f} % vs {100 * area(rb):.1f} %" for ra, rb in pairs)
    far = [ra["c"] for ra, rb in pairs if area(ra) >= 2 * area(rb) and area(ra) - area(rb) >= 0.05]
    neither = [ra["c"] for ra, rb in pairs if max(area(ra), area(rb)) < 0.01]
    if len(far) == len(pairs):
        L.append(f"- **Set (a) covers far more of the surface than set (b) at every c**, as in the paper "
                 f"(covered area, (a) vs (b): {per_c}).")
    else:
        cs = lambda xs: ", ".join(f"{c:g}" for c in xs) or "none"  # noqa: E731
        L.append(f"- Set (a) covers far more than set (b) (at least twice the area and 5 percentage "
                 f"points more) at c = {cs(far)}; neither set covers 1 % at c = {cs(neither)}; so the "
                 f"paper's finding holds at c = {cs(far)} only (covered area, (a) vs (b): {per_c}).")
    L.append(f"- Why: d(P) of the union is {d['P']:.3g} mm, {d['P1'] / d['P']:.1f}× smaller than d(P1) = "
             f"{d['P1']:.3g} mm. Both cameras see the same laser line, so almost every point has a twin "
             f"from the other camera a few hundredths of a millimetre away (the paper's explanation: "
             f"d(P) \"is a poor indication of point distances\"). In the paper d(P) was only "
             f"{100 * (1 - 4.49917 / 4.62789):.0f} % smaller than d(P1); here the effect is much stronger.")
    gap = 2 * 3.141592653589793 * 40.0 / s["steps"] if s.get("steps") else None
    if gap:
        L.append(f"- The spacing the ball must bridge is the distance between laser lines: with "
                 f"{s['steps']} steps about {gap:.2f} mm on the 40 mm wall, against {d['P1']:.3g} mm "
                 f"between points along a line. A ball of diameter 2r > {gap:.2f} mm needs c > "
                 f"{gap / (2 * d['P_prime_estimate']):.2g} in set (a) and c > {gap / (2 * d['P']):.0f} "
                 f"in set (b); below that BPA only makes strips along single lines (set (b) at c = "
                 f"{b[-1]['c']:g}: {b[-1]['faces']} faces in {b[-1]['holes']} boundary loops). With fewer "
                 f"steps the lines are farther apart and small c fails in set (a) too (see "
                 f"[accuracy.md](accuracy.md)).")
    L.append(f"- {100 * (1 - max(cov(r) for r in a)):.0f} % of the true surface is farther than "
             f"{rows[0]['distance']['cover_tol_mm']:.2g} mm from every mesh of set (a). It includes the "
             f"underside (on the platform), most of the inside of the cup and the inner bottom, which no "
             f"camera sees; so the truth→mesh Hausdorff distance is at least "
             f"{min(r['distance']['truth_to_mesh']['hausdorff'] for r in a):.3g} mm for every c, and only "
             f"the mesh→truth direction can meet a 1 % target.")
    L.append("")
    L.append(f"Raw numbers: `results.json` in the `--out` folder (default `./experiment`), with the scan. "
             f"Reproduce (the virtual scan is deterministic): `{cmd} --force`.")
    L.append("")
    return "\n".join(L)
