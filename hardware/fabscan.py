"""Driver for FabScan / FabScanPi boards (Arduino firmware), over pyserial.

Protocol (lines end in ``\\n``; every command is answered by one line, ``ok`` or ``error...``,
except ``M200`` which answers with the version line):

========================  ==================================================
``M200``                  firmware version, e.g. ``FabScanPi v.20240101``
``M17`` / ``M18``         turntable motor enable / disable
``G02 T<steps> F<feed>``  relative turntable move of ``steps`` micro-steps at ``feed`` steps/s;
                          blocking: ``ok`` comes once the move is done
``M19`` / ``M20``         laser 1 on / off
``M21`` / ``M22``         laser 0 on / off
========================  ==================================================

FabScanPi's own server calls ``sys.exit`` when the port fails; here every failure raises an
exception (:mod:`hardware.errors`) that says what to check.
"""
from __future__ import annotations

import math

from ._serial import SerialBoard, SerialLink, open_serial
from .errors import BoardTimeoutError, HandshakeError
from .horus import BoardLaser

__all__ = ["FabScanBoard"]

_LASER_CODES = {0: ("M21", "M22"), 1: ("M19", "M20")}


class FabScanBoard(SerialBoard):
    """A FabScan turntable + laser board.

    Parameters
    ----------
    port : str
    baudrate : int
        115200 for FabScanPi firmware.
    timeout : float
        Seconds to wait for one reply line.
    move_timeout : float
        Seconds to wait for the ``ok`` of a blocking move: the whole wait, not re-sent.
    retries : int
    steps_per_revolution : int
        Micro-steps per platform revolution (3200 = 200 full steps × 16).
    feed : float
        Speed of moves in steps/s (the ``F`` of ``G02``).
    n_lasers : {1, 2}
    direction : {1, -1}
        Sign between the calibration's platform angle and the firmware's step direction.
    serial_factory : callable, optional

    Notes
    -----
    Moves are relative in the firmware; the driver keeps the absolute position in whole
    micro-steps, so rounding never accumulates: ``move_to(a)`` goes to the step nearest to
    ``a`` and :attr:`angle_deg` reports that step's angle.
    """

    banner_prefix = "FabScan"
    firmware = "fabscan"

    def __init__(self, port: str, *, baudrate: int = 115200, timeout: float = 2.0,
                 move_timeout: float = 60.0, retries: int = 2, steps_per_revolution: int = 3200,
                 feed: float = 1000.0, n_lasers: int = 1, direction: int = 1, serial_factory=None):
        if n_lasers not in (1, 2):
            raise ValueError(f"n_lasers must be 1 or 2 for FabScan boards, got {n_lasers}")
        if int(steps_per_revolution) <= 0:
            raise ValueError(f"steps_per_revolution must be > 0, got {steps_per_revolution}")
        if not feed > 0:
            raise ValueError(f"feed must be > 0 steps/s, got {feed}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be 1 or -1, got {direction!r}")
        self.port = port
        self.steps_per_revolution = int(steps_per_revolution)
        self.feed = float(feed)
        self.move_timeout = float(move_timeout)
        self.direction = int(direction)
        self.laser_state = [False] * int(n_lasers)
        self.enabled = False
        self._steps = 0
        self.version = None
        ser = open_serial(port, baudrate=baudrate, timeout=timeout, serial_factory=serial_factory)
        self.link = SerialLink(ser, name=f"FabScan board on {port}", timeout=timeout, retries=retries)
        self.lasers = [BoardLaser(self, i) for i in range(int(n_lasers))]
        try:
            self.handshake()
        except BaseException:
            self.link.close()
            raise

    def handshake(self) -> str:
        """Ask for the firmware version (``M200``) and check that a FabScan firmware answered."""
        try:
            lines = self.link.command("M200", ok="", expect_lines=1)
        except BoardTimeoutError as exc:
            raise BoardTimeoutError(f"{self.link.name} did not answer M200 (version): check that the "
                                    f"board is powered and plugged in, that it runs the FabScan "
                                    f"firmware and the baud rate is 115200") from exc
        line = lines[0]
        if not line.startswith(self.banner_prefix):
            raise HandshakeError(f"{self.link.name} answered M200 with {line!r} instead of a FabScan "
                                 f"version: check that the board runs the FabScan firmware and that "
                                 f"the baud rate is 115200")
        self.version = line
        return line

    # -- turntable ----------------------------------------------------------------------------
    def move_to(self, angle_deg: float) -> None:
        """Move to the absolute platform angle ``angle_deg`` (nearest micro-step), blocking.

        A relative ``G02`` is not idempotent, so a move that times out is *not* re-sent: the
        driver raises and the position is unknown (re-home before continuing).
        """
        angle_deg = float(angle_deg)
        if not math.isfinite(angle_deg):
            raise ValueError(f"angle_deg must be finite, got {angle_deg}")
        target = int(round(angle_deg * self.steps_per_revolution / 360.0))
        delta = target - self._steps
        if delta == 0:
            return
        self.command(f"G02 T{self.direction * delta} F{self.feed:g}", timeout=self.move_timeout,
                     retries=0)
        self._steps = target

    def set_angle(self, angle_deg: float) -> None:
        """Declare that the platform stands at ``angle_deg`` now (no motion; nearest micro-step).

        The firmware counts from where it was powered on; a resumed scan tells the driver where
        the scan left the platform.
        """
        angle_deg = float(angle_deg)
        if not math.isfinite(angle_deg):
            raise ValueError(f"angle_deg must be finite, got {angle_deg}")
        self._steps = int(round(angle_deg * self.steps_per_revolution / 360.0))

    def reset_origin(self) -> None:
        """Make the current position angle 0 (driver side; the firmware has no absolute frame)."""
        self._steps = 0

    @property
    def angle_deg(self) -> float:
        return self._steps * 360.0 / self.steps_per_revolution

    # -- lasers -------------------------------------------------------------------------------
    def _laser_command(self, index: int, on: bool) -> str:
        return _LASER_CODES[index][0 if on else 1]
