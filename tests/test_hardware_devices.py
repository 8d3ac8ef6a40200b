"""OpenCV camera back end (with a fake VideoCapture), device listing, Protocol conformance."""
from __future__ import annotations

import numpy as np
import pytest

from hardware.devices import list_cameras, list_serial_ports
from hardware.errors import CameraError
from hardware.opencv_camera import OpenCVCamera
from hardware.protocols import Camera, Laser, Turntable


class FakeCapture:
    """A webcam that queues 3 frames: each frame shows the laser state when it was exposed."""

    def __init__(self, index, *, exists=(0, 1), state=None):
        self.index = index
        self.opened = index in exists
        self.state = state if state is not None else {"laser": 0}
        self.queue = []
        self.props = {}
        self.released = False

    def isOpened(self):
        return self.opened

    def _expose(self):
        self.queue.append(np.full((4, 6, 3), 200 if self.state["laser"] else 10, np.uint8))
        while len(self.queue) > 3:
            self.queue.pop(0)

    def grab(self):
        self._expose()
        self.queue.pop(0)
        return True

    def read(self):
        if not self.opened:
            return False, None
        while len(self.queue) < 3:
            self._expose()
        frame = self.queue.pop(0)
        self._expose()
        return True, frame

    def set(self, prop, value):
        self.props[prop] = value
        return True

    def get(self, prop):
        return self.props.get(prop, -1.0)

    def release(self):
        self.released = True


def test_flush_drops_stale_frames():
    state = {"laser": 0}
    cam = OpenCVCamera(0, capture_factory=lambda i: FakeCapture(i, state=state), flush_frames=3)
    assert isinstance(cam, Camera)
    assert cam.capture().shape == (4, 6)
    state["laser"] = 1
    stale = cam.capture()
    assert stale.max() == 10  # without a flush the buffered frame still shows the laser off
    cam.flush()
    assert cam.capture().min() == 200


def test_colour_frames_and_exposure_is_optional():
    cam = OpenCVCamera(1, capture_factory=FakeCapture, gray=False, exposure=-4)
    assert cam.capture().shape == (4, 6, 3)
    assert cam.exposure == -4.0
    cam.close()
    assert cam._cap.released


def test_colour_frames_are_rgb_converted_once_from_opencvs_bgr():
    class BGRCapture(FakeCapture):
        def read(self):
            frame = np.zeros((2, 3, 3), np.uint8)
            frame[..., 0], frame[..., 1], frame[..., 2] = 10, 20, 30     # B, G, R
            return True, frame

    rgb = OpenCVCamera(0, capture_factory=BGRCapture, gray=False).capture()
    assert rgb.shape == (2, 3, 3) and rgb[0, 0].tolist() == [30, 20, 10] and rgb.flags.c_contiguous
    red = OpenCVCamera(0, capture_factory=BGRCapture).capture()
    assert red.shape == (2, 3) and int(red[0, 0]) == 30


def test_unknown_camera_index():
    with pytest.raises(CameraError, match="camera index 5 does not exist"):
        OpenCVCamera(5, capture_factory=FakeCapture)
    with pytest.raises(ValueError, match="integer >= 0"):
        OpenCVCamera(-1, capture_factory=FakeCapture)


def test_list_cameras_with_fake():
    cams = list_cameras(4, capture_factory=FakeCapture)
    assert [(c.index, c.width, c.height) for c in cams] == [(0, 6, 4), (1, 6, 4)]


def test_list_serial_ports_sees_an_emulator():
    pytest.importorskip("termios")
    from hardware.emulators import HorusEmulator

    ports = list_serial_ports()
    assert all(isinstance(p.device, str) for p in ports)
    with HorusEmulator():  # a pty is not a USB port: pyserial lists it or not; listing must not fail
        assert isinstance(list_serial_ports(), list)


def test_real_opencv_missing_index():
    pytest.importorskip("cv2")
    with pytest.raises(CameraError, match="does not exist"):
        OpenCVCamera(97)


def test_boards_are_turntables_and_lasers():
    pytest.importorskip("termios")
    from hardware.emulators import HorusEmulator
    from hardware.horus import HorusBoard

    with HorusEmulator() as emu, HorusBoard(emu.port, timeout=0.2) as board:
        assert isinstance(board, Turntable)
        assert all(isinstance(las, Laser) for las in board.lasers)
