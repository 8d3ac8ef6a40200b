"""Devices that fail on purpose, for the scan loop's fault and resume tests."""
from __future__ import annotations


class Exploding:
    """A camera that fails after ``n`` captures (a cable pulled mid-scan)."""

    def __init__(self, cam, n):
        self.cam, self.n = cam, n

    def capture(self):
        if self.n <= 0:
            raise OSError("camera unplugged")
        self.n -= 1
        return self.cam.capture()
