"""``bpa scan`` and ``bpa devices`` through the CLI front door (in-process)."""
from __future__ import annotations

import json
import sys

import pytest

from bpa.app.cli import main
from bpa.io import read_points


def test_scan_virtual_then_refuse_then_force(tmp_path, capsys):
    out = tmp_path / "scan"
    args = ["scan", "--out", str(out), "--steps", "4", "--width", "200", "--height", "150"]
    assert main(args + ["-q"]) == 0
    assert (out / "camera1.ply").exists() and (out / "camera2.ply").exists()
    stamp = (out / "camera1.ply").read_bytes()
    assert main(args) == 2
    assert "already holds a finished scan" in capsys.readouterr().err
    assert (out / "camera1.ply").read_bytes() == stamp
    assert main(args + ["--force"]) == 0
    assert "camera1.ply" in capsys.readouterr().out             # the summary is the result: stdout
    assert main(args + ["--force", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["steps"] == 4 and [c["path"] for c in result["clouds"]] == [
        str(out / "camera1.ply"), str(out / "camera2.ply")]
    assert result["clouds"][0]["points"] > 0 and result["seconds"]["total"] > 0


def test_scan_sphere_and_mesh_file(tmp_path, mesh_dir):
    assert main(["scan", "--out", str(tmp_path / "a"), "--steps", "2", "--object", "sphere",
                 "--width", "160", "--height", "120", "-q"]) == 0
    assert main(["scan", "--out", str(tmp_path / "b"), "--steps", "2", "--mesh",
                 str(mesh_dir / "spot.obj"), "--mesh-scale", "60", "--width", "160",
                 "--height", "120", "-q"]) == 0
    meta = json.loads((tmp_path / "b" / "scan.json").read_text())
    assert meta["finished"] and meta["settings"]["steps"] == 2


@pytest.mark.parametrize("extra, message", [
    (["--steps", "0"], "--steps must be > 0"),
    (["--mesh", "bunny", "--mesh-scale", "0"], "--mesh-scale must be > 0"),
    (["--mesh", "/does/not/exist.obj"], "does not exist"),
    (["--camera", "0"], "--camera needs --port"),
    (["--port", "/dev/ttyDOESNOTEXIST"], "needs --camera"),
    (["--port", "/dev/ttyDOESNOTEXIST", "--camera", "0"], "needs --calibration"),
])
def test_scan_bad_input(tmp_path, capsys, extra, message):
    assert main(["scan", "--out", str(tmp_path / "x"), "-q"] + extra) == 2
    assert message in capsys.readouterr().err


def test_scan_real_rig_errors(tmp_path, capsys):
    assert main(["scan", "--out", str(tmp_path / "v"), "--steps", "2", "--width", "160",
                 "--height", "120", "-q"]) == 0
    cal = str(tmp_path / "v" / "scan.json")
    base = ["scan", "--out", str(tmp_path / "r"), "-q", "--calibration", cal]
    assert main(base + ["--port", "/dev/ttyDOESNOTEXIST", "--camera", "0"]) == 2
    assert "describes 2 cameras but 1 --camera" in capsys.readouterr().err
    code = main(base + ["--port", "/dev/ttyDOESNOTEXIST", "--camera", "0", "--camera", "1"])
    err = capsys.readouterr().err
    assert code == 2
    assert "does not exist" in err or "OpenCV is needed" in err


@pytest.mark.skipif(sys.platform == "win32", reason="pty emulators need POSIX")
def test_scan_real_rig_wrong_firmware_banner(tmp_path, capsys):
    pytest.importorskip("cv2")
    from hardware.emulators import HorusEmulator

    assert main(["scan", "--out", str(tmp_path / "v"), "--steps", "2", "--width", "160",
                 "--height", "120", "-q"]) == 0
    with HorusEmulator(fault="wrong_banner") as emu:
        code = main(["scan", "--out", str(tmp_path / "r"), "-q", "--calibration",
                     str(tmp_path / "v" / "scan.json"), "--port", emu.port, "--camera", "0",
                     "--camera", "1"])
    assert code == 2
    assert "instead of the Horus banner" in capsys.readouterr().err


def test_devices(capsys):
    assert main(["devices", "--max-cameras", "0"]) == 0
    assert "serial ports:" in capsys.readouterr().out
    assert main(["devices", "--json", "--max-cameras", "0"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert isinstance(data["serial_ports"], list) and data["cameras"] == []


def test_scan_places_a_bundled_sample_like_demo(tmp_path):
    # One placement rule for both commands: the bunny (metres) is scaled to 100 mm and stood on
    # the platform, so a short scan finds points on it.
    assert main(["scan", "--out", str(tmp_path / "s"), "--steps", "2", "--mesh", "bunny",
                 "--width", "160", "--height", "120", "-q"]) == 0
    meta = json.loads((tmp_path / "s" / "scan.json").read_text())
    assert meta["finished"] and sum(meta["points"]) > 0


def test_scan_refuses_to_overwrite_its_calibration(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["scan", "--out", str(out), "--steps", "2", "--width", "160", "--height", "120",
                 "-q"]) == 0
    before = (out / "scan.json").read_bytes()
    assert main(["scan", "--out", str(out), "-q", "--force", "--calibration", str(out / "scan.json"),
                 "--port", "/dev/ttyDOESNOTEXIST", "--camera", "0", "--camera", "1"]) == 2
    assert "is the input --calibration" in capsys.readouterr().err
    assert (out / "scan.json").read_bytes() == before


def test_scan_color_pass_colours_from_the_lit_frame(tmp_path):
    """``--color-pass`` reaches the scan loop: recorded in scan.json, and the points' colours
    are those of the lit frame (brighter than the room's light), not of the laser-off frame."""
    common = ["--steps", "2", "--width", "200", "--height", "150", "-q"]
    assert main(["scan", "--out", str(tmp_path / "room"), *common]) == 0
    assert main(["scan", "--out", str(tmp_path / "lit"), "--color-pass", *common]) == 0
    assert json.loads((tmp_path / "lit" / "scan.json").read_text())["settings"]["color_pass"] is True
    assert "color_pass" not in json.loads((tmp_path / "room" / "scan.json").read_text())["settings"]
    room, lit = (read_points(tmp_path / name / "camera1.ply") for name in ("room", "lit"))
    assert len(lit.points) == len(room.points) > 0
    assert lit.colors.astype(float).mean() > room.colors.astype(float).mean() + 20


@pytest.mark.parametrize("argv, match", [
    (["demo", "--poses", "2", "--color-pass"], "--color-pass is not available with --poses"),
    (["scan", "--out", "x", "--port", "/dev/null", "--camera", "0", "--color-pass"],
     "--color-pass needs a light the scan can switch on"),
])
def test_color_pass_refusals(argv, match, capsys):
    with pytest.raises(SystemExit, match="^2$"):
        main(argv)
    assert match in capsys.readouterr().err
