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

from hardware import scan, virtual_rig
from hardware.protocols import Rig
from triangulation import find_laser_line

POSIX = pytest.mark.skipif(sys.platform == "win32", reason="pty emulators need POSIX")


def _rig(**kw):
    return virtual_rig(width=kw.pop("width", 160), height=kw.pop("height", 120), **kw)


class Exploding:
    """A camera that fails after ``n`` captures."""

    def __init__(self, cam, n):
        self.cam, self.n = cam, n

    def capture(self):
        if self.n <= 0:
            raise OSError("camera unplugged")
        self.n -= 1
        return self.cam.capture()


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


_CTRL_C = textwrap.dedent("""
    import os, signal, sys, threading, time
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
            time.sleep(1.0)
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
