"""hardware: device Protocols, real serial/OpenCV back ends, firmware emulators, a virtual rig,
the one rule that places a mesh on the platform, and the scan loop.

Imports public names of :mod:`triangulation` (camera model, profiler, triangulator, the rig
calibration, colour sampling) and of the ``bpa`` core (:mod:`bpa.io` for PLY writing,
:mod:`bpa.samples` for the bundled meshes, :mod:`bpa.colour` for the sRGB curve), nothing else of
the project. Public names load on first use, so
``import hardware`` stays cheap and does not need OpenCV.
"""
from __future__ import annotations

import importlib

_LAZY = {
    "Camera": "hardware.protocols",
    "Laser": "hardware.protocols",
    "Turntable": "hardware.protocols",
    "Rig": "hardware.protocols",
    "RigCalibration": "hardware.protocols",
    "has_capability": "hardware.protocols",
    "HorusBoard": "hardware.horus",
    "FabScanBoard": "hardware.fabscan",
    "OpenCVCamera": "hardware.opencv_camera",
    "HorusEmulator": "hardware.emulators",
    "FabScanEmulator": "hardware.emulators",
    "list_serial_ports": "hardware.devices",
    "list_cameras": "hardware.devices",
    "read_calibration": "hardware.devices",
    "open_rig": "hardware.devices",
    "pencil_holder": "hardware.objects",
    "sphere": "hardware.objects",
    "place_object": "hardware.objects",
    "rest_poses": "hardware.objects",
    "Placement": "hardware.objects",
    "VirtualRig": "hardware.virtual",
    "virtual_rig": "hardware.virtual",
    "RigGeometry": "hardware.virtual",
    "scan": "hardware.scan_loop",
    "ScanResult": "hardware.scan_loop",
    "ScanTimings": "hardware.scan_loop",
    "load_scan": "hardware.scan_loop",
    "ScanResolution": "hardware.scan_loop",
    "scan_resolution": "hardware.scan_loop",
    "MAX_STEPS": "hardware.limits",
    "MAX_IMAGE_SIDE": "hardware.limits",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'hardware' has no attribute {name!r}")


def __dir__():
    return __all__
