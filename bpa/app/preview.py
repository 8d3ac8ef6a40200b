"""Shaded PNG previews of triangle meshes: a small Numba z-buffer rasteriser.

The picture a person looks at before reading numbers: the mesh seen from the front and a little
above (y up, as on the turntable), smooth Lambert shading from a key light and a fill light, a
soft background, and the *back* side of the surface (seen through holes, e.g. where no camera
saw the object) drawn in a different colour so that holes are obvious rather than hidden.
Rendered at ``supersample`` × the size and averaged down, so edges are anti-aliased.

Used by ``bpa demo`` and ``bpa experiment``; nothing below the front door imports it. Only
NumPy, Numba and Pillow.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from bpa.app._config import NUMBA_OPTS
from bpa.colour import linear_to_srgb, srgb_to_linear
from bpa.io import check_output_path

__all__ = ["render", "save_preview", "tile"]

#: Surface colours (linear 0..1 RGB): the outside (normal side) and the back side.
FRONT_COLOUR = (0.78, 0.80, 0.86)
BACK_COLOUR = (0.85, 0.45, 0.30)
#: The back side of a mesh drawn with its vertex colours: magenta, which the orange of an
#: uncoloured back side would not be against the browns and oranges of real objects.
COLOURED_BACK_COLOUR = (0.75, 0.10, 0.75)

#: Vertex colours are drawn brightened by one gain, so that a scan taken under dim light is
#: seen: the gain takes the :data:`DISPLAY_QUANTILE` quantile of the shown vertices' brightest
#: linear channel to :data:`DISPLAY_LEVEL` (never darkens, at most :data:`MAX_DISPLAY_GAIN`).
#: Only the picture: the mesh and its files keep the colours as recorded.
DISPLAY_LEVEL = 0.8
DISPLAY_QUANTILE = 0.95
MAX_DISPLAY_GAIN = 64.0


@njit(**NUMBA_OPTS)
def _raster(sx, sy, sz, corner, back, faces, width, height, zbuf, ibuf, bbuf):
    """Fill the z-buffer: per pixel the nearest face's values ``corner`` (m, 3, k) interpolated
    from its three corners into ``ibuf`` (height, width, k) (smaller z = nearer)."""
    channels = corner.shape[2]
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, y0, z0 = sx[a], sy[a], sz[a]
        x1, y1, z1 = sx[b], sy[b], sz[b]
        x2, y2, z2 = sx[c], sy[c], sz[c]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area == 0.0 or not np.isfinite(area):
            continue
        xmin = max(int(np.floor(min(x0, min(x1, x2)))), 0)
        xmax = min(int(np.ceil(max(x0, max(x1, x2)))), width - 1)
        ymin = max(int(np.floor(min(y0, min(y1, y2)))), 0)
        ymax = min(int(np.ceil(max(y0, max(y1, y2)))), height - 1)
        inv = 1.0 / area
        is_back = back[f]
        for py in range(ymin, ymax + 1):
            cy = py + 0.5
            for px in range(xmin, xmax + 1):
                cx = px + 0.5
                w0 = ((x1 - cx) * (y2 - cy) - (x2 - cx) * (y1 - cy)) * inv
                w1 = ((x2 - cx) * (y0 - cy) - (x0 - cx) * (y2 - cy)) * inv
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = w0 * z0 + w1 * z1 + w2 * z2
                if z < zbuf[py, px]:
                    zbuf[py, px] = z
                    for k in range(channels):
                        ibuf[py, px, k] = w0 * corner[f, 0, k] + w1 * corner[f, 1, k] + w2 * corner[f, 2, k]
                    bbuf[py, px] = is_back


def _rotation(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """World → camera rotation: camera on a sphere round the object, y up, looking at it."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    # Direction from the object toward the camera.
    back = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    right = np.cross([0.0, 1.0, 0.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return np.stack([right, up, back])  # rows: camera x (right), y (up), z (toward the viewer)


def render(vertices, faces, *, normals=None, width: int = 800, height: int = 600,
           azimuth: float = 30.0, elevation: float = 25.0, supersample: int = 2,
           background=((0.97, 0.97, 0.99), (0.80, 0.83, 0.88)), bounds=None,
           colors=None, color_valid=None) -> np.ndarray:
    """Render a triangle mesh to an RGB image.

    Orthographic view from ``azimuth`` degrees about the y axis (0 = from +z) and ``elevation``
    degrees above the xz plane, framing the mesh's bounding box (or ``bounds``) with a margin.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
        Counter-clockwise seen from the outside (the normal side); m may be 0 (background only).
    normals : (n, 3) array_like of float, optional
        Vertex normals for smooth shading. Default: area-weighted face normals per vertex.
    width, height : int
        Output size in pixels, 16..4096.
    azimuth, elevation : float
        View direction in degrees.
    supersample : int
        Render at this multiple of the size and average down (anti-aliasing), 1..4.
    background : pair of RGB triples in 0..1
        Top and bottom colours of the vertical background gradient.
    bounds : (2, 3) array_like of float, optional
        Box to frame instead of the mesh's own (so that several meshes share one framing).
    colors : (n, 3) uint8 or (n, 3) float in [0, 1], optional
        sRGB vertex colours (8-bit, or 8-bit divided by 255 as :attr:`bpa.Mesh.colors` holds
        them). The outside of the surface is then shaded with them, interpolated across each
        face in linear light, brightened by one gain when they are dark (see
        :data:`DISPLAY_LEVEL`).
    color_valid : (n,) bool, optional
        False for vertices without a colour: they are drawn in the uncoloured grey-blue.
        Default: every colour is valid.

    Returns
    -------
    (height, width, 3) uint8
        sRGB image. The outside of the surface is grey-blue, its back side (seen through holes)
        orange; with ``colors`` the outside has its vertex colours and the back side is magenta.

    Raises
    ------
    ValueError
        Bad shapes, face indices out of range, non-finite vertices, sizes out of range,
        colours out of range or of the wrong shape.
    TypeError
        ``colors`` not of a real dtype, ``color_valid`` not bool.

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box()
    >>> render(box.vertices, box.faces, width=64, height=48).shape
    (48, 64, 3)
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.size == 0:
        f = np.zeros((0, 3), np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be an (m, 3) integer array, got shape {f.shape}, dtype {f.dtype}")
    f = f.astype(np.int64)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces index vertices 0..{len(v) - 1}, got indices {f.min()}..{f.max()}")
    for name, val in (("width", width), ("height", height)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or not 16 <= val <= 4096:
            raise ValueError(f"{name} must be an integer in 16..4096, got {val!r}")
    if isinstance(supersample, bool) or not isinstance(supersample, (int, np.integer)) \
            or not 1 <= supersample <= 4:
        raise ValueError(f"supersample must be an integer in 1..4, got {supersample!r}")
    used = np.unique(f) if len(f) else np.zeros(0, np.int64)
    albedo = _linear_vertex_colours(colors, color_valid, len(v), used)
    if len(used) and not np.isfinite(v[used]).all():
        raise ValueError("vertices used by faces must be finite")
    W, H = int(width) * supersample, int(height) * supersample
    top, bottom = (np.asarray(c, np.float64) for c in background)
    grad = np.linspace(0.0, 1.0, H)[:, None, None]
    image = np.broadcast_to(top * (1 - grad) + bottom * grad, (H, W, 3)).copy()
    if len(f) == 0:
        return linear_to_srgb(_downsample(image, supersample), dtype=np.uint8)

    R = _rotation(azimuth, elevation)
    if bounds is None:
        lo, hi = v[used].min(axis=0), v[used].max(axis=0)
    else:
        lo, hi = np.asarray(bounds, np.float64)
    centre = (lo + hi) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    cc = (corners - centre) @ R.T
    half_w = max(np.abs(cc[:, 0]).max(), 1e-12)
    half_h = max(np.abs(cc[:, 1]).max(), 1e-12)
    scale = 0.9 * min(W / (2 * half_w), H / (2 * half_h))
    p = (v - centre) @ R.T
    sx = np.ascontiguousarray(W / 2 + p[:, 0] * scale)
    sy = np.ascontiguousarray(H / 2 - p[:, 1] * scale)
    sz = np.ascontiguousarray(-p[:, 2])  # smaller = nearer the viewer

    shade, back = _shading(v, f, normals, R)
    zbuf = np.full((H, W), np.inf)
    bbuf = np.zeros((H, W), np.bool_)
    if albedo is None:
        corner = shade[:, :, None]
    else:   # the shade, then the vertex's linear colour, at each face corner
        corner = np.concatenate([shade[:, :, None], albedo[f]], axis=2)
    ibuf = np.zeros((H, W, corner.shape[2]))
    _raster(sx, sy, sz, np.ascontiguousarray(corner), np.ascontiguousarray(back), np.ascontiguousarray(f),
            W, H, zbuf, ibuf, bbuf)
    hit = np.isfinite(zbuf)
    front = np.asarray(FRONT_COLOUR) if albedo is None else ibuf[..., 1:]
    back_colour = BACK_COLOUR if albedo is None else COLOURED_BACK_COLOUR
    colour = np.where(bbuf[..., None], np.asarray(back_colour), front)
    shaded = np.clip(colour * ibuf[..., :1], 0.0, 1.0)
    # Soft contact shadow of the silhouette, offset down-right, under the object.
    shadow = _box_blur(hit.astype(np.float64), max(2, W // 160))
    shift = max(1, W // 200)
    shadow = np.roll(np.roll(shadow, shift, axis=0), shift, axis=1)
    image *= (1.0 - 0.25 * shadow)[..., None]
    image[hit] = shaded[hit]
    return linear_to_srgb(_downsample(image, supersample), dtype=np.uint8)


def _linear_vertex_colours(colors, color_valid, n: int, used):
    """(n, 3) float64 linear RGB of checked sRGB vertex colours, brightened by one display gain
    (:data:`DISPLAY_LEVEL`), :data:`FRONT_COLOUR` where a vertex has none; None without colours."""
    if colors is None:
        if color_valid is not None:
            raise ValueError("color_valid given without colors")
        return None
    c = np.asarray(colors)
    if c.dtype.kind not in "iuf":
        raise TypeError(f"colors must hold real numbers, got dtype {c.dtype}")
    if c.shape != (n, 3):
        raise ValueError(f"colors must have shape ({n}, 3) (one per vertex), got {c.shape}")
    if c.dtype.kind in "iu":
        if c.size and (c.min() < 0 or c.max() > 255):
            raise ValueError("integer colors must lie in 0..255")
        srgb = c.astype(np.float64) / 255.0
    else:
        srgb = c.astype(np.float64)
        if not (np.isfinite(srgb).all() and (srgb >= 0).all() and (srgb <= 1).all()):
            raise ValueError("float colors must lie in [0, 1] (sRGB, 8-bit values / 255)")
    valid = np.ones(n, bool)
    if color_valid is not None:
        valid = np.asarray(color_valid)
        if valid.dtype != np.bool_ or valid.shape != (n,):
            raise TypeError(f"color_valid must be ({n},) bool, got {valid.dtype} {valid.shape}")
    linear = srgb_to_linear(srgb)
    shown = used[valid[used]]
    if len(shown):
        level = np.quantile(linear[shown].max(axis=1), DISPLAY_QUANTILE)
        linear = linear * min(max(DISPLAY_LEVEL / max(level, 1e-12), 1.0), MAX_DISPLAY_GAIN)
    return np.where(valid[:, None], linear, np.asarray(FRONT_COLOUR))


def _shading(v, f, normals, R):
    """Per face-corner Lambert + Blinn shade (m, 3) float64 of the side the viewer sees, and
    (m,) bool: the face is turned away (its back side is seen)."""
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if normals is None:
        vn = np.zeros_like(v)
        for k in range(3):
            np.add.at(vn, f[:, k], fn)
    else:
        vn = np.asarray(normals, dtype=np.float64)
        if vn.shape != v.shape:
            raise ValueError(f"normals must have the shape of vertices {v.shape}, got {vn.shape}")
    vn = vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    n_cam = vn @ R.T  # camera-frame normals; +z toward the viewer
    back = (fn @ R.T)[:, 2] < 0  # face turned away from the viewer: we see its back side
    # Two lights in camera space (key upper left, fill lower right) and ambient.
    key = np.array([-0.45, 0.6, 0.66]); key /= np.linalg.norm(key)
    fill = np.array([0.6, -0.2, 0.77]); fill /= np.linalg.norm(fill)
    sign = np.where(back, -1.0, 1.0)[:, None]  # shade the side we see
    nf = n_cam[f] * sign[:, :, None]
    lam = 0.18 + 0.72 * np.clip(nf @ key, 0, None) + 0.25 * np.clip(nf @ fill, 0, None)
    # a little specular on the key light (Blinn), for shape
    half = key + np.array([0.0, 0.0, 1.0]); half /= np.linalg.norm(half)
    lam += 0.18 * np.clip(nf @ half, 0, None) ** 24
    shade = np.ascontiguousarray(lam, dtype=np.float64)
    return shade, back


def _box_blur(a: np.ndarray, r: int) -> np.ndarray:
    for axis in (0, 1):
        c = np.cumsum(np.pad(a, [(r + 1, r) if ax == axis else (0, 0) for ax in (0, 1)], mode="edge"),
                      axis=axis)
        hi = np.take(c, np.arange(2 * r + 1, c.shape[axis]), axis=axis)
        lo = np.take(c, np.arange(0, c.shape[axis] - 2 * r - 1), axis=axis)
        a = (hi - lo) / (2 * r + 1)
    return a


def _downsample(image: np.ndarray, k: int) -> np.ndarray:
    if k == 1:
        return image
    H, W, _ = image.shape
    return image.reshape(H // k, k, W // k, k, 3).mean(axis=(1, 3))


def _label(image: np.ndarray, lines, *, size: int = 14) -> np.ndarray:
    """Write text lines at the top left of an image (Pillow's default font)."""
    from PIL import Image, ImageDraw, ImageFont  # Pillow loads only when text is drawn

    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    y = 4
    for line in lines:
        draw.text((6, y), line, fill=(30, 30, 40), font=font)
        y += size + 3
    return np.asarray(im)


def save_preview(mesh, path, *, title=None, views=None, force: bool = False, **options) -> Path:
    """Render ``mesh`` (a :class:`bpa.Mesh` or a trimesh) and write a PNG.

    Parameters
    ----------
    mesh : bpa.Mesh or trimesh.Trimesh
    path : str or Path
        A ``.png`` file; an existing one is refused unless ``force``.
    title : str or sequence of str, optional
        Caption lines drawn at the top left.
    views : sequence of (azimuth, elevation), optional
        Several views side by side, each ``width`` × ``height`` (default: one view, from
        ``options``' azimuth and elevation).
    force : bool
    **options
        Passed to :func:`render` (``width``, ``height``, ``azimuth``, ``elevation``,
        ``color_valid`` ...). ``colors`` defaults to the mesh's vertex colours
        (:attr:`bpa.Mesh.colors`, or a trimesh's vertex colours); ``colors=None`` draws the
        mesh uncoloured.

    Returns
    -------
    Path
    """
    from PIL import Image  # Pillow loads only when a PNG is written

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"preview path {str(path)!r} must end in .png")
    check_output_path(path, force)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    normals = getattr(mesh, "normals", None) if hasattr(mesh, "stats") else None
    if "colors" not in options:
        options["colors"] = _mesh_colours(mesh)
    if views:
        if len(f) and "bounds" not in options:
            used = np.unique(f)
            options["bounds"] = np.stack([v[used].min(0), v[used].max(0)])
        opts = {k: val for k, val in options.items() if k not in ("azimuth", "elevation")}
        image = np.concatenate([render(v, f, normals=normals, azimuth=az, elevation=el, **opts)
                                for az, el in views], axis=1)
    else:
        image = render(v, f, normals=normals, **options)
    if title:
        image = _label(image, [title] if isinstance(title, str) else list(title))
    Image.fromarray(image).save(path, optimize=True)
    return path


def _mesh_colours(mesh):
    """The vertex colours a mesh carries: :attr:`bpa.Mesh.colors` ((n, 3) float in [0, 1]), a
    trimesh's per-vertex colours ((n, 3) uint8, alpha dropped), or None."""
    if hasattr(mesh, "stats"):
        return getattr(mesh, "colors", None)
    visual = getattr(mesh, "visual", None)
    if getattr(visual, "kind", None) == "vertex":
        return np.asarray(visual.vertex_colors)[:, :3]
    return None


def tile(images, columns: int, *, captions=None, row_labels=None, pad: int = 4,
         label_width: int = 0, caption_size: int = 13) -> np.ndarray:
    """Tile equally sized RGB images into a grid, with a caption on each and labels per row.

    Parameters
    ----------
    images : sequence of (h, w, 3) uint8
    columns : int
    captions : sequence of str, optional
        One per image, drawn at its top left.
    row_labels : sequence of str, optional
        Drawn in a strip ``label_width`` pixels wide left of each row.

    Returns
    -------
    (H, W, 3) uint8
    """
    if not images:
        raise ValueError("images must not be empty")
    h, w, _ = images[0].shape
    if any(im.shape != images[0].shape for im in images):
        raise ValueError("all images must have the same shape")
    if columns < 1:
        raise ValueError(f"columns must be >= 1, got {columns}")
    rows = -(-len(images) // columns)
    H = rows * h + (rows + 1) * pad
    W = label_width + columns * w + (columns + 1) * pad
    grid = np.full((H, W, 3), 255, np.uint8)
    for i, im in enumerate(images):
        if captions is not None:
            im = _label(im, [captions[i]], size=caption_size)
        r, c = divmod(i, columns)
        y, x = pad + r * (h + pad), label_width + pad + c * (w + pad)
        grid[y:y + h, x:x + w] = im
    if row_labels and label_width:
        from PIL import Image, ImageDraw, ImageFont  # Pillow loads only when text is drawn

        pil = Image.fromarray(grid)
        draw = ImageDraw.Draw(pil)
        try:
            font = ImageFont.load_default(size=caption_size + 1)
        except TypeError:  # Pillow < 10.1
            font = ImageFont.load_default()
        for r, text in enumerate(row_labels):
            y = pad + r * (h + pad) + h // 2 - 20
            for k, line in enumerate(str(text).split("\n")):
                draw.text((6, y + k * (caption_size + 4)), line, fill=(20, 20, 30), font=font)
        grid = np.asarray(pil)
    return grid
