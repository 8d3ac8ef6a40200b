"""The rig calibration: cameras, laser planes and turntable axis, and its JSON file."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bpa.io import json_safe

from .._validate import as_scalar
from ..camera import CameraModel
from ..geometry import LaserPlane, TurntableAxis
from ._common import CalibrationError

FORMAT = "bpa-scan/rig-calibration"
#: Version 2 holds one plane per laser (``"laser_planes"``); version 1 held one ``"laser_plane"``.
VERSION = 2


@dataclass
class RigCalibration:
    """Where everything is: the cameras, one plane per laser and the turntable axis.

    The one calibration of a rig: :mod:`triangulation.calibration` produces it, the scan loop
    triangulates with it, ``scan.json`` records it, and ``bpa scan --calibration`` reads it back.

    Attributes
    ----------
    cameras : list of CameraModel
        One per physical camera, in the rig's camera order.
    planes : list of LaserPlane
        One per laser, in the rig's laser order.
    turntable : TurntableAxis
    quality : dict
        Numbers behind the calibration's gates (reprojection RMS, plane residual, circle
        residuals ...); ``quality["units"]`` names the length unit when it is known.

    Raises
    ------
    TypeError
        An element of the wrong type (e.g. a single LaserPlane instead of a list of them).
    """

    cameras: list
    planes: list
    turntable: TurntableAxis
    quality: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.planes, (list, tuple)):
            raise TypeError(f"planes must be a list of LaserPlane, got {type(self.planes).__name__}")
        self.cameras, self.planes = list(self.cameras), list(self.planes)
        for i, c in enumerate(self.cameras):
            if not isinstance(c, CameraModel):
                raise TypeError(f"cameras[{i}] must be a CameraModel, got {type(c).__name__}")
        for i, p in enumerate(self.planes):
            if not isinstance(p, LaserPlane):
                raise TypeError(f"planes[{i}] must be a LaserPlane, got {type(p).__name__}")
        if not isinstance(self.turntable, TurntableAxis):
            raise TypeError(f"turntable must be a TurntableAxis, got {type(self.turntable).__name__}")

    def to_dict(self):
        """The JSON document (:data:`FORMAT`, version :data:`VERSION`) that :meth:`save` writes."""
        return {"format": FORMAT, "version": VERSION,
                "units": self.quality.get("units", "board units (the square size's unit)"),
                "cameras": [c.to_dict() for c in self.cameras],
                "laser_planes": [p.to_dict() for p in self.planes],
                "turntable": self.turntable.to_dict(),
                "quality": json_safe(self.quality)}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`; also reads the two older layouts.

        Version 1 files (one ``"laser_plane"``, written by :meth:`save` before a rig could have
        several lasers) and the unversioned calibration inside older ``scan.json`` files
        (``"planes"``, no ``"format"``) are read as they are.

        Raises
        ------
        ValueError
            Not a calibration document, a newer version, or a missing key (named).
        """
        if not isinstance(d, dict):
            raise ValueError(f"not a {FORMAT} document")
        if "format" not in d and "planes" in d:  # the calibration inside an older scan.json
            return cls(*_parts(d, "planes"))
        if d.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} document")
        if int(d.get("version", 0)) > VERSION:
            raise ValueError(f"calibration file version {d['version']} is newer than {VERSION}")
        if int(d.get("version", 0)) < 2:
            cameras, planes, turntable = _parts(d, "laser_plane")
        else:
            cameras, planes, turntable = _parts(d, "laser_planes")
        return cls(cameras, planes, turntable, dict(d.get("quality", {})))

    def save(self, path):
        """Write the calibration as indented JSON (UTF-8)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path):
        """Read a file written by :meth:`save` (any version); ValueError for anything else."""
        try:
            d = json.loads(Path(path).read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not a JSON calibration file ({exc})") from exc
        return cls.from_dict(d)

    def transformed(self, rotation, translation):
        """The rig after the rigid world change ``X_new = rotation @ X + translation``."""
        q = np.asarray(rotation, dtype=np.float64)
        o = np.asarray(translation, dtype=np.float64)
        cams = []
        for c in self.cameras:
            r = c.rotation @ q.T
            cams.append(c.with_pose(r, c.translation - r @ o))
        return RigCalibration(cams, [p.transformed(q, o) for p in self.planes],
                              self.turntable.transformed(q, o), dict(self.quality))

    def in_paper_frame(self, platform_offset=0.0):
        """Re-express the rig in the paper's frame.

        y = turntable axis direction, x = the normal of laser 0's plane made perpendicular to y
        (so that plane is x = const, 0 when the laser passes through the axis), z = x × y; origin
        on the axis at ``turntable.axis_point - platform_offset · y`` (give the height of the
        calibration corner above the platform to put the origin on the platform).
        """
        y = self.turntable.axis_direction
        n = self.planes[0].normal
        x = n - (n @ y) * y
        if np.linalg.norm(x) < 1e-6:
            raise CalibrationError("the laser plane is perpendicular to the turntable axis")
        x /= np.linalg.norm(x)
        z = np.cross(x, y)
        q = np.stack([x, y, z])
        origin = self.turntable.axis_point - as_scalar(platform_offset, "platform_offset") * y
        return self.transformed(q, -q @ origin)


def _parts(d, planes_key):
    """Cameras, planes and turntable of a calibration dict; ``planes_key`` names its layout."""
    for key in ("cameras", planes_key, "turntable"):
        if key not in d:
            raise ValueError(f"calibration: missing key {key!r}")
    raw = d[planes_key]
    planes = [LaserPlane.from_dict(raw)] if planes_key == "laser_plane" else \
        [LaserPlane.from_dict(p) for p in raw]
    return ([CameraModel.from_dict(c) for c in d["cameras"]], planes,
            TurntableAxis.from_dict(d["turntable"]))
