"""Listing the serial ports and cameras a rig could use (``bpa devices``)."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SerialPortInfo", "CameraInfo", "list_serial_ports", "list_cameras"]


@dataclass(frozen=True)
class SerialPortInfo:
    """One serial port: ``device`` is what to pass as ``port``."""

    device: str
    description: str
    hwid: str


@dataclass(frozen=True)
class CameraInfo:
    """One camera OpenCV could open: ``index`` is what to pass as ``camera``."""

    index: int
    width: int
    height: int


def list_serial_ports() -> list[SerialPortInfo]:
    """The serial ports pyserial can see, sorted by device name."""
    from serial.tools import list_ports

    ports = [SerialPortInfo(p.device, p.description or "", p.hwid or "") for p in list_ports.comports()]
    return sorted(ports, key=lambda p: p.device)


def list_cameras(max_index: int = 8, *, capture_factory=None) -> list[CameraInfo]:
    """Probe OpenCV camera indices ``0 .. max_index-1``; those that deliver a frame.

    Raises ``ImportError`` (with the install hint) when OpenCV is missing and no
    ``capture_factory`` is given.
    """
    if max_index < 0:
        raise ValueError(f"max_index must be >= 0, got {max_index}")
    if capture_factory is None:
        from .opencv_camera import import_cv2

        capture_factory = import_cv2().VideoCapture
    found = []
    for index in range(int(max_index)):
        cap = capture_factory(index)
        try:
            if cap is None or not cap.isOpened():
                continue
            ok, frame = cap.read()
            if ok and frame is not None:
                found.append(CameraInfo(index, int(frame.shape[1]), int(frame.shape[0])))
        finally:
            if cap is not None:
                cap.release()
    return found
