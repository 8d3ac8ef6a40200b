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
