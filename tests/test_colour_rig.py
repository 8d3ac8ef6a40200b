"""The coloured virtual rig: object colours, colour frames, the colour truth, and a coloured scan."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from bpa.colour import delta_e_2000, linear_to_lab, linear_to_srgb, srgb_to_lab
from hardware import place_object, scan, virtual_rig
from hardware._render_kernels import _compose_rgb
from hardware.objects import pencil_holder, procedural_albedo
from hardware.virtual import CODE_TABLE_SIZE, RenderSettings, RigGeometry, VirtualScene
from triangulation import sample_colors

GEOMETRY = RigGeometry(width=480, height=360)
QUIET = RenderSettings(read_noise=0.0, shot_gain=0.0)


@pytest.fixture(scope="module")
def placed():
    return place_object()


@pytest.fixture(scope="module")
def quiet_scene(placed):
    return VirtualScene(placed.mesh, GEOMETRY, QUIET, albedo=placed.albedo)


# -- object colours ---------------------------------------------------------------------------

def test_objects_carry_a_default_procedural_colouring(placed):
    assert placed.coloring == "procedural bands and checker"
    assert placed.albedo.shape == (len(placed.mesh.vertices), 3)
    assert 0.02 < placed.albedo.min() and placed.albedo.max() < 0.6
    # bands and a checker: hue changes up the object and around it
    assert np.ptp(placed.albedo[:, 0]) > 0.3 and np.ptp(placed.albedo[:, 2]) > 0.2
    for name in ("bunny", "spot", "fandisk"):     # spot's material has no real texture image
        assert place_object(name).coloring == "procedural bands and checker"


def test_vertex_colours_of_a_mesh_are_its_albedo():
    box = trimesh.creation.box(extents=(40.0, 40.0, 40.0))
    box.visual.vertex_colors = np.tile([188, 0, 255, 255], (len(box.vertices), 1))
    placed = place_object(box)
    assert placed.coloring == "the mesh's vertex colours"
    assert np.allclose(placed.albedo, [[0.50289, 0.0, 1.0]] * len(box.vertices), atol=1e-5)


def test_albedo_moves_with_the_object_into_a_pose(placed):
    turn = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    lying = place_object(rotation=turn)
    assert np.array_equal(lying.albedo, placed.albedo)      # the same vertex, the same colour
    k = np.arange(0, len(placed.mesh.vertices), 97)
    assert np.allclose(lying.albedo_at(lying.mesh.vertices[k]), placed.albedo[k], atol=1e-9)


def test_albedo_at_interpolates_at_the_nearest_surface_point(placed):
    mesh = placed.mesh
    f = np.array([5, 900, 4000])
    bary = np.array([[0.2, 0.3, 0.5], [0.6, 0.2, 0.2], [1 / 3, 1 / 3, 1 / 3]])
    corners = mesh.vertices[mesh.faces[f]]
    on = np.einsum("kc,kcj->kj", bary, corners)
    off = on + 0.01 * mesh.face_normals[f]                 # a hair off the surface
    expected = np.einsum("kc,kcj->kj", bary, placed.albedo[mesh.faces[f]])
    assert np.allclose(placed.albedo_at(off), expected, atol=1e-6)
    with pytest.raises(ValueError, match=r"points must have shape \(k, 3\)"):
        placed.albedo_at(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        placed.albedo_at(np.full((1, 3), np.nan))


def test_procedural_albedo_rejects_bad_input():
    with pytest.raises(ValueError, match="vertices must be"):
        procedural_albedo(np.zeros((0, 3)))


# -- colour frames -----------------------------------------------------------------------------

def test_grey_rig_is_the_rig_before_colour(placed):
    grey = virtual_rig(color=False, width=320, height=240)
    assert grey.scene.color is False and grey.info["color"] is False
    plain = VirtualScene(pencil_holder(), replace(grey.scene.geometry))
    for laser in (False, True):
        assert np.array_equal(grey.scene.render(1, 0.7, laser), plain.render(1, 0.7, laser))
    with pytest.raises(ValueError, match="grey"):
        grey.scene.true_colors(np.zeros((1, 3)))


def test_white_object_renders_the_grey_levels_in_every_channel(placed):
    white = VirtualScene(placed.mesh, GEOMETRY, QUIET, albedo=np.ones((len(placed.mesh.vertices), 3)))
    grey = VirtualScene(placed.mesh, GEOMETRY, QUIET)
    rgb, g = white.render(0, 0.4, False), grey.render(0, 0.4, False)
    assert rgb.shape == (360, 480, 3) and rgb.dtype == np.uint8
    for ch in range(3):
        diff = np.abs(rgb[..., ch].astype(int) - g.astype(int))
        # the colour image takes each pixel's exact position, the grey one the nearest buffer
        # pixel: they can differ where that moves across a face edge
        assert diff.max() <= 40 and np.mean(diff == 0) > 0.99


def test_the_laser_lights_the_red_channel_only(placed):
    whole = VirtualScene(placed.mesh, GEOMETRY, replace(QUIET, laser_frame_channels=3),
                         albedo=placed.albedo)
    off, on = whole.render(0, 0.4, False), whole.render(0, 0.4, True)
    assert on.shape == (360, 480, 3)
    d = on.astype(int) - off.astype(int)
    assert d[..., 0].max() > 100 and d[..., 1:].max() == 0 and d[..., 1:].min() == 0
    stripe, _ = whole.stripe_image(0, 0.4)
    exact = np.clip(np.rint(off[..., 0] + stripe), 0, 255)
    assert np.abs(on[..., 0] - exact).max() <= 1


@pytest.mark.parametrize("settings", [RenderSettings(), RenderSettings(seed=5, background=0.0)])
def test_laser_on_frames_are_the_red_channel_of_the_whole_frame(placed, settings):
    """The default laser-on frame is the red channel alone: the very values (noise included) of
    the whole frame's red channel; the laser-off frames are whole either way."""
    red_only = VirtualScene(placed.mesh, GEOMETRY, settings, albedo=placed.albedo)
    whole = VirtualScene(placed.mesh, GEOMETRY, replace(settings, laser_frame_channels=3),
                         albedo=placed.albedo)
    for cam, angle in ((0, 0.4), (1, 2.9)):
        on = red_only.render(cam, angle, True)
        assert on.shape == (360, 480) and on.dtype == np.uint8
        assert np.array_equal(on, whole.render(cam, angle, True)[..., 0])
        assert np.array_equal(red_only.render(cam, angle, False), whole.render(cam, angle, False))


@pytest.mark.parametrize("bad", [0, 2, 4, True, "red", 3.0, 1.0])
def test_laser_frame_channels_must_be_1_or_3(bad):
    with pytest.raises(ValueError, match="laser_frame_channels must be 1"):
        RenderSettings(laser_frame_channels=bad)


def test_lit_pass_is_brighter_by_its_gain(quiet_scene):
    off = quiet_scene.render(1, 0.4, False).astype(float)
    lit = quiet_scene.render(1, 0.4, False, lit=True).astype(float)
    obj = off.sum(axis=2) > 3 * 8
    assert lit[obj].mean() > 2.5 * off[obj].mean()


def _smooth_neighbourhood(scene, index, rows, cols):
    """Whether the 2 x 2 pixels a bilinear sample reads all show the object under the same light
    (within 1 %): no crease, silhouette or background among them."""
    cs, rm = scene._cam_cache[index], scene._remaps[index]
    w = scene.cameras[index].width
    fid = cs["fid"].ravel()
    light = np.concatenate([cs["light"], [np.nan]])          # index -1: no face
    r0, c0 = np.floor(rows).astype(int), np.floor(cols).astype(int)
    lights = []
    for dr in (0, 1):
        for dc in (0, 1):
            j = rm["remap"][(r0 + dr) * w + (c0 + dc)]
            lights.append(light[np.where(j >= 0, fid[np.maximum(j, 0)], -1)])
    lights = np.stack(lights)
    return np.all(np.isfinite(lights), axis=0) & (np.ptp(lights, axis=0) <= 0.01 * lights.min(axis=0))


@pytest.mark.parametrize("cam_index", [0, 1])
def test_sampling_at_the_stripe_centre_matches_the_analytic_colour(placed, cam_index):
    """Noise-free frame at full size, sampled at the exact sub-pixel projection of lit, visible
    surface points: within 0.5 grey levels RMS of the true recorded colour (8-bit rounding
    alone is 0.29) wherever the pixels read see one smooth surface; creases and silhouettes,
    where the four pixels mix two surfaces, are few."""
    scene = VirtualScene(placed.mesh, RigGeometry(), QUIET, albedo=placed.albedo)
    errors, smooth_share = [], []
    for angle in (0.3, 1.9, 4.0):
        off = scene.render(cam_index, angle, False)
        _, world = scene.stripe_image(cam_index, angle)
        pix = scene.cameras[cam_index].project(world)
        colors, valid = sample_colors(off, pix[:, 1], pix[:, 0])
        smooth = valid & _smooth_neighbourhood(scene, cam_index, pix[:, 1], pix[:, 0])
        obj = scene.turntable.to_object(world[smooth], angle)
        truth = 255.0 * linear_to_srgb(scene.true_colors(obj, angles_rad=angle))
        errors.append(colors[smooth].astype(float) - truth)
        smooth_share.append(smooth.sum() / valid.sum())
    err = np.concatenate(errors)
    assert len(err) > 2000 and min(smooth_share) > 0.9
    rms = float(np.sqrt(np.mean(err ** 2)))
    assert rms < 0.5, rms


def test_truth_is_albedo_times_shading(quiet_scene, placed):
    pts = placed.mesh.vertices[::211]
    a, e = quiet_scene.albedo_at(pts), quiet_scene.shading_at(pts)
    assert np.allclose(a, placed.albedo[::211], atol=1e-9)
    assert np.allclose(quiet_scene.true_colors(pts), np.clip(a * e[:, None], 0, 1), atol=1e-12)
    assert np.all(e > 0) and np.all(e <= 1)
    lit = quiet_scene.shading_at(pts, lit=True)
    assert np.allclose(lit / e, lit[0] / e[0]) and lit[0] > 5 * e[0]
    # the angle the point is sampled at puts it in the laser plane, on the cameras' side
    theta = quiet_scene._angle_in_laser_plane(pts)
    world = np.stack([quiet_scene.turntable.to_world(p[None], t)[0] for p, t in zip(pts, theta)])
    assert np.allclose(world[:, 0], 0.0, atol=1e-9)


def test_bad_albedo_is_refused(placed):
    n = len(placed.mesh.vertices)
    with pytest.raises(ValueError, match=r"albedo must be \(\d+, 3\)"):
        VirtualScene(placed.mesh, GEOMETRY, albedo=np.ones((n - 1, 3)))
    with pytest.raises(ValueError, match="linear RGB in 0..1"):
        VirtualScene(placed.mesh, GEOMETRY, albedo=np.full((n, 3), 2.0))
    with pytest.raises(ValueError, match="color_pass_level must be in"):
        RenderSettings(color_pass_level=300.0)


# -- a coloured scan ---------------------------------------------------------------------------

def test_coloured_scan_matches_the_truth(tmp_path):
    rig = virtual_rig(width=320, height=240)
    result = scan(rig, steps=12, out=tmp_path / "s", progress=False)
    for cloud in result.clouds:
        assert cloud.colors is not None and cloud.color_valid.all()
        angles = np.radians(result.angles_deg[cloud.frame])
        truth = rig.scene.true_colors(cloud.points, angles_rad=angles)
        de = delta_e_2000(srgb_to_lab(cloud.colors), linear_to_lab(truth))
        assert float(np.mean(de)) < 2.0 and float(np.percentile(de, 95)) < 5.0
    assert result.points_without_color == [0, 0]


def test_an_object_larger_than_the_view_loses_colour_at_the_border_only(tmp_path):
    big = place_object(scale=2.2)             # the holder, 2.2 times: it leaves the frame
    rig = virtual_rig(big, width=64, height=48)
    result = scan(rig, steps=4, out=tmp_path / "b", progress=False)
    h, w = 48, 64
    for cloud in result.clouds:
        assert len(cloud) > 0
        inside = (cloud.row >= 0) & (cloud.row <= h - 1) & (cloud.col >= 0) & (cloud.col <= w - 1)
        assert np.array_equal(cloud.color_valid, inside)
    assert result.points_without_color == [int(np.sum(~c.color_valid)) for c in result.clouds]
    assert math.isfinite(float(result.clouds[0].points.sum()))


# -- the colour frame against a naive reference of its formula ------------------------------------

def _reference_frame(scene, index, angle, laser_on, lit=False, channels=3):
    """The frame by the rig's formula, one value at a time in NumPy: the ambient colour of each
    pixel (perspective-correct albedo times its face's light, sRGB-encoded through the table),
    plus the stripe in red, plus the noise read at ``offset + 3 p + ch``, rounded."""
    frame = scene.render(index, angle, laser_on, lit=lit)        # fills the camera's state
    cs, rm, cam, s = scene._cam_cache[index], scene._remaps[index], scene.cameras[index], scene.settings
    j = rm["remap"]
    face = np.where(j >= 0, cs["fid"].ravel()[np.maximum(j, 0)], -1)
    obj = np.flatnonzero(face >= 0)
    f = face[obj]
    corners = scene.faces[f]
    (x0, y0), (x1, y1), (x2, y2) = (cs["uv"][corners[:, c]].T for c in range(3))
    x, y = rm["bu"][obj], rm["bv"][obj]
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / area
        w0 = np.where(area != 0, ((x1 - x) * (y2 - y) - (y1 - y) * (x2 - x)) * inv, 1 / 3)
        w1 = np.where(area != 0, ((x2 - x) * (y0 - y) - (y2 - y) * (x0 - x)) * inv, 1 / 3)
    w2 = 1.0 - w0 - w1
    iz = 1.0 / cs["depth"][corners]
    q = np.stack([np.maximum(w0, 0.0), np.maximum(w1, 0.0), np.maximum(w2, 0.0)], axis=1) * iz
    light = cs["light"] * (scene._lit_gain if lit else 1.0)
    e = light[f] / (q[:, 0] + q[:, 1] + q[:, 2])
    alb = scene.albedo[corners]                                  # (k, 3 corners, 3 channels)
    lin = (q[:, 0, None] * alb[:, 0] + q[:, 1, None] * alb[:, 1] + q[:, 2, None] * alb[:, 2]) * e[:, None]
    lut, n = scene._srgb_lut, scene._srgb_lut.shape[0] - 1
    xs = np.clip(lin, 0.0, 1.0) * n
    k = np.minimum(xs.astype(np.int64), n - 1)
    code = np.where(lin >= 1.0, lut[n], np.where(lin > 0.0, lut[k] + (xs - k) * (lut[k + 1] - lut[k]), lut[0]))
    # green and blue: the code of the midpoint of the table's step of linear light
    rows = np.clip(lin[:, 1:] * CODE_TABLE_SIZE, 0.0, CODE_TABLE_SIZE).astype(np.int64)
    mid = np.where(rows < CODE_TABLE_SIZE, (rows + 0.5) / CODE_TABLE_SIZE, 1.0)
    code[:, 1:] = (255.0 * linear_to_srgb(mid)).astype(np.float32)
    ambient = np.full((cam.height * cam.width, 3), np.float32(s.background), np.float32)
    ambient[obj] = code.astype(np.float32)
    if laser_on:
        ambient[:, 0] += scene.stripe_image(index, angle)[0].ravel()
    key = [int(s.seed), int(index), int(round(angle * 1e9)) & (2**62 - 1), 2 if lit else int(laser_on)]
    offset = int(np.random.default_rng(key).integers(0, len(scene._noise)))
    where = (offset + np.arange(ambient.size)) & (len(scene._noise) - 1)
    sd = scene._sd_lut[np.clip(ambient.astype(np.int64), 0, len(scene._sd_lut) - 1)]
    val = ambient + sd * scene._noise[where].reshape(ambient.shape)
    out = np.floor(np.clip(val.astype(np.float64), 0.0, s.full_scale) + 0.5).astype(np.uint8)
    out = out.reshape(cam.height, cam.width, 3)
    return frame, (out if channels == 3 else out[..., 0])


@pytest.mark.parametrize("seed", [0, 11])
def test_colour_frames_match_the_naive_reference(placed, seed):
    settings = RenderSettings(seed=seed)
    for channels in (1, 3):
        scene = VirtualScene(placed.mesh, GEOMETRY, replace(settings, laser_frame_channels=channels),
                             albedo=placed.albedo)
        for index, angle in ((0, 0.4), (1, 4.1)):
            for laser_on, lit in ((False, False), (True, False), (False, True)):
                frame, expected = _reference_frame(scene, index, angle, laser_on, lit,
                                                   channels if laser_on else 3)
                assert frame.shape == expected.shape
                assert np.array_equal(frame, expected), (channels, index, angle, laser_on, lit)


def test_colour_frame_noise_wraps_round_the_table(placed):
    """A frame whose noise runs past the end of the table continues at its start, in every
    pass (background, object, stripe) and for both kinds of laser-on frame."""
    scene = VirtualScene(placed.mesh, GEOMETRY, RenderSettings(), albedo=placed.albedo)
    scene.render(0, 0.4, True)
    cs, cam = scene._cam_cache[0], scene.cameras[0]
    pixels, level, sd = cs["ambient"]
    stripe = scene.stripe_image(0, 0.4)[0]
    lo = np.zeros(cam.height, np.int32)
    hi = np.full(cam.height, cam.width - 1, np.int32)               # every column
    size = len(scene._noise)
    n = cam.height * cam.width
    for offset in (size - 3 * (n // 2) - 1, size - 3 * pixels[len(pixels) // 2], size - 2):
        frames = {}
        for channels in (1, 3):
            out = np.empty(n * channels, np.uint8)
            _compose_rgb(np.float32(scene.settings.background), pixels, level, sd, stripe, lo, hi,
                         True, scene._noise, offset, scene._sd_lut, np.float32(255.0), channels, out)
            frames[channels] = out
        # the reference: one value at a time
        amb = np.full((n, 3), np.float32(scene.settings.background), np.float32)
        amb[pixels] = level
        amb[:, 0] += stripe.ravel()
        where = (offset + np.arange(3 * n)) & (size - 1)
        sdv = scene._sd_lut[np.clip(amb.astype(np.int64), 0, len(scene._sd_lut) - 1)]
        val = amb + sdv * scene._noise[where].reshape(n, 3)
        ref = np.floor(np.clip(val.astype(np.float64), 0.0, 255.0) + 0.5).astype(np.uint8)
        assert np.array_equal(frames[3], ref.ravel()), offset
        assert np.array_equal(frames[1], ref[:, 0]), offset


def test_green_and_blue_table_is_within_three_hundredths_of_a_code(quiet_scene):
    """The green and blue channels' code table against the exact sRGB curve, over the whole
    range and densely where the curve is steepest (near black)."""
    rng = np.random.default_rng(3)
    lin = np.concatenate([rng.random(20000), 0.01 * rng.random(20000), [0.0, 1e-9, 0.5, 1.0]])
    rows = np.clip(lin * CODE_TABLE_SIZE, 0, CODE_TABLE_SIZE).astype(np.int64)
    table = quiet_scene._code_sd
    assert table.shape == (CODE_TABLE_SIZE + 1, 2) and table.dtype == np.float32
    assert np.abs(table[rows, 0] - 255.0 * linear_to_srgb(lin)).max() < 0.03
    top = len(quiet_scene._sd_lut) - 1
    assert np.array_equal(table[:, 1], quiet_scene._sd_lut[np.clip(table[:, 0].astype(int), 0, top)])


def test_reused_buffers_never_leak_one_position_into_another(placed):
    """The object pixels' buffers are kept from one platform position to the next: frames
    rendered after other positions, cameras and the lit pass are those of a fresh scene."""
    scene = VirtualScene(placed.mesh, GEOMETRY, RenderSettings(), albedo=placed.albedo)
    first = {(i, lit): scene.render(i, 0.4, False, lit=lit) for i in (0, 1) for lit in (False, True)}
    for angle in (2.0, 5.1):
        for i in (1, 0):
            scene.render(i, angle, True)
            scene.render(i, angle, False, lit=True)
    for (i, lit), frame in first.items():
        assert np.array_equal(scene.render(i, 0.4, False, lit=lit), frame), (i, lit)
        fresh = VirtualScene(placed.mesh, GEOMETRY, RenderSettings(), albedo=placed.albedo)
        assert np.array_equal(fresh.render(i, 0.4, False, lit=lit), frame), (i, lit)
    # at one position, in the orders a scan takes them: the lit pass, then the room's light,
    # of one camera; and a camera's laser-on frame after the other camera's laser-off one
    interleaved = VirtualScene(placed.mesh, GEOMETRY, RenderSettings(), albedo=placed.albedo)
    interleaved.render(0, 0.4, False, lit=True)
    assert np.array_equal(interleaved.render(0, 0.4, False), first[0, False])
    interleaved.render(1, 0.4, False)
    interleaved.render(0, 0.4, False)
    on = VirtualScene(placed.mesh, GEOMETRY, RenderSettings(), albedo=placed.albedo).render(1, 0.4, True)
    assert np.array_equal(interleaved.render(1, 0.4, True), on)


def _reference_window(scene, index, cs):
    """The object's window by its definition, in NumPy."""
    rm = scene._remaps[index]
    front = (cs["depth"] > 1e-3) & np.isfinite(cs["uv"]).all(axis=1)
    if not front.any():
        return np.zeros(4, np.int64)
    lo, hi = cs["uv"][front].min(axis=0) - 1.0, cs["uv"][front].max(axis=0) + 1.0

    def block(span, a, b):
        with np.errstate(invalid="ignore"):
            inside = np.flatnonzero((span[1] >= a) & (span[0] <= b))
        return (int(inside[0]), int(inside[-1]) + 1) if inside.size else (0, 0)

    return np.array(block(rm["row_bv"], lo[1], hi[1]) + block(rm["col_bu"], lo[0], hi[0]))


def test_object_window_matches_its_definition(placed):
    big = place_object(scale=2.2)                 # leaves the frame: the window is the frame
    for p, geometry in ((placed, GEOMETRY), (big, RigGeometry(width=64, height=48))):
        scene = VirtualScene(p.mesh, geometry, QUIET, albedo=p.albedo)
        for angle in (0.4, 2.5):
            for index in (0, 1):
                cs = scene._camera_state(index, scene._prepare(angle))
                window = scene._object_window(index, cs)
                assert np.array_equal(window, _reference_window(scene, index, cs))
                assert 0 <= window[0] < window[1] <= geometry.height
                assert 0 <= window[2] < window[3] <= geometry.width
        behind = dict(cs, depth=-np.ones_like(cs["depth"]))    # nothing in front of the camera
        assert np.array_equal(scene._object_window(1, behind), np.zeros(4))
