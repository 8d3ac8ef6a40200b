"""The paper's ball-radius experiment (Koyuncu & Küllü, Section 6, Table 1, Figures 11 and 12).

Set (a): Ball-Pivoting on the averaged cloud P' with r = c · d(P'); set (b): on the plain union
P = P1 ∪ P2 with r = c · d(P); c = 1, 1.5, ..., 4. :func:`radius_experiment` makes and measures
every mesh of one scan; :func:`results_table`, :func:`render_grid` and :func:`results_page`
turn the rows into what ``bpa experiment`` writes (docs/experiment.md and its picture grid).
"""
from __future__ import annotations

import time

import numpy as np

from averaging import PAPER_C, paper_table_1
from bpa import reconstruct
from bpa.app._checks import d_choice, positive_float, positive_int
from bpa.app.pipeline import average, say
from bpa.app.preview import render, tile
from bpa.app.report import mesh_report
from bpa.spacing import mean_spacing, spatial_tree
from triangulation import CameraPoints

__all__ = ["radius_experiment", "best_of_set_a", "results_table", "render_grid",
           "save_grid", "results_page"]

_TILE = (210, 250)  # width, height of one picture in the grid


def radius_experiment(clouds, normals, truth, *, cs=PAPER_C, d: str = "estimate", method=None,
                      samples: int = 10_000, seed: int = 0, keep_meshes: bool = False,
                      progress: bool = False) -> dict:
    """The paper's experiment sets (a) and (b) on one scan (Koyuncu & Küllü, Section 6, Table 1).

    Set (a): BPA on the averaged cloud P' with r = c · d(P'); set (b): BPA on the plain union
    P = P1 ∪ P2 with r = c · d(P), for every c in ``cs``. Each mesh is measured against the truth
    (:func:`bpa.app.report.mesh_report`).

    Parameters
    ----------
    clouds : sequence of (n_i, 3) float64 or triangulation.CameraPoints
    normals : sequence of (n_i, 3) float64
        Per-point normals (the scan's, facing the camera).
    truth : trimesh.Trimesh
    cs : sequence of float
        The constants c (default the paper's 1, 1.5, ..., 4).
    d : {"estimate", "measured"}
        d(P') of set (a): the paper's 2 · min d(P_i) (default) or measured on P'.
    method : str, optional
        Averaging method.
    samples, seed : int
        Surface samples per direction for the distances.
    keep_meshes : bool
        Keep every mesh in the rows (``"mesh"``), e.g. to render them.
    progress : bool
        Print a line per mesh (stderr).

    Returns
    -------
    dict
        ``d`` (d(P1), d(P2), d(P), d(P') estimate and measured), ``points`` (|P1|, |P2|, |P|,
        |P'|), ``averaged`` (the AveragedCloud), ``rows``: one dict per (set, c) with ``set``,
        ``c``, ``r``, :func:`~bpa.app.report.mesh_report`'s numbers and ``seconds``.
    """
    d = d_choice(d)
    cs = [positive_float("cs", x) for x in cs]
    if not cs:
        raise ValueError("cs must hold at least one constant c")
    if normals is None or len(normals) != len(clouds):
        raise ValueError("normals must hold one (n_i, 3) array per cloud")
    samples = positive_int("samples", samples, 100)
    pts = [np.asarray(x.points if isinstance(x, CameraPoints) else x, dtype=np.float64) for x in clouds]
    av = average(pts, normals, method=method)
    union = np.concatenate(pts)
    union_normals = np.concatenate([np.asarray(n, np.float64) for n in normals])
    # One tree per cloud: d(P) and the empty-ball checks of all seven meshes on it share it.
    union_tree = spatial_tree(union)
    d_union = float(mean_spacing(union, tree=union_tree))
    d_a = float(av.d_estimate if d == "estimate" else av.d_measured)
    sets = (("a", av.points, av.normals, d_a, spatial_tree(av.points)),
            ("b", union, union_normals, d_union, union_tree))
    rows = []
    for name, cloud, nrm, dval, tree in sets:
        for c in cs:
            r = c * dval
            say(progress, f"set ({name}) c = {c:g}: r = {r:.4g} mm on {len(cloud)} points")
            t = time.perf_counter()
            m = reconstruct(cloud, float(r), normals=nrm)
            row = {"set": name, "c": c, "r": float(r), "seconds": time.perf_counter() - t}
            row.update(mesh_report(m, truth, samples=samples, seed=seed, tree=tree))
            if keep_meshes:
                row["mesh"] = m
            rows.append(row)
    return {"d": {**{f"P{i + 1}": float(x) for i, x in enumerate(av.d_clouds)}, "P": d_union,
                  "P_prime_estimate": float(av.d_estimate), "P_prime_measured": float(av.d_measured),
                  "set_a_uses": d},
            "points": {**{f"P{i + 1}": len(p) for i, p in enumerate(pts)}, "P": len(union),
                       "P_prime": int(len(av.points))},
            "region_size": float(av.region_size), "averaged": av, "rows": rows}


def best_of_set_a(rows: list):
    """Set (a)'s best row of :func:`radius_experiment` (None when no mesh is accurate).

    The best c: the largest covered area (mesh area / true area) among the meshes whose
    mesh->truth Hausdorff distance is under 1 % of the object size (an accurate surface); areas
    within 0.1 percentage point of each other count as equal, and then the smaller c wins.
    """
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


def results_table(rows: list) -> list:
    """The Markdown table of the rows, one line each after the header."""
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


def render_grid(rows: list, truth) -> np.ndarray:
    """The picture grid: every mesh of the rows from one view, set (a) above set (b).

    Parameters
    ----------
    rows : list of dict
        :func:`radius_experiment`'s rows, with their meshes (``keep_meshes=True``).
    truth : trimesh.Trimesh
        Its bounding box frames every picture.

    Returns
    -------
    (H, W, 3) uint8
    """
    bounds = truth.bounds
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


def save_grid(image: np.ndarray, path) -> None:
    """Write the grid as a PNG of 128 colours."""
    from PIL import Image  # Pillow loads only when a grid is written

    # 128 colours keep the grid small (< 500 KB) and look the same on shaded grey surfaces
    Image.fromarray(image).quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)




def results_page(results: dict, rows: list, best, *, grid: str, command: str) -> str:
    """The results page (Markdown) of the experiment.

    Parameters
    ----------
    results : dict
        What ``results.json`` holds (``object``, ``settings``, ``d``, ``points``,
        ``region_size``, ``rows``, ``seconds``).
    rows : list of dict
        :func:`radius_experiment`'s rows.
    best : dict or None
        :func:`best_of_set_a`.
    grid : str
        Path of the picture grid, relative to the page.
    command : str
        The command line that reproduces the page.

    Returns
    -------
    str
    """
    lines = (_page_intro(results, command) + _page_scan(results) + _page_results(results, rows, grid)
             + _page_findings(results, rows, best))
    lines.append(f"Raw numbers: `results.json` in the `--out` folder (default `./experiment`), with the scan. "
                 f"Reproduce (the virtual scan is deterministic): `{command} --force`.")
    lines.append("")
    return "\n".join(lines)


def _page_intro(results: dict, cmd: str) -> list:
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
    return L


def _page_scan(results: dict) -> list:
    d, pts = results["d"], results["points"]
    size = results["object"]["size_mm"]
    paper = paper_table_1()
    s = results["settings"]
    L = []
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
    return L


def _page_results(results: dict, rows: list, grid_rel: str) -> list:
    L = []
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
    L.extend(results_table(rows))
    L.append("")
    L.append(f"![sets (a) and (b), c = 1 … 4]({grid_rel})")
    L.append("")
    L.append("*Like the paper's Figures 11 (set a) and 12 (set b): each mesh from the same view; grey is the "
             "outside of the surface, orange its back side, seen through holes.*")
    L.append("")
    return L


def _page_findings(results: dict, rows: list, best) -> list:
    d = results["d"]
    size = results["object"]["size_mm"]
    a = [r for r in rows if r["set"] == "a"]
    b = [r for r in rows if r["set"] == "b"]
    cov = lambda r: r["distance"]["covered_fraction"]  # noqa: E731
    s = results["settings"]
    L = []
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
    return L
