"""Unit tests of the front door's pipeline (radius, stages), its report (edges, distances) and
bpa.app.preview."""
from __future__ import annotations

import doctest
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from bpa import reconstruct
from bpa.app import pipeline as P
from bpa.app import preview, report
from bpa.app.preview import render, save_preview, tile
from bpa.audit import edge_report
from bpa.radii import ResolutionWarning


# The placement rule (hardware.place_object) is tested with the rest of hardware, in
# test_virtual_rig.py.

# ---------------------------------------------------------------- edges and distances

def test_edge_report_closed_and_open_meshes():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    rep = edge_report(sphere.faces)
    assert rep == {"faces": len(sphere.faces), "boundary_edges": 0, "non_manifold_edges": 0,
                   "misoriented_edges": 0, "holes": 0}
    # Remove two faces far apart: two holes of three boundary edges each.
    far = int(np.argmin(sphere.triangles_center @ sphere.triangles_center[0]))
    keep = np.setdiff1d(np.arange(len(sphere.faces)), [0, far])
    rep = edge_report(sphere.faces[keep])
    assert rep["boundary_edges"] == 6 and rep["holes"] == 2


def test_edge_report_finds_flipped_and_non_manifold_faces():
    f = np.array([[0, 1, 2], [0, 2, 3]])
    assert edge_report(f)["misoriented_edges"] == 0
    assert edge_report(np.array([[0, 1, 2], [0, 3, 2]]))["misoriented_edges"] == 1
    fan = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    assert edge_report(fan)["non_manifold_edges"] == 1
    assert edge_report(np.zeros((0, 3), int))["faces"] == 0


def test_report_of_a_perfect_and_a_shifted_reconstruction():
    truth = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    rep = report.mesh_report(truth, truth, samples=2000)
    assert rep["distance"]["mesh_to_truth"]["hausdorff"] < 1e-9
    assert rep["distance"]["truth_to_mesh"]["hausdorff"] < 1e-9
    assert rep["acceptance"]["symmetric"] and rep["holes"] == 0
    assert rep["area_fraction"] == pytest.approx(1.0)
    shifted = truth.copy()
    shifted.apply_translation((0.0, 2.0, 0.0))  # 2 mm off: 2.5 % of the 80 mm sphere
    rep = report.mesh_report(shifted, truth, samples=2000)
    h = rep["distance"]["mesh_to_truth"]["hausdorff"]
    assert 1.8 < h <= 2.0 + 1e-6
    assert not rep["acceptance"]["mesh_to_truth"]


def test_truth_to_mesh_sees_missing_surface():
    truth = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    top = truth.triangles_center[:, 1] > 0
    half = trimesh.Trimesh(truth.vertices, truth.faces[top], process=False)
    rep = report.mesh_report(half, truth, samples=4000)
    assert rep["distance"]["mesh_to_truth"]["hausdorff"] < 1e-6
    # the far pole of the missing half is 40*sqrt(2) from the rim
    assert rep["distance"]["truth_to_mesh"]["hausdorff"] > 40.0
    assert 0.4 < rep["distance"]["covered_fraction"] < 0.6
    assert rep["acceptance"]["mesh_to_truth"] and not rep["acceptance"]["truth_to_mesh"]


def test_point_to_mesh_matches_trimesh():
    m = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(300, 3)) * 8
    _, ref, _ = trimesh.proximity.closest_point(m, q)
    np.testing.assert_allclose(report._point_to_mesh(q, np.asarray(m.triangles), k=32), ref, atol=1e-9)


# ---------------------------------------------------------------- radius and BPA

class _Av:  # the two attributes paper_radius reads
    d_estimate = 0.2
    d_measured = 0.1


def test_paper_radius_estimate_and_measured():
    assert P.paper_radius(_Av(), 2.5) == pytest.approx(0.5)
    assert P.paper_radius(_Av(), 2.5, d="measured") == pytest.approx(0.25)
    with pytest.raises(ValueError, match="d must be"):
        P.paper_radius(_Av(), 2.5, d="mean")
    with pytest.raises(ValueError, match="c must be a positive"):
        P.paper_radius(_Av(), -1)


def test_average_then_mesh_from_cloud_on_two_noisy_samples():
    truth = trimesh.creation.icosphere(subdivisions=5, radius=40.0)
    rng = np.random.default_rng(1)
    clouds, normals = [], []
    for seed in (1, 2):
        pts, fi = trimesh.sample.sample_surface_even(truth, 6000, seed=seed)
        clouds.append(pts + rng.normal(scale=0.02, size=pts.shape))
        normals.append(truth.face_normals[fi])
    av = P.average(clouds, normals)
    assert av.counts.sum(axis=0).tolist() == [len(c) for c in clouds]
    mesh = P.mesh_from_cloud(av, c=2.5)
    assert mesh.stats.radii[0] == pytest.approx(2.5 * av.d_estimate)
    rep = report.mesh_report(mesh, truth, samples=5000)
    assert rep["non_manifold_edges"] == 0 and rep["misoriented_edges"] == 0
    assert rep["distance"]["mesh_to_truth"]["hausdorff"] < 0.01 * 80
    assert rep["area_fraction"] > 0.9


def test_average_and_mesh_from_cloud_reject_bad_input():
    with pytest.raises(ValueError, match="at least one cloud"):
        P.average([])
    with pytest.raises(ValueError, match="radius must be a positive"):
        P.mesh_from_cloud(np.random.default_rng(0).random((10, 3)), radius=-1.0)


@pytest.mark.parametrize("kw, match", [
    (dict(steps=0), "steps must be an integer >= 1"),
    (dict(steps=2.5), "steps must be an integer"),
    (dict(c=0), "c must be a positive"),
    (dict(d="other"), "d must be 'estimate' or 'measured'"),
    (dict(samples=5), "samples must be an integer >= 100"),
    (dict(color_pass=1), "color_pass must be True or False"),
])
def test_scan_to_mesh_validates_before_work(kw, match):
    with pytest.raises(ValueError, match=match):
        P.scan_to_mesh(**kw)


def test_scan_to_mesh_refuses_a_finished_demo(tmp_path):
    (tmp_path / "report.json").write_text("{}")
    with pytest.raises(FileExistsError, match="finished demo"):
        P.scan_to_mesh(steps=4, out=tmp_path)
    (tmp_path / "report.json").unlink()
    (tmp_path / "mesh.ply").write_text("x")
    with pytest.raises(FileExistsError, match="earlier run"):
        P.scan_to_mesh(steps=4, out=tmp_path)


def test_scan_to_mesh_without_out_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = P.scan_to_mesh(steps=24, width=160, height=120, samples=500, preview=False)
    assert res.paths == {} and list(tmp_path.iterdir()) == []
    assert res.mesh.n_faces > 100
    assert res.report["scan"]["points_total"] == sum(len(c) for c in res.clouds)
    assert res.radius == pytest.approx(2.5 * res.averaged.d_estimate)


# ---------------------------------------------------------------- resolution and auto radii

_COARSE = dict(width=160, height=120, samples=2000, preview=False)


def test_auto_radius_changes_nothing_where_the_papers_ball_bridges_the_lines():
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResolutionWarning)   # lines close enough: no warning
        plain = P.scan_to_mesh(steps=32, **_COARSE)
        auto = P.scan_to_mesh(steps=32, radius="auto", **_COARSE)
    # the paper's ball last (after the crease ball, which bridges these lines too), nothing larger
    assert plain.radii == auto.radii and plain.radii[-1] == pytest.approx(2.5 * plain.averaged.d_estimate)
    np.testing.assert_array_equal(auto.mesh.faces, plain.mesh.faces)
    assert plain.report["resolution"]["check"]["warning"] is None
    assert auto.report["ball"]["rule"].startswith("auto")


def test_auto_radius_meshes_a_scan_whose_lines_the_papers_ball_cannot_bridge():
    with pytest.warns(ResolutionWarning, match=r"--steps \d+"):
        plain = P.scan_to_mesh(steps=12, **_COARSE)
    auto = P.scan_to_mesh(steps=12, radius="auto", **_COARSE)
    fine = P.scan_to_mesh(steps=48, **_COARSE)
    covered = {k: r.report["distance"]["covered_fraction"] for k, r in
               (("plain", plain), ("auto", auto), ("fine", fine))}
    assert covered["plain"] < 0.01 and covered["auto"] > 0.5 * covered["fine"], covered
    assert len(auto.radii) > 2 and auto.radii[0] == pytest.approx(plain.radius)
    assert list(auto.mesh.stats.radii) == list(auto.radii)
    assert auto.report["resolution"]["check"]["ball_bridges"]
    assert auto.report["resolution"]["check"]["normals_k"] > 16
    rep = report.mesh_report(auto.mesh, auto.truth, samples=2000)
    assert rep["non_manifold_edges"] == 0 and rep["misoriented_edges"] == 0


def _crease_reference(gap, spacing, d, c):
    """The crease ball written out: 1.5 d where it is below c d and reaches across the line gap."""
    r = 1.5 * d
    reach = 0.5 * np.sqrt(gap ** 2 + spacing ** 2)
    return r if (r < c * d and r >= reach) else None


@pytest.mark.parametrize("gap", [0.3, 0.63, 0.9, 1.2, 1.26, 2.5])
@pytest.mark.parametrize("d, c", [(0.4, 2.5), (0.4, 1.5), (0.8, 2.5), (0.4, 4.0)])
def test_crease_radius_is_the_smaller_ball_where_it_bridges_the_lines(gap, d, c):
    res = SimpleNamespace(line_gap_mm=gap, line_spacing_mm=0.18)
    got, want = P.crease_radius(res, d, c), _crease_reference(gap, 0.18, d, c)
    assert (got is None) == (want is None) and (got is None or got == pytest.approx(want))


def test_crease_radius_without_measured_lines_and_bad_input():
    assert P.crease_radius(None, 0.4) is None
    assert P.crease_radius(SimpleNamespace(line_gap_mm=0.0, line_spacing_mm=0.18), 0.4) is None
    assert P.crease_radius(SimpleNamespace(line_gap_mm=0.6, line_spacing_mm=float("nan")), 0.4) is None
    with pytest.raises(ValueError, match="d must be a positive"):
        P.crease_radius(None, 0.0)
    with pytest.raises(ValueError, match="c must be a positive"):
        P.crease_radius(None, 0.4, c=-1.0)
    with pytest.raises(ValueError, match="radius must be a positive number or 'auto' or 'paper', got 'small'"):
        P.scan_to_mesh(steps=4, radius="small")


def test_the_crease_ball_goes_first_where_it_bridges_and_paper_keeps_the_one_ball():
    # 64 steps at 160x120: lines 3.9 mm apart, points 1.5 mm apart along them, d(P') about 2.9 mm
    default = P.scan_to_mesh(steps=64, **_COARSE)
    paper = P.scan_to_mesh(steps=64, radius="paper", **_COARSE)
    d = default.averaged.d_estimate
    assert default.radii == pytest.approx((1.5 * d, 2.5 * d)) and default.radius == default.radii[0]
    assert list(default.mesh.stats.radii) == list(default.radii)
    assert default.report["ball"]["rule"].startswith("r = 1.5 * d(P') first")
    assert paper.radii == (paper.radius,) and paper.radius == pytest.approx(2.5 * d)
    assert paper.report["ball"]["rule"].startswith("r = c * d(P')")
    # "paper" is the paper's one ball on the same kept points, bit for bit
    av, limit = paper.averaged, paper.report["averaging"]["max_sigma"]["mm"]
    alone = reconstruct(av.points, paper.radius, normals=av.normals, sigma=av.sigma, max_sigma=limit)
    np.testing.assert_array_equal(paper.mesh.faces, alone.faces)
    assert not np.array_equal(default.mesh.faces, paper.mesh.faces)
    # every guarantee holds with two balls, and the smaller one loses no coverage
    r = default.report
    assert r["mesh"]["non_manifold_edges"] == 0 and r["mesh"]["misoriented_edges"] == 0
    assert r["mesh"]["empty_ball"]["checked"] > 1000 and r["mesh"]["empty_ball"]["violations"] == 0
    assert r["distance"]["covered_fraction"] >= paper.report["distance"]["covered_fraction"] - 0.01


def test_mesh_from_cloud_takes_auto_radii_measured_on_the_cloud():
    lines = np.array([(x, y, 0.0) for x in np.arange(0.0, 40.0, 4.0) for y in np.arange(0.0, 30.0, 0.5)])
    up = np.tile([0.0, 0.0, 1.0], (len(lines), 1))
    paper = P.mesh_from_cloud(lines, normals=up)
    auto = P.mesh_from_cloud(lines, normals=up, radius="auto")
    assert paper.n_faces == 0 and auto.n_faces == 2 * (10 - 1) * (60 - 1)   # every cell, twice
    assert auto.stats.radii[0] == pytest.approx(paper.stats.radii[0])
    with pytest.raises(ValueError, match="radius must be a positive number or 'auto'"):
        P.mesh_from_cloud(lines, radius="large")


# ---------------------------------------------------------------- preview

def test_render_draws_the_mesh_and_the_back_side_differently():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    img = render(box.vertices, box.faces, width=80, height=60, supersample=1)
    assert img.shape == (60, 80, 3) and img.dtype == np.uint8
    bg = render(box.vertices, np.zeros((0, 3), int), width=80, height=60, supersample=1)
    assert (np.abs(img.astype(int) - bg).sum(axis=2) > 30).mean() > 0.2  # the box covers the middle
    inside_out = render(box.vertices, box.faces[:, ::-1], width=80, height=60, supersample=1)
    # seen from outside, an inverted box shows its back side: orange, red > blue
    centre = inside_out[30, 40].astype(int)
    assert centre[0] > centre[2] + 40
    centre = img[30, 40].astype(int)
    assert centre[2] >= centre[0]


def test_render_rejects_bad_input():
    with pytest.raises(ValueError, match="vertices must have shape"):
        render(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="faces index vertices"):
        render(np.zeros((3, 3)), [[0, 1, 3]])
    with pytest.raises(ValueError, match="width must be an integer"):
        render(np.zeros((3, 3)), [[0, 1, 2]], width=4)


def test_save_preview_and_tile(tmp_path):
    box = trimesh.creation.box()
    path = save_preview(box, tmp_path / "p.png", title="box", width=64, height=48)
    from PIL import Image

    assert Image.open(path).size == (64, 48)
    with pytest.raises(FileExistsError, match="exists"):
        save_preview(box, path)
    with pytest.raises(ValueError, match="must end in .png"):
        save_preview(box, tmp_path / "p.jpg")
    im = np.zeros((10, 20, 3), np.uint8)
    grid = tile([im] * 5, 3, pad=2)
    assert grid.shape == (2 * 10 + 3 * 2, 3 * 20 + 4 * 2, 3)


def test_empty_ball_check_finds_a_point_inside_a_ball():
    import bpa

    g = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0), [0.0]), -1).reshape(-1, 3)
    mesh = bpa.reconstruct(g, 0.8, normals=np.tile([0.0, 0.0, 1.0], (len(g), 1)))
    ok = report.empty_ball_check(mesh)
    assert ok == {"checked": mesh.n_faces, "violations": 0, "no_ball": 0}
    # a point just above the middle of the first face sits inside its ball (on the normal side)
    f0 = mesh.faces[0]
    extra = g[f0].mean(axis=0) + [0.0, 0.0, 0.3]
    bad = bpa.Mesh(np.vstack([g, extra]), mesh.faces[:1], np.vstack([mesh.normals, [0, 0, 1.0]]),
                   mesh.stats, mesh.face_radius[:1])
    assert report.empty_ball_check(bad)["violations"] == 1
    # a radius smaller than the circumradius: no ball at all
    tiny = bpa.Mesh(g, mesh.faces[:1], mesh.normals, mesh.stats, np.array([0.1]))
    assert report.empty_ball_check(tiny)["no_ball"] == 1


@pytest.mark.parametrize("module", [report, preview])
def test_front_door_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted > 0
