"""Hostile and unlucky input at the hardware end: damaged frame files on resume, non-finite
pixels in the profiler, boards that fall silent mid-move, Ctrl-C, and resumes that must prove
they continue the same scan on a platform that stands where the scan left it."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from bpa.app import _checks as cli_checks
from hardware import scan, virtual_rig
from hardware._serial import MAX_LINE_BYTES, SerialLink
from hardware.errors import BoardReplyError
from hardware.protocols import Rig
from hardware.virtual import MAX_IMAGE_SIDE, RigGeometry
from triangulation import find_laser_line
from faulty_devices import Exploding

POSIX = pytest.mark.skipif(sys.platform == "win32", reason="pty emulators need POSIX")


def _rig(**kw):
    return virtual_rig(width=kw.pop("width", 160), height=kw.pop("height", 120), **kw)


def _cut_scan(out, steps=4, captures=5):
    rig = _rig()
    broken = Rig([rig.cameras[0], Exploding(rig.cameras[1], captures)], rig.lasers, rig.turntable,
                 rig.calibration, name=rig.name, info=rig.info)
    with pytest.raises(OSError, match="camera unplugged"):
        scan(broken, steps=steps, out=out, progress=False)


# ------------------------------------------------------------------------------ damaged frames
@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_damaged_frame_on_resume_says_delete_it(tmp_path, damage):
    out = tmp_path / "cut"
    _cut_scan(out)
    frame = out / "frames" / "step_0001.npz"
    data = frame.read_bytes()
    frame.write_bytes({"truncate": data[: len(data) // 2], "garbage": b"PK\x03\x04" + b"\x00" * 64,
                       "empty": b""}[damage])
    with pytest.raises(ValueError, match=r"step_0001\.npz.*is damaged.*delete it and resume"):
        scan(_rig(), steps=4, out=out, resume=True, progress=False)
    frame.unlink()
    result = scan(_rig(), steps=4, out=out, resume=True, progress=False)
    assert result.steps_scanned == 3


# ------------------------------------------------------------------------------ virtual rig
@pytest.mark.parametrize("size, match", [
    (dict(width=9000), r"width and height must be <= 8192 px, got 9000x960"),
    (dict(height=10 ** 6), r"width and height must be <= 8192 px"),
])
def test_the_virtual_rig_refuses_images_above_its_limit(size, match):
    """Held by hardware.virtual itself, not only by the command line (the same bound)."""
    assert MAX_IMAGE_SIDE == cli_checks.MAX_IMAGE_SIDE   # one limit, read by the command line
    with pytest.raises(ValueError, match=match):
        virtual_rig(**size)
    with pytest.raises(ValueError, match=match.replace("960", r"\d+")):
        RigGeometry(**size)


@pytest.mark.parametrize("bad", [16.5, "640", None, True])
def test_the_virtual_rig_refuses_image_sizes_that_are_not_whole_numbers(bad):
    with pytest.raises(TypeError, match="width must be a whole number of pixels"):
        RigGeometry(width=bad)


# ------------------------------------------------------------------------------ NaN pixels
def _stripe_image(dtype=np.float32, rows=12, width=80, centre=40.3):
    x = np.arange(width, dtype=np.float64)
    rng = np.random.default_rng(7)
    img = 10.0 + 200.0 * np.exp(-0.5 * ((x - centre) / 1.6) ** 2) + rng.normal(0, 1.0, (rows, width))
    return img.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("method", ["fit", "cog", "parabolic", "gaussian", "steger"])
def test_a_non_finite_pixel_away_from_the_stripe_keeps_the_row(dtype, bad, method):
    img = _stripe_image(dtype)
    ref = find_laser_line(img, method=method)
    assert ref.rows.tolist() == list(range(12))
    hurt = img.copy()
    hurt[3, 5] = bad
    hurt[7, 75] = bad
    line = find_laser_line(hurt, method=method)
    assert line.rows.tolist() == list(range(12))
    assert np.all(np.isfinite(line.cols)) and np.all(np.abs(line.cols - 40.3) < 0.5)
    keep = [r for r in range(12) if r not in (3, 7)]
    assert np.array_equal(line.cols[keep], ref.cols[keep])     # other rows bit for bit


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_pixel_on_the_stripe_drops_only_its_row(bad):
    img = _stripe_image()
    img[4, 40] = bad
    line = find_laser_line(img)
    assert line.rows.tolist() == [r for r in range(12) if r != 4]
    assert np.all(np.isfinite(line.cols)) and np.all(np.isfinite(line.quality))


def test_non_finite_background_pixels_are_missing_samples_too():
    img = _stripe_image(np.float64)
    bg = np.full_like(img, 10.0)
    bg[2, 10] = np.nan
    line = find_laser_line(img, background=bg)
    assert line.rows.tolist() == list(range(12))
    all_nan = np.full_like(img, np.nan)
    assert len(find_laser_line(all_nan)) == 0


def test_finite_float_frames_are_unchanged_by_the_missing_sample_check():
    img = _stripe_image(np.float64, rows=64)
    for method in ("fit", "cog", "blais-rioux"):
        a = find_laser_line(img, method=method)
        b = find_laser_line(img.astype(np.float64), method=method)
        assert np.array_equal(a.cols, b.cols) and np.array_equal(a.width, b.width)


# ------------------------------------------------------------------------------ silent boards
@POSIX
@pytest.mark.parametrize("firmware", ["horus", "fabscan"])
def test_a_board_silent_during_a_move_is_reported_after_the_move_timeout(firmware):
    """The move timeout is the whole wait, as the message says, closing included."""
    from hardware.emulators import FabScanEmulator, HorusEmulator
    from hardware.errors import BoardTimeoutError
    from hardware.fabscan import FabScanBoard
    from hardware.horus import HorusBoard

    if firmware == "horus":   # connect: G1F, $120; enable; laser on: then G1X answered, G4P0 not
        emu, make, after = HorusEmulator(fault="silent", fault_after=5), HorusBoard, "G4P0"
    else:                     # M17, laser on; then the G02 goes unanswered
        emu, make, after = FabScanEmulator(fault="silent", fault_after=2), FabScanBoard, "G02"
    with emu:
        board = make(emu.port, timeout=0.2, retries=2, move_timeout=1.0)
        board.enable()
        board.laser_on(0)
        t0 = time.monotonic()
        with pytest.raises(BoardTimeoutError, match=rf"did not answer '{after}.*within 1 s"):
            board.move_to(90.0)
        raised = time.monotonic() - t0
        board.close()
        closed = time.monotonic() - t0
        time.sleep(0.05)
        sent = list(emu.received)
    assert 0.9 < raised < 1.3
    assert closed - raised < 0.2   # laser-off and motor-off are sent, not waited for
    assert sent[-3:] == (["M70T1", "M70T2", "M18"] if firmware == "horus" else ["G02 T800 F1000", "M22", "M18"])
    assert board.laser_state == [False] * len(board.laser_state) and not board.enabled


class _Babbler:
    """A port that sends bytes without a line end for ever (a wrong baud rate, line noise)."""

    timeout = 0.05

    def __init__(self):
        self.largest_read = 0

    def readline(self, size=-1):
        n = 1024 if size is None or size < 0 else min(size, 1024)
        self.largest_read = max(self.largest_read, n)
        return b"\x55" * n

    def reset_input_buffer(self):
        pass

    def write(self, data):
        return len(data)

    def close(self):
        pass


def test_a_reply_without_line_ends_is_refused_once_past_the_line_bound():
    """The reply buffer is bounded by size, not only by the timeout."""
    port = _Babbler()
    link = SerialLink(port, name="Horus board on /dev/ttyUSB0", timeout=3.0)
    t0 = time.monotonic()
    with pytest.raises(BoardReplyError, match=rf"more than {MAX_LINE_BYTES} bytes without a line end"):
        link.read_line()
    assert time.monotonic() - t0 < 1.0
    with pytest.raises(BoardReplyError, match="check that the baud rate matches"):
        link.command("M17")
    assert port.largest_read <= MAX_LINE_BYTES + 1


_CTRL_C = textwrap.dedent("""
    import faulthandler, os, signal, sys, threading, time
    # the SIGINT state a terminal gives, whatever the test runner's process left to its children
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {{signal.SIGINT}})
    faulthandler.dump_traceback_later(50, exit=True)   # a hang shows where, before the timeout
    from hardware.emulators import {emu}
    from hardware.{mod} import {board}
    from hardware import scan, virtual_rig
    from hardware.protocols import Rig
    from hardware.virtual import VirtualCamera
    virtual = virtual_rig(width=120, height=90)
    with {emu}(fault="silent", fault_after={after}, time_scale=1e4) as emu:
        b = {board}(emu.port, timeout=2.0, retries=2)
        cams = [VirtualCamera(virtual.scene, i, b, b.lasers[:1]) for i in range(2)]
        rig = Rig(cams, b.lasers[:1], b, virtual.calibration, name="{mod}")
        def interrupt():
            # once the board has gone silent (however long the first frames took to render),
            # and the scan waits on it
            deadline = time.monotonic() + 30.0
            while emu.n_commands < {after} and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.5)
            global t_sig
            t_sig = time.monotonic()
            os.kill(os.getpid(), signal.SIGINT)
        threading.Thread(target=interrupt, daemon=True).start()
        try:
            with rig:
                scan(rig, steps=4, out=sys.argv[1], progress=False)
        except KeyboardInterrupt:
            print("LATENCY", time.monotonic() - t_sig)
""")


@POSIX
@pytest.mark.parametrize("emu, mod, board, after", [
    ("HorusEmulator", "horus", "HorusBoard", 2 + 2 + 4 + 1),
    ("FabScanEmulator", "fabscan", "FabScanBoard", 2 + 4 + 1)])
def test_ctrl_c_on_a_silent_board_acts_at_once(tmp_path, emu, mod, board, after):
    code = _CTRL_C.format(emu=emu, mod=mod, board=board, after=after)
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    latency = float(proc.stdout.split("LATENCY")[1])
    assert latency < 0.5, proc.stdout


# ------------------------------------------------------------------------------ resume
class _Platform:
    """What the cameras see: the platform where the emulated board has physically turned it."""

    def __init__(self, emu):
        self.emu = emu

    @property
    def angle_deg(self):
        return self.emu.platform_deg


def _board_rig(virtual, board, emu):
    from hardware.virtual import VirtualCamera

    cams = [VirtualCamera(virtual.scene, i, _Platform(emu), board.lasers[:1]) for i in range(2)]
    return Rig(cams, board.lasers[:1], board, virtual.calibration, name=board.firmware,
               info={"object": virtual.info["object"]})


_FIRMWARES = {   # the fault: the board goes away while step 3 is captured, after its move
    "fabscan": dict(emu="FabScanEmulator", board="FabScanBoard", after=2 + 2 + 3 + 3 + 1),
    "horus": dict(emu="HorusEmulator", board="HorusBoard", after=2 + 2 + 4 * 3 + 2),
}


@POSIX
@pytest.mark.parametrize("firmware", sorted(_FIRMWARES))
def test_resume_continues_from_where_the_platform_stands(tmp_path, firmware):
    """A reconnected board counts from 0 again; the resumed scan tells it the platform is at 180°."""
    import hardware.emulators as emulators
    import hardware.fabscan
    import hardware.horus
    from hardware.errors import BoardDisconnectedError

    spec = _FIRMWARES[firmware]
    make_emu = getattr(emulators, spec["emu"])
    make_board = getattr(getattr(hardware, firmware), spec["board"])
    kw = dict(timeout=0.3, retries=1, move_timeout=2.0)
    virtual = _rig()
    with make_emu(time_scale=1e4) as emu, make_board(emu.port, **kw) as board:
        full = scan(_board_rig(virtual, board, emu), steps=6, out=tmp_path / "full", progress=False)
    out = tmp_path / "cut"
    with make_emu(fault="disconnect", fault_after=spec["after"], time_scale=1e4) as emu:
        board = make_board(emu.port, **kw)
        with pytest.raises(BoardDisconnectedError, match="disconnected or reset"):
            scan(_board_rig(virtual, board, emu), steps=6, out=out, progress=False)
        board.close()
        assert emu.platform_deg == pytest.approx(180.0, abs=0.1)
    assert len(list((out / "frames").glob("*.npz"))) == 3
    with make_emu(platform_deg=180.0, time_scale=1e4) as emu, make_board(emu.port, **kw) as board:
        assert board.angle_deg == 0.0                       # the driver starts from 0 again
        resumed = scan(_board_rig(virtual, board, emu), steps=6, out=out, resume=True, progress=False)
        assert emu.platform_deg == pytest.approx(300.0, abs=0.1)   # not 120° further (micro-steps)
    assert resumed.steps_scanned == 3
    assert resumed.angles_deg.tolist() == pytest.approx([0, 60, 120, 180, 240, 300], abs=0.1)
    for a, b in zip(full.clouds, resumed.clouds):
        assert np.array_equal(a.points, b.points) and np.array_equal(a.frame, b.frame)


class _StallingTable:
    """A turntable whose motor stalls on the ``n``-th move (the platform stops part-way)."""

    def __init__(self, n=None):
        from hardware.virtual import VirtualTurntable

        self.table, self.n = VirtualTurntable(), n

    enable = property(lambda self: self.table.enable)
    disable = property(lambda self: self.table.disable)
    set_angle = property(lambda self: self.table.set_angle)
    angle_deg = property(lambda self: self.table.angle_deg)

    def move_to(self, angle_deg):
        if self.n is not None:
            self.n -= 1
            if self.n < 0:
                self.table.move_to(0.5 * (self.table.angle_deg + angle_deg))
                raise OSError("motor stalled")
        self.table.move_to(angle_deg)


def _table_rig(table):
    from hardware.virtual import VirtualCamera

    virtual = _rig()
    cams = [VirtualCamera(virtual.scene, i, table, virtual.lasers) for i in range(2)]
    return Rig(cams, virtual.lasers, table, virtual.calibration, name="stalling", info=virtual.info)


def test_resume_after_a_move_that_did_not_finish_needs_the_platform_angle(tmp_path):
    full = scan(_table_rig(_StallingTable()), steps=6, out=tmp_path / "full", progress=False)
    out = tmp_path / "cut"
    with pytest.raises(OSError, match="motor stalled"):
        scan(_table_rig(_StallingTable(3)), steps=6, out=out, progress=False)
    with pytest.raises(ValueError, match=r"move from 120° to 180° did not finish.*platform_deg"):
        scan(_table_rig(_StallingTable()), steps=6, out=out, resume=True, progress=False)
    with pytest.raises(ValueError, match="platform_deg must be a finite angle"):
        scan(_table_rig(_StallingTable()), steps=6, out=out, resume=True, progress=False,
             platform_deg=float("nan"))
    table = _StallingTable()
    table.table.move_to(120.0)        # the user turned it back to a mark
    resumed = scan(_table_rig(table), steps=6, out=out, resume=True, progress=False,
                   platform_deg=120.0)
    assert resumed.steps_scanned == 3
    for a, b in zip(full.clouds, resumed.clouds):
        assert np.array_equal(a.points, b.points)


def test_resume_with_another_object_is_refused(tmp_path):
    from hardware.objects import sphere

    out = tmp_path / "cut"
    _cut_scan(out)
    other = virtual_rig(mesh=sphere(), width=160, height=120)
    with pytest.raises(ValueError, match="'object' differs"):
        scan(other, steps=4, out=out, resume=True, progress=False)
    meta = json.loads((out / "scan.json").read_text())
    meta["settings"]["rig"] = "horus:/dev/ttyUSB0"
    (out / "scan.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="'rig' differs"):
        scan(_rig(), steps=4, out=out, resume=True, progress=False)


def test_a_new_scan_takes_no_platform_angle(tmp_path):
    with pytest.raises(ValueError, match=r"platform_deg.*given with resume=True"):
        scan(_rig(), steps=4, out=tmp_path / "new", progress=False, platform_deg=10.0)
