"""A physically honest virtual rig: what two cameras see of a mesh on the turntable under a line laser.

Geometry (the paper's frame, millimetres): origin at the platform centre, platform = xz plane,
y up = rotation axis, the laser a point source at ``(0, laser_height, laser_distance)`` fanning
in the plane ``x = 0``, the cameras at ``x = ±D sin α, z = D cos α`` either side of the laser,
looking at the object.

How a frame is rendered (per platform angle, then per camera):

1. the mesh is rotated by the platform angle (:meth:`triangulation.TurntableAxis.to_world`);
2. the laser-lit curve is the mesh's section by the laser plane (exact, per triangle); samples
   along it are kept where the laser source sees them: no other part of the section crosses
   the ray from the source (an exact 2-D test inside the plane; the laser sheet is thin);
3. a z-buffer of the whole mesh is rasterised for the camera (Numba); a lit sample is visible
   when it is not behind the buffer, so each camera's cloud gets the occlusion holes the paper
   describes (parts hidden from the laser, parts hidden from this camera);
4. each visible sample adds a 2-D Gaussian of σ = ``stripe_sigma_px`` at its *distorted* pixel
   position (:meth:`triangulation.CameraModel.project`), weighted by its projected length, so the
   stripe is a ridge of set width centred exactly (sub-pixel) on the projected curve, with a
   peak ∝ cos(incidence) / distance² of the laser;
5. the ambient image (the object flat-shaded under a fixed room light, a dark platform and
   background) is resampled through the lens distortion; sensor noise (read noise plus shot
   noise, from a seeded table) is added; values saturate at 255 and are rounded to uint8.

The laser-off frame is the same without step 4 and with its own noise. The platform is modelled
as dark, non-reflecting felt: the stripe is seen on the object only.

Colour (the default of :func:`virtual_rig`; ``color=False`` renders the grey frames above, bit
for bit as before colour existed). The object carries a linear-RGB albedo per vertex
(:class:`hardware.Placement`), interpolated perspective-correctly over each triangle at each
pixel's exact undistorted position. A frame is ``(h, w, 3)`` uint8 sRGB: in each channel the
recorded linear value is ``albedo * E``, where ``E = srgb_to_linear(shade / 255)`` and ``shade``
is the grey model's flat face shading in DN, so that a white face renders exactly the grey
model's level in every channel; it is sRGB-encoded, then the grey model's sensor noise is
added per channel. The laser adds its stripe to the red channel only, as in step 4, so the
profiler (red channel) sees what it saw in the grey frames; with the laser on a camera delivers
that red channel alone, ``(h, w)``, unless ``RenderSettings.laser_frame_channels`` is 3 (the
same red values either way). With the rig's light on (the lit
colour pass, ``scan(..., color_pass=True)``), ``E`` is multiplied by the gain that takes a white
face from ``RenderSettings.ambient`` to ``RenderSettings.color_pass_level`` DN.
:meth:`VirtualScene.true_colors` gives the noise-free truth of what the camera records at a
surface point, :meth:`VirtualScene.shading_at` its ``E`` and :meth:`VirtualScene.albedo_at`
the albedo (the shading divided out).
"""
from __future__ import annotations

import hashlib
import math
import time
import warnings
from dataclasses import asdict, dataclass, replace

import numpy as np

from bpa.colour import linear_to_srgb, srgb_to_linear
from triangulation import CameraModel, LaserPlane, TurntableAxis, rotation_about_axis

from . import _config as cfg
from ._render_kernels import (
    _ambient, _compose, _compose_rgb, _face_shading, _laser_lit, _object_rgb, _object_window,
    _project_pinhole, _rasterize, _slice_plane, _splat, _splat_rows, _visible_from_camera,
)
from .objects import Placement, mesh_albedo, nearest_surface, pencil_holder
from .limits import MAX_IMAGE_SIDE
from .protocols import Rig, RigCalibration

__all__ = ["RigGeometry", "RenderSettings", "VirtualScene", "VirtualCamera", "VirtualLaser",
           "VirtualLight", "VirtualTurntable", "VirtualRig", "virtual_rig", "object_fingerprint",
           "MAX_IMAGE_SIDE", "SRGB_LUT_SIZE", "CODE_TABLE_SIZE"]

#: Entries of the table that sRGB-encodes the red channel of the colour ambient image (linear
#: interpolation between them is within 0.01 code values of the exact curve).
SRGB_LUT_SIZE = 4096

#: Rows of the table that encodes the green and blue channels: the code of the midpoint of
#: each of this many equal steps of linear light, read without interpolation (within 0.03
#: code values of the exact curve, whose steepest slope is 12.92 * 255 codes per unit).
CODE_TABLE_SIZE = 65536

@dataclass(frozen=True)
class RigGeometry:
    """Where the virtual rig's parts are (mm, degrees).

    Attributes
    ----------
    camera_distance : float
        Horizontal distance D of the cameras from the rotation axis.
    camera_angle_deg : float
        α: each camera sits at ±α from the laser plane, seen from above.
    camera_height : float
        Height of the camera centres above the platform.
    target : (3,) float
        The point both cameras look at.
    laser_distance, laser_height : float
        The laser source is at ``(0, laser_height, laser_distance)``.
    fan_angle_deg : float
        Full opening angle of the laser fan.
    width, height : int
        Image size in pixels, 16 to :data:`MAX_IMAGE_SIDE` (8192).
    focal_px : float, optional
        Focal length in pixels; default ``1.25 * width`` (the object fills ~60 % of the frame).
    distortion : (5,) float
        ``(k1, k2, p1, p2, k3)`` of both cameras (OpenCV model).
    """

    camera_distance: float = 300.0
    camera_angle_deg: float = 30.0
    camera_height: float = 130.0
    target: tuple = (0.0, 45.0, 0.0)
    laser_distance: float = 320.0
    laser_height: float = 170.0
    fan_angle_deg: float = 90.0
    width: int = 1280
    height: int = 960
    focal_px: float | None = None
    distortion: tuple = (-0.06, 0.015, 0.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("camera_distance", "laser_distance", "fan_angle_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.camera_angle_deg < 90:
            raise ValueError(f"camera_angle_deg must be in (0, 90), got {self.camera_angle_deg}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) and not (
                    isinstance(value, (float, np.floating)) and float(value).is_integer()):
                raise TypeError(f"{name} must be a whole number of pixels, got {value!r}")
        if int(self.width) < 16 or int(self.height) < 16:
            raise ValueError(f"width and height must be >= 16 px, got {self.width}x{self.height}")
        if int(self.width) > MAX_IMAGE_SIDE or int(self.height) > MAX_IMAGE_SIDE:
            raise ValueError(f"width and height must be <= {MAX_IMAGE_SIDE} px, got "
                             f"{self.width}x{self.height}")
        if self.focal_px is not None and not self.focal_px > 0:
            raise ValueError(f"focal_px must be > 0, got {self.focal_px}")

    @property
    def laser_origin(self) -> np.ndarray:
        return np.array([0.0, self.laser_height, self.laser_distance])

    def cameras(self):
        """The two true :class:`triangulation.CameraModel` models: camera 0 at +x, camera 1 at −x."""
        a = math.radians(self.camera_angle_deg)
        f = self.focal_px if self.focal_px is not None else 1.25 * self.width
        cams = []
        for sign in (1.0, -1.0):
            eye = (sign * self.camera_distance * math.sin(a), self.camera_height,
                   self.camera_distance * math.cos(a))
            cams.append(CameraModel.look_at(eye, self.target, fx=f, width=int(self.width),
                                            height=int(self.height), distortion=self.distortion))
        return cams

    def calibration(self) -> RigCalibration:
        """The rig's true calibration: both cameras, the plane ``x = 0``, the y axis."""
        return RigCalibration(self.cameras(), [LaserPlane((1.0, 0.0, 0.0), 0.0)], TurntableAxis(),
                              {"units": "mm"})


@dataclass(frozen=True)
class RenderSettings:
    """Photometry of the virtual cameras (digital numbers, DN, of an 8-bit sensor).

    Attributes
    ----------
    stripe_sigma_px : float
        Gaussian σ of the stripe across its length, in pixels.
    laser_peak : float
        Stripe peak at normal incidence and the reference distance (laser to axis), DN.
    ambient : float
        Brightest ambient shading of the object, DN (room light at ``light_direction``).
    ambient_floor : float
        Shading of faces turned away from the room light, DN.
    background : float
        Level where no object is seen (dark platform and backdrop), DN.
    read_noise : float
        Gaussian read noise σ, DN.
    shot_gain : float
        Shot noise variance per DN of signal.
    full_scale : float
        Saturation level (255 for uint8).
    light_direction : (3,) float
        Direction toward the room light, world frame.
    seed : int
        Seed of the sensor noise. A frame's noise depends only on (seed, camera, platform
        angle, laser state), so re-rendering a state gives the same image (resumed scans match).
    color_pass_level : float
        Level (DN) of a white face turned to the light in a frame of the lit colour pass (the
        rig's light on); ``ambient`` is that level without it.
    laser_frame_channels : int
        What a colour camera delivers with the laser on: 1, its red channel alone, ``(h, w)``
        (the laser's channel: all that the profiler reads of a laser-on frame; a third of the
        rendering), or 3, the whole ``(h, w, 3)`` frame. The red values are the same either
        way, bit for bit; the laser-off frames (the colour of the scan) are always whole.
    """

    stripe_sigma_px: float = 1.5
    laser_peak: float = 190.0
    ambient: float = 45.0
    ambient_floor: float = 12.0
    background: float = 5.0
    read_noise: float = 1.2
    shot_gain: float = 0.04
    full_scale: float = 255.0
    light_direction: tuple = (0.4, 1.0, 0.7)
    seed: int = 0
    color_pass_level: float = 200.0
    laser_frame_channels: int = 1

    def __post_init__(self):
        if not self.stripe_sigma_px > 0.3:
            raise ValueError(f"stripe_sigma_px must be > 0.3 px, got {self.stripe_sigma_px}")
        for name in ("laser_peak", "ambient", "ambient_floor", "background", "read_noise",
                     "shot_gain"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if (isinstance(self.laser_frame_channels, bool)
                or not isinstance(self.laser_frame_channels, (int, np.integer))
                or self.laser_frame_channels not in (1, 3)):
            raise ValueError(f"laser_frame_channels must be 1 (the red channel) or 3 (RGB), got "
                             f"{self.laser_frame_channels!r}")
        object.__setattr__(self, "laser_frame_channels", int(self.laser_frame_channels))
        if not self.full_scale >= self.color_pass_level > 0:
            raise ValueError(f"color_pass_level must be in (0, full_scale = {self.full_scale}], got "
                             f"{self.color_pass_level}")


@dataclass
class RenderTimes:
    """Seconds spent in each stage (accumulated)."""

    geometry: float = 0.0
    zbuffer: float = 0.0
    ambient: float = 0.0
    stripe: float = 0.0
    compose: float = 0.0

    @property
    def total(self) -> float:
        return self.geometry + self.zbuffer + self.ambient + self.stripe + self.compose


class VirtualScene:
    """The renderer: a mesh on the turntable, the laser, the cameras' true models.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        In the object frame (mm), standing on ``y = 0``. It is copied; the caller's mesh is
        never changed.
    geometry : RigGeometry
    settings : RenderSettings
    albedo : (n, 3) array_like of float, optional
        Linear-RGB albedo (0..1) of every vertex: frames are then ``(h, w, 3)`` sRGB colour;
        without it ``(h, w)`` grey, as before colour existed.
    """

    def __init__(self, mesh, geometry: RigGeometry | None = None,
                 settings: RenderSettings | None = None, *, albedo=None):
        self.geometry = geometry or RigGeometry()
        self.settings = settings or RenderSettings()
        vertices = np.ascontiguousarray(np.asarray(mesh.vertices, dtype=np.float64)).copy()
        faces = np.asarray(mesh.faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 3:
            raise ValueError(f"mesh must have (n >= 3, 3) vertices, got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"mesh must have (m >= 1, 3) triangle faces, got {faces.shape}")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise ValueError("mesh faces index vertices that do not exist")
        if not np.isfinite(vertices).all():
            raise ValueError("mesh has non-finite vertices")
        self.albedo = None if albedo is None else _checked_albedo(albedo, len(vertices))
        self.color = self.albedo is not None
        self.vertices = vertices
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        e1 = vertices[self.faces[:, 1]] - vertices[self.faces[:, 0]]
        e2 = vertices[self.faces[:, 2]] - vertices[self.faces[:, 0]]
        fn = np.cross(e1, e2)
        ln = np.linalg.norm(fn, axis=1)
        fn[ln > 0] /= ln[ln > 0, None]
        self.face_normals = fn
        #: Closed, outward-oriented meshes are rasterised with back-face culling.
        self.closed = bool(getattr(mesh, "is_watertight", False)) and \
            bool(getattr(mesh, "is_winding_consistent", False)) and float(getattr(mesh, "volume", -1)) > 0
        cal = self.geometry.calibration()
        self.calibration = cal
        self.cameras = cal.cameras
        self.plane = cal.planes[0]
        self.turntable = cal.turntable
        self.times = RenderTimes()
        self._noise = np.random.default_rng(self.settings.seed).standard_normal(
            cfg.NOISE_TABLE).astype(np.float32)
        self._remaps = [self._build_remap(c) for c in self.cameras]
        self._state_angle = None
        self._state = None
        self._cam_cache = {}
        light = np.asarray(self.settings.light_direction, dtype=np.float64)
        self._light = light / np.linalg.norm(light)
        levels = np.arange(1024, dtype=np.float64) + 0.5
        self._sd_lut = np.sqrt(self.settings.read_noise ** 2 + self.settings.shot_gain * levels).astype(np.float32)
        self._srgb_lut = 255.0 * linear_to_srgb(np.linspace(0.0, 1.0, SRGB_LUT_SIZE + 1))
        self._code_sd = self._code_table()
        # per (camera, lit): the object pixels' buffers, reused from one platform position to
        # the next (allocating them for a frame full of object and copying out the object's
        # part cost 1.3 ms of 6.9 a camera position at 1280 x 960; 2026-12-16, commit a7ec836)
        self._rgb_buffers = {}
        s = self.settings
        self._lit_gain = float(srgb_to_linear(min(s.color_pass_level / s.full_scale, 1.0))
                               / max(float(srgb_to_linear(min(s.ambient / s.full_scale, 1.0))), 1e-12))
        self._mesh_for_queries = None

    # -- per camera, once ---------------------------------------------------------------------
    def _build_remap(self, cam):
        """Distorted output pixel -> nearest pixel of an undistorted buffer with margins."""
        h, w = cam.height, cam.width
        vv, uu = np.mgrid[0:h, 0:w]
        pix = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
        xy = cam.undistort_pixels(pix)
        up = cam.fx * xy[:, 0] + cam.cx
        vp = cam.fy * xy[:, 1] + cam.cy
        ok = np.isfinite(up) & np.isfinite(vp)
        mx = int(math.ceil(max(np.max(np.abs(up[ok] - pix[ok, 0])), 0.0))) + 2
        my = int(math.ceil(max(np.max(np.abs(vp[ok] - pix[ok, 1])), 0.0))) + 2
        W, H = w + 2 * mx, h + 2 * my
        iu = np.floor(up + mx + 0.5)
        iv = np.floor(vp + my + 0.5)
        ok &= (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
        remap = np.full(h * w, -1, dtype=np.int32)
        remap[ok] = (iv[ok] * W + iu[ok]).astype(np.int32)
        # the span of buffer positions each output row and column reaches (to skip those that
        # cannot meet the object)
        bu_ok = np.where(ok, up + mx, np.nan).reshape(h, w)
        bv_ok = np.where(ok, vp + my, np.nan).reshape(h, w)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)     # rows with no pixel inside
            spans = {"row_bv": (np.nanmin(bv_ok, axis=1), np.nanmax(bv_ok, axis=1)),
                     "col_bu": (np.nanmin(bu_ok, axis=0), np.nanmax(bu_ok, axis=0))}
        return {"remap": remap, "mx": float(mx), "my": float(my), "W": W, "H": H, **spans,
                "bu": np.ascontiguousarray(np.where(ok, up + mx, 0.0)),
                "bv": np.ascontiguousarray(np.where(ok, vp + my, 0.0))}

    # -- per platform angle -------------------------------------------------------------------
    def _prepare(self, angle_rad: float):
        if self._state_angle == angle_rad:
            return self._state
        t0 = time.perf_counter()
        tt = self.turntable
        rot = tt.rotation(angle_rad)
        verts = np.ascontiguousarray(tt.axis_point + (self.vertices - tt.axis_point) @ rot.T)
        normals = np.ascontiguousarray(self.face_normals @ rot.T)
        m = self.faces.shape[0]
        a = np.empty((m, 3))
        b = np.empty((m, 3))
        seg_face = np.empty(m, dtype=np.int32)
        k = _slice_plane(verts, self.faces, np.ascontiguousarray(self.plane.normal, dtype=np.float64),
                         float(self.plane.offset), a, b, seg_face)
        a, b, seg_face = a[:k], b[:k], seg_face[:k]
        # Samples along each segment, dense enough for the most magnified camera.
        lengths = np.zeros(k)
        for cam in self.cameras:
            pa, pb = self._pinhole(cam, a), self._pinhole(cam, b)
            seg_px = np.linalg.norm(pa - pb, axis=1)
            lengths = np.maximum(lengths, np.nan_to_num(seg_px, nan=0.0))
        n_per = np.maximum(np.ceil(lengths / cfg.SAMPLE_SPACING_PX).astype(np.int64), 1)
        seg_idx = np.repeat(np.arange(k, dtype=np.int32), n_per)
        starts = np.cumsum(n_per) - n_per
        local = np.arange(seg_idx.shape[0]) - np.repeat(starts, n_per)
        wpos = (local + 0.5) / np.repeat(n_per, n_per)
        samples = a[seg_idx] + wpos[:, None] * (b[seg_idx] - a[seg_idx])
        frac = 1.0 / np.repeat(n_per, n_per)  # share of its segment's length
        # Laser visibility, in the plane's 2-D frame centred on the source.
        src = self.geometry.laser_origin
        n_pl = np.asarray(self.plane.normal, dtype=np.float64)
        src = src - (n_pl @ src - self.plane.offset) * n_pl
        towards = tt.axis_point + np.array([0.0, self.geometry.target[1], 0.0]) - src
        towards -= (towards @ n_pl) * n_pl
        e1 = towards / np.linalg.norm(towards)
        e2 = np.cross(n_pl, e1)
        basis = np.ascontiguousarray(np.stack([e1, e2], axis=1))
        a2 = np.ascontiguousarray((a - src) @ basis)
        b2 = np.ascontiguousarray((b - src) @ basis)
        s2 = np.ascontiguousarray((samples - src) @ basis)
        lit = np.zeros(samples.shape[0], dtype=np.bool_)
        _laser_lit(a2, b2, s2, seg_idx, cfg.LASER_BINS, cfg.LASER_TOL_REL,
                   math.radians(self.geometry.fan_angle_deg) / 2, lit)
        to_src = self.geometry.laser_origin - samples
        dist = np.linalg.norm(to_src, axis=1)
        cos_i = np.abs(np.einsum("ij,ij->i", normals[seg_face[seg_idx]], to_src)) / dist
        ref = np.linalg.norm(self.geometry.laser_origin - tt.axis_point
                             - np.array([0.0, self.geometry.target[1], 0.0]))
        irr = self.settings.laser_peak * cos_i * (ref / dist) ** 2
        keep = lit & (irr > 0)
        state = {
            "verts": verts, "normals": normals,
            "seg_a": a, "seg_b": b,
            "samples": np.ascontiguousarray(samples[keep]),
            "sample_seg": np.ascontiguousarray(seg_idx[keep]),
            "sample_face": np.ascontiguousarray(seg_face[seg_idx[keep]]),
            "sample_frac": frac[keep], "irradiance": irr[keep],
            "n_samples": int(samples.shape[0]), "n_lit": int(keep.sum()),
        }
        self._state_angle = angle_rad
        self._state = state
        self._cam_cache = {}
        self.times.geometry += time.perf_counter() - t0
        return state

    @staticmethod
    def _pinhole(cam, points):
        pc = points @ cam.rotation.T + cam.translation
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.column_stack([cam.fx * pc[:, 0] / pc[:, 2] + cam.cx,
                                    cam.fy * pc[:, 1] / pc[:, 2] + cam.cy])

    def _camera_state(self, index: int, state):
        if index in self._cam_cache:
            return self._cam_cache[index]
        t0 = time.perf_counter()
        cam = self.cameras[index]
        rm = self._remaps[index]
        rot = np.ascontiguousarray(cam.rotation)
        trans = np.ascontiguousarray(cam.translation)
        verts = state["verts"]
        uv = np.empty((verts.shape[0], 2))
        depth = np.empty(verts.shape[0])
        _project_pinhole(verts, rot, trans, cam.fx, cam.fy, cam.cx, cam.cy, rm["mx"], rm["my"], uv, depth)
        zbuf = np.zeros((rm["H"], rm["W"]), dtype=np.float32)  # inverse depth
        fid = np.full((rm["H"], rm["W"]), -1, dtype=np.int32)
        _rasterize(uv, depth, self.faces, 1e-3, self.closed, zbuf, fid)
        m = self.faces.shape[0]
        shade = np.empty(m, dtype=np.float32)
        face_cos = np.empty(m)
        _face_shading(verts, self.faces, state["normals"], self._light, np.ascontiguousarray(cam.center),
                      float(self.settings.ambient_floor), float(self.settings.ambient), shade, face_cos)
        t1 = time.perf_counter()
        self.times.zbuffer += t1 - t0
        out = {"zbuf": zbuf, "fid": fid, "shade": shade, "face_cos": face_cos, "uv": uv,
               "depth": depth}
        if self.color:
            if "light" not in state:    # the room light on each face: the same for every camera
                state["light"] = srgb_to_linear(np.clip(shade.astype(np.float64)
                                                        / self.settings.full_scale, 0.0, 1.0))
            out["light"] = state["light"]
            out["ambient"] = self._object_rgb(index, out, 1.0)
        else:
            ambient = np.empty((cam.height, cam.width), dtype=np.float32)
            _ambient(rm["remap"], fid.ravel(), shade, np.float32(self.settings.background), ambient)
            out["ambient"] = ambient
        self.times.ambient += time.perf_counter() - t1
        self._cam_cache[index] = out
        return out

    def _code_table(self) -> np.ndarray:
        """(CODE_TABLE_SIZE + 1, 2) float32: per row i the sRGB code value of linear
        ``(i + 0.5) / CODE_TABLE_SIZE`` (the last row: of 1, saturation) and its noise σ."""
        n = CODE_TABLE_SIZE
        lin = np.append((np.arange(n) + 0.5) / n, 1.0)
        code = (255.0 * linear_to_srgb(lin)).astype(np.float32)
        top = self._sd_lut.shape[0] - 1
        sd = self._sd_lut[np.clip(code.astype(np.int64), 0, top)]
        return np.ascontiguousarray(np.stack([code, sd], axis=1))

    def _object_rgb(self, index: int, cs: dict, gain: float, lit: bool = False):
        """The noise-free colour of the pixels of camera ``index`` that show the object, under
        the room light times ``gain``: their flat indices (k,) int32 (increasing), (k, 3)
        float32 code values and (k, 3) float32 noise σ (the rest of the frame is the background
        level).

        The arrays are views of buffers kept per (camera, ``lit``) and overwritten at the next
        platform position: only the camera state of the current position holds them.
        """
        cam, rm = self.cameras[index], self._remaps[index]
        window = self._object_window(index, cs)
        # no more object pixels than the window has pixels
        need = max(int((window[1] - window[0]) * (window[3] - window[2])), 1)
        buffers = self._rgb_buffers.get((index, lit))
        if buffers is None or buffers[0].shape[0] < need:
            buffers = (np.empty(need, dtype=np.int32), np.empty((need, 3), dtype=np.float32),
                       np.empty((need, 3), dtype=np.float32))
            self._rgb_buffers[(index, lit)] = buffers
        pixels, level, sd = buffers
        with np.errstate(divide="ignore"):
            inv_depth = 1.0 / cs["depth"]
        k = _object_rgb(rm["remap"], cs["fid"].ravel(), rm["bu"], rm["bv"], cs["uv"], inv_depth,
                        self.faces, self.albedo, np.ascontiguousarray(cs["light"] * gain),
                        self._srgb_lut, self._code_sd, self._sd_lut,
                        np.empty((self.faces.shape[0], 2)), window, cam.width, pixels, level, sd)
        return pixels[:k], level[:k], sd[:k]

    def _object_window(self, index: int, cs: dict) -> np.ndarray:
        """``(row0, row1, col0, col1)`` int64: the half-open block of camera ``index``'s output
        pixels outside which none can show the object.

        The z-buffer draws a face only at buffer pixels within its vertices' box, and an output
        pixel takes the buffer pixel nearest its exact position (within half a pixel), so an
        output row or column whose positions all lie a pixel or more outside the box of the
        vertices in front of the camera shows background only.
        """
        rm = self._remaps[index]
        window = np.empty(4, dtype=np.int64)
        _object_window(cs["uv"], cs["depth"], 1e-3, *rm["row_bv"], *rm["col_bu"], window)
        return window

    def stripe_image(self, index: int, angle_rad: float):
        """The noise-free stripe alone, (h, w) float32 DN, and the visible samples' world points."""
        img, pts, _ = self._stripe(index, angle_rad)
        return img, pts

    def _stripe(self, index: int, angle_rad: float):
        """:meth:`stripe_image`, and the distorted pixel position of each visible sample
        ((s, 2) float64, the centres of the splatted Gaussians)."""
        state = self._prepare(angle_rad)
        cs = self._camera_state(index, state)
        t0 = time.perf_counter()
        cam = self.cameras[index]
        rm = self._remaps[index]
        samples = state["samples"]
        uv = np.empty((samples.shape[0], 2))
        depth = np.empty(samples.shape[0])
        _project_pinhole(samples, np.ascontiguousarray(cam.rotation), np.ascontiguousarray(cam.translation),
                         cam.fx, cam.fy, cam.cx, cam.cy, rm["mx"], rm["my"], uv, depth)
        vis = np.zeros(samples.shape[0], dtype=np.bool_)
        _visible_from_camera(uv, depth, state["sample_face"], cs["face_cos"], cam.fx, cs["zbuf"],
                             cs["fid"], cfg.DEPTH_TOL_MM, cfg.DEPTH_TAN_MAX, cfg.DEPTH_TOL_PX, vis)
        pts = samples[vis]
        img = np.zeros((cam.height, cam.width), dtype=np.float32)
        pix = np.zeros((0, 2))
        if pts.shape[0]:
            pix = np.ascontiguousarray(cam.project(pts))
            seg = state["sample_seg"][vis]
            pa = cam.project(state["seg_a"][seg])
            pb = cam.project(state["seg_b"][seg])
            seg_len_px = np.linalg.norm(pa - pb, axis=1)
            sigma = self.settings.stripe_sigma_px
            # A ridge of line density λ has peak λ / (√(2π) σ): weight so that the peak is the
            # sample's irradiance whatever the curve's foreshortening.
            weight = state["irradiance"][vis] * state["sample_frac"][vis] * seg_len_px \
                * math.sqrt(2 * math.pi) * sigma
            _splat(pix, np.ascontiguousarray(np.nan_to_num(weight)), sigma, cfg.SPLAT_SIGMAS, img)
        self.times.stripe += time.perf_counter() - t0
        return img, pts, pix

    def render(self, index: int, angle_rad: float, laser_on: bool, *, lit: bool = False) -> np.ndarray:
        """One camera frame: (h, w) uint8 grey, or (h, w, 3) uint8 sRGB for a coloured scene
        (with the laser on, its (h, w) red channel unless ``settings.laser_frame_channels`` is 3).

        ``lit``: the rig's light is on (the lit colour pass; a grey scene ignores it).
        """
        if not 0 <= index < len(self.cameras):
            raise ValueError(f"camera index must be in 0..{len(self.cameras) - 1}, got {index}")
        state = self._prepare(float(angle_rad))
        cs = self._camera_state(index, state)
        if self.color:
            return self._render_rgb(index, float(angle_rad), bool(laser_on), bool(lit), cs)
        if laser_on:
            stripe, _ = self.stripe_image(index, float(angle_rad))
        else:
            stripe = np.zeros((1, 1), dtype=np.float32)
        t0 = time.perf_counter()
        cam = self.cameras[index]
        out = np.empty((cam.height, cam.width), dtype=np.uint8)
        key = [int(self.settings.seed), int(index), int(round(float(angle_rad) * 1e9)) & (2**62 - 1),
               int(bool(laser_on))]
        offset = int(np.random.default_rng(key).integers(0, cfg.NOISE_TABLE))
        s = self.settings
        _compose(cs["ambient"], stripe, bool(laser_on), self._noise, offset, self._sd_lut,
                 np.float32(s.full_scale), out)
        self.times.compose += time.perf_counter() - t0
        return out

    def _render_rgb(self, index: int, angle_rad: float, laser_on: bool, lit: bool, cs: dict):
        cam = self.cameras[index]
        lo = np.empty(cam.height, dtype=np.int32)
        hi = np.empty(cam.height, dtype=np.int32)
        if laser_on:
            stripe, _, pix = self._stripe(index, angle_rad)
            t0 = time.perf_counter()
            _splat_rows(pix, self.settings.stripe_sigma_px, cfg.SPLAT_SIGMAS, cam.width, lo, hi)
            self.times.stripe += time.perf_counter() - t0
        else:
            stripe = np.zeros((1, 1), dtype=np.float32)
        t0 = time.perf_counter()
        if lit:
            if "ambient_lit" not in cs:
                cs["ambient_lit"] = self._object_rgb(index, cs, self._lit_gain, lit=True)
                self.times.ambient += time.perf_counter() - t0
                t0 = time.perf_counter()
            pixels, level, sd = cs["ambient_lit"]
        else:
            pixels, level, sd = cs["ambient"]
        channels = self.settings.laser_frame_channels if laser_on else 3
        out = np.empty((cam.height, cam.width, 3) if channels == 3 else (cam.height, cam.width),
                       dtype=np.uint8)
        key = [int(self.settings.seed), int(index), int(round(angle_rad * 1e9)) & (2**62 - 1),
               2 if lit else int(laser_on)]
        offset = int(np.random.default_rng(key).integers(0, cfg.NOISE_TABLE))
        _compose_rgb(np.float32(self.settings.background), pixels, level, sd, stripe, lo, hi,
                     laser_on, self._noise, offset, self._sd_lut,
                     np.float32(self.settings.full_scale), channels, out.reshape(-1))
        self.times.compose += time.perf_counter() - t0
        return out

    # -- the truth of the colours ---------------------------------------------------------------
    def _surface(self, points):
        """(face, barycentric, platform angle in rad) of the surface point nearest each point,
        the angle being the one at which that point lies in the laser plane on the cameras' side."""
        import trimesh  # heavy (~0.3 s): only the colour truth needs it here

        if self._mesh_for_queries is None:
            self._mesh_for_queries = trimesh.Trimesh(self.vertices, self.faces, process=False)
        try:
            pts = np.asarray(points, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("points must be (k, 3) numbers") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
            raise ValueError(f"points must be (k, 3) finite numbers, got shape {pts.shape}")
        if len(pts) == 0:
            return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
        face, bary = nearest_surface(self._mesh_for_queries, pts)
        on_surface = np.einsum("kc,kcj->kj", bary, self.vertices[self.faces[face]])
        return face, bary, self._angle_in_laser_plane(on_surface)

    def _angle_in_laser_plane(self, points):
        """Platform angle (rad) at which each object-frame point lies in the laser plane; of the
        two, the one nearer the laser source (a point the plane never meets: the nearest)."""
        tt, n, d = self.turntable, np.asarray(self.plane.normal, float), float(self.plane.offset)
        k = np.asarray(tt.axis_direction, float)
        k = k / np.linalg.norm(k)
        a = np.asarray(tt.axis_point, float)
        v = points - a
        kv = v @ k
        A = v @ n - (n @ k) * kv
        B = np.cross(k, v) @ n
        C = n @ a + (n @ k) * kv - d
        rho = np.hypot(A, B)
        base = np.arctan2(B, A)
        half = np.arccos(np.clip(-C / np.where(rho > 0, rho, 1.0), -1.0, 1.0))
        best = np.zeros(len(points))
        best_dist = np.full(len(points), np.inf)
        src = self.geometry.laser_origin
        for theta in (base + half, base - half):
            world = a + np.einsum("kij,kj->ki", rotation_about_axis(k, theta), v)
            dist = np.linalg.norm(world - src, axis=1)
            better = dist < best_dist
            best[better], best_dist[better] = theta[better], dist[better]
        return best

    def shading_at(self, points, *, angles_rad=None, lit: bool = False) -> np.ndarray:
        """The light factor ``E`` (linear, white = 1 at full scale) at the surface point nearest
        each point, as the cameras record it in the laser-off frame (or the lit pass).

        Parameters
        ----------
        points : (k, 3) array_like of float
            Object-frame positions (mm).
        angles_rad : (k,) array_like of float, optional
            The platform angle at which each point was seen; default the angle at which it
            lies in the laser plane (where a stripe point is sampled).
        lit : bool
            The lit colour pass's light instead of the room light.

        Returns
        -------
        (k,) float64
        """
        face, _, theta = self._surface(points)
        return self._shading(face, theta, angles_rad, lit)

    def _shading(self, face, theta, angles_rad, lit):
        if angles_rad is not None:
            theta = np.broadcast_to(np.asarray(angles_rad, dtype=np.float64), theta.shape)
        s = self.settings
        rot = rotation_about_axis(self.turntable.axis_direction, np.asarray(theta, dtype=np.float64))
        normals = np.einsum("kij,kj->ki", rot.reshape(-1, 3, 3), self.face_normals[face]) \
            if len(face) else np.zeros((0, 3))
        shade = s.ambient_floor + (s.ambient - s.ambient_floor) * np.maximum(normals @ self._light, 0.0)
        e = srgb_to_linear(np.clip(shade / s.full_scale, 0.0, 1.0))
        return e * (self._lit_gain if lit else 1.0)

    def albedo_at(self, points) -> np.ndarray:
        """The albedo (linear RGB, 0..1) at the surface point nearest each point: the colour with
        the shading divided out. Raises ValueError for a grey scene (it has none)."""
        if not self.color:
            raise ValueError("this scene is grey (no albedo): make it with color=True")
        face, bary, _ = self._surface(points)
        return np.einsum("kc,kcj->kj", bary, self.albedo[self.faces[face]])

    def true_colors(self, points, *, angles_rad=None, lit: bool = False) -> np.ndarray:
        """What the camera records at the surface point nearest each point, without noise.

        ``albedo_at(points) * shading_at(points)``, clipped at 1 (saturation), in linear RGB:
        the truth to compare a scan's colours with (CIEDE2000 after ``bpa.colour``'s conversion),
        under the same light. Parameters as :meth:`shading_at`.

        Returns
        -------
        (k, 3) float64
            Linear RGB in 0..1.

        Raises
        ------
        ValueError
            A grey scene, or ``points`` not (k, 3) finite numbers.
        """
        if not self.color:
            raise ValueError("this scene is grey (no colours): make it with color=True")
        face, bary, theta = self._surface(points)
        albedo = np.einsum("kc,kcj->kj", bary, self.albedo[self.faces[face]])
        return np.clip(albedo * self._shading(face, theta, angles_rad, lit)[:, None], 0.0, 1.0)


class VirtualTurntable:
    """The virtual platform (a :class:`hardware.protocols.Turntable`), in degrees.

    ``simulated``: it stands wherever it is told, so a resumed scan never has to prove where.
    """

    simulated = True

    def __init__(self):
        self._angle = 0.0
        self.enabled = False
        self.moves = 0

    def enable(self) -> None:
        self.enabled = True

    def disable(self) -> None:
        self.enabled = False

    def move_to(self, angle_deg: float) -> None:
        angle_deg = float(angle_deg)
        if not math.isfinite(angle_deg):
            raise ValueError(f"angle_deg must be finite, got {angle_deg}")
        self._angle = angle_deg
        self.moves += 1

    def set_angle(self, angle_deg: float) -> None:
        """Declare where the platform stands (no motion), as a resumed scan does."""
        angle_deg = float(angle_deg)
        if not math.isfinite(angle_deg):
            raise ValueError(f"angle_deg must be finite, got {angle_deg}")
        self._angle = angle_deg

    @property
    def angle_deg(self) -> float:
        return self._angle


class VirtualLaser:
    """The virtual line laser (a :class:`hardware.protocols.Laser`)."""

    def __init__(self):
        self._on = False

    def on(self) -> None:
        self._on = True

    def off(self) -> None:
        self._on = False

    @property
    def is_on(self) -> bool:
        return self._on


class VirtualLight(VirtualLaser):
    """The virtual rig's light for the lit colour pass (``rig.light``): on, the cameras record
    the object under ``RenderSettings.color_pass_level``."""


class VirtualCamera:
    """One camera of the virtual rig (a :class:`hardware.protocols.Camera`).

    ``capture()`` renders what the camera sees now: the platform at the turntable's angle, the
    laser on or off, the light (when the rig has one) on or off.
    """

    def __init__(self, scene: VirtualScene, index: int, turntable: VirtualTurntable,
                 lasers: list, light: VirtualLight | None = None):
        self.scene = scene
        self.index = int(index)
        self.turntable = turntable
        self.lasers = lasers
        self.light = light

    def capture(self) -> np.ndarray:
        angle = math.radians(self.turntable.angle_deg)
        lit = self.light is not None and self.light.is_on
        return self.scene.render(self.index, angle, any(las.is_on for las in self.lasers), lit=lit)


class VirtualRig(Rig):
    """A :class:`hardware.protocols.Rig` whose devices are simulated; ``scene`` is the renderer."""

    scene: VirtualScene = None
    mesh: object = None


def object_fingerprint(mesh, albedo=None) -> str:
    """SHA-256 of a mesh's vertices (float64) and faces (int64), and of its albedo (float64)
    when it is coloured: which object a scan is of."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    if albedo is not None:
        h.update(np.ascontiguousarray(albedo, dtype=np.float64).tobytes())
    return h.hexdigest()


def _checked_albedo(albedo, n: int) -> np.ndarray:
    try:
        a = np.array(albedo, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("albedo must be (n, 3) numbers in 0..1") from None
    if a.shape != (n, 3):
        raise ValueError(f"albedo must be ({n}, 3), one linear RGB per vertex, got {a.shape}")
    if not (np.isfinite(a).all() and a.min() >= 0.0 and a.max() <= 1.0):
        raise ValueError("albedo must be linear RGB in 0..1 (finite)")
    return np.ascontiguousarray(a)


def virtual_rig(mesh=None, *, geometry: RigGeometry | None = None,
                settings: RenderSettings | None = None, width: int | None = None,
                height: int | None = None, seed: int | None = None,
                color: bool = True) -> VirtualRig:
    """The default virtual rig: two cameras either side of one laser, the pencil holder on the platform.

    Parameters
    ----------
    mesh : hardware.Placement or trimesh.Trimesh, optional
        Object in mm, standing on ``y = 0`` (see :func:`hardware.place_object`, whose
        Placement brings the object's colour); the pencil holder by default. A trimesh is
        coloured by its own vertex colours or texture, else the procedural pattern.
    geometry : RigGeometry, optional
    settings : RenderSettings, optional
    width, height : int, optional
        Shortcut for ``geometry`` with another image size (the focal length scales with it).
    seed : int, optional
        Shortcut for ``settings`` with another noise seed.
    color : bool
        Colour cameras ((h, w, 3) sRGB frames, the object's albedo) or, False, the grey
        (h, w) frames of the rig before colour, bit for bit.

    Returns
    -------
    VirtualRig
        ``rig.calibration`` is the rig's *true* calibration; ``rig.scene`` the renderer (its
        ``true_colors``, ``shading_at`` and ``albedo_at`` are the colour truth); ``rig.light``
        the light of the lit colour pass.

    Examples
    --------
    >>> from hardware import virtual_rig, scan                # doctest: +SKIP
    >>> result = scan(virtual_rig(width=640, height=480), steps=90, out="scan-out")
    """
    if mesh is None:
        mesh = pencil_holder()
    albedo = None
    if isinstance(mesh, Placement):
        mesh, albedo = mesh.mesh, mesh.albedo
    elif color:
        albedo, _ = mesh_albedo(mesh)
    if not color:
        albedo = None
    geometry = geometry or RigGeometry()
    if width is not None or height is not None:
        geometry = replace(geometry, width=int(width or geometry.width),
                           height=int(height or geometry.height))
    settings = settings or RenderSettings()
    if seed is not None:
        settings = replace(settings, seed=int(seed))
    scene = VirtualScene(mesh, geometry, settings, albedo=albedo)
    turntable = VirtualTurntable()
    lasers = [VirtualLaser()]
    light = VirtualLight()
    cameras = [VirtualCamera(scene, i, turntable, lasers, light) for i in range(len(scene.cameras))]
    rig = VirtualRig(cameras, lasers, turntable, scene.calibration, name="virtual",
                     info={"geometry": asdict(geometry), "settings": asdict(settings),
                           "faces": int(scene.faces.shape[0]),
                           "object": object_fingerprint(mesh, scene.albedo), "color": scene.color},
                     light=light)
    rig.scene = scene
    rig.mesh = mesh
    return rig
