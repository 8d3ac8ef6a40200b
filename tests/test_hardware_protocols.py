"""Rig and RigCalibration: validation, JSON round trip, best-effort close."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hardware.protocols import Rig, RigCalibration, has_capability
from hardware.virtual import RigGeometry, VirtualLaser, VirtualTurntable


class Cam:
    def __init__(self):
        self.closed = False

    def capture(self):
        return np.zeros((4, 4), np.uint8)

    def close(self):
        self.closed = True


class BrokenLaser(VirtualLaser):
    def off(self):
        raise OSError("board gone")


def test_calibration_round_trip():
    cal = RigGeometry(width=320, height=240).calibration()
    data = json.loads(json.dumps(cal.to_dict()))
    back = RigCalibration.from_dict(data)
    assert back.cameras == cal.cameras
    assert np.allclose(back.planes[0].normal, cal.planes[0].normal)
    assert np.allclose(back.turntable.axis_direction, [0.0, 1.0, 0.0])
    assert back.to_dict() == data
    del data["laser_planes"]
    with pytest.raises(ValueError, match="missing key 'laser_planes'"):
        RigCalibration.from_dict(data)


def test_one_rig_calibration_class():
    import triangulation
    from triangulation.calibration import RigCalibration as Calibrated

    assert RigCalibration is Calibrated is triangulation.RigCalibration


def test_rig_validation():
    cal = RigGeometry(width=320, height=240).calibration()
    with pytest.raises(ValueError, match="calibration has 2 cameras, the rig has 1"):
        Rig([Cam()], [VirtualLaser()], VirtualTurntable(), cal)
    with pytest.raises(TypeError, match=r"cameras\[1\] has no capture"):
        Rig([Cam(), object()], [VirtualLaser()], VirtualTurntable(), cal)
    with pytest.raises(TypeError, match="turntable is not a Turntable"):
        Rig([Cam(), Cam()], [VirtualLaser()], object(), cal)
    with pytest.raises(ValueError, match="at least one laser"):
        Rig([Cam(), Cam()], [], VirtualTurntable(), cal)


def test_rig_close_is_best_effort():
    cal = RigGeometry(width=320, height=240).calibration()
    cams = [Cam(), Cam()]
    with Rig(cams, [BrokenLaser()], VirtualTurntable(), cal):
        pass
    assert all(c.closed for c in cams)     # a failing laser did not stop the rest
    assert not has_capability(cams[0], "exposure") and has_capability(cams[0], "capture")


def test_rig_calibration_reads_the_file_that_calibration_writes(tmp_path):
    """A rig calibrated with triangulation.calibration scans with bpa scan --calibration."""
    from hardware.devices import read_calibration
    from triangulation import CameraModel, LaserPlane, TurntableAxis

    cams = [CameraModel.look_at((x, 120.0, 300.0), (0.0, 50.0, 0.0), fx=900.0, width=640, height=480)
            for x in (-120.0, 120.0)]
    calibrated = RigCalibration(cams, [LaserPlane((1.0, 0.0, 0.0), 0.0)],
                                TurntableAxis((0, 0, 0), (0, 1, 0)), {"units": "mm"})
    path = tmp_path / "calibration.json"
    calibrated.save(path)
    rig = read_calibration(path)
    assert len(rig.cameras) == 2 and len(rig.planes) == 1
    np.testing.assert_allclose(rig.planes[0].normal, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(rig.cameras[1].center, cams[1].center)
    with pytest.raises(ValueError, match="missing key 'turntable'"):
        RigCalibration.from_dict({"cameras": [], "planes": []})


def test_read_calibration_of_an_older_scan_json(tmp_path):
    """``scan.json`` files written before the one calibration format (``planes``, no format)."""
    from hardware.devices import read_calibration

    cal = RigGeometry(width=320, height=240).calibration()
    legacy = {"cameras": [c.to_dict() for c in cal.cameras],
              "planes": [{"normal": [1.0, 0.0, 0.0], "offset": 0.0}],
              "turntable": {"axis_point": [0.0, 0.0, 0.0], "axis_direction": [0.0, 1.0, 0.0]}}
    path = tmp_path / "scan.json"
    path.write_text(json.dumps({"format": "bpa-scan/1", "settings": {"calibration": legacy}}))
    back = read_calibration(path)
    assert back.cameras == cal.cameras and len(back.planes) == 1
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_calibration(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="is not valid JSON"):
        read_calibration(tmp_path / "bad.json")
    (tmp_path / "odd.json").write_text("{}")
    with pytest.raises(ValueError, match="not a bpa-scan/rig-calibration document"):
        read_calibration(tmp_path / "odd.json")


def test_open_rig_checks_before_opening_anything(tmp_path):
    from hardware.devices import open_rig

    cal = RigGeometry(width=320, height=240).calibration()
    with pytest.raises(ValueError, match="needs --camera"):
        open_rig("/dev/ttyDOESNOTEXIST", cameras=[], calibration=cal)
    with pytest.raises(ValueError, match="needs --calibration"):
        open_rig("/dev/ttyDOESNOTEXIST", cameras=[0], calibration=None)
    with pytest.raises(ValueError, match="describes 2 cameras but 1 --camera"):
        open_rig("/dev/ttyDOESNOTEXIST", cameras=[0], calibration=cal)
    with pytest.raises(ValueError, match="firmware must be one of"):
        open_rig("/dev/ttyDOESNOTEXIST", firmware="grbl", cameras=[0, 1], calibration=cal)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        open_rig("/dev/ttyDOESNOTEXIST", cameras=[0, 1], calibration=tmp_path / "nope.json")


@pytest.mark.skipif(__import__("sys").platform == "win32", reason="pty emulators need POSIX")
def test_open_rig_closes_the_board_when_the_handshake_fails():
    pytest.importorskip("cv2")
    from hardware.devices import open_rig
    from hardware.emulators import HorusEmulator
    from hardware.errors import HandshakeError

    cal = RigGeometry(width=320, height=240).calibration()
    with HorusEmulator(fault="wrong_banner") as emu:
        with pytest.raises(HandshakeError, match="instead of the Horus banner"):
            open_rig(emu.port, cameras=[0, 1], calibration=cal)
