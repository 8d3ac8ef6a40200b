"""The device Protocols the scan loop talks to, and the :class:`Rig` that holds them.

The Protocols are structural (:class:`typing.Protocol`): any object with the right methods is a
camera, a laser or a turntable; nothing has to inherit from anything. Only the methods listed
are required. Settings such as exposure, gain or white balance are *optional capabilities*: a
camera that has them exposes e.g. ``exposure`` as a settable attribute, and code asks with
:func:`has_capability` instead of refusing a camera that lacks them (Horus #56, #98 rejected
such cameras).

Units: the turntable API works in **degrees** (what the firmware speaks); the calibration
(:class:`triangulation.Turntable`) and the triangulator work in radians. The scan loop converts.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Camera", "Laser", "Turntable", "Rig", "RigCalibration", "has_capability"]


@runtime_checkable
class Camera(Protocol):
    """Something that captures images.

    ``capture()`` returns the next frame taken *after* the call began, as ``(h, w)`` or
    ``(h, w, 3)`` uint8. A camera that buffers frames (USB webcams do) may also offer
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
    """A rotating platform, positioned in degrees (absolute, about its axis, right-handed)."""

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
class RigCalibration:
    """Where everything is, in the world frame of the paper (origin at the platform centre, y up).

    Attributes
    ----------
    cameras : list of triangulation.Camera
        One per physical camera, in the rig's camera order.
    planes : list of triangulation.LaserPlane
        One per laser, in the rig's laser order.
    turntable : triangulation.Turntable
    """

    cameras: list
    planes: list
    turntable: Any

    def to_dict(self) -> dict:
        """A JSON-ready description (used in ``scan.json``)."""
        return {
            "cameras": [c.to_dict() for c in self.cameras],
            "planes": [{"normal": [float(v) for v in np.asarray(p.normal)], "offset": float(p.offset)}
                       for p in self.planes],
            "turntable": {
                "axis_point": [float(v) for v in np.asarray(self.turntable.axis_point)],
                "axis_direction": [float(v) for v in np.asarray(self.turntable.axis_direction)],
            },
        }

    @classmethod
    def from_dict(cls, data: dict) -> "RigCalibration":
        """Inverse of :meth:`to_dict`; raises ``ValueError`` naming the missing key.

        Also reads the file that calibration writes
        (:meth:`triangulation.calibration.RigCalibration.save`: one ``laser_plane``), so that a
        rig calibrated with :mod:`triangulation` can scan with ``bpa scan --calibration``.
        """
        from triangulation import Camera as CameraModel, LaserPlane, Turntable as TurntableModel

        if isinstance(data, dict) and "planes" not in data and "laser_plane" in data:
            from triangulation.calibration import RigCalibration as Calibrated

            calibrated = Calibrated.from_dict(data)
            return cls(list(calibrated.cameras), [calibrated.laser], calibrated.turntable)
        try:
            cameras = [CameraModel.from_dict(c) for c in data["cameras"]]
            planes = [LaserPlane(np.asarray(p["normal"], dtype=np.float64), float(p["offset"]))
                      for p in data["planes"]]
            tt = data["turntable"]
            turntable = TurntableModel(np.asarray(tt["axis_point"], dtype=np.float64),
                                       np.asarray(tt["axis_direction"], dtype=np.float64))
        except KeyError as exc:
            raise ValueError(f"calibration: missing key {exc.args[0]!r}") from exc
        return cls(cameras, planes, turntable)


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
    """

    cameras: list
    lasers: list
    turntable: Turntable
    calibration: RigCalibration
    name: str = "rig"
    info: dict = field(default_factory=dict)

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
        if not isinstance(self.turntable, Turntable):
            raise TypeError("rig: turntable is not a Turntable (needs enable(), disable(), "
                            "move_to(), angle_deg)")

    def close(self) -> None:
        """Switch every laser off, disable the motor and close what can be closed (best effort)."""
        for las in self.lasers:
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
