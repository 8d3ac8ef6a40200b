"""Exceptions raised by the hardware layer.

Every failure talking to a board or a camera raises one of these, with a message that says what
to check; nothing in :mod:`hardware` calls ``sys.exit``. They subclass the built-in exception a
caller would naturally catch (``ValueError`` for a bad argument such as a missing port,
``OSError`` for a failure of the link), so that ``bpa``'s CLI prints them as one-line errors.
"""
from __future__ import annotations

__all__ = [
    "HardwareError", "PortError", "BoardError", "BoardTimeoutError", "BoardReplyError",
    "HandshakeError", "BoardDisconnectedError", "CameraError", "ScanExistsError",
]


class HardwareError(Exception):
    """Base class of every error raised by :mod:`hardware`."""


class PortError(HardwareError, ValueError):
    """The ``port`` argument names a serial port that does not exist, is busy, or cannot be opened."""


class BoardError(HardwareError, OSError):
    """The board was opened but the conversation with it failed."""


class BoardTimeoutError(BoardError, TimeoutError):
    """The board did not answer within the timeout, even after the bounded retries."""


class BoardReplyError(BoardError):
    """The board answered a command with an error reply (``error:...``) or an unexpected line."""


class HandshakeError(BoardError):
    """The board answered the handshake with something other than the expected firmware banner."""


class BoardDisconnectedError(BoardError):
    """The serial link went away in the middle of a conversation (cable, power, USB reset)."""


class CameraError(HardwareError, ValueError):
    """A camera index that does not exist, or a camera that delivers no frames."""


class ScanExistsError(HardwareError, FileExistsError, ValueError):
    """The ``out`` folder already holds a finished scan (pass ``force=True`` / ``--force``)."""
