"""Objects for the virtual rig: the paper's test object (a pencil holder), a sphere, mesh files.

All objects are in millimetres in the object frame of the turntable: standing on the platform
(``y = 0``), centred on the rotation axis (the y axis).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["pencil_holder", "sphere", "load_object"]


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
    import trimesh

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
    import trimesh

    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=float(radius))
    mesh.apply_translation(np.asarray(center, dtype=np.float64))
    return mesh


def load_object(path, *, scale: float = 1.0, place: bool = True):
    """Read a mesh file for the virtual rig.

    Parameters
    ----------
    path : str or Path
        Any mesh format trimesh reads (``.obj``, ``.stl``, ``.ply``, ``.off``, ``.glb``).
    scale : float
        Factor applied to the vertices (e.g. 1000 for a mesh in metres).
    place : bool
        Stand the mesh on the platform: translate it so that its lowest point is at ``y = 0``
        and the centre of its bounding box lies on the rotation axis.

    Returns
    -------
    trimesh.Trimesh
        A new mesh (the file is never modified).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValueError
        The file cannot be read as a mesh, or holds no triangles.
    """
    import trimesh

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"mesh file {str(path)!r} does not exist")
    if path.is_dir():
        raise ValueError(f"mesh {str(path)!r} is a directory, not a mesh file")
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for a corrupt file
        raise ValueError(f"mesh {str(path)!r} cannot be read: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"mesh {str(path)!r} holds no triangles")
    vertices = np.asarray(mesh.vertices, dtype=np.float64) * float(scale)
    if not np.isfinite(vertices).all():
        raise ValueError(f"mesh {str(path)!r} has non-finite vertex coordinates")
    if place:
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        vertices = vertices - np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    return trimesh.Trimesh(vertices, np.asarray(mesh.faces, dtype=np.int64), process=False)
