"""Firmware emulators for tests and demos: Horus and FabScan, byte for byte, on a pseudo-terminal.

An emulator opens a pty pair (``os.openpty``), puts it in raw mode, and serves the master side
from a thread; the real drivers open the slave side (:attr:`FirmwareEmulator.port`) with
pyserial exactly as they would open ``/dev/ttyUSB0``. POSIX only.

Fault modes (``fault=``), each after ``fault_after`` commands (0 = from the start):

``None``            normal operation
``"error"``         every command is answered ``error:...`` (Horus) / ``error ...`` (FabScan)
``"silent"``        the board never answers anything (not even the handshake)
``"wrong_banner"``  the handshake answer is another firmware's (GRBL's / a version line)
``"disconnect"``    the board goes away: the master side is closed, as when a USB cable is pulled

:attr:`platform_deg` is where the platform physically stands: a reset, ``G50`` or ``G92`` changes
the firmware's coordinates, never the platform; start an emulator with ``platform_deg=`` to stand
for a board reconnected to a platform left at that angle.

Moves take ``distance / speed / time_scale`` seconds of real time, so tests stay fast while the
order of events (a move ``ok`` before it has finished, ``G4P0`` waiting for it) is the board's.

Examples
--------
>>> from hardware.emulators import HorusEmulator          # doctest: +SKIP
>>> from hardware.horus import HorusBoard
>>> with HorusEmulator() as emu, HorusBoard(emu.port, timeout=0.5) as board:
...     board.move_to(90); emu.angle
90.0
"""
from __future__ import annotations

import os
import re
import select
import threading
import time
import tty

__all__ = ["FirmwareEmulator", "HorusEmulator", "FabScanEmulator", "FAULTS"]

FAULTS = (None, "error", "silent", "wrong_banner", "disconnect")


class FirmwareEmulator:
    """Base class: pty plumbing, the serving thread, fault injection, a log of what came in.

    Parameters
    ----------
    fault : {None, "error", "silent", "wrong_banner", "disconnect"}
    fault_after : int
        Number of commands served normally before the fault starts (handshake excluded for
        ``"error"``/``"disconnect"``; ``"silent"`` and ``"wrong_banner"`` act from the start
        when it is 0).
    time_scale : float
        Real time runs this many times faster than the emulated motor.
    """

    eol = b"\r\n"

    def __init__(self, *, fault=None, fault_after: int = 0, time_scale: float = 100.0):
        if fault not in FAULTS:
            raise ValueError(f"fault must be one of {FAULTS}, got {fault!r}")
        if fault_after < 0:
            raise ValueError(f"fault_after must be >= 0, got {fault_after}")
        if not time_scale > 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.fault = fault
        self.fault_after = int(fault_after)
        self.time_scale = float(time_scale)
        self.received: list[str] = []  # every command line, in order
        self.n_commands = 0
        self.lasers = {}
        self.motor_enabled = False
        self._master = self._slave = None
        self._thread = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.disconnected = False
        self.port = None

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> "FirmwareEmulator":
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)  # no echo, no CR/NL translation even before pyserial opens it
        self.port = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for name in ("_master", "_slave"):
            fd = getattr(self, name)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # -- plumbing -----------------------------------------------------------------------------
    def _faulty(self) -> bool:
        return self.fault is not None and self.n_commands >= self.fault_after

    def _send(self, text: str) -> None:
        if self._master is None or self.disconnected:
            return
        try:
            os.write(self._master, text.encode("ascii") + self.eol)
        except OSError:
            pass

    def _disconnect(self) -> None:
        self.disconnected = True
        fd, self._master = self._master, None
        if fd is not None:
            os.close(fd)
        # Closing the master alone leaves the line open while our own slave fd stays open;
        # closing it too makes the driver's reads and writes fail with EIO, like a pulled cable.
        fd, self._slave = self._slave, None
        if fd is not None:
            os.close(fd)

    def _serve(self) -> None:
        buf = b""
        while not self._stop.is_set() and not self.disconnected:
            try:
                ready, _, _ = select.select([self._master], [], [], 0.02)
            except (OSError, ValueError, TypeError):
                return
            if not ready:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                continue
            if not data:
                continue
            for byte in data:
                ch = bytes([byte])
                if ch in self.special_bytes():
                    self._on_special(ch)
                    buf = b""
                elif ch in (b"\n", b"\r"):
                    line, buf = buf.decode("ascii", "replace").strip(), b""
                    if line:
                        self._on_line(line)
                else:
                    buf += ch

    def _on_line(self, line: str) -> None:
        with self._lock:
            self.received.append(line)
        if self.fault == "disconnect" and self._faulty():
            self._disconnect()
            return
        if self.fault == "silent" and self._faulty():
            self.n_commands += 1
            return
        if self.fault == "error" and self._faulty() and not self.is_handshake(line):
            self.n_commands += 1
            self._send(self.error_text("injected fault"))
            return
        for reply in self.handle(line):
            self._send(reply)
        if not self.is_handshake(line):
            self.n_commands += 1

    # -- per firmware -------------------------------------------------------------------------
    def special_bytes(self) -> tuple:
        return ()

    def _on_special(self, ch: bytes) -> None:  # pragma: no cover - per firmware
        pass

    def is_handshake(self, line: str) -> bool:
        return False

    def error_text(self, reason: str) -> str:
        return f"error:{reason}"

    def handle(self, line: str) -> list[str]:  # pragma: no cover - per firmware
        raise NotImplementedError


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)"


class HorusEmulator(FirmwareEmulator):
    """The Horus 0.2 firmware (GRBL 0.9 derivative) of a BQ Ciclop board.

    State: :attr:`angle` (deg, firmware coordinates of where the platform will be once moves
    finish), :attr:`platform_deg` (the same place in the platform's own frame), :attr:`speed`,
    :attr:`acceleration`, :attr:`lasers` (1-based index -> on), :attr:`motor_enabled`.
    """

    banner = "Horus 0.2 ['$' for help]"
    wrong_banner = "Grbl 0.9j ['$' for help]"

    def __init__(self, *, n_lasers: int = 2, platform_deg: float = 0.0, **kwargs):
        super().__init__(**kwargs)
        self.n_lasers = int(n_lasers)
        self.lasers = {i: False for i in range(1, self.n_lasers + 1)}
        self.angle = 0.0
        self.platform_deg = float(platform_deg)
        self.speed = 200.0
        self.acceleration = 200.0
        self.busy_until = 0.0
        self.resets = 0

    def special_bytes(self):
        return (b"\x18",)

    def _on_special(self, ch):
        if self.fault == "disconnect" and self._faulty():
            self._disconnect()
            return
        if self.fault == "silent" and self._faulty():
            return
        self.resets += 1
        self.lasers = {i: False for i in self.lasers}
        self.angle = 0.0
        self.busy_until = 0.0
        banner = self.wrong_banner if self.fault == "wrong_banner" and self._faulty() else self.banner
        self._send("")  # GRBL prints an empty line before its banner
        self._send(banner)

    def handle(self, line: str) -> list[str]:
        cmd = line.replace(" ", "").upper()
        if cmd == "$":
            return ["$0=... (Horus settings)", "ok"]
        m = re.fullmatch(r"\$120=(" + _NUM + ")", cmd)
        if m:
            value = float(m.group(1))
            if value <= 0:
                return ["error:Value < 0.0"]
            self.acceleration = value
            return ["ok"]
        if cmd in ("M17", "M18"):
            self.motor_enabled = cmd == "M17"
            return ["ok"]
        if cmd == "G50":
            self.angle = 0.0
            return ["ok"]
        m = re.fullmatch(r"G92X(" + _NUM + ")", cmd)
        if m:
            self.angle = float(m.group(1))
            return ["ok"]
        m = re.fullmatch(r"G4P(" + _NUM + ")", cmd)
        if m:
            wait = max(self.busy_until - time.monotonic(), 0.0) + float(m.group(1)) / self.time_scale
            if self._stop.wait(wait):
                return []
            return ["ok"]
        m = re.fullmatch(r"M7([01])T(\d+)", cmd)
        if m:
            n = int(m.group(2))
            if n not in self.lasers:
                return [self.error_text("Invalid laser")]
            self.lasers[n] = m.group(1) == "1"
            return ["ok"]
        m = re.fullmatch(r"M50T(\d+)", cmd)
        if m:
            return [str(512 + 300 * any(self.lasers.values())), "ok"]
        m = re.fullmatch(r"G1(?:X(" + _NUM + "))?(?:F(" + _NUM + "))?", cmd)
        if m and (m.group(1) or m.group(2)):
            if m.group(2):
                speed = float(m.group(2))
                if speed <= 0:
                    return [self.error_text("Invalid feed rate")]
                self.speed = speed
            if m.group(1):
                target = float(m.group(1))
                if self.motor_enabled:  # a disabled motor does not turn the platform
                    start = max(self.busy_until, time.monotonic())
                    self.busy_until = start + abs(target - self.angle) / self.speed / self.time_scale
                    self.platform_deg += target - self.angle
                    self.angle = target
            return ["ok"]
        return [self.error_text("Unsupported statement")]


class FabScanEmulator(FirmwareEmulator):
    """The FabScanPi Arduino firmware.

    State: :attr:`steps` (micro-steps since power-on), :attr:`platform_deg` (where the platform
    stands, ``steps_per_revolution`` micro-steps a turn), :attr:`lasers` (0-based index -> on),
    :attr:`motor_enabled`.
    """

    version = "FabScanPi v.20240101"
    wrong_version = "Grbl 1.1h ['$' for help]"

    def __init__(self, *, n_lasers: int = 2, platform_deg: float = 0.0,
                 steps_per_revolution: int = 3200, **kwargs):
        super().__init__(**kwargs)
        self.lasers = {i: False for i in range(int(n_lasers))}
        self.steps = 0
        self.steps_per_revolution = int(steps_per_revolution)
        self.platform_steps = int(round(float(platform_deg) * self.steps_per_revolution / 360.0))

    @property
    def platform_deg(self) -> float:
        """Where the platform stands (deg), from the micro-steps it has turned since step 0."""
        return self.platform_steps * 360.0 / self.steps_per_revolution

    def is_handshake(self, line):
        return line.strip().upper() == "M200"

    def error_text(self, reason):
        return f"error {reason}"

    def handle(self, line: str) -> list[str]:
        words = line.upper().split()
        if not words:
            return ["ok"]
        head = words[0]
        if head == "M200":
            return [self.wrong_version if self.fault == "wrong_banner" and self._faulty() else self.version]
        if head in ("M17", "M18"):
            self.motor_enabled = head == "M17"
            return ["ok"]
        codes = {"M19": (1, True), "M20": (1, False), "M21": (0, True), "M22": (0, False)}
        if head in codes:
            index, state = codes[head]
            if index not in self.lasers:
                return [self.error_text("no such laser")]
            self.lasers[index] = state
            return ["ok"]
        if head in ("G02", "G2"):
            args = {w[0]: w[1:] for w in words[1:] if w}
            try:
                steps = int(args["T"])
                feed = float(args.get("F", "200"))
            except (KeyError, ValueError):
                return [self.error_text("bad G02 arguments")]
            if feed <= 0:
                return [self.error_text("bad feed")]
            if self.motor_enabled:
                if self._stop.wait(abs(steps) / feed / self.time_scale):
                    return []
                self.steps += steps
                self.platform_steps += steps
            return ["ok"]
        return [self.error_text("unknown command")]
