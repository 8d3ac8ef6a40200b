"""A camera read through OpenCV (``pip install bpa-scan[camera]`` for ``opencv-python-headless``).

OpenCV is imported only when a camera is opened, so the rest of :mod:`hardware` works without it.
"""
from __future__ import annotations

import numpy as np

from .errors import CameraError

__all__ = ["OpenCVCamera", "import_cv2"]


def import_cv2():
    """Import ``cv2`` or raise an ``ImportError`` that says how to install it."""
    try:
        import cv2  # optional extra "camera": only real cameras need OpenCV
    except ImportError as exc:
        raise ImportError("OpenCV is needed for real cameras: pip install 'bpa-scan[camera]' "
                          "(opencv-python-headless)") from exc
    return cv2


class OpenCVCamera:
    """A :class:`hardware.protocols.Camera` over ``cv2.VideoCapture``.

    Parameters
    ----------
    index : int
        OpenCV device index (``0`` is ``/dev/video0`` on Linux); see :func:`hardware.list_cameras`.
    width, height : int, optional
        Requested frame size.
    flush_frames : int
        Frames read and discarded by :meth:`flush`. USB cameras queue a few frames; without
        flushing after a laser switch, the next ``capture()`` shows the old laser state.
    gray : bool
        Return ``(h, w)`` uint8 (the red channel, where the laser is) instead of ``(h, w, 3)``
        RGB. Pass ``gray=False`` for a scan with colour.
    exposure : float, optional
        Set ``CAP_PROP_EXPOSURE`` when the camera supports it. Exposure is an *optional*
        capability: a camera that ignores it still works.
    capture_factory : callable, optional
        Replaces ``cv2.VideoCapture`` (tests).

    Raises
    ------
    CameraError
        No camera answers at ``index``, or it delivers no frame.
    """

    def __init__(self, index: int = 0, *, width: int | None = None, height: int | None = None,
                 flush_frames: int = 4, gray: bool = True, exposure: float | None = None,
                 capture_factory=None):
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise CameraError(f"camera index must be an integer >= 0, got {index!r}")
        if flush_frames < 0:
            raise ValueError(f"flush_frames must be >= 0, got {flush_frames}")
        self.index = int(index)
        self.flush_frames = int(flush_frames)
        self.gray = bool(gray)
        if capture_factory is None:
            cv2 = import_cv2()
            capture_factory = cv2.VideoCapture
            self._props = cv2
        else:
            self._props = None
        self._cap = capture_factory(self.index)
        if self._cap is None or not self._cap.isOpened():
            raise CameraError(f"camera index {self.index} does not exist or cannot be opened: run "
                              f"`bpa devices` to list cameras, and close other programs using it")
        if width is not None:
            self._set("CAP_PROP_FRAME_WIDTH", 3, width)
        if height is not None:
            self._set("CAP_PROP_FRAME_HEIGHT", 4, height)
        if exposure is not None:
            self.exposure = exposure
        ok, frame = self._cap.read()
        if not ok or frame is None:
            self._cap.release()
            raise CameraError(f"camera index {self.index} opened but delivers no frames: check "
                              f"the cable and that no other program holds it")

    def _set(self, name, fallback, value) -> bool:
        prop = getattr(self._props, name, fallback) if self._props is not None else fallback
        return bool(self._cap.set(prop, float(value)))

    @property
    def exposure(self) -> float:
        prop = getattr(self._props, "CAP_PROP_EXPOSURE", 15) if self._props is not None else 15
        return float(self._cap.get(prop))

    @exposure.setter
    def exposure(self, value: float) -> None:
        self._set("CAP_PROP_EXPOSURE", 15, value)  # silently ignored by cameras without it

    def flush(self) -> None:
        """Drop the frames the driver has buffered (call after every laser switch or move)."""
        for _ in range(self.flush_frames):
            self._cap.grab()

    def capture(self) -> np.ndarray:
        """One frame: ``(h, w)`` uint8 (red channel) when ``gray``, else ``(h, w, 3)`` uint8 RGB.

        OpenCV delivers BGR (BGRA for some drivers); this is the one place that order is turned
        into the RGB that :class:`hardware.protocols.Camera` promises (an alpha channel is dropped).
        """
        ok, frame = self._cap.read()
        if not ok or frame is None:
            raise CameraError(f"camera index {self.index} stopped delivering frames: check the "
                              f"USB cable")
        frame = np.asarray(frame)
        if frame.dtype != np.uint8:
            frame = np.clip(frame, 0, 255).astype(np.uint8)
        if frame.ndim == 3 and frame.shape[2] >= 3:
            if self.gray:
                return np.ascontiguousarray(frame[:, :, 2])  # BGR: the red laser is channel 2
            return np.ascontiguousarray(frame[:, :, 2::-1])  # BGR(A) -> RGB
        return frame

    def close(self) -> None:
        self._cap.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
