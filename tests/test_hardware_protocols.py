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
    del data["planes"]
    with pytest.raises(ValueError, match="missing key 'planes'"):
        RigCalibration.from_dict(data)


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
    from hardware.protocols import RigCalibration as RigFile
    from triangulation import Camera, LaserPlane, Turntable
    from triangulation.calibration import RigCalibration as Calibrated

    cams = [Camera.look_at((x, 120.0, 300.0), (0.0, 50.0, 0.0), fx=900.0, width=640, height=480)
            for x in (-120.0, 120.0)]
    calibrated = Calibrated(cams, LaserPlane((1.0, 0.0, 0.0), 0.0), Turntable((0, 0, 0), (0, 1, 0)),
                            {"units": "mm"})
    path = tmp_path / "calibration.json"
    calibrated.save(path)
    import json

    rig = RigFile.from_dict(json.loads(path.read_text()))
    assert len(rig.cameras) == 2 and len(rig.planes) == 1
    np.testing.assert_allclose(rig.planes[0].normal, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(rig.cameras[1].center, cams[1].center)
    with pytest.raises(ValueError, match="missing key 'turntable'"):
        RigFile.from_dict({"cameras": [], "planes": []})
