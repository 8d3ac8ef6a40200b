"""Real devices: listing the serial ports and cameras a rig could use (``bpa devices``), and
assembling a rig of them from a calibration (``bpa scan --port``)."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from serial.tools import list_ports

from triangulation import RigCalibration

from .fabscan import FabScanBoard
from .horus import HorusBoard
from .opencv_camera import OpenCVCamera, import_cv2
from .protocols import Rig

__all__ = ["SerialPortInfo", "CameraInfo", "list_serial_ports", "list_cameras", "read_calibration",
           "open_rig", "FIRMWARES"]

#: Board drivers by firmware name.
FIRMWARES = {"horus": HorusBoard, "fabscan": FabScanBoard}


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


def read_calibration(path) -> RigCalibration:
    """The rig calibration in a JSON file: a calibration file, or the one a ``scan.json`` holds.

    Parameters
    ----------
    path : str or Path
        A file written by :meth:`RigCalibration.save` (any version), a previous scan's
        ``scan.json`` (its ``settings.calibration``), or a document with a ``calibration`` key.

    Returns
    -------
    RigCalibration

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValueError
        Not JSON, or no readable calibration in it (the message names the file and the fault).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"--calibration {str(path)!r} does not exist")
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:
        raise ValueError(f"--calibration {str(path)!r} is not valid JSON: {exc}") from exc
    if isinstance(data, dict) and "calibration" in data.get("settings", {}):
        data = data["settings"]["calibration"]  # a scan.json
    elif isinstance(data, dict) and "calibration" in data:
        data = data["calibration"]
    try:
        return RigCalibration.from_dict(data)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"--calibration {str(path)!r}: {exc}") from exc


def open_rig(port, *, firmware: str = "horus", cameras, calibration) -> Rig:
    """A rig of real devices: one turntable/laser board and OpenCV cameras, with their calibration.

    Parameters
    ----------
    port : str
        Serial port of the board (``/dev/ttyUSB0``, ``COM3``; see :func:`list_serial_ports`).
    firmware : {"horus", "fabscan"}
        The board's firmware (:data:`FIRMWARES`).
    cameras : sequence of int
        OpenCV camera indices (see :func:`list_cameras`), in the calibration's camera order.
    calibration : str, Path or RigCalibration
        The rig's calibration, or a file :func:`read_calibration` reads.

    Returns
    -------
    Rig
        Named ``"<firmware>:<port>"``; the board's first ``len(calibration.planes)`` lasers.
        Close it (``with open_rig(...) as rig:``) to switch the lasers off and release the
        devices.

    Raises
    ------
    FileNotFoundError
        The calibration file does not exist.
    ValueError
        No cameras or no calibration given, an unknown firmware, a calibration for another number
        of cameras or for more lasers than the board has; a port that cannot be opened
        (:class:`hardware.errors.PortError`) or a camera that does not deliver frames
        (:class:`hardware.errors.CameraError`).
    ImportError
        OpenCV is not installed (``pip install 'bpa-scan[camera]'``).
    hardware.errors.BoardError
        The board was opened but does not answer as ``firmware`` should.
    """
    if firmware not in FIRMWARES:
        raise ValueError(f"firmware must be one of {sorted(FIRMWARES)}, got {firmware!r}")
    if not cameras:
        raise ValueError("a real rig needs --camera I for each camera (see `bpa devices`)")
    if calibration is None:
        raise ValueError("a real rig needs --calibration JSON (cameras, laser planes, turntable)")
    cameras = list(cameras)
    cal = calibration if isinstance(calibration, RigCalibration) else read_calibration(calibration)
    if len(cal.cameras) != len(cameras):
        raise ValueError(f"--calibration describes {len(cal.cameras)} cameras but "
                         f"{len(cameras)} --camera were given")
    import_cv2()
    board = FIRMWARES[firmware](port)
    opened = []
    try:
        for index, model in zip(cameras, cal.cameras):
            opened.append(OpenCVCamera(index, width=model.width, height=model.height))
        lasers = board.lasers[:len(cal.planes)]
        if len(lasers) < len(cal.planes):
            raise ValueError(f"--calibration has {len(cal.planes)} laser planes, the board "
                             f"{len(board.lasers)} lasers")
        return Rig(opened, lasers, board, cal, name=f"{firmware}:{port}",
                   info={"port": port, "firmware": firmware, "cameras": cameras})
    except BaseException:
        for cam in opened:
            cam.close()
        board.close()
        raise
