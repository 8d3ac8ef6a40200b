"""``bpa scan --pose``, ``bpa fuse`` and ``bpa demo --poses`` through the CLI front door
(in-process), on small virtual scans (60 steps, 320 x 240 images)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from bpa.app.cli import main

SMALL = ["--steps", "60", "--width", "320", "--height", "240"]


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """A scan folder holding two poses of the bunny: upright and its first other resting pose."""
    out = tmp_path_factory.mktemp("bunny")
    for name, rest in (("0-upright", "0"), ("1-side", "1")):
        assert main(["scan", "--out", str(out), "--mesh", "bunny", "--pose", name,
                     "--rest-pose", rest, "-q"] + SMALL) == 0
    return out


def test_scan_pose_writes_its_own_folder(scans):
    for name in ("0-upright", "1-side"):
        folder = scans / "poses" / name
        assert (folder / "camera1.ply").exists() and (folder / "camera2.ply").exists()
        assert json.loads((folder / "scan.json").read_text())["pose"] == name
    assert not (scans / "camera1.ply").exists() and not (scans / "scan.json").exists()
    upright = trimesh.load(scans / "poses" / "0-upright" / "camera1.ply", process=False).vertices
    side = trimesh.load(scans / "poses" / "1-side" / "camera1.ply", process=False).vertices
    assert np.ptp(upright[:, 1]) > np.ptp(side[:, 1]) + 10      # the bunny lies down: lower


def test_fuse_writes_the_mesh_and_the_report(scans, tmp_path, capsys):
    out = tmp_path / "fused" / "mesh.ply"
    assert main(["fuse", str(scans), "-o", str(out), "--close-holes", "200", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    report = result["report"]
    assert [p["name"] for p in report["poses"]] == ["0-upright", "1-side"]
    assert report["poses"][0]["registration"] is None
    reg = report["poses"][1]["registration"]
    assert reg["ok"] and reg["overlap"] > 0.5 and reg["rms"] > 0
    assert len(report["averaging"]["sources"]) == 4
    assert report["holes"]["max_edges"] == 200 and report["holes"]["closed"] > 0
    saved = json.loads((tmp_path / "fused" / "report.json").read_text())
    assert saved["mesh"] == report["mesh"] and result["paths"]["mesh.ply"] == str(out)
    mesh = trimesh.load(out, process=False)
    assert len(mesh.faces) == report["mesh"]["faces"]
    assert report["mesh"]["watertight"] == bool(mesh.is_watertight)
    assert sorted(p.name for p in out.parent.iterdir()) == ["mesh.ply", "report.json"]


def test_fuse_prints_a_summary_and_refuses_to_overwrite(scans, tmp_path, capsys):
    out = tmp_path / "m.ply"
    args = ["fuse", str(scans / "poses" / "0-upright"), str(scans / "poses" / "1-side"),
            "-o", str(out), "--report", str(tmp_path / "fuse.json")]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "pose 1  : 1-side:" in text and "registered with overlap" in text and "watertight: " in text
    stamp = out.read_bytes()
    assert main(args) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_bytes() == stamp


def test_fuse_refuses_a_pose_folder_missing_a_camera(scans, tmp_path, capsys):
    broken = tmp_path / "scan"
    shutil.copytree(scans, broken)
    (broken / "poses" / "1-side" / "camera2.ply").unlink()
    assert main(["fuse", str(broken), "-o", str(tmp_path / "m.ply"), "-q"]) == 2
    assert "camera2.ply missing" in capsys.readouterr().err
    assert not (tmp_path / "m.ply").exists() and not (tmp_path / "report.json").exists()


def test_fuse_refuses_the_same_scan_twice(scans, tmp_path, capsys):
    pose = scans / "poses" / "0-upright"
    assert main(["fuse", str(pose), str(pose), "-o", str(tmp_path / "m.ply"), "-q"]) == 2
    assert "is given twice" in capsys.readouterr().err
    shutil.copytree(pose, tmp_path / "copy")
    assert main(["fuse", str(pose), str(tmp_path / "copy"), "-o", str(tmp_path / "m.ply"), "-q"]) == 2
    assert "hold the same points: one scan given twice" in capsys.readouterr().err
    assert not (tmp_path / "m.ply").exists()


def test_fuse_with_a_distance_too_small_to_find_the_overlap_writes_nothing(scans, tmp_path, capsys):
    out = tmp_path / "m.ply"
    assert main(["fuse", str(scans), "-o", str(out), "--max-distance", "0.001", "-q"]) == 2
    assert "registration failed, nothing fused: pose 1 ('1-side')" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["fuse", "{t}/nope", "-o", "{t}/m.ply"], "does not exist"),
    (["fuse", "{t}", "-o", "{t}/m.ply"], "holds no camera clouds"),
    (["fuse", "{t}", "-o", "{t}/m.vtk"], "unknown mesh format 'vtk'"),
    (["fuse", "{t}", "-o", "{t}/m.ply", "--close-holes", "2"], "--close-holes must be >= 3"),
    (["fuse", "{t}", "-o", "{t}/m.ply", "--max-distance", "0"], "must be a positive, finite length"),
    (["demo", "--out", "{t}/d", "--close-holes", "100"], "--close-holes applies to --poses 2 or more"),
    (["demo", "--out", "{t}/d", "--poses", "2", "--radius", "2"], "--radius is not available with --poses"),
    (["demo", "--out", "{t}/d", "--poses", "0"], "--poses must be >= 1"),
    (["demo", "--out", "{t}/d", "--poses", "2", "--choose", "best"], "invalid choice: 'best'"),
    (["scan", "--out", "{t}/s", "--pose", "../up"], "pose name must be a plain folder name"),
    (["scan", "--out", "{t}/s", "--rest-pose", "-1"], "--rest-pose must be >= 0"),
    (["scan", "--out", "{t}/s", "--rest-pose", "1", "--port", "/dev/null"], "--rest-pose lays the virtual object"),
])
def test_bad_options_are_refused_before_any_work(tmp_path, capsys, argv, message):
    code = None
    try:
        code = main([a.format(t=tmp_path) for a in argv] + ["-q"])
    except SystemExit as exc:          # argparse's refusals
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_demo_poses_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    # "probable" keeps the test fast: predicting what each candidate pose shows of the bunny
    # ("coverage", the default) casts rays for minutes; tests/test_poses_pipeline.py covers it
    code = main(["demo", "--mesh", "bunny", "--poses", "2", "--close-holes", "200", "--out", str(out),
                 "--no-preview", "--choose", "probable"] + SMALL)
    captured = capsys.readouterr()
    assert code == 3                              # 60 steps miss the 99 % target, and it says so
    assert "the fused mesh misses the target" in captured.err
    assert "pose 0 (turned 0.0 deg) alone covers" in captured.out and "the fused mesh covers" in captured.out
    report = json.loads((out / "report.json").read_text())
    truth = report["truth"]
    assert truth["covered_fraction"] > max(p["covered_fraction"] for p in truth["poses"])
    assert truth["poses"][1]["rotation_error_deg"] < 1.5
    assert report["scan"]["choose"] == "probable"
    assert sorted(p.name for p in out.iterdir()) == ["averaged.ply", "mesh.ply", "poses", "report.json"]
    assert main(["demo", "--mesh", "bunny", "--poses", "2", "--out", str(out), "-q"] + SMALL) == 2
    assert "holds files of an earlier run" in capsys.readouterr().err
