"""Driver for BQ Ciclop boards running the Horus firmware (a GRBL 0.9 derivative), over pyserial.

Protocol (115200 baud, lines end in ``\\n``, replies ``ok`` or ``error:...``):

========================  ==================================================
``Ctrl-X`` (0x18)         soft reset; the board prints ``Horus 0.2 ['$' for help]``
``G1F<deg/s>``            turntable speed
``$120=<deg/s²>``         turntable acceleration
``M17`` / ``M18``         motor enable / disable
``G50``                   current position becomes 0
``G92X<deg>``             current position becomes ``deg`` (no motion)
``G1X<deg>``              absolute move (``ok`` once the move is queued)
``G4P0``                  dwell 0: ``ok`` only once every queued move has finished
``M71T<n>`` / ``M70T<n>`` laser n on / off, 1-based
``M50T<pin>``             read the light sensor (a value line, then ``ok``)
========================  ==================================================

Unlike Horus itself, every reply is read and checked: an ``error`` reply raises
:class:`~hardware.errors.BoardReplyError`, silence raises
:class:`~hardware.errors.BoardTimeoutError` after a bounded retry.
"""
from __future__ import annotations

import math

from ._serial import SerialBoard, SerialLink, open_serial
from .errors import BoardReplyError, BoardTimeoutError, HandshakeError

__all__ = ["HorusBoard", "BoardLaser"]


class BoardLaser:
    """One laser of a board, as a :class:`hardware.protocols.Laser` (0-based ``index``)."""

    def __init__(self, board, index: int):
        self.board = board
        self.index = int(index)

    def on(self) -> None:
        self.board.laser_on(self.index)

    def off(self) -> None:
        self.board.laser_off(self.index)

    @property
    def is_on(self) -> bool:
        return self.board.laser_state[self.index]

    def __repr__(self):
        return f"BoardLaser({self.board!r}, {self.index})"


class HorusBoard(SerialBoard):
    """A Ciclop turntable + laser board running the Horus firmware.

    The board is also the rig's :class:`~hardware.protocols.Turntable`; its lasers are
    :attr:`lasers` (``lasers[0]`` is the firmware's laser 1).

    Parameters
    ----------
    port : str
        Serial device, e.g. ``"/dev/ttyUSB0"``.
    baudrate : int
        115200 for every released Horus firmware.
    timeout : float
        Seconds to wait for one reply line.
    move_timeout : float
        Seconds to wait for a move to finish (``G4P0``): the whole wait, not re-sent.
    retries : int
        Extra attempts for a command that got no answer at all.
    n_lasers : int
        Lasers on the board (the Ciclop has 2).
    speed : float
        Turntable speed in deg/s sent at connect (``G1F``).
    acceleration : float
        Turntable acceleration in deg/s² sent at connect (``$120=``).
    direction : {1, -1}
        Sign between the platform angle of the calibration (right-handed about +y) and the
        firmware's X axis.
    serial_factory : callable, optional
        Replacement for ``serial.serial_for_url`` (tests).

    Raises
    ------
    PortError
        The port does not exist, is busy or is not accessible.
    HandshakeError
        Something answered, but not the Horus banner (another firmware, wrong baud rate).
    BoardTimeoutError
        Nothing answered the handshake.

    Examples
    --------
    >>> with HorusBoard("/dev/ttyUSB0") as board:          # doctest: +SKIP
    ...     board.enable(); board.lasers[0].on(); board.move_to(90.0)
    """

    banner_prefix = "Horus"
    firmware = "horus"

    def __init__(self, port: str, *, baudrate: int = 115200, timeout: float = 2.0,
                 move_timeout: float = 60.0, retries: int = 2, n_lasers: int = 2,
                 speed: float = 200.0, acceleration: float = 200.0, direction: int = 1,
                 serial_factory=None):
        if n_lasers < 1:
            raise ValueError(f"n_lasers must be >= 1, got {n_lasers}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be 1 or -1, got {direction!r}")
        if not speed > 0 or not acceleration > 0:
            raise ValueError(f"speed and acceleration must be > 0, got {speed}, {acceleration}")
        if not move_timeout > 0:
            raise ValueError(f"move_timeout must be > 0 seconds, got {move_timeout}")
        self.port = port
        self.move_timeout = float(move_timeout)
        self.direction = int(direction)
        self.laser_state = [False] * int(n_lasers)
        self._angle = 0.0
        self.move_started = True
        self.enabled = False
        self.banner = None
        ser = open_serial(port, baudrate=baudrate, timeout=timeout, serial_factory=serial_factory)
        self.link = SerialLink(ser, name=f"Horus board on {port}", timeout=timeout, retries=retries)
        self.lasers = [BoardLaser(self, i) for i in range(int(n_lasers))]
        try:
            self.handshake()
            self.set_speed(speed)
            self.set_acceleration(acceleration)
        except BaseException:
            self.link.close()
            raise

    # -- connection ---------------------------------------------------------------------------
    def handshake(self) -> str:
        """Soft-reset the board (Ctrl-X) and check its banner; returns the banner line."""
        link = self.link
        for _ in range(link.retries + 1):
            link.discard_input()
            link.log.append((">", "^X"))
            link.write_raw(b"\x18")
            line = link.read_line()
            if line is None:
                continue
            if not line.startswith(self.banner_prefix):
                raise HandshakeError(
                    f"{link.name} answered the reset with {line!r} instead of the Horus banner "
                    f"'Horus 0.2 [...]': check that the board runs the Horus firmware (flash it "
                    f"from Horus's preferences) and that the baud rate is 115200")
            self.banner = line
            self._angle = 0.0  # a reset forgets the position
            self.laser_state = [False] * len(self.laser_state)
            return line
        raise BoardTimeoutError(f"{link.name} did not answer the reset (Ctrl-X) within "
                                f"{link.timeout:g} s ({link.retries + 1} attempts): check that "
                                f"the board is powered and plugged in and the baud rate is 115200")

    # -- settings -----------------------------------------------------------------------------
    def set_speed(self, deg_per_s: float) -> None:
        if not deg_per_s > 0:
            raise ValueError(f"speed must be > 0 deg/s, got {deg_per_s}")
        self.command(f"G1F{deg_per_s:g}")

    def set_acceleration(self, deg_per_s2: float) -> None:
        if not deg_per_s2 > 0:
            raise ValueError(f"acceleration must be > 0 deg/s², got {deg_per_s2}")
        self.command(f"$120={deg_per_s2:g}")

    # -- turntable ----------------------------------------------------------------------------
    def reset_origin(self) -> None:
        """Make the current position angle 0 (``G50``)."""
        self.command("G50")
        self._angle = 0.0

    def set_angle(self, angle_deg: float) -> None:
        """Declare that the platform stands at ``angle_deg`` now, without moving (``G92X``).

        The reset of the handshake makes wherever the platform stands 0; a resumed scan tells
        the board where the scan left it.
        """
        angle_deg = float(angle_deg)
        if not math.isfinite(angle_deg):
            raise ValueError(f"angle_deg must be finite, got {angle_deg}")
        self.command(f"G92X{self.direction * angle_deg:.4f}")
        self._angle = angle_deg

    def move_to(self, angle_deg: float, *, wait: bool = True) -> None:
        """Absolute move to ``angle_deg``; with ``wait`` return once the move has finished.

        :attr:`move_started` is false until the board has acknowledged the move (``G1X``): a
        move that failed before that is taken as not executed, one that failed after it (in the
        ``G4P0`` wait) as going on to ``angle_deg`` (a resumed scan relies on it).
        """
        angle_deg = float(angle_deg)
        if not math.isfinite(angle_deg):
            raise ValueError(f"angle_deg must be finite, got {angle_deg}")
        self.move_started = False
        self.command(f"G1X{self.direction * angle_deg:.4f}")
        self.move_started = True   # queued: the board turns there even if nobody waits
        self._angle = angle_deg
        if wait:
            self.command("G4P0", timeout=self.move_timeout, retries=0)  # the whole wait

    @property
    def angle_deg(self) -> float:
        return self._angle

    # -- lasers and sensor --------------------------------------------------------------------
    def _laser_command(self, index: int, on: bool) -> str:
        return f"M71T{index + 1}" if on else f"M70T{index + 1}"   # 1-based in the firmware

    def read_ldr(self, pin: int = 0) -> int:
        """Read the light sensor on analog ``pin`` (``M50T<pin>``)."""
        lines = self.command(f"M50T{int(pin)}")
        try:
            return int(lines[-1])
        except (IndexError, ValueError):
            raise BoardReplyError(f"{self.link.name}: M50T{pin} gave {lines!r}, expected a number: "
                                  f"check the firmware version") from None
