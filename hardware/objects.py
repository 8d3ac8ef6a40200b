"""Objects to scan: the paper's test object (a pencil holder), a sphere, and the one rule that
places any mesh (file, bundled sample or trimesh) on the platform, with its known colour.

Colour. Every placed object carries an albedo per vertex (linear RGB, 0..1), interpolated
barycentrically over each triangle: that *is* the object's true colour, which the virtual rig
renders and :meth:`Placement.albedo_at` reports. It comes from the mesh's own vertex colours,
else from its texture image (sampled at the vertices' UV coordinates), else from
:func:`procedural_albedo`: smooth colour bands along the object's height and a soft checker
around it, so that colour put on the wrong point shows.

All objects are in millimetres in the object frame of the turntable: standing on the platform
(``y = 0``), centred on the rotation axis (the y axis).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bpa.colour import srgb_to_linear
from bpa.samples import MESHES, mesh_path

__all__ = ["pencil_holder", "sphere", "place_object", "rest_poses", "procedural_albedo",
           "Placement", "PLACE_TOL_MM", "MM_RANGE", "FIT_SIZE_MM", "ROTATION_TOL"]

#: A mesh "already stands on the platform" when its lowest point is within this of y = 0 and the
#: centre of its bounding box within this of the rotation axis (x = z = 0), in mm.
PLACE_TOL_MM = 0.01

#: A mesh whose largest extent lies in this range (mm) is taken to be in millimetres as it is.
MM_RANGE = (10.0, 200.0)

#: Otherwise (units unknown: metres, unit-less models) it is scaled so that its largest extent is
#: this many mm: the size of the default pencil holder, which the virtual rig's cameras frame.
FIT_SIZE_MM = 100.0

#: How far a given ``rotation`` may be from a proper rotation (``|R Rᵀ - I|`` and ``|det R - 1|``).
ROTATION_TOL = 1e-6

#: trimesh's stable poses rest the mesh on the xy plane (z up); this turns z up into our y up.
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

_BUILT_IN = "pencil holder (built-in)"


def _ribbed_radius(phi, radius, n_ribs, rib_depth, rib_width):
    """Outer radius at azimuths ``phi``: ``radius`` plus ``rib_depth`` on ``n_ribs`` ribs."""
    if n_ribs == 0:
        return np.full_like(phi, radius)
    period = 2 * np.pi / n_ribs
    local = np.mod(phi + 0.5 * period, period) - 0.5 * period  # rib centred at phi = k * period
    half = 0.5 * rib_width / radius
    return np.where(np.abs(local) <= half, radius + rib_depth, radius)


def _notched_height(phi, height, n_notches, notch_depth, notch_width, radius):
    if n_notches == 0:
        return np.full_like(phi, height)
    period = 2 * np.pi / n_notches
    local = np.mod(phi - 0.5 * period, period) - 0.5 * period  # notches between ribs
    half = 0.5 * notch_width / radius
    return np.where(np.abs(local) <= half, height - notch_depth, height)


def pencil_holder(*, radius: float = 36.0, height: float = 100.0, wall: float = 3.0,
                  bottom: float = 4.0, n_ribs: int = 8, rib_depth: float = 4.0,
                  rib_width: float = 6.0, n_notches: int = 3, notch_depth: float = 22.0,
                  notch_width: float = 24.0, segments: int = 360):
    """The default test object: an open cylindrical cup with a bottom, ribs and rim notches.

    The outer wall carries ``n_ribs`` vertical ribs (they hide the wall beside them from one
    camera or from the laser), the rim has ``n_notches`` rectangular cut-outs (the laser reaches
    the inside of the far wall through them), and the open top lets both the laser and the
    cameras see parts of the inner wall and of the inner bottom. Watertight and outward-oriented
    by construction (a surface of revolution with an azimuth-dependent profile).

    Parameters
    ----------
    radius : float
        Outer radius of the wall without ribs (mm). Across the ribs the cup is
        ``2 * (radius + rib_depth)`` wide: 80 mm by default.
    height : float
        Height of the rim (mm).
    wall, bottom : float
        Wall and bottom thickness (mm); the inner radius is ``radius - wall``.
    n_ribs, rib_depth, rib_width : int, float, float
        Number of ribs, how far they stand out, their width along the wall (mm).
    n_notches, notch_depth, notch_width : int, float, float
        Cut-outs in the rim, centred between ribs.
    segments : int
        Azimuth samples; the rib and notch flanks span one sample, ``2π r / segments`` wide.

    Returns
    -------
    trimesh.Trimesh
        Vertices (n, 3) float64 in mm, y up, standing on ``y = 0``, centred on the y axis.

    Examples
    --------
    >>> mesh = pencil_holder()
    >>> bool(mesh.is_watertight), round(float(mesh.bounds[1, 1]), 1)
    (True, 100.0)
    """
    import trimesh  # heavy (~0.3 s): only objects need it, not `import hardware`

    if not (0 < wall < radius) or not (0 < bottom < height):
        raise ValueError(f"need 0 < wall < radius and 0 < bottom < height, got wall={wall}, "
                         f"radius={radius}, bottom={bottom}, height={height}")
    if segments < 16:
        raise ValueError(f"segments must be >= 16, got {segments}")
    if n_notches and not 0 < notch_depth < height - bottom:
        raise ValueError(f"notch_depth must be in (0, height - bottom), got {notch_depth}")
    n = int(segments)
    phi = (np.arange(n) + 0.5) * (2 * np.pi / n)
    r_out = _ribbed_radius(phi, radius, n_ribs, rib_depth, rib_width)
    h_rim = _notched_height(phi, height, n_notches, notch_depth, notch_width, radius)
    r_in = np.full(n, radius - wall)
    # Profile rings from the outer bottom edge round to the inner bottom edge. Intermediate rows
    # (about 10 mm apart, scaled to each column's rim height) keep triangles from becoming needles.
    rows = []
    rows.append((r_out, np.zeros(n)))
    n_up = max(int(np.ceil(height / 10.0)), 1)
    for k in range(1, n_up):
        rows.append((r_out, h_rim * k / n_up))
    rows.append((r_out, h_rim))
    rows.append((r_in, h_rim))
    n_down = max(int(np.ceil((height - bottom) / 10.0)), 1)
    for k in range(1, n_down):
        rows.append((r_in, h_rim - (h_rim - bottom) * k / n_down))
    rows.append((r_in, np.full(n, bottom)))
    # Radial rings on the two discs.
    inner_disc = [0.75, 0.5, 0.25]
    for f in inner_disc:
        rows.append((r_in * f, np.full(n, bottom)))
    outer_disc = [0.25, 0.5, 0.75]
    rows = [(r_out * f, np.zeros(n)) for f in outer_disc] + rows
    verts = [np.array([[0.0, 0.0, 0.0]])]
    for r, y in rows:
        verts.append(np.column_stack([r * np.cos(phi), y, r * np.sin(phi)]))
    verts.append(np.array([[0.0, bottom, 0.0]]))
    vertices = np.concatenate(verts)
    n_rows = len(rows)
    ring = lambda j, k: 1 + j * n + (k % n)  # noqa: E731
    faces = []
    k = np.arange(n)
    faces.append(np.column_stack([np.zeros(n, np.int64), ring(0, k + 1), ring(0, k)]))
    for j in range(n_rows - 1):
        a, b = ring(j, k), ring(j, k + 1)
        c, d = ring(j + 1, k), ring(j + 1, k + 1)
        faces.append(np.column_stack([a, b, d]))
        faces.append(np.column_stack([a, d, c]))
    top = len(vertices) - 1
    faces.append(np.column_stack([np.full(n, top), ring(n_rows - 1, k), ring(n_rows - 1, k + 1)]))
    faces = np.concatenate(faces).astype(np.int64)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def sphere(radius: float = 40.0, *, center=(0.0, 45.0, 0.0), subdivisions: int = 5):
    """An icosphere of ``radius`` mm (default 80 mm across) above the platform.

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh  # heavy (~0.3 s): only objects need it, not `import hardware`

    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=float(radius))
    mesh.apply_translation(np.asarray(center, dtype=np.float64))
    return mesh


@dataclass
class Placement:
    """The object to scan, in mm in the turntable frame, and how it got there.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The true surface as scanned: standing on y = 0, centred on the y axis.
    source : str
        What it was made from: ``"pencil holder (built-in)"``, a sample name or a file path.
    scale : float
        Factor applied to the input's coordinates (1.0 when it was used as it is).
    offset : (3,) float64
        Translation applied after scaling (mm).
    rule : str
        Which placement rule was applied, in words.
    rotation : (3, 3) float64
        Rotation applied to the input's coordinates before scaling and translation (the
        identity unless ``place_object(rotation=...)`` gave one): a point ``x`` of the input is
        at ``scale * rotation @ x + offset`` on the platform.
    albedo : (n, 3) float64
        Linear-RGB albedo (0..1) of every vertex of ``mesh``, interpolated over the triangles;
        it moves with the object in every pose.
    coloring : str
        Where the albedo came from, in words.
    """

    mesh: object
    source: str
    scale: float
    offset: np.ndarray
    rule: str
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    albedo: np.ndarray | None = None
    coloring: str = ""

    def __post_init__(self):
        if self.albedo is None:
            self.albedo = procedural_albedo(np.asarray(self.mesh.vertices, dtype=np.float64))
            self.coloring = self.coloring or "procedural bands and checker"

    def albedo_at(self, points) -> np.ndarray:
        """The true albedo at the surface point nearest each of ``points``.

        Parameters
        ----------
        points : (k, 3) array_like of float
            Platform-frame positions (mm), e.g. the vertices of a reconstructed mesh.

        Returns
        -------
        (k, 3) float64
            Linear RGB in 0..1: :attr:`albedo` interpolated barycentrically at the nearest
            point of :attr:`mesh` (found exactly, by :func:`trimesh.proximity.closest_point`).

        Raises
        ------
        ValueError
            ``points`` not (k, 3) finite numbers.
        """
        pts = _query_points(points)
        if len(pts) == 0:
            return np.zeros((0, 3))
        face, bary = nearest_surface(self.mesh, pts)
        corners = self.albedo[np.asarray(self.mesh.faces)[face]]          # (k, 3 corners, 3)
        return np.clip(np.einsum("kc,kcj->kj", bary, corners), 0.0, 1.0)

    @property
    def size(self) -> float:
        """Largest extent of the object's bounding box (mm): the "object size" of the 1 % target."""
        return float(np.max(self.mesh.extents))

    def as_dict(self) -> dict:
        """JSON-ready summary: source, scale, offset, rule, size, bounds, true area and faces."""
        lo, hi = self.mesh.bounds
        return {"source": self.source, "scale": float(self.scale),
                "offset_mm": [float(x) for x in self.offset], "rule": self.rule,
                "rotation": [[float(x) for x in row] for row in np.asarray(self.rotation)],
                "coloring": self.coloring,
                "size_mm": self.size, "bounds_mm": [[float(x) for x in lo], [float(x) for x in hi]],
                "true_area_mm2": float(self.mesh.area), "true_faces": int(len(self.mesh.faces))}


def place_object(mesh=None, *, scale=None, rotation=None) -> Placement:
    """The object to scan, in mm, standing on the platform centre.

    Rules, in this order:

    1. ``mesh=None``: the built-in pencil holder (already in place).
    2. ``scale`` given: coordinates × ``scale``, then rule 4's translation (unless the scaled mesh
       already stands, rule 3).
    3. A mesh that already stands on the platform (lowest point within :data:`PLACE_TOL_MM` of
       y = 0, bounding-box centre within :data:`PLACE_TOL_MM` of the axis) and whose largest
       extent is in :data:`MM_RANGE` is scanned where it is, so outputs compare to it in its own
       frame.
    4. Otherwise it is translated so that its lowest point is at y = 0 and the centre of its
       bounding box on the y axis; and, when its largest extent is outside :data:`MM_RANGE`
       (units unknown: the bundled bunny is in metres, spot and fandisk are unit-less), scaled
       first so that the largest extent is :data:`FIT_SIZE_MM` (the pencil holder's size, which
       the virtual cameras frame). The object is not rotated unless ``rotation`` says so: y is up.

    A ``rotation`` is applied to the input's coordinates (about the input's origin) before these
    rules, so that a resting pose (:func:`rest_poses`) is placed by the same rule as the upright
    object; a rotated mesh is always moved to stand on the platform centre (rule 4), and the unit
    rule judges the extent of the input before the rotation, so that every pose of an object is
    scaled alike.

    Parameters
    ----------
    mesh : None, str, Path or trimesh.Trimesh
        ``None`` (pencil holder), a bundled sample name (``"bunny"``, ``"spot"``, ``"fandisk"``),
        a mesh file trimesh reads (``.obj``, ``.stl``, ``.ply``, ``.off``, ``.glb``), or a mesh
        (not modified).
    scale : float, optional
        Explicit factor (e.g. 1000 for metres); turns off the automatic unit rule.
    rotation : (3, 3) or (4, 4) array_like of float, optional
        A proper rotation (orthonormal, determinant +1, within :data:`ROTATION_TOL`), or a rigid
        4 x 4 transform whose translation is ignored (as :func:`trimesh.poses.compute_stable_poses`
        gives them, once turned to y up; :func:`rest_poses` does that). Recorded in
        ``placement.rotation``.

    Returns
    -------
    Placement
        ``placement.mesh`` is a new trimesh.Trimesh, vertices (n, 3) float64 in mm, faces (m, 3)
        int64 in the input's order (the file is never modified).

    Raises
    ------
    FileNotFoundError
        A path that does not exist (and is not a sample name).
    ValueError
        ``scale`` not positive, a file that cannot be read or holds no triangles, non-finite
        coordinates, a mesh of zero size, a ``rotation`` that is not a proper rotation.

    Examples
    --------
    >>> placed = place_object("bunny")                      # doctest: +SKIP
    >>> round(placed.size, 6), float(placed.mesh.bounds[0, 1])
    (100.0, 0.0)
    """
    import trimesh  # heavy (~0.3 s): only objects need it, not `import hardware`

    if scale is not None:
        scale = _positive_float("scale", scale)
    rot = _checked_rotation(rotation)
    if mesh is None:
        if scale is None and rot is None:
            return Placement(pencil_holder(), _BUILT_IN, 1.0, np.zeros(3),
                             "built-in object, already standing on the platform")
    tm, source = _load_input(mesh)
    albedo, coloring = mesh_albedo(tm)
    v = np.asarray(tm.vertices, dtype=np.float64)
    faces = np.asarray(tm.faces, dtype=np.int64)
    if not np.isfinite(v).all():
        raise ValueError("mesh has non-finite vertex coordinates")
    extent = float(np.max(v.max(0) - v.min(0)))   # of the input as it is: the same in every pose
    if not extent > 0:
        raise ValueError("mesh has zero size")
    turned = ""
    if rot is not None:
        v = v @ rot.T
        turned = "rotated as given; "
    rot = np.eye(3) if rot is None else rot
    if scale is None:
        if not turned and _stands(v) and MM_RANGE[0] <= extent <= MM_RANGE[1]:
            return Placement(trimesh.Trimesh(v.copy(), faces, process=False), source, 1.0,
                             np.zeros(3), f"already stands on the platform (within "
                                          f"{PLACE_TOL_MM} mm) and is {extent:.4g} mm: scanned where it is",
                             rot, albedo, coloring)
        if MM_RANGE[0] <= extent <= MM_RANGE[1]:
            factor, why = 1.0, f"taken as mm ({extent:.4g} mm)"
        else:
            factor = FIT_SIZE_MM / extent
            why = (f"largest extent {extent:.4g} is outside {MM_RANGE[0]:g}..{MM_RANGE[1]:g} mm: "
                   f"scaled by {factor:.6g} to {FIT_SIZE_MM:g} mm")
    else:
        factor, why = scale, f"scaled by {scale:g} (given)"
    v = v * factor
    if not turned and _stands(v):
        return Placement(trimesh.Trimesh(v, faces, process=False), source, factor, np.zeros(3),
                         why + "; already stands on the platform: not moved", rot, albedo, coloring)
    lo, hi = v.min(0), v.max(0)
    offset = -np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    return Placement(trimesh.Trimesh(v + offset, faces, process=False), source, factor, offset,
                     turned + why + "; moved to stand on the platform centre (min y = 0, bbox "
                     "centre on the axis)", rot, albedo, coloring)


def _checked_rotation(rotation):
    """``rotation`` as a (3, 3) float64 proper rotation, or None; raises ValueError otherwise."""
    if rotation is None:
        return None
    try:
        r = np.array(rotation, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"rotation must be a (3, 3) rotation or a (4, 4) rigid transform of "
                         f"numbers, got {type(rotation).__name__}") from None
    if r.shape == (4, 4):
        if not (np.isfinite(r).all() and np.allclose(r[3], [0.0, 0.0, 0.0, 1.0], atol=ROTATION_TOL)):
            raise ValueError(f"rotation (4, 4) must be a rigid transform with last row 0 0 0 1, "
                             f"got last row {r[3].tolist()}")
        r = r[:3, :3].copy()
    if r.shape != (3, 3):
        raise ValueError(f"rotation must be (3, 3) or (4, 4), got shape {r.shape}")
    if not np.isfinite(r).all():
        raise ValueError("rotation holds non-finite numbers")
    ortho = float(np.max(np.abs(r @ r.T - np.eye(3))))
    det = float(np.linalg.det(r))
    if ortho > ROTATION_TOL or abs(det - 1.0) > ROTATION_TOL:
        raise ValueError(f"rotation must be a proper rotation (orthonormal, determinant +1, within "
                         f"{ROTATION_TOL:g}); got |R R^T - I| = {ortho:.3g}, det = {det:.6g}")
    return r


def rest_poses(mesh=None, n: int = 4) -> list:
    """The ``n`` most probable resting poses of a mesh on a flat platform, as y-up rotations.

    Computed by :func:`trimesh.poses.compute_stable_poses` on the input as it is (before
    placement; the poses of a shape do not depend on its scale or position), turned from
    trimesh's z up to the platform's y up. Give one to :func:`place_object` as ``rotation``.

    Parameters
    ----------
    mesh : None, str, Path or trimesh.Trimesh
        As :func:`place_object` takes it (None is the pencil holder).
    n : int
        How many poses at most (>= 1); fewer when the shape has fewer.

    Returns
    -------
    list of (3, 3) float64
        Proper rotations, the most probable pose first. The first of the pencil holder stands it
        on its bottom (upright, up to a spin about the vertical).

    Raises
    ------
    ValueError, TypeError, FileNotFoundError
        As :func:`place_object` for ``mesh``; ``n`` not an integer >= 1.
    """
    from trimesh.poses import compute_stable_poses   # heavy, and it needs networkx

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    tm, _ = _load_input(mesh)
    if not np.isfinite(np.asarray(tm.vertices, dtype=np.float64)).all():
        raise ValueError("mesh has non-finite vertex coordinates")
    transforms, _probabilities = compute_stable_poses(tm)   # sorted, most probable first
    out = []
    for t in transforms[: int(n)]:
        r = _Z_UP_TO_Y_UP @ np.asarray(t, dtype=np.float64)[:3, :3]
        u, _, vt = np.linalg.svd(r)             # re-orthonormalise the float noise away
        out.append(u @ vt)
    return out


#: The two ends of the procedural colour bands (linear RGB): a terracotta and a teal.
_BAND_ENDS = (np.array([0.55, 0.16, 0.06]), np.array([0.06, 0.30, 0.38]))


def procedural_albedo(vertices) -> np.ndarray:
    """The default colouring of an object without colour of its own, per vertex.

    Three smooth colour bands along the object's height (its own y, so the colour moves with
    the object into any pose), between a terracotta and a teal, times a soft checker of eight
    columns around the y axis by four rows up it (shade factor 0.45..1). The pattern is
    scale-free: it depends on the position relative to the bounding box only.

    Parameters
    ----------
    vertices : (n, 3) array_like of float

    Returns
    -------
    (n, 3) float64
        Linear RGB albedo in [0.027, 0.55].
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0 or not np.isfinite(v).all():
        raise ValueError(f"vertices must be (n >= 1, 3) finite numbers, got shape {v.shape}")
    lo, hi = v.min(0), v.max(0)
    extent = max(float(np.max(hi - lo)), 1e-300)
    p = (v - (lo + hi) / 2) / extent
    t = (v[:, 1] - lo[1]) / max(float(hi[1] - lo[1]), 1e-300)      # 0..1 up the object
    band = 0.5 + 0.5 * np.cos(2 * np.pi * 1.5 * t)                   # 3 half-periods
    phi = np.arctan2(p[:, 2], p[:, 0])
    checker = 0.5 + 0.5 * np.tanh(2.0 * np.sin(4 * phi) * np.sin(2 * np.pi * 2 * t))
    a, b = _BAND_ENDS
    base = band[:, None] * a + (1.0 - band[:, None]) * b
    return base * (0.45 + 0.55 * checker)[:, None]


def mesh_albedo(tm):
    """(albedo (n, 3) float64 linear RGB, where it came from) of a trimesh as read.

    The mesh's vertex colours; else its texture image sampled at the vertices' UVs (an image of
    16 pixels or fewer is trimesh's placeholder for a material without one, and does not count);
    else :func:`procedural_albedo`.
    """
    visual = getattr(tm, "visual", None)
    kind = getattr(visual, "kind", None)
    rgb, coloring = None, ""
    try:
        if kind == "vertex":
            rgb, coloring = np.asarray(visual.vertex_colors)[:, :3], "the mesh's vertex colours"
        elif kind == "texture" and _real_image(getattr(getattr(visual, "material", None), "image", None)):
            rgb = np.asarray(visual.to_color().vertex_colors)[:, :3]
            coloring = "the mesh's texture, sampled at its vertices"
    except (AttributeError, ValueError, IndexError, TypeError):   # a broken texture: no colour
        rgb = None
    if rgb is not None and rgb.shape == (len(tm.vertices), 3):
        return srgb_to_linear(rgb.astype(np.uint8)), coloring
    return procedural_albedo(tm.vertices), "procedural bands and checker"


def _real_image(image) -> bool:
    """A texture image, not the tiny placeholder trimesh makes for a material without one."""
    size = getattr(image, "size", None)
    return image is not None and size is not None and int(np.prod(size)) > 16


def _query_points(points) -> np.ndarray:
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("points must be (k, 3) numbers") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (k, 3), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("points must be finite")
    return pts


def nearest_surface(mesh, points):
    """(face (k,) int64, barycentric (k, 3) float64) of the point of ``mesh`` nearest each point."""
    import trimesh  # heavy (~0.3 s): only objects need it, not `import hardware`

    closest, _, face = trimesh.proximity.closest_point(mesh, points)
    face = np.asarray(face, dtype=np.int64)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)[face]]
    bary = trimesh.triangles.points_to_barycentric(tri, closest)
    bary = np.clip(np.nan_to_num(bary, nan=1.0 / 3.0), 0.0, 1.0)
    return face, bary / bary.sum(axis=1, keepdims=True)


def _load_input(mesh):
    """(trimesh.Trimesh as read, source in words) of what :func:`place_object` takes."""
    import trimesh  # heavy (~0.3 s): only objects need it, not `import hardware`

    if mesh is None:
        return pencil_holder(), _BUILT_IN
    if isinstance(mesh, trimesh.Trimesh):
        if len(mesh.faces) == 0:
            raise ValueError("mesh holds no triangles")
        return mesh, "trimesh.Trimesh"
    if isinstance(mesh, (str, Path)):
        path = Path(mesh)
        if not path.exists() and str(mesh) in MESHES:
            path, source = mesh_path(str(mesh)), f"{mesh} (bundled sample)"
        else:
            source = str(path)
        return _read_mesh(path), source
    raise ValueError(f"mesh must be None, a path, a sample name or a trimesh.Trimesh, "
                     f"got {type(mesh).__name__}")


def _stands(v: np.ndarray) -> bool:
    lo, hi = v.min(0), v.max(0)
    return bool(abs(lo[1]) <= PLACE_TOL_MM and abs((lo[0] + hi[0]) / 2) <= PLACE_TOL_MM
                and abs((lo[2] + hi[2]) / 2) <= PLACE_TOL_MM)


def _positive_float(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return v


def _read_mesh(path: Path):
    """The triangles of a mesh file as they are (not placed, not scaled); errors name the file."""
    import trimesh  # heavy (~0.3 s): only objects need it, not `import hardware`

    if not path.exists():
        raise FileNotFoundError(f"mesh file {str(path)!r} does not exist")
    if path.is_dir():
        raise ValueError(f"mesh {str(path)!r} is a directory, not a mesh file")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for a corrupt file
        raise ValueError(f"mesh {str(path)!r} cannot be read: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"mesh {str(path)!r} holds no triangles")
    if not np.isfinite(np.asarray(mesh.vertices, dtype=np.float64)).all():
        raise ValueError(f"mesh {str(path)!r} has non-finite vertex coordinates")
    return mesh
