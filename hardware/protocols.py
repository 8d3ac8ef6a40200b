"""The device Protocols the scan loop talks to, and the :class:`Rig` that holds them.

The Protocols are structural (:class:`typing.Protocol`): any object with the right methods is a
camera, a laser or a turntable; nothing has to inherit from anything. Only the methods listed
are required. Settings such as exposure, gain or white balance are *optional capabilities*: a
camera that has them exposes e.g. ``exposure`` as a settable attribute, and code asks with
:func:`has_capability` instead of refusing a camera that lacks them (Horus #56, #98 rejected
such cameras).

Units: the turntable API works in **degrees** (what the firmware speaks); the calibration
(:class:`triangulation.TurntableAxis`) and the triangulator work in radians. The scan loop converts.

:class:`RigCalibration` is :class:`triangulation.calibration.RigCalibration` (one class, one file
format), re-exported here because every :class:`Rig` holds one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from triangulation.calibration import RigCalibration

__all__ = ["Camera", "Laser", "Turntable", "Rig", "RigCalibration", "has_capability"]


@runtime_checkable
class Camera(Protocol):
    """Something that captures images.

    ``capture()`` returns the next frame taken *after* the call began, as ``(h, w)`` uint8 (grey,
    or the laser's channel) or ``(h, w, 3)`` uint8 **RGB** in sRGB (drivers convert their own
    order once, as :class:`hardware.OpenCVCamera` does OpenCV's BGR). A colour camera gives the
    scan its points' colours; the profiler reads its red channel (the laser's). A camera that
    buffers frames (USB webcams do) may also offer
    ``flush()``, which the scan loop calls after every laser switch and turntable move, so that
    no stale frame shows the previous state.
    """

    def capture(self) -> np.ndarray: ...


@runtime_checkable
class Laser(Protocol):
    """A line laser that can be switched on and off."""

    def on(self) -> None: ...

    def off(self) -> None: ...

    @property
    def is_on(self) -> bool: ...


@runtime_checkable
class Turntable(Protocol):
    """A rotating platform, positioned in degrees (absolute, about its axis, right-handed).

    Optional: ``set_angle(angle_deg)`` declares where the platform stands without moving it (a
    resumed scan needs it when the driver's count started again at 0).
    """

    def enable(self) -> None: ...

    def disable(self) -> None: ...

    def move_to(self, angle_deg: float) -> None:
        """Move to the absolute platform angle ``angle_deg`` and return once it is there."""

    @property
    def angle_deg(self) -> float: ...


def has_capability(device: Any, name: str) -> bool:
    """True when ``device`` offers the optional capability ``name`` (e.g. ``"exposure"``)."""
    return hasattr(device, name)


@dataclass
class Rig:
    """Two or more cameras, one or more lasers, a turntable, and their calibration.

    Attributes
    ----------
    cameras : list of Camera
    lasers : list of Laser
    turntable : Turntable
    calibration : RigCalibration
        ``calibration.cameras[i]`` describes ``cameras[i]``; ``calibration.planes[j]`` the plane
        of ``lasers[j]``.
    name : str
        Free text recorded in ``scan.json`` (``"virtual"``, ``"horus:/dev/ttyUSB0"`` ...).
    info : dict
        Free JSON-ready facts about the rig, recorded in ``scan.json``.
    light : object with on(), off() and is_on, optional
        A light for the lit colour pass (``scan(..., color_pass=True)``), e.g. a board's LED
        ring; without one, the colour pass is a second laser-off frame.
    """

    cameras: list
    lasers: list
    turntable: Turntable
    calibration: RigCalibration
    name: str = "rig"
    info: dict = field(default_factory=dict)
    light: Any = None

    def __post_init__(self):
        if len(self.cameras) < 1:
            raise ValueError("rig: cameras must hold at least one camera")
        if len(self.lasers) < 1:
            raise ValueError("rig: lasers must hold at least one laser")
        if len(self.calibration.cameras) != len(self.cameras):
            raise ValueError(f"rig: calibration has {len(self.calibration.cameras)} cameras, "
                             f"the rig has {len(self.cameras)}")
        if len(self.calibration.planes) != len(self.lasers):
            raise ValueError(f"rig: calibration has {len(self.calibration.planes)} laser planes, "
                             f"the rig has {len(self.lasers)} lasers")
        for i, cam in enumerate(self.cameras):
            if not isinstance(cam, Camera):
                raise TypeError(f"rig: cameras[{i}] has no capture() method")
        for i, las in enumerate(self.lasers):
            if not isinstance(las, Laser):
                raise TypeError(f"rig: lasers[{i}] is not a Laser (needs on(), off(), is_on)")
        if self.light is not None and not isinstance(self.light, Laser):
            raise TypeError("rig: light must have on(), off() and is_on")
        if not isinstance(self.turntable, Turntable):
            raise TypeError("rig: turntable is not a Turntable (needs enable(), disable(), "
                            "move_to(), angle_deg)")

    def close(self) -> None:
        """Switch every laser off, disable the motor and close what can be closed (best effort)."""
        for las in [*self.lasers, *([self.light] if self.light is not None else [])]:
            try:
                las.off()
            except Exception:  # noqa: BLE001 - closing must not hide the original failure
                pass
        try:
            self.turntable.disable()
        except Exception:  # noqa: BLE001
            pass
        seen = set()
        for dev in [*self.cameras, *self.lasers, self.turntable]:
            closer = getattr(dev, "close", None)
            owner = getattr(dev, "board", dev)
            if closer is not None and id(owner) not in seen:
                seen.add(id(owner))
                try:
                    closer()
                except Exception:  # noqa: BLE001
                    pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
