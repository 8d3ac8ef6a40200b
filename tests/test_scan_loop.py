"""The scan loop: files, sidecar, refusal of finished scans, interruption and resume (also over a
real serial driver against the emulator), and the accuracy / occlusion-hole acceptance tests."""
from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from bpa.io import read_points
from bpa.radii import bridging_radius
from hardware import scan, virtual_rig
from hardware.errors import BoardDisconnectedError, ScanExistsError
from hardware.objects import pencil_holder, sphere
from hardware.protocols import Rig
from hardware.virtual import RenderSettings, VirtualCamera
from faulty_devices import Exploding


def _rig(**kw):
    return virtual_rig(width=kw.pop("width", 240), height=kw.pop("height", 180), **kw)


def test_scan_writes_clouds_frames_and_sidecar(tmp_path):
    from bpa.io import read_points

    out = tmp_path / "s"
    result = scan(_rig(), steps=6, out=out, progress=False)
    assert [p.name for p in result.paths] == ["camera1.ply", "camera2.ply"]
    assert len(list((out / "frames").glob("step_*.npz"))) == 6
    assert result.steps_scanned == 6 and all(n > 100 for n in result.n_points)
    for c, path in enumerate(result.paths):
        data = read_points(path)
        assert len(data.points) == result.n_points[c]
        assert set(data.properties) >= {"camera", "frame", "row", "col"}
        assert np.all(data.properties["camera"] == c)
        assert set(np.unique(data.properties["frame"])) <= set(range(6))
        assert np.allclose(np.linalg.norm(data.normals, axis=1), 1.0)
        assert np.array_equal(data.points, result.clouds[c].points)  # written as doubles
    meta = json.loads((out / "scan.json").read_text())
    assert meta["finished"] and meta["settings"]["steps"] == 6
    assert meta["angles_deg"] == [0.0, 60.0, 120.0, 180.0, 240.0, 300.0]
    assert len(meta["settings"]["calibration"]["cameras"]) == 2
    assert meta["library_version"] and meta["points"] == result.n_points
    t = result.timings
    assert t.capture_s > 0 and t.profiling_s > 0 and t.triangulation_s > 0
    assert t.total_s >= t.capture_s + t.profiling_s + t.triangulation_s
    assert result.render_times["zbuffer"] > 0


def test_scan_records_its_line_gap_against_its_line_spacing(tmp_path):
    result = scan(_rig(), steps=6, out=tmp_path / "s", progress=False)
    res = result.resolution
    meta = json.loads((tmp_path / "s" / "scan.json").read_text())
    assert meta["resolution"] == json.loads(json.dumps(res.as_dict()))
    assert res.steps == 6 and res.step_deg == pytest.approx(60.0)
    assert res.points == sum(result.n_points) and len(res.cameras) == 2
    # the pencil holder: its ribs stand 40 mm from the axis; one point per image row
    assert 39.0 < res.axis_distance_mm < 40.5
    assert res.line_gap_mm == pytest.approx(res.axis_distance_mm * math.radians(60.0))
    assert 0.1 < res.line_spacing_mm < 2.0 and res.line_spacing_mm < res.line_gap_mm
    assert res.bridging_radius_mm == pytest.approx(bridging_radius(res.line_gap_mm, res.line_spacing_mm))
    assert not res.bridges(1.0) and res.bridges(res.bridging_radius_mm)
    assert res.normals_k == 16 and not res.normals_reach_next_line


def test_bad_steps(tmp_path):
    with pytest.raises(ValueError, match="steps must be > 0"):
        scan(_rig(), steps=0, out=tmp_path / "a", progress=False)
    with pytest.raises(TypeError, match="steps must be an integer"):
        scan(_rig(), steps=2.5, out=tmp_path / "a", progress=False)
    with pytest.raises(ValueError, match="steps must be <= 100000"):
        scan(_rig(), steps=10 ** 9, out=tmp_path / "a", progress=False)  # not only at the CLI
    with pytest.raises(TypeError, match="rig must be a hardware.Rig"):
        scan(object(), steps=3, out=tmp_path / "a", progress=False)
    with pytest.raises(ValueError, match="laser must be an index"):
        scan(_rig(), steps=3, out=tmp_path / "a", laser=1, progress=False)
    assert not (tmp_path / "a").exists()   # nothing written before the checks


def test_finished_scan_is_refused_without_force(tmp_path):
    out = tmp_path / "s"
    scan(_rig(), steps=3, out=out, progress=False)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(ScanExistsError, match="already holds a finished scan") as info:
        scan(_rig(), steps=3, out=out, progress=False)
    assert isinstance(info.value, FileExistsError) and isinstance(info.value, ValueError)
    with pytest.raises(ScanExistsError, match="finished scan"):
        scan(_rig(), steps=3, out=out, resume=True, progress=False)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    again = scan(_rig(), steps=4, out=out, force=True, progress=False)
    assert again.steps_scanned == 4
    assert len(list((out / "frames").glob("step_*.npz"))) == 4  # old frames did not survive


def test_interrupted_scan_resumes_to_the_same_result(tmp_path):
    full = scan(_rig(), steps=8, out=tmp_path / "full", progress=False)
    rig = _rig()
    broken = Rig([rig.cameras[0], Exploding(rig.cameras[1], 9)], rig.lasers, rig.turntable,
                 rig.calibration, name=rig.name)
    out = tmp_path / "cut"
    with pytest.raises(OSError, match="camera unplugged"):
        scan(broken, steps=8, out=out, progress=False)
    saved = sorted(p.name for p in (out / "frames").glob("step_*.npz"))
    assert saved == [f"step_{k:04d}.npz" for k in range(4)]   # 2 captures per camera per step
    assert not json.loads((out / "scan.json").read_text())["finished"]
    assert not rig.lasers[0].is_on                            # the laser was switched off
    with pytest.raises(ScanExistsError, match="unfinished scan"):
        scan(_rig(), steps=8, out=out, progress=False)
    with pytest.raises(ValueError, match="'steps' differs"):
        scan(_rig(), steps=9, out=out, resume=True, progress=False)
    resumed = scan(_rig(), steps=8, out=out, resume=True, progress=False)
    assert resumed.steps_scanned == 4
    for a, b in zip(full.clouds, resumed.clouds):
        assert np.array_equal(a.points, b.points) and np.array_equal(a.frame, b.frame)
        # each point's predicted sigma survives the frame files (not NaN for the early steps)
        assert a.sigma is not None and np.array_equal(a.sigma, b.sigma)
    cam1 = read_points(out / "camera1.ply")
    assert np.allclose(cam1.properties["sigma"], resumed.clouds[0].sigma, rtol=1e-6)


def test_scan_started_with_the_older_calibration_layout_resumes(tmp_path):
    """``scan.json`` of an older version (calibration as ``planes``, no format) still resumes."""
    rig = _rig()
    broken = Rig([rig.cameras[0], Exploding(rig.cameras[1], 5)], rig.lasers, rig.turntable,
                 rig.calibration, name=rig.name)
    out = tmp_path / "cut"
    with pytest.raises(OSError, match="camera unplugged"):
        scan(broken, steps=4, out=out, progress=False)
    meta = json.loads((out / "scan.json").read_text())
    cal = meta["settings"]["calibration"]
    meta["settings"]["calibration"] = {
        "cameras": cal["cameras"], "turntable": cal["turntable"],
        "planes": [{"normal": p["normal"], "offset": p["offset"]} for p in cal["laser_planes"]]}
    (out / "scan.json").write_text(json.dumps(meta))
    resumed = scan(_rig(), steps=4, out=out, resume=True, progress=False)
    assert resumed.steps_scanned == 2
    moved = json.loads((out / "scan.json").read_text())
    moved["settings"]["calibration"]["cameras"][0]["fx"] += 1.0
    moved["finished"] = False
    (out / "scan.json").write_text(json.dumps(moved))
    with pytest.raises(ValueError, match="'calibration' differs"):
        scan(_rig(), steps=4, out=out, resume=True, progress=False)


@pytest.mark.skipif(sys.platform == "win32", reason="pty emulators need POSIX")
def test_scan_over_the_horus_driver_survives_a_disconnect(tmp_path):
    from hardware.emulators import HorusEmulator
    from hardware.horus import HorusBoard

    virtual = _rig()

    def rig_on(board):
        cams = [VirtualCamera(virtual.scene, i, board, board.lasers[:1]) for i in range(2)]
        return Rig(cams, board.lasers[:1], board, virtual.calibration, name="horus")

    out = tmp_path / "horus"
    # connect: 2 commands; enable + laser off: 2; each step: G1X, G4P0, M71T1, M70T1.
    with HorusEmulator(fault="disconnect", fault_after=2 + 2 + 4 * 3 + 1, time_scale=1e4) as emu:
        board = HorusBoard(emu.port, timeout=0.2, retries=1, move_timeout=1.0)
        with pytest.raises(BoardDisconnectedError, match="disconnected or reset"):
            scan(rig_on(board), steps=6, out=out, progress=False)
        board.close()
    assert len(list((out / "frames").glob("*.npz"))) == 3
    with HorusEmulator(time_scale=1e4) as emu, HorusBoard(emu.port, timeout=0.2) as board:
        result = scan(rig_on(board), steps=6, out=out, resume=True, progress=False)
        assert emu.angle == pytest.approx(300.0)
    assert result.steps_scanned == 3 and result.angles_deg.tolist() == [0, 60, 120, 180, 240, 300]


# ------------------------------------------------------------------------------ acceptance
def _rms_to_surface(mesh, points):
    import trimesh

    _, dist, _ = trimesh.proximity.closest_point(mesh, points)
    return float(np.sqrt(np.mean(dist ** 2)))


@pytest.mark.parametrize("name", ["sphere", "pencil_holder"])
def test_virtual_scan_accuracy(tmp_path, name):
    mesh = sphere() if name == "sphere" else pencil_holder()
    size = float(np.max(mesh.extents))                       # 80 mm and 100 mm
    result = scan(virtual_rig(mesh), steps=6, out=tmp_path / name, progress=False)  # 1280x960
    rng = np.random.default_rng(0)
    for cloud in result.clouds:
        assert len(cloud) > 1500
        pick = rng.choice(len(cloud), size=min(3000, len(cloud)), replace=False)
        rms = _rms_to_surface(mesh, cloud.points[pick])
        assert rms < 1e-3 * size, (name, rms)


def test_each_camera_has_holes_the_other_fills(tmp_path):
    import trimesh
    from scipy.spatial import cKDTree

    mesh = pencil_holder()
    result = scan(virtual_rig(mesh, width=480, height=360), steps=72, out=tmp_path / "h",
                  progress=False)
    surface, _ = trimesh.sample.sample_surface_even(mesh, 20000, seed=1)
    radius = 3.0                          # 5 deg steps: lines ~3.5 mm apart on the outer wall
    covered = [cKDTree(c.points).query(surface, distance_upper_bound=radius)[0] < radius
               for c in result.clouds]
    only = [covered[0] & ~covered[1], covered[1] & ~covered[0]]
    union = covered[0] | covered[1]
    assert union.mean() > 0.5
    for c in (0, 1):
        assert only[c].mean() > 0.01, (c, only[c].mean())   # camera c sees what the other misses
    # the union covers more than either camera alone
    assert union.mean() > max(covered[0].mean(), covered[1].mean()) + 0.01


def test_hardware_scan_is_the_function_whatever_was_imported_first():
    """``hardware.scan`` names the scan function only: its module is ``hardware.scan_loop``."""
    import hardware
    import hardware.scan_loop

    assert hardware.scan is hardware.scan_loop.scan and callable(hardware.scan)


# -- colour in the loop, and poses ----------------------------------------------------------------

class TintedCamera:
    """A colour camera made from a grey one: R = grey (the laser's channel, so the stripe and
    every point stay those of the grey scan), G = grey // 2, B = 255 - grey."""

    def __init__(self, cam):
        self.cam = cam

    def capture(self):
        return tint(self.cam.capture())


def tint(grey):
    g = grey.astype(np.int64)
    return np.stack([g, g // 2, 255 - g], axis=-1).astype(np.uint8)


def _tinted(rig, **kw):
    return Rig([TintedCamera(c) for c in rig.cameras], rig.lasers, rig.turntable,
               rig.calibration, name=rig.name, info=rig.info, **kw)


def test_grey_cameras_give_a_scan_without_colour(tmp_path):
    from bpa.io import read_points

    result = scan(_rig(color=False), steps=4, out=tmp_path / "g", progress=False)
    assert all(c.colors is None and c.color_valid is None for c in result.clouds)
    assert result.points_without_color == result.n_points
    data = read_points(result.paths[0])
    assert data.colors is None and "color_valid" not in data.properties
    meta = json.loads(result.sidecar.read_text())
    assert "points_without_color" not in meta and "color_pass" not in meta["settings"]
    with np.load(tmp_path / "g" / "frames" / "step_0000.npz") as z:
        assert not any("color" in name for name in z.files)


def test_colour_comes_from_the_laser_off_frame_at_the_stripe_position(tmp_path):
    from bpa.io import read_points
    from triangulation import sample_colors

    grey = scan(_rig(color=False), steps=4, out=tmp_path / "g", progress=False)
    rig = _rig(color=False)
    result = scan(_tinted(rig), steps=4, out=tmp_path / "c", progress=False)
    for c, (a, b) in enumerate(zip(grey.clouds, result.clouds)):
        assert np.array_equal(a.points, b.points)            # the red channel is the grey frame
        assert b.colors.shape == (len(b), 3) and b.color_valid.all()
        for k in (0, 3):
            sel = b.frame == k
            off = tint(rig.scene.render(c, math.radians(90.0 * k), False))
            expected, valid = sample_colors(off, b.row[sel], b.col[sel])
            assert valid.all() and np.array_equal(b.colors[sel], expected)
        data = read_points(result.paths[c])
        assert np.array_equal(data.colors, b.colors)
        assert np.array_equal(data.properties["color_valid"], np.ones(len(b), np.uint8))
    assert result.points_without_color == [0, 0]
    assert json.loads(result.sidecar.read_text())["points_without_color"] == [0, 0]
    # the laser is not in the colour: the off frame's red is the dark ambient, never the stripe
    assert int(np.percentile(result.clouds[0].colors[:, 0], 99)) < 100


def test_colours_survive_an_interrupted_and_resumed_scan(tmp_path):
    full = scan(_tinted(_rig(color=False)), steps=6, out=tmp_path / "full", progress=False)
    rig = _rig(color=False)
    cams = [TintedCamera(rig.cameras[0]), Exploding(TintedCamera(rig.cameras[1]), 5)]
    broken = Rig(cams, rig.lasers, rig.turntable, rig.calibration, name=rig.name, info=rig.info)
    with pytest.raises(OSError, match="camera unplugged"):
        scan(broken, steps=6, out=tmp_path / "cut", progress=False)
    resumed = scan(_tinted(_rig(color=False)), steps=6, out=tmp_path / "cut", resume=True, progress=False)
    assert resumed.steps_scanned < 6
    for a, b in zip(full.clouds, resumed.clouds):
        assert np.array_equal(a.colors, b.colors) and np.array_equal(a.color_valid, b.color_valid)


def test_lit_colour_pass_switches_the_light_and_is_recorded(tmp_path):
    class Light:
        def __init__(self):
            self.is_on, self.switches = False, 0

        def on(self):
            self.is_on, self.switches = True, self.switches + 1

        def off(self):
            self.is_on = False

    light = Light()
    result = scan(_tinted(_rig(color=False), light=light), steps=3, out=tmp_path / "p", progress=False,
                  color_pass=True)
    assert light.switches == 3 and not light.is_on
    assert json.loads(result.sidecar.read_text())["settings"]["color_pass"] is True
    assert all(c.color_valid.all() for c in result.clouds)
    with pytest.raises(TypeError, match="light must have on"):
        _tinted(_rig(color=False), light=object())


def test_pose_scans_go_to_their_own_folder(tmp_path):
    result = scan(_rig(), steps=3, out=tmp_path / "obj", pose="side-1", progress=False)
    folder = tmp_path / "obj" / "poses" / "side-1"
    assert result.out == folder and result.pose == "side-1"
    assert (folder / "camera1.ply").exists() and (folder / "camera2.ply").exists()
    assert len(list((folder / "frames").glob("step_*.npz"))) == 3
    assert json.loads((folder / "scan.json").read_text())["pose"] == "side-1"
    assert not (tmp_path / "obj" / "scan.json").exists()
    other = scan(_rig(), steps=3, out=tmp_path / "obj", pose="upright", progress=False)
    assert other.out.name == "upright" and (folder / "scan.json").exists()
    with pytest.raises(ScanExistsError, match="finished scan"):
        scan(_rig(), steps=3, out=tmp_path / "obj", pose="side-1", progress=False)
    for bad in ("", "..", "a/b", "x y"):
        with pytest.raises(ValueError, match="pose must be a name"):
            scan(_rig(), steps=3, out=tmp_path / "obj", pose=bad, progress=False)
    with pytest.raises(TypeError, match="pose must be a str"):
        scan(_rig(), steps=3, out=tmp_path / "obj", pose=1, progress=False)


def test_laser_channel_frames_give_the_scan_of_whole_colour_frames(tmp_path):
    """The virtual cameras' default laser-on frame is the red channel alone; the scan loop
    profiles the laser channel of whole colour frames as a grey image too: both give the very
    points and colours of the profile of the whole frame with channel weights (1, 0, 0)."""
    whole = virtual_rig(width=320, height=240, settings=RenderSettings(laser_frame_channels=3))
    red = virtual_rig(width=320, height=240)
    weighted = virtual_rig(width=320, height=240, settings=RenderSettings(laser_frame_channels=3))
    a = scan(whole, steps=6, out=tmp_path / "whole", progress=False)
    b = scan(red, steps=6, out=tmp_path / "red", progress=False)
    c = scan(weighted, steps=6, out=tmp_path / "weighted", progress=False,
             profiler_options={"channel": [1.0, 0.0, 0.0]})
    for x, y, z in zip(a.clouds, b.clouds, c.clouds):
        assert len(x) > 100
        for field in ("points", "row", "col", "colors", "color_valid", "sigma"):
            assert np.array_equal(getattr(x, field), getattr(y, field)), field
            assert np.array_equal(getattr(x, field), getattr(z, field)), field


def test_one_channel_laser_frames_need_an_integer_channel(tmp_path):
    with pytest.raises(ValueError, match="profiler_options channel must be the index"):
        scan(virtual_rig(width=64, height=48), steps=2, out=tmp_path / "s", progress=False,
             profiler_options={"channel": [0.5, 0.5, 0.0]})
    with pytest.raises(ValueError, match="profiler_options channel must be the index"):
        scan(virtual_rig(width=64, height=48), steps=2, out=tmp_path / "t", progress=False,
             profiler_options={"channel": 3})
