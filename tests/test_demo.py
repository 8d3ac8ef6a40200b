"""End to end: ``bpa demo`` on a small virtual scan writes every file and an honest report."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bpa.app.cli import build_parser, main
from bpa.io import read_points
from bpa.radii import ResolutionWarning

# A small scan misses the full-size demo's accuracy target (exit status 3): --warn-only keeps 0.
_SMALL = ["--steps", "48", "--width", "320", "--height", "240", "-q", "--warn-only"]


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "holder"
    assert main(["demo", "--out", str(out), *_SMALL]) == 0
    return out


def test_demo_writes_every_file(demo_dir):
    for name in ("camera1.ply", "camera2.ply", "averaged.ply", "mesh.ply", "report.json", "preview.png"):
        assert (demo_dir / name).is_file() and (demo_dir / name).stat().st_size > 0, name


def test_demo_report_is_consistent_with_the_files(demo_dir):
    r = json.loads((demo_dir / "report.json").read_text())
    c1, c2 = read_points(demo_dir / "camera1.ply"), read_points(demo_dir / "camera2.ply")
    assert r["scan"]["points"] == {"camera1": len(c1.points), "camera2": len(c2.points)}
    av = read_points(demo_dir / "averaged.ply")
    assert r["averaging"]["points"] == len(av.points)
    # per-source counts: column sums are the cameras' cloud sizes
    assert int(av.properties["count_0"].sum()) == len(c1.points)
    assert int(av.properties["count_1"].sum()) == len(c2.points)
    d = r["averaging"]["d"]
    assert d["P_prime_estimate"] == pytest.approx(2 * min(d["P1"], d["P2"]))
    assert d["P"] < min(d["P1"], d["P2"])  # the union's near-duplicates make d(P) small
    assert r["averaging"]["region_size"] == pytest.approx(min(d["P1"], d["P2"]))
    assert r["ball"]["radii"] == [pytest.approx(2.5 * d["P_prime_estimate"])]
    import trimesh

    mesh = trimesh.load(demo_dir / "mesh.ply", process=False, force="mesh")
    assert r["mesh"]["faces"] == len(mesh.faces) > 1000
    assert r["mesh"]["non_manifold_edges"] == 0 and r["mesh"]["misoriented_edges"] == 0
    assert r["mesh"]["empty_ball"]["checked"] > 1000 and r["mesh"]["empty_ball"]["violations"] == 0
    assert r["mesh"]["boundary_edges"] > 0 and r["mesh"]["holes"] > 0
    m2t = r["distance"]["mesh_to_truth"]
    assert m2t["mean"] <= m2t["rms"] <= m2t["hausdorff"]
    # even this coarse scan (48 steps, 320x240) lies on the surface: RMS well under 1 % of 100 mm
    assert m2t["rms"] < 1.0
    # the underside and the inside of the cup are seen by no camera
    assert r["distance"]["truth_to_mesh"]["hausdorff"] > 10.0
    assert 0.05 < r["distance"]["covered_fraction"] < 0.9
    # 48 steps at 320x240: lines 5.2 mm apart, points 0.74 mm apart along them: bridged
    check = r["resolution"]["check"]
    assert check["warning"] is None and check["ball_bridges"] and check["normals_reach_next_line"]
    assert r["resolution"]["scan"]["steps"] == 48 and r["resolution"]["auto"] is False
    for stage in ("scan", "average", "reconstruct", "audit", "preview", "total"):
        assert r["timings_s"][stage] >= 0
    assert r["timings_s"]["total"] >= r["timings_s"]["scan"]


def test_demo_preview_is_a_picture_of_the_object(demo_dir):
    from PIL import Image

    im = np.asarray(Image.open(demo_dir / "preview.png").convert("RGB")).astype(int)
    h, w, _ = im.shape
    assert (w, h) == (1120, 600)  # two views side by side
    # the background is a smooth gradient; the object adds structure in the middle
    middle = im[h // 4: 3 * h // 4, w // 3: 2 * w // 3]
    assert middle.std() > 15


def test_demo_warns_before_meshing_names_the_steps_and_exits_non_zero(tmp_path, capsys):
    out = tmp_path / "coarse"
    with pytest.warns(ResolutionWarning, match=r"--steps \d+") as record:
        status = main(["demo", "--out", str(out), "--steps", "10", "--width", "320", "--height",
                       "240", "-q", "--no-preview"])
    assert status == 3
    r = json.loads((out / "report.json").read_text())
    check = r["resolution"]["check"]
    assert check["steps_needed"] > 10 and not check["ball_bridges"]
    assert f"--steps {check['steps_needed']}" in str(record[0].message)
    assert f"--steps {check['steps_needed']}" in capsys.readouterr().err


def test_demo_refuses_a_finished_demo_without_force(demo_dir, capsys):
    before = (demo_dir / "report.json").read_text()
    assert main(["demo", "--out", str(demo_dir), *_SMALL]) == 2
    assert "already holds a finished demo" in capsys.readouterr().err
    assert (demo_dir / "report.json").read_text() == before


@pytest.mark.parametrize("args, match", [
    (["--steps", "0"], "--steps must be > 0"),
    (["--c", "-1"], "--c must be > 0"),
    (["--scale", "0"], "--scale must be > 0"),
    (["--width", "8"], "--width and --height must be >= 16"),
    (["--mesh", "/nonexistent/x.obj"], "does not exist"),
])
def test_demo_bad_arguments(tmp_path, capsys, args, match):
    assert main(["demo", "--out", str(tmp_path / "o"), "-q", *args]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.json").exists()


@pytest.mark.parametrize("word, value", [("paper", "paper"), ("AUTO", "auto"), ("0.7", 0.7)])
def test_demo_radius_takes_a_length_auto_or_paper(word, value):
    assert build_parser().parse_args(["demo", "--radius", word]).radius == value


def test_demo_radius_refuses_another_word(capsys):
    with pytest.raises(SystemExit, match="2"):
        main(["demo", "--radius", "small", "-q"])
    assert "must be a positive length, 'auto' or 'paper', got 'small'" in capsys.readouterr().err


def test_demo_other_mesh_force_and_scale(tmp_path, capsys):
    import trimesh

    box = trimesh.creation.box(extents=(0.06, 0.08, 0.05))  # metres, off the axis
    box.apply_translation((0.01, 0.3, 0.0))
    path = tmp_path / "box.stl"
    box.export(path)
    out = tmp_path / "box-demo"
    assert main(["demo", "--mesh", str(path), "--out", str(out), "--scale", "1000", *_SMALL]) == 0
    r = json.loads((out / "report.json").read_text())
    assert r["object"]["scale"] == 1000.0
    lo, hi = np.array(r["object"]["bounds_mm"])
    np.testing.assert_allclose(hi - lo, [60.0, 80.0, 50.0], atol=1e-4)  # STL is float32
    assert lo[1] == pytest.approx(0.0, abs=1e-9)
    m2t = r["distance"]["mesh_to_truth"]
    assert m2t["rms"] < 1.0 and r["mesh"]["non_manifold_edges"] == 0
    # --force re-runs in the same folder
    assert main(["demo", "--mesh", str(path), "--out", str(out), "--scale", "1000", "--force",
                 *_SMALL]) == 0


def test_demo_mesh_and_preview_are_coloured_and_trimesh_and_open3d_read_the_colours(demo_dir):
    import trimesh
    from PIL import Image

    from bpa.app.pipeline import NO_COLOR, point_colors
    from bpa.app.preview import save_preview

    r = json.loads((demo_dir / "report.json").read_text())
    color = r["color"]
    assert color is not None and color["mesh"]["delta_e00"] is not None
    assert color["mesh"]["vertices"] == color["samples"] > 1000
    assert color["points"]["camera1"]["colored"] > 0.9 * r["scan"]["points"]["camera1"]
    # the averaged cloud's colours are the mesh's, NO_COLOR where a point has none
    av_colors, av_valid = point_colors(read_points(demo_dir / "averaged.ply"))
    expect = np.where(av_valid[:, None], av_colors, np.array(NO_COLOR, np.uint8))
    tm = trimesh.load(demo_dir / "mesh.ply", process=False, force="mesh")
    np.testing.assert_array_equal(np.asarray(tm.visual.vertex_colors)[:, :3], expect)
    assert len(np.unique(expect[av_valid], axis=0)) > 50   # a coloured object, not one grey
    o3d = pytest.importorskip("open3d")
    om = o3d.io.read_triangle_mesh(str(demo_dir / "mesh.ply"))
    assert om.has_vertex_colors()
    np.testing.assert_array_equal(np.rint(np.asarray(om.vertex_colors) * 255).astype(np.uint8), expect)
    # the preview shows those colours: it is nearer the mesh file drawn with its colours than
    # the same drawn uncoloured
    def drawn(name, **kw):
        path = save_preview(tm, demo_dir.parent / name, views=((30.0, 25.0), (210.0, 25.0)),
                            width=560, height=600, force=True, **kw)
        return np.asarray(Image.open(path).convert("RGB")).astype(int)

    shown = np.asarray(Image.open(demo_dir / "preview.png").convert("RGB")).astype(int)
    coloured, plain = drawn("coloured.png"), drawn("plain.png", colors=None)
    far, near = np.abs(shown - plain).sum(axis=2).mean(), np.abs(shown - coloured).sum(axis=2).mean()
    assert np.abs(coloured - plain).sum(axis=2).mean() > 5 and near < 0.5 * far
