"""The real Horus and FabScan drivers against the firmware emulators on a pty, every fault mode."""
from __future__ import annotations

import os
import sys
import time

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="pty emulators need POSIX")

from hardware.emulators import FabScanEmulator, HorusEmulator  # noqa: E402
from hardware.errors import (  # noqa: E402
    BoardDisconnectedError, BoardError, BoardReplyError, BoardTimeoutError, HandshakeError, PortError,
)
from hardware.fabscan import FabScanBoard  # noqa: E402
from hardware.horus import HorusBoard  # noqa: E402

FAST = dict(timeout=0.15, retries=1, move_timeout=0.5)


def _horus(emu, **kw):
    return HorusBoard(emu.port, **{**FAST, **kw})


def _fabscan(emu, **kw):
    return FabScanBoard(emu.port, n_lasers=2, **{**FAST, **kw})


# ------------------------------------------------------------------------------ normal operation
def test_horus_session_byte_for_byte():
    with HorusEmulator() as emu, _horus(emu, speed=120, acceleration=300) as board:
        assert board.banner == "Horus 0.2 ['$' for help]"
        board.enable()
        board.lasers[1].on()
        board.move_to(45.5)
        assert emu.angle == pytest.approx(45.5)
        assert emu.lasers == {1: False, 2: True}
        assert board.lasers[1].is_on and not board.lasers[0].is_on
        board.lasers[1].off()
        board.reset_origin()
        assert board.angle_deg == 0.0 and emu.angle == 0.0
        assert board.read_ldr(0) == 512
        assert emu.received == ["G1F120", "$120=300", "M17", "M71T2", "G1X45.5000", "G4P0",
                                "M70T2", "G50", "M50T0"]
        assert emu.speed == 120 and emu.acceleration == 300 and emu.motor_enabled
    assert emu.received[-1] == "M18"  # close() disables the motor


def test_horus_move_waits_for_the_motion():
    # 90 deg at 90 deg/s is 1 s of motor time; time_scale=10 makes it 0.1 s of real time.
    with HorusEmulator(time_scale=10.0) as emu, _horus(emu, speed=90) as board:
        board.enable()
        t0 = time.monotonic()
        board.move_to(90.0)
        assert time.monotonic() - t0 >= 0.09
        board.move_to(80.0, wait=False)  # queued only: no G4P0 sent
        assert emu.received[-1] == "G1X80.0000"


def test_horus_direction_flips_the_firmware_axis():
    with HorusEmulator() as emu, _horus(emu, direction=-1) as board:
        board.enable()
        board.move_to(30)
        assert emu.angle == pytest.approx(-30.0) and board.angle_deg == 30.0


def test_fabscan_session_byte_for_byte():
    with FabScanEmulator() as emu, _fabscan(emu, steps_per_revolution=3200, feed=5000) as board:
        assert board.version.startswith("FabScanPi")
        board.enable()
        board.lasers[0].on()
        board.lasers[1].on()
        board.move_to(90.0)
        board.move_to(45.0)
        board.move_to(45.0)  # no move at all: nothing sent
        assert emu.steps == 400 and board.angle_deg == 45.0
        assert emu.lasers == {0: True, 1: True}
        assert emu.received == ["M200", "M17", "M21", "M19", "G02 T800 F5000", "G02 T-400 F5000"]
    assert emu.received[-3:] == ["M22", "M20", "M18"]


def test_fabscan_positions_do_not_drift():
    with FabScanEmulator(time_scale=1e4) as emu, _fabscan(emu, steps_per_revolution=3200) as board:
        board.enable()
        for k in range(1, 8):
            board.move_to(k * 360.0 / 7)  # 457.14... steps each: rounding must not accumulate
        assert emu.steps == 3200 and board.angle_deg == 360.0


# ------------------------------------------------------------------------------ bad arguments
def test_missing_port():
    with pytest.raises(PortError, match="does not exist"):
        HorusBoard("/dev/ttyDOESNOTEXIST", **FAST)
    with pytest.raises(ValueError, match="does not exist"):  # PortError is a ValueError
        FabScanBoard("/dev/ttyDOESNOTEXIST", **FAST)


def test_busy_port():
    with HorusEmulator() as emu, _horus(emu):
        with pytest.raises(PortError, match="busy"):
            _horus(emu)


def test_bad_laser_index_and_angle():
    with HorusEmulator() as emu, _horus(emu) as board:
        with pytest.raises(ValueError, match="laser index"):
            board.laser_on(2)
        with pytest.raises(ValueError, match="angle_deg must be finite"):
            board.move_to(float("nan"))
    with pytest.raises(ValueError, match="n_lasers"):
        FabScanBoard("/dev/null", n_lasers=3)


# ------------------------------------------------------------------------------ faults
@pytest.mark.parametrize("make, board, after", [(HorusEmulator, _horus, 2),  # G1F, $120 at connect
                                                (FabScanEmulator, _fabscan, 0)])
def test_error_replies_raise(make, board, after):
    with make(fault="error", fault_after=after) as emu, board(emu) as b:
        with pytest.raises(BoardReplyError, match="rejected 'M17' with 'error"):
            b.enable()
        assert not b.enabled


def test_horus_unsupported_command_is_an_error():
    with HorusEmulator() as emu, _horus(emu) as board:
        with pytest.raises(BoardReplyError, match="Unsupported statement"):
            board.command("M999")


@pytest.mark.parametrize("make, board, what", [(HorusEmulator, _horus, "reset"),
                                               (FabScanEmulator, _fabscan, "M200")])
def test_board_that_never_answers(make, board, what):
    with make(fault="silent") as emu:
        t0 = time.monotonic()
        with pytest.raises(BoardTimeoutError, match=f"did not answer.*{what}.*powered"):
            board(emu)
        assert time.monotonic() - t0 < 2.0  # bounded: (1 + retries) timeouts, not forever


def test_timeout_retries_are_bounded_and_counted():
    with HorusEmulator(fault="silent", fault_after=2) as emu, _horus(emu, retries=2) as b:
        with pytest.raises(BoardTimeoutError, match=r"'M17' within 0.15 s \(3 attempts\)"):
            b.enable()
        assert emu.received.count("M17") == 3


@pytest.mark.parametrize("make, board, what", [(HorusEmulator, _horus, "Grbl 0.9j"),
                                               (FabScanEmulator, _fabscan, "Grbl 1.1h")])
def test_wrong_banner(make, board, what):
    with make(fault="wrong_banner") as emu:
        with pytest.raises(HandshakeError, match=f"{what}.*check that the board runs"):
            board(emu)


@pytest.mark.parametrize("make, board, after", [(HorusEmulator, _horus, 9),  # 2 commands per move
                                                (FabScanEmulator, _fabscan, 4)])
def test_disconnect_mid_scan(make, board, after):
    with make(fault="disconnect", fault_after=after) as emu:
        b = board(emu)
        b.enable()
        done = []
        with pytest.raises(BoardDisconnectedError, match="disconnected or reset"):
            for k in range(1, 20):
                b.move_to(k * 10.0)
                done.append(k)
        assert done == [1, 2, 3]
        assert isinstance(BoardDisconnectedError("x"), (BoardError, OSError))
        b.close()  # closing a dead board does not raise


def test_no_sys_exit_anywhere():
    import hardware

    root = os.path.dirname(hardware.__file__)
    for name in os.listdir(root):
        if name.endswith(".py"):
            with open(os.path.join(root, name)) as fh:
                assert "sys.exit(" not in fh.read(), name
