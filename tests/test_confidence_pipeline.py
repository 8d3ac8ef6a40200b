"""Per-point sigma through the front door: read from the scan, merged by inverse variance, kept in
averaged.ply, used to leave out low-confidence points, and reported per sigma decile against the
truth; ``weights="equal"`` and clouds without sigma go through exactly as before."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from averaging import average_clouds
from bpa import reconstruct
from bpa.app import pipeline as P
from bpa.app.cli import main
from bpa.app.commands import reconstruct as reconstruct_command
from bpa.app.commands.demo import confidence_lines
from bpa.app.errors import CommandError
from bpa.app.report import confidence_report, distances_to_truth, empty_ball_check, vertex_report
from bpa.io import PointData, read_points, write_points
from triangulation import CameraPoints

_TINY = dict(steps=24, width=160, height=120, samples=600, preview=False)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One tiny demo by default (sigma weights, the automatic threshold), and one with equal
    weights, on the same scan (same seed)."""
    root = tmp_path_factory.mktemp("confidence")
    weighted = P.scan_to_mesh(out=root / "sigma", **_TINY)
    equal = P.scan_to_mesh(out=root / "equal", weights="equal", **_TINY)
    return root, weighted, equal


# ------------------------------------------------------------------ reading sigma

def test_the_scan_folder_gives_each_camera_clouds_sigma(runs):
    root, weighted, _ = runs
    sigma = P.read_scan_sigma(root / "sigma")
    assert [s.dtype for s in sigma] == [np.float64, np.float64]
    for s, cl in zip(sigma, weighted.clouds):
        # the file holds float32: the values read back are the scan's own, rounded to float32
        np.testing.assert_array_equal(s, cl.sigma.astype(np.float32).astype(np.float64))


def test_a_scan_whose_clouds_carry_no_sigma_reads_as_none(runs, tmp_path):
    root, _, _ = runs
    for name in ("camera1.ply", "camera2.ply"):
        data = read_points(root / "sigma" / name)
        props = {k: v for k, v in data.properties.items() if k != "sigma"}
        write_points(tmp_path / name, data.points, data.normals, props, colors=data.colors)
    assert P.read_scan_sigma(tmp_path) is None
    clouds, normals, _ = P.read_scan_clouds(tmp_path)      # the clouds themselves read as before
    assert [len(c) for c in clouds] == [len(c) for c in P.read_scan_clouds(root / "sigma").clouds]


def test_sigma_property_widens_float32_and_refuses_what_is_not_a_number():
    data = PointData(np.zeros((2, 3)), properties={"sigma": np.array([0.5, 0.25], np.float32)})
    out = P.sigma_property(data)
    assert out.dtype == np.float64 and out.tolist() == [0.5, 0.25]
    assert P.sigma_property(PointData(np.zeros((2, 3)))) is None
    with pytest.raises(TypeError, match="'sigma' property must hold real numbers"):
        P.sigma_property(PointData(np.zeros((2, 3)), properties={"sigma": np.array(["a", "b"])}))


# ------------------------------------------------------------------ the averaging

def _pair(seed=0, n=300):
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 10, (n, 3)) * [1, 1, 0]
    b = a + rng.normal(0, 0.01, a.shape)
    sa, sb = rng.uniform(0.01, 0.02, n), rng.uniform(0.05, 0.1, n)
    dirs = np.tile([0.0, 0.0, -1.0], (n, 1))
    zero = np.zeros(n, np.int64)
    cam = [CameraPoints(p, dirs, zero, zero, zero, zero.astype(float), sigma=s) for p, s in ((a, sa), (b, sb))]
    return cam, [sa, sb]


def test_average_weights_by_the_carried_sigma_and_equal_ignores_it():
    cams, sigma = _pair()
    pts = [c.points for c in cams]
    weighted = P.average(cams)
    np.testing.assert_array_equal(weighted.points, average_clouds(pts, sigma=sigma).points)
    np.testing.assert_array_equal(weighted.sigma, average_clouds(pts, sigma=sigma).sigma)
    equal = P.average(cams, weights="equal")
    plain = average_clouds(pts)
    assert equal.sigma is None
    np.testing.assert_array_equal(equal.points, plain.points)
    # the better camera pulls the merged points: they lie nearer camera 1's than the plain means
    m = weighted.merged
    own = np.zeros_like(weighted.points)
    own[weighted.inverse[0]] = pts[0]          # camera 1's member of each output
    assert np.abs(weighted.points[m] - own[m]).mean() < 0.5 * np.abs(plain.points[m] - own[m]).mean()


def test_average_falls_back_to_equal_weights_when_a_cloud_lacks_sigma_somewhere():
    cams, _ = _pair()
    broken = cams[1].sigma.copy()
    broken[3] = np.nan    # a resumed scan that joined a part without sigma
    cams[1] = cams[1]._replace(sigma=broken)
    out = P.average(cams)
    assert out.sigma is None
    np.testing.assert_array_equal(out.points, average_clouds([c.points for c in cams]).points)
    arrays = [c.points for c in cams]     # plain arrays carry nothing: equal weights
    assert P.average(arrays).sigma is None


def test_clouds_without_sigma_are_averaged_as_before_whatever_the_weights():
    cams, _ = _pair()
    bare = [c._replace(sigma=None) for c in cams]
    out = P.average(bare)
    assert out.sigma is None
    np.testing.assert_array_equal(out.points, P.average(bare, weights="equal").points)
    np.testing.assert_array_equal(out.points, average_clouds([c.points for c in cams]).points)


@pytest.mark.parametrize("kw, match", [
    (dict(weights="inverse"), "weights must be one of 'sigma', 'equal'"),
    (dict(weights=None), "weights must be one of"),
    (dict(weights="equal", sigma=[np.ones(300), np.ones(300)]), "sigma given with weights='equal'"),
    (dict(sigma=[np.ones(300), -np.ones(300)]), r"sigma\[1\]"),
])
def test_average_refuses_bad_weights_and_sigma(kw, match):
    cams, _ = _pair()
    with pytest.raises(ValueError, match=match):
        P.average(cams, **kw)


# ------------------------------------------------------------------ scan_to_mesh

def test_equal_weights_give_the_papers_averaged_cloud_and_mesh_bit_for_bit(runs):
    root, _, equal = runs
    clouds = [c.points for c in equal.clouds]
    normals = [c.normals for c in (read_points(root / "equal" / f"camera{i}.ply") for i in (1, 2))]
    # the colours do not change the points: the averaging of the bare clouds is the reference
    plain = average_clouds(clouds, normals=normals)
    np.testing.assert_array_equal(equal.averaged.points, plain.points)
    np.testing.assert_array_equal(equal.averaged.normals, plain.normals)
    assert equal.averaged.sigma is None and equal.mesh.stats.low_confidence == 0
    faces = reconstruct(plain.points, equal.radius, normals=plain.normals).faces
    np.testing.assert_array_equal(equal.mesh.faces, faces)
    written = read_points(root / "equal" / "averaged.ply")
    assert "sigma" not in written.properties
    np.testing.assert_array_equal(written.points, plain.points)
    r = equal.report
    assert r["averaging"]["weights"] == "equal" and r["confidence"] is None
    assert r["averaging"]["max_sigma"] == {"rule": "none", "mm": None, "left_out": 0}


def test_sigma_weights_merge_by_inverse_variance_and_keep_the_merged_sigma(runs):
    root, weighted, equal = runs
    clouds = [c.points for c in weighted.clouds]
    ref = average_clouds(clouds, normals=[c.normals for c in (read_points(root / "sigma" / f"camera{i}.ply")
                                                              for i in (1, 2))],
                         sigma=[c.sigma for c in weighted.clouds])
    np.testing.assert_array_equal(weighted.averaged.points, ref.points)
    np.testing.assert_array_equal(weighted.averaged.sigma, ref.sigma)
    assert not np.array_equal(weighted.averaged.points, equal.averaged.points)
    np.testing.assert_array_equal(weighted.averaged.counts, equal.averaged.counts)   # same members
    written = read_points(root / "sigma" / "averaged.ply")
    np.testing.assert_array_equal(written.properties["sigma"], ref.sigma.astype(np.float32))
    assert weighted.report["averaging"]["weights"] == "sigma"


def test_auto_max_sigma_leaves_out_exactly_the_points_above_the_factor_times_the_median(runs):
    _, weighted, _ = runs
    av, m = weighted.averaged, weighted.mesh
    limit = P.SIGMA_FACTOR * np.median(av.sigma)
    out = av.sigma > limit
    rule = weighted.report["averaging"]["max_sigma"]
    assert rule["mm"] == pytest.approx(limit) and rule["left_out"] == m.stats.low_confidence == out.sum() > 0
    assert not np.isin(np.flatnonzero(out), m.faces).any()      # they belong to no face
    # the empty-ball check judges the kept points, among which the guarantee holds
    assert weighted.report["mesh"]["empty_ball"]["violations"] == 0
    # the mesh is that of the kept points alone
    kept = np.flatnonzero(~out)
    alone = reconstruct(av.points[kept], weighted.radius, normals=av.normals[kept])
    np.testing.assert_array_equal(np.sort(kept[alone.faces], axis=None), np.sort(m.faces, axis=None))


def test_the_decile_report_is_sorted_by_sigma_and_sees_the_worst_points(runs):
    _, weighted, _ = runs
    conf, v = weighted.report["confidence"], weighted.report["vertices"]
    rows = conf["rows"]
    assert conf["bins"] == len(rows) == 10 and conf["points"] == v["judged"] == 600
    assert sum(r["points"] for r in rows) == conf["points"]
    for a, b in zip(rows, rows[1:]):
        assert a["sigma_max"] <= b["sigma_min"] and a["sigma_rms"] <= b["sigma_rms"]
    for r in rows:
        assert r["sigma_min"] <= r["sigma_rms"] <= r["sigma_max"]
        assert r["error_rms"] <= r["error_max"] and r["error_p95"] <= r["error_max"]
        assert r["ratio"] == pytest.approx(r["sigma_rms"] / r["error_rms"])
    # the worst decile is worse than the best: sigma orders the error even on this coarse scan
    assert rows[-1]["error_rms"] > rows[0]["error_rms"]
    assert conf["worst_to_best"] == pytest.approx(rows[-1]["error_rms"] / rows[0]["error_rms"])
    assert v["used"] == len(np.unique(weighted.mesh.faces)) and 0 <= v["far_fraction"] < 0.5


def test_the_report_says_how_far_the_weighting_moved_the_merged_points(runs):
    _, weighted, equal = runs
    shift = weighted.report["averaging"]["weighting_shift"]
    merged = weighted.averaged.merged
    # the same members (counts) averaged both ways: the shift is the distance between them
    moved = np.linalg.norm(weighted.averaged.points - equal.averaged.points, axis=1)[merged]
    assert shift["merged_points"] == int(merged.sum()) > 0
    assert shift["max_mm"] == pytest.approx(moved.max(), rel=1e-9, abs=1e-12)
    assert shift["mean_mm"] == pytest.approx(moved.mean(), rel=1e-9, abs=1e-12)
    assert 0 < shift["mean_mm"] <= shift["rms_mm"] <= shift["max_mm"]
    assert equal.report["averaging"]["weighting_shift"] is None
    assert P.weighting_shift([c.points for c in equal.clouds], equal.averaged) is None


def test_the_demo_report_json_and_summary_hold_the_table(runs):
    root, weighted, equal = runs
    r = json.loads((root / "sigma" / "report.json").read_text())
    assert r["confidence"]["rows"][0] == pytest.approx(weighted.report["confidence"]["rows"][0])
    assert r["vertices"]["far_mm"] == 0.2
    lines = confidence_lines(r["confidence"])
    assert len(lines) == 12 and lines[2].split()[0] == "1" and lines[-1].split()[0] == "10"
    worst = r["confidence"]["rows"][-1]
    assert f"{1e3 * worst['error_rms']:.1f}" in lines[-1] and f"{1e3 * worst['sigma_rms']:.1f}" in lines[-1]
    assert confidence_lines(equal.report["confidence"]) == []


@pytest.mark.parametrize("kw, match", [
    (dict(weights="inverse"), "weights must be one of"),
    (dict(max_sigma=-1.0), "max_sigma must be a positive number"),
    (dict(max_sigma="median"), "max_sigma must be a number > 0"),
    (dict(max_sigma=0.05, weights="equal"), "max_sigma needs the merged sigma"),
])
def test_scan_to_mesh_refuses_bad_confidence_options_before_work(kw, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        P.scan_to_mesh(out=tmp_path / "never", **kw)
    assert not (tmp_path / "never").exists()


# ------------------------------------------------------------------ the report's functions

def _naive_deciles(sigma, dist, bins):
    order = sorted(range(len(sigma)), key=lambda i: (sigma[i], i))
    size, extra = divmod(len(order), bins)
    rows, start = [], 0
    for b in range(bins):
        idx = order[start:start + size + (1 if b < extra else 0)]
        start += len(idx)
        e = np.array([dist[i] for i in idx])
        s = np.array([sigma[i] for i in idx])
        rows.append((len(idx), np.sqrt(np.mean(s ** 2)), np.sqrt(np.mean(e ** 2)), e.max(),
                     np.mean(e > 0.2)))
    return rows


def test_confidence_report_matches_a_naive_binning():
    rng = np.random.default_rng(3)
    sigma = rng.uniform(0.001, 0.1, 253).round(3)     # ties: the stable order decides
    dist = np.abs(rng.normal(0, 2 * sigma))
    out = confidence_report(np.zeros((253, 3)), sigma, distances=dist, bins=7)
    for row, (n, s, e, mx, far) in zip(out["rows"], _naive_deciles(sigma, dist, 7)):
        assert (row["points"], row["far_fraction"]) == (n, pytest.approx(far))
        assert row["sigma_rms"] == pytest.approx(s) and row["error_rms"] == pytest.approx(e)
        assert row["error_max"] == mx


def test_confidence_report_measures_the_distance_to_the_truth_itself():
    box = trimesh.creation.box(extents=(40.0, 40.0, 40.0))
    pts = np.array([[0.0, 0, 20.3], [0, 0, 19.9], [5, 5, 20.0], [0, 0, 20.05]])
    out = confidence_report(pts, [0.3, 0.1, 0.01, 0.05], box, bins=4)
    assert [round(r["error_max"], 6) for r in out["rows"]] == [0.0, 0.05, 0.1, 0.3]
    np.testing.assert_allclose(distances_to_truth(pts, box), [0.3, 0.1, 0.0, 0.05], atol=1e-12)


@pytest.mark.parametrize("args, kw, error, match", [
    ((np.zeros((3, 3)), [0.1, 0.1]), dict(distances=[0, 0, 0], bins=3), ValueError, r"sigma must have shape \(3,\)"),
    ((np.zeros((3, 3)), [0.1, 0.0, 0.1]), dict(distances=[0, 0, 0], bins=3), ValueError, "sigma must be finite and > 0"),
    ((np.zeros((3, 3)), ["a", "b", "c"]), dict(distances=[0, 0, 0], bins=3), TypeError, "sigma must hold real numbers"),
    ((np.zeros((3, 2)), [0.1] * 3), dict(distances=[0, 0, 0], bins=3), ValueError, r"points must be an \(n, 3\)"),
    ((np.zeros((3, 3)), [0.1] * 3), dict(distances=[0, 0, 0], bins=4), ValueError, "bins must be an integer <= 3"),
    ((np.zeros((3, 3)), [0.1] * 3), dict(distances=[0, -1, 0], bins=3), ValueError, "distances must be finite and >= 0"),
    ((np.zeros((3, 3)), [0.1] * 3), dict(bins=3), ValueError, "give the truth or the points' distances"),
    ((np.zeros((3, 3)), [0.1] * 3), dict(distances=[0, 0, 0], bins=3, far_mm=0), ValueError, "far_mm must be"),
])
def test_confidence_report_refuses_bad_input(args, kw, error, match):
    with pytest.raises(error, match=match):
        confidence_report(*args, **kw)


def test_vertex_report_counts_the_far_vertices():
    out = vertex_report([0.1, 0.25, 0.2, 0.5], used=10)
    assert out == {"used": 10, "judged": 4, "far": 2, "far_fraction": 0.5, "far_mm": 0.2, "max_mm": 0.5}
    assert vertex_report([])["far_fraction"] == 0.0
    with pytest.raises(ValueError, match="used must be an integer >= 4"):
        vertex_report([0.1, 0.25, 0.2, 0.5], used=3)


def test_empty_ball_check_judges_only_the_kept_points():
    grid = np.stack(np.meshgrid(np.arange(6.0), np.arange(6.0), [0.0]), -1).reshape(-1, 3)
    mesh = reconstruct(grid, 0.8, normals=np.tile([0.0, 0, 1], (len(grid), 1)))
    centre = grid[mesh.faces[0]].mean(axis=0) + [0, 0, 0.3]   # inside that face's ball
    with_extra = dataclasses.replace(mesh, vertices=np.vstack([grid, centre]),
                                     normals=np.vstack([mesh.normals, [0.0, 0, 1]]))
    assert empty_ball_check(with_extra)["violations"] >= 1
    keep = np.ones(len(grid) + 1, bool)
    keep[-1] = False
    assert empty_ball_check(with_extra, keep=keep)["violations"] == 0
    keep[mesh.faces[0, 0]] = False
    with pytest.raises(ValueError, match="keep leaves out a vertex that a face uses"):
        empty_ball_check(with_extra, keep=keep)


# ------------------------------------------------------------------ the command line

def test_bpa_reconstruct_max_sigma_leaves_out_the_uncertain_points(runs, tmp_path, capsys):
    root, _, _ = runs
    src = root / "sigma" / "averaged.ply"
    sigma = read_points(src).properties["sigma"]
    limit = float(np.quantile(sigma, 0.9))
    assert main(["reconstruct", str(src), "-o", str(tmp_path / "m.ply"), "--max-sigma", str(limit),
                 "--json", "-q"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["stats"]["low_confidence"] == int(np.count_nonzero(sigma > limit)) > 0
    assert main(["reconstruct", str(src), "-o", str(tmp_path / "all.ply"), "--json", "-q"]) == 0
    assert json.loads(capsys.readouterr().out)["stats"]["low_confidence"] == 0


def test_bpa_reconstruct_max_sigma_needs_a_sigma_in_the_input(tmp_path, capsys):
    write_points(tmp_path / "plain.ply", np.random.default_rng(0).uniform(0, 1, (50, 3)))
    assert main(["reconstruct", str(tmp_path / "plain.ply"), "-o", str(tmp_path / "m.ply"),
                 "--max-sigma", "0.1"]) == 2
    assert "--max-sigma needs a 'sigma' property in INPUT" in capsys.readouterr().err
    assert not (tmp_path / "m.ply").exists()
    write_points(tmp_path / "bad.ply", np.zeros((3, 3)) + [[0], [1], [2]],
                 properties={"sigma": np.array([0.1, np.nan, 0.1], np.float32)})
    with pytest.raises(CommandError, match="its 'sigma' property must be finite and > 0"):
        reconstruct_command._input_sigma("bad.ply", read_points(tmp_path / "bad.ply"))


def test_the_demos_help_states_the_librarys_factor(capsys):
    with pytest.raises(SystemExit, match="^0$"):
        main(["demo", "--help"])
    assert f"'auto' (default): {P.SIGMA_FACTOR:g} times the median" in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("argv, match", [
    (["reconstruct", "--sample", "bunny", "-o", "m.ply", "--max-sigma", "0.1"], "--sample has none"),
    (["reconstruct", "in.ply", "-o", "m.ply", "--max-sigma", "0.1", "--distributed"],
     "not available with --distributed"),
    (["reconstruct", "in.ply", "-o", "m.ply", "--max-sigma", "-1"], "positive, finite length"),
    (["demo", "--weights", "inverse"], "invalid choice: 'inverse'"),
    (["demo", "--max-sigma", "0.05", "--weights", "equal"], "needs the merged sigma of --weights sigma"),
    (["demo", "--max-sigma", "median"], "must be a positive length, 'auto' or 'none'"),
    (["demo", "--max-sigma", "0.05", "--poses", "2"], "--max-sigma is not available with --poses"),
    (["average", "a.ply", "b.ply", "-o", "c.ply", "--weights", "none"], "invalid choice: 'none'"),
])
def test_the_cli_refuses_bad_confidence_options(argv, match, capsys):
    with pytest.raises(SystemExit, match="^2$"):
        main(argv)
    assert match in capsys.readouterr().err


def test_bpa_average_merges_by_sigma_when_every_cloud_has_it(runs, tmp_path, capsys):
    root, weighted, _ = runs
    cams = [str(root / "sigma" / f"camera{i}.ply") for i in (1, 2)]
    assert main(["average", *cams, "-o", str(tmp_path / "w.ply"), "--json", "-q"]) == 0
    assert json.loads(capsys.readouterr().out)["weights"] == "sigma"
    data = [read_points(c) for c in cams]
    ref = average_clouds([d.points for d in data], normals=[d.normals for d in data],
                         sigma=[P.sigma_property(d) for d in data])
    out = read_points(tmp_path / "w.ply")
    np.testing.assert_array_equal(out.points, ref.points)
    np.testing.assert_array_equal(out.properties["sigma"], ref.sigma.astype(np.float32))
    assert main(["average", *cams, "-o", str(tmp_path / "e.ply"), "--weights", "equal", "--json", "-q"]) == 0
    assert "weights" not in json.loads(capsys.readouterr().out)
    equal = read_points(tmp_path / "e.ply")
    assert "sigma" not in equal.properties
    np.testing.assert_array_equal(equal.points, average_clouds([d.points for d in data],
                                                               normals=[d.normals for d in data]).points)


def test_bpa_average_of_clouds_without_sigma_writes_what_it_wrote_before(tmp_path, capsys):
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 10, (200, 3))
    write_points(tmp_path / "a.ply", a)
    write_points(tmp_path / "b.ply", a + rng.normal(0, 0.01, a.shape),
                 properties={"sigma": np.full(200, 0.01, np.float32)})
    assert main(["average", str(tmp_path / "a.ply"), str(tmp_path / "a.ply"), "-o",
                 str(tmp_path / "aa.ply"), "-q"]) == 0
    assert "sigma" not in read_points(tmp_path / "aa.ply").properties
    # one cloud with sigma and one without: equal weights, said on stderr
    assert main(["average", str(tmp_path / "a.ply"), str(tmp_path / "b.ply"), "-o",
                 str(tmp_path / "ab.ply"), "-q"]) == 0
    assert "not every cloud has a sigma property" in capsys.readouterr().err
    assert "sigma" not in read_points(tmp_path / "ab.ply").properties
