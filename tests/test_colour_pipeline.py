"""Colour at the front door: the pipeline carries the cameras' colours into the averaged cloud,
the mesh, its files and the preview, and the report measures them against the truth."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from bpa.app import pipeline as P
from bpa.app import report
from bpa.app.preview import DISPLAY_LEVEL, FRONT_COLOUR, MAX_DISPLAY_GAIN, render, save_preview
from bpa.colour import linear_to_srgb, srgb_to_linear
from bpa.io import read_points, write_points
from naive_colour import naive_delta_e_2000, naive_lab, naive_lab_of_linear


def _grid(n=12):
    g = np.stack(np.meshgrid(np.arange(float(n)), np.arange(float(n)), [0.0]), -1).reshape(-1, 3)
    return g, np.tile([0.0, 0.0, 1.0], (len(g), 1))


# ---------------------------------------------------------------- the colour report

def test_color_report_matches_a_naive_ciede2000_and_counts_vertices_without_colour():
    rng = np.random.default_rng(3)
    measured = rng.integers(0, 256, size=(40, 3)).astype(np.uint8)
    truth = rng.random((40, 3))
    valid = rng.random(40) > 0.2
    used = np.arange(5, 40)
    rep = report.color_report(measured, truth, color_valid=valid, vertices=used)
    judged = [i for i in used if valid[i]]
    ref = np.array([naive_delta_e_2000(naive_lab(measured[i]), naive_lab_of_linear(truth[i]))
                    for i in judged])
    assert rep["vertices"] == 35 and rep["with_color"] == len(judged)
    assert rep["without_color"] == 35 - len(judged) > 0
    de = rep["delta_e00"]
    assert de["mean"] == pytest.approx(ref.mean(), rel=1e-9)
    assert de["max"] == pytest.approx(ref.max(), rel=1e-9)
    assert de["p95"] == pytest.approx(np.quantile(ref, 0.95), rel=1e-9)
    assert rep["meets_target"] is False  # random colours are far from random truths


def test_color_report_of_the_truth_itself_meets_the_target():
    rng = np.random.default_rng(4)
    truth = rng.random((50, 3))
    rep = report.color_report(linear_to_srgb(truth, dtype=np.uint8), truth)
    # 8-bit rounding only: well under one just-noticeable difference
    assert rep["delta_e00"]["max"] < 1.0 and rep["meets_target"] is True
    assert rep["without_color"] == 0
    # float colours (8-bit / 255, as bpa.Mesh.colors) give the same numbers as uint8
    as_float = report.color_report(linear_to_srgb(truth, dtype=np.uint8) / 255.0, truth)
    assert as_float["delta_e00"] == rep["delta_e00"]


def test_color_report_without_any_colour_has_no_statistics():
    rep = report.color_report(np.zeros((3, 3), np.uint8), np.zeros((3, 3)), color_valid=np.zeros(3, bool))
    assert rep["delta_e00"] is None and rep["without_color"] == 3 and rep["meets_target"] is False


@pytest.mark.parametrize("kw, err, match", [
    (dict(colors=np.zeros((3, 3), np.uint8), truth=np.zeros((4, 3))), ValueError, r"truth must have shape \(3, 3\)"),
    (dict(colors=np.zeros((3, 3), np.uint8), truth=np.zeros((3, 3), np.uint8)), TypeError, "truth must be float"),
    (dict(colors=np.zeros(3, np.uint8), truth=np.zeros((3, 3))), ValueError, "colors must have shape"),
    (dict(colors=np.zeros((3, 3), np.uint8), truth=np.zeros((3, 3)), color_valid=np.ones(3)), TypeError,
     "color_valid must be"),
    (dict(colors=np.zeros((3, 3), np.uint8), truth=np.zeros((3, 3)), vertices=np.array([0, 3])), ValueError,
     "vertices must index 0..2"),
    (dict(colors=np.full((3, 3), 1.5), truth=np.zeros((3, 3))), ValueError, "srgb"),
])
def test_color_report_rejects_bad_input(kw, err, match):
    with pytest.raises(err, match=match):
        report.color_report(**kw)


# ---------------------------------------------------------------- the preview

def _square():
    v = np.array([[-1.0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_render_shades_the_surface_with_its_vertex_colours():
    v, f = _square()
    red = np.tile(np.array([[200, 30, 30]], np.uint8), (4, 1))
    img = render(v, f, colors=red, azimuth=0.0, elevation=0.0, width=40, height=40, supersample=1)
    plain = render(v, f, azimuth=0.0, elevation=0.0, width=40, height=40, supersample=1)
    centre, grey = img[20, 20].astype(int), plain[20, 20].astype(int)
    assert centre[0] > centre[1] + 80 and centre[0] > centre[2] + 80
    # the shade is the uncoloured one's: red's linear intensity, brightened to the display level,
    # times the same light
    shade = srgb_to_linear(grey / 255.0)[2] / FRONT_COLOUR[2]
    linear = srgb_to_linear(red[0])
    gain = DISPLAY_LEVEL / linear.max()
    expect = linear_to_srgb(np.clip(linear * gain * shade, 0, 1), dtype=np.uint8)
    np.testing.assert_allclose(centre, expect, atol=2)
    # float colours (bpa.Mesh.colors) draw the same as 8-bit ones
    same = render(v, f, colors=red / 255.0, azimuth=0.0, elevation=0.0, width=40, height=40, supersample=1)
    np.testing.assert_array_equal(img, same)
    # vertices without colour are drawn as an uncoloured surface
    none = render(v, f, colors=red, color_valid=np.zeros(4, bool), azimuth=0.0, elevation=0.0,
                  width=40, height=40, supersample=1)
    np.testing.assert_array_equal(none, plain)


def test_render_brightens_dark_colours_by_one_gain_and_never_darkens():
    v, f = _square()
    kw = dict(azimuth=0.0, elevation=0.0, width=40, height=40, supersample=1)
    plain = render(v, f, **kw)[20, 20]
    shade = srgb_to_linear(plain[2]) / FRONT_COLOUR[2]
    dim = np.tile(np.array([[60, 40, 25]], np.uint8), (4, 1))
    # one gain: a dim colour is drawn as the same colour brighter (its channels' ratios kept),
    # its brightest channel at the display level
    drawn = srgb_to_linear(render(v, f, colors=dim, **kw)[20, 20])
    linear = srgb_to_linear(dim[0])
    assert DISPLAY_LEVEL / linear.max() < MAX_DISPLAY_GAIN
    np.testing.assert_allclose(drawn, linear * DISPLAY_LEVEL / linear.max() * shade, rtol=0.03)
    # a colour brighter than the display level is not darkened
    white = np.full((4, 3), 255, np.uint8)
    lit = render(v, f, colors=white, **kw)[20, 20].astype(int)
    assert (lit >= plain.astype(int) - 1).all()


def test_render_draws_the_back_of_a_coloured_mesh_magenta():
    v, f = _square()
    kw = dict(azimuth=0.0, elevation=0.0, width=40, height=40, supersample=1)
    brown = np.tile(np.array([[150, 80, 40]], np.uint8), (4, 1))
    plain = render(v, f[:, ::-1], **kw)[20, 20].astype(int)
    coloured = render(v, f[:, ::-1], colors=brown, **kw)[20, 20].astype(int)
    assert plain[0] > plain[1] > plain[2]                                  # orange
    assert coloured[0] > coloured[1] + 80 and coloured[2] > coloured[1] + 80   # magenta


def test_render_interpolates_colours_in_linear_light():
    v, f = _square()
    # left edge black, right edge white: half-way across the linear mean 0.5, sRGB 188, not 128
    cols = np.array([[0, 0, 0], [255, 255, 255], [255, 255, 255], [0, 0, 0]], np.uint8)
    img = render(v, f, colors=cols, azimuth=0.0, elevation=0.0, width=64, height=64, supersample=1)
    plain = render(v, f, azimuth=0.0, elevation=0.0, width=64, height=64, supersample=1)
    shade = srgb_to_linear(plain[32, 32, 2] / 255.0) / FRONT_COLOUR[2]
    row = srgb_to_linear(img[32] / 255.0)[:, 1] / shade
    mid = row[31:33].mean()
    assert abs(mid - 0.5) < 0.05


@pytest.mark.parametrize("kw, err, match", [
    (dict(colors=np.zeros((3, 3), np.uint8)), ValueError, r"colors must have shape \(4, 3\)"),
    (dict(colors=np.full((4, 3), 300)), ValueError, "integer colors must lie in 0..255"),
    (dict(colors=np.full((4, 3), 2.0)), ValueError, r"float colors must lie in \[0, 1\]"),
    (dict(colors=np.full((4, 3), "a")), TypeError, "colors must hold real numbers"),
    (dict(colors=np.zeros((4, 3), np.uint8), color_valid=np.ones(4)), TypeError, "color_valid must be"),
    (dict(color_valid=np.ones(4, bool)), ValueError, "color_valid given without colors"),
])
def test_render_rejects_bad_colours(kw, err, match):
    v, f = _square()
    with pytest.raises(err, match=match):
        render(v, f, width=16, height=16, **kw)


def test_save_preview_takes_the_mesh_colours(tmp_path):
    from PIL import Image

    g, up = _grid()
    cols = np.zeros((len(g), 3), np.uint8)
    cols[:, 1] = 220   # green
    mesh = P.mesh_from_cloud(g, normals=up, radius=0.8, colors=cols)
    path = save_preview(mesh, tmp_path / "p.png", width=48, height=48, azimuth=0.0, elevation=80.0)
    px = np.asarray(Image.open(path).convert("RGB"))[24, 24].astype(int)
    assert px[1] > px[0] + 60 and px[1] > px[2] + 60
    plain = save_preview(mesh, tmp_path / "q.png", width=48, height=48, azimuth=0.0, elevation=80.0,
                         colors=None)
    px = np.asarray(Image.open(plain).convert("RGB"))[24, 24].astype(int)
    assert px[2] >= px[1] >= px[0] - 5  # the uncoloured grey-blue


# ---------------------------------------------------------------- the mesh's colours

def test_mesh_from_cloud_carries_colours_without_changing_the_faces():
    g, up = _grid()
    rng = np.random.default_rng(5)
    cols = rng.integers(0, 256, size=(len(g), 3)).astype(np.uint8)
    valid = rng.random(len(g)) > 0.1
    plain = P.mesh_from_cloud(g, normals=up, radius=0.8)
    coloured = P.mesh_from_cloud(g, normals=up, radius=0.8, colors=cols, color_valid=valid)
    assert plain.colors is None
    np.testing.assert_array_equal(coloured.faces, plain.faces)
    np.testing.assert_array_equal(coloured.vertices, plain.vertices)
    expect = np.where(valid[:, None], cols, np.array(P.NO_COLOR, np.uint8)) / 255.0
    np.testing.assert_array_equal(coloured.colors, expect)
    auto = P.mesh_from_cloud(g, normals=up, radius="auto", colors=cols)
    np.testing.assert_array_equal(auto.faces, P.mesh_from_cloud(g, normals=up, radius="auto").faces)
    np.testing.assert_array_equal(auto.colors, cols / 255.0)


def test_mesh_colors_fills_vertices_without_colour_and_leaves_the_input_alone():
    cols = np.array([[10, 20, 30], [40, 50, 60]], np.uint8)
    before = cols.copy()
    out = P.mesh_colors(cols, np.array([True, False]))
    assert out.tolist() == [[10, 20, 30], list(P.NO_COLOR)]
    np.testing.assert_array_equal(cols, before)
    with pytest.raises(TypeError, match="colors must be uint8"):
        P.mesh_colors(cols.astype(float))
    with pytest.raises(ValueError, match=r"color_valid must have shape \(2,\)"):
        P.mesh_colors(cols, np.ones(3, bool))
    with pytest.raises(ValueError, match="color_valid given without colors"):
        P.mesh_from_cloud(_grid()[0], radius=0.8, color_valid=np.ones(144, bool))


# ---------------------------------------------------------------- scan folders

def test_read_scan_colors_of_coloured_grey_and_mixed_scans(tmp_path):
    rng = np.random.default_rng(6)
    pts = [rng.random((20, 3)), rng.random((15, 3))]
    nrm = [np.tile([0.0, 0.0, 1.0], (len(p), 1)) for p in pts]
    cols = [rng.integers(0, 256, size=(len(p), 3)).astype(np.uint8) for p in pts]
    grey = tmp_path / "grey"
    grey.mkdir()
    for i in range(2):
        write_points(grey / f"camera{i + 1}.ply", pts[i], nrm[i])
    assert P.read_scan_colors(grey) == P.ScanColors(None, None)
    both = tmp_path / "both"
    both.mkdir()
    flag = (np.arange(20) % 3 != 0).astype(np.uint8)
    write_points(both / "camera1.ply", pts[0], nrm[0], {"color_valid": flag}, colors=cols[0])
    write_points(both / "camera2.ply", pts[1], nrm[1], colors=cols[1])
    sc = P.read_scan_colors(both)
    np.testing.assert_array_equal(sc.colors[0], cols[0])
    np.testing.assert_array_equal(sc.color_valid[0], flag == 1)
    assert sc.color_valid[1].all()
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    write_points(mixed / "camera1.ply", pts[0], nrm[0], colors=cols[0])
    write_points(mixed / "camera2.ply", pts[1], nrm[1])
    sc = P.read_scan_colors(mixed)
    assert sc.colors[1].shape == (15, 3) and not sc.color_valid[1].any() and sc.color_valid[0].all()
    # the geometry reader is unchanged
    clouds, normals, _ = P.read_scan_clouds(mixed)
    np.testing.assert_array_equal(clouds[0], pts[0])
    with pytest.raises(ValueError, match="is not a finished scan"):
        P.read_scan_colors(tmp_path / "nowhere")


# ---------------------------------------------------------------- averaging through the pipeline

def _camera_clouds(seed=7, n=400, colours=True):
    """Two cameras' noisy samples of one plane, each cloud CameraPoints, with colour or not."""
    from triangulation import CameraPoints

    rng = np.random.default_rng(seed)
    base = np.column_stack([rng.random((n, 2)) * 20.0, np.zeros(n)])
    out, normals = [], []
    for cam, colour in ((0, (0, 0, 0)), (1, (255, 255, 255))):
        pts = base + rng.normal(scale=1e-3, size=base.shape)
        view = np.tile([0.0, 0.0, 1.0], (n, 1))
        cp = CameraPoints(pts, view, np.full(n, cam), np.zeros(n, np.int64), np.arange(n), rng.random(n))
        if colours:
            valid = np.ones(n, bool)
            valid[:10] = False
            cp = cp.with_colors(np.tile(np.array([colour], np.uint8), (n, 1)), valid)
        out.append(cp)
        normals.append(view.copy())
    return out, normals


def test_average_takes_the_camera_points_colours_and_keeps_the_geometry():
    from averaging import average_clouds

    coloured, normals = _camera_clouds()
    plain, _ = _camera_clouds(colours=False)
    av = P.average(coloured, normals)
    ref = P.average(plain, normals)
    assert ref.colors is None and av.colors is not None
    for name in ("points", "normals", "counts", "merged"):
        np.testing.assert_array_equal(getattr(av, name), getattr(ref, name))
    # the colours are those of average_clouds given the clouds' colours and view directions
    direct = average_clouds([c.points for c in coloured], normals=normals,
                            colors=[c.colors for c in coloured], color_valid=[c.color_valid for c in coloured],
                            view_dirs=[c.view_dirs for c in coloured])
    np.testing.assert_array_equal(av.colors, direct.colors)
    np.testing.assert_array_equal(av.color_valid, direct.color_valid)
    # a point merged from a black and a white sample is the linear-light mean: sRGB 188, not 128
    both = av.merged & av.color_valid & (av.counts.min(axis=1) > 0)
    assert both.sum() > 100
    assert set(np.unique(av.colors[both])) <= {187, 188}
    # explicit colours override the carried ones
    again = P.average(plain, normals, colors=[c.colors for c in coloured])
    assert again.color_valid.all() and again.colors is not None


def test_mesh_from_an_averaged_coloured_cloud_has_its_colours_and_the_same_faces():
    coloured, normals = _camera_clouds(n=900)
    plain, _ = _camera_clouds(n=900, colours=False)
    av, ref = P.average(coloured, normals), P.average(plain, normals)
    mesh, mesh0 = P.mesh_from_cloud(av), P.mesh_from_cloud(ref)
    assert mesh0.colors is None and mesh.n_faces > 100
    np.testing.assert_array_equal(mesh.faces, mesh0.faces)
    np.testing.assert_array_equal(mesh.colors, P.mesh_colors(av.colors, av.color_valid) / 255.0)


def test_write_averaged_round_trips_colours_and_their_validity(tmp_path):
    coloured, normals = _camera_clouds()
    av = P.average(coloured, normals)
    path = P.write_averaged(tmp_path / "a.ply", av)
    data = read_points(path)
    colors, valid = P.point_colors(data)
    np.testing.assert_array_equal(colors, av.colors)
    np.testing.assert_array_equal(valid, av.color_valid)
    assert int(data.properties["count_0"].sum()) == len(coloured[0])
    plain = P.write_averaged(tmp_path / "b.ply", P.average(_camera_clouds(colours=False)[0], normals))
    assert read_points(plain).colors is None and "color_valid" not in read_points(plain).properties


# ---------------------------------------------------------------- the commands

def _write_camera_plys(folder, coloured):
    clouds, normals = _camera_clouds(n=900, colours=coloured)
    paths = []
    for i, (c, n) in enumerate(zip(clouds, normals)):
        props = {} if c.colors is None else {"color_valid": c.color_valid.astype(np.uint8)}
        paths.append(write_points(folder / f"camera{i + 1}.ply", c.points, n, props, colors=c.colors))
    return paths, clouds, normals


def test_bpa_average_writes_the_averaged_colours(tmp_path, capsys):
    from bpa.app.cli import main

    paths, clouds, normals = _write_camera_plys(tmp_path, True)
    out = tmp_path / "avg.ply"
    expect = P.average(clouds, normals)
    k, m = int(np.count_nonzero(expect.color_valid)), len(expect.points)
    assert main(["average", *map(str, paths), "-o", str(out)]) == 0
    assert f"colour : {k} of {m} points coloured (averaged in linear light), {m - k} without" \
        in capsys.readouterr().out
    assert 0 < k < m   # the points whose every sample was invalid have none
    assert main(["average", *map(str, paths), "-o", str(out), "--json", "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["colored"] == k
    data = read_points(out)
    colors, valid = P.point_colors(data)
    np.testing.assert_array_equal(data.points, expect.points)
    np.testing.assert_array_equal(colors, expect.colors)
    np.testing.assert_array_equal(valid, expect.color_valid)
    # without colour: no colour columns, the same points
    grey = tmp_path / "grey"
    grey.mkdir()
    gpaths, _, _ = _write_camera_plys(grey, False)
    assert main(["average", *map(str, gpaths), "-o", str(grey / "avg.ply"), "--json"]) == 0
    assert "colored" not in json.loads(capsys.readouterr().out)
    g = read_points(grey / "avg.ply")
    assert g.colors is None
    np.testing.assert_array_equal(g.points, data.points)


@pytest.mark.parametrize("extra, with_normals", [
    ([], True), (["--estimate-normals"], True), ([], False), (["--distributed", "--workers", "1"], True),
    (["--distributed", "--workers", "1"], False)])
def test_bpa_reconstruct_keeps_the_colours_of_a_coloured_cloud(tmp_path, extra, with_normals):
    from bpa.app.cli import main

    if "--distributed" in extra:
        pytest.importorskip("distributed")

    g, up = _grid(20)
    g[:, 2] = 0.05 * np.sin(g[:, 0]) * np.cos(g[:, 1])   # not flat: estimated normals are not trivial
    up = up if with_normals else None
    rng = np.random.default_rng(8)
    cols = rng.integers(0, 256, size=(len(g), 3)).astype(np.uint8)
    write_points(tmp_path / "c.ply", g, up, colors=cols)
    write_points(tmp_path / "p.ply", g, up)
    args = ["-r", "0.8", "-q", *extra]
    assert main(["reconstruct", str(tmp_path / "c.ply"), "-o", str(tmp_path / "c-mesh.ply"), *args]) == 0
    assert main(["reconstruct", str(tmp_path / "p.ply"), "-o", str(tmp_path / "p-mesh.ply"), *args]) == 0
    coloured = trimesh.load(tmp_path / "c-mesh.ply", process=False, force="mesh")
    plain = trimesh.load(tmp_path / "p-mesh.ply", process=False, force="mesh")
    assert len(plain.faces) > 500
    np.testing.assert_array_equal(coloured.faces, plain.faces)
    np.testing.assert_array_equal(np.asarray(coloured.visual.vertex_colors)[:, :3], cols)


# ---------------------------------------------------------------- the colour audit

class _Scene:
    """A stand-in renderer: the camera records albedo x a shade that varies over the surface."""

    def __init__(self, albedo_of):
        self.albedo_of = albedo_of

    @staticmethod
    def shade(points):
        return 0.3 + 0.6 * np.asarray(points)[:, 1] / 20.0

    def true_colors(self, points, *, angles_rad=None, lit=False):
        self.angles_rad = angles_rad
        return self.albedo_of(points) * self.shade(points)[:, None] * (2.0 if lit else 1.0)


class _Placement:
    def __init__(self, albedo_of):
        self.albedo_at = albedo_of


def _albedo_of(points):
    """Two bands: reddish for x < 10, bluish beyond."""
    left = (np.asarray(points)[:, 0] < 10.0)[:, None]
    return np.where(left, [[0.6, 0.15, 0.1]], [[0.1, 0.2, 0.7]])


def _coloured_scan(error=0.0, seed=9, n=900):
    """A VirtualScan stand-in whose measured colours are the truth (plus ``error`` in linear light)."""
    clouds, normals = _camera_clouds(seed=seed, n=n, colours=False)
    scene = _Scene(_albedo_of)
    rng = np.random.default_rng(seed)
    out = []
    for cl in clouds:
        truth = scene.true_colors(cl.points)
        noisy = np.clip(truth + error * rng.standard_normal(truth.shape), 0, 1)
        valid = np.ones(len(cl), bool)
        valid[:7] = False
        out.append(cl.with_colors(linear_to_srgb(noisy, dtype=np.uint8), valid))
    vs = P.VirtualScan(out, normals, _Placement(_albedo_of), [], {}, {"steps": 2}, None, scene)
    return vs


def test_color_audit_of_exact_colours_is_near_zero_and_counts_what_has_none():
    vs = _coloured_scan()
    av = P.average(vs.clouds, vs.normals)
    mesh = P.mesh_from_cloud(av)
    rep = P.color_audit(vs, av, mesh)
    assert rep["points"] == {"camera1": {"colored": 893, "without_color": 7},
                             "camera2": {"colored": 893, "without_color": 7}}
    used = np.unique(mesh.faces)
    assert rep["mesh"]["vertices"] == rep["samples"] == len(used) < 5000   # all of them judged
    assert rep["mesh_vertices"] == {"used": len(used),
                                    "without_color": int(np.count_nonzero(~av.color_valid[used]))}
    assert rep["mesh"]["without_color"] == rep["mesh_vertices"]["without_color"] > 0
    # 8-bit rounding of the measured and of the true colours only
    assert rep["mesh"]["delta_e00"]["mean"] < 0.5 and rep["mesh"]["meets_target"]
    # with the shading divided out the colour is the albedo, except along the band edge where a
    # vertex's nearest surface colour is the other band's
    assert rep["albedo"]["delta_e00"]["median"] < 0.6 and rep["albedo"]["meets_target"]


def test_color_audit_asks_the_scene_for_the_angle_of_the_step_that_saw_each_point():
    vs = _coloured_scan()
    angles = np.array([10.0, 200.0])          # the stand-in's clouds have frames 0 and 1
    vs = dataclasses.replace(vs, angles_deg=angles)
    seen = []
    true_colors = vs.scene.true_colors

    def recording(points, *, angles_rad=None, lit=False):
        seen.append((np.asarray(points), angles_rad))
        return true_colors(points, angles_rad=angles_rad, lit=lit)

    vs.scene.true_colors = recording
    av = P.average(vs.clouds, vs.normals)
    P.color_audit(vs, av, P.mesh_from_cloud(av))
    assert seen and all(a is not None for _, a in seen)
    frames = np.concatenate([cl.frame for cl in vs.clouds])
    assert set(np.round(np.degrees(np.concatenate([a for _, a in seen])), 9)) <= \
        set(angles[np.unique(frames)])


def test_color_audit_sees_wrong_colours_and_a_sample_gives_the_same_figures():
    vs = _coloured_scan(error=0.04)
    av = P.average(vs.clouds, vs.normals)
    mesh = P.mesh_from_cloud(av)
    rep = P.color_audit(vs, av, mesh)
    assert rep["mesh"]["delta_e00"]["mean"] > 2.0 and not rep["mesh"]["meets_target"]
    # a sample of the vertices
    part = P.color_audit(vs, av, mesh, samples=300, seed=1)
    assert part["samples"] == part["mesh"]["vertices"] == 300
    assert part["mesh_vertices"] == rep["mesh_vertices"]
    assert abs(part["mesh"]["delta_e00"]["mean"] - rep["mesh"]["delta_e00"]["mean"]) < 0.6
    # each sampled vertex gets the truth of all its members: exact colours stay exactly right
    exact = _coloured_scan()
    av = P.average(exact.clouds, exact.normals)
    assert P.color_audit(exact, av, P.mesh_from_cloud(av), samples=300)["mesh"]["delta_e00"]["max"] == 0.0
    with pytest.raises(ValueError, match="samples must be an integer >= 1"):
        P.color_audit(vs, av, mesh, samples=0)


def test_color_audit_needs_colour_and_a_scene():
    vs = _coloured_scan()
    av = P.average(vs.clouds, vs.normals)
    mesh = P.mesh_from_cloud(av)
    plain = P.average([cl._replace(colors=None, color_valid=None) for cl in vs.clouds], vs.normals)
    with pytest.raises(ValueError, match="needs a scan and an averaged cloud with colour"):
        P.color_audit(vs, plain, mesh)
    from dataclasses import replace

    with pytest.raises(ValueError, match="needs the scan's scene"):
        P.color_audit(replace(vs, scene=None), av, mesh)
