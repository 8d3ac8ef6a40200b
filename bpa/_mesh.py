"""Result types of :func:`bpa.reconstruct`."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bpa import _kernels as K
from bpa.audit import boundary_edges
from bpa.io import write_mesh


def counter_fields(counters) -> dict:
    """The :class:`ReconstructionStats` fields read off the kernels' counters.

    Parameters
    ----------
    counters : (NCOUNTERS,) int64
        Summed over every front, slab, tile and seam of a run (see :mod:`bpa._kernels`).

    Returns
    -------
    dict
        ``seeds``, ``pivots``, ``seed_candidates``, ``reactivated`` and ``rejections``, as
        Python ints.
    """
    c = counters
    return dict(seeds=int(c[K.C_SEEDS]), pivots=int(c[K.C_PIVOTS]),
                seed_candidates=int(c[K.C_SEED_TRIED]), reactivated=int(c[K.C_REACTIVATED]),
                rejections={"no_hit": int(c[K.C_NO_HIT]), "normal": int(c[K.C_NORMAL]),
                            "interior_vertex": int(c[K.C_INTERIOR]),
                            "non_manifold": int(c[K.C_NONMANIFOLD]),
                            "degenerate": int(c[K.C_DEGENERATE])})


@dataclass
class ReconstructionStats:
    """What the reconstruction did, so that holes and empty results are explainable.

    Attributes
    ----------
    radii : tuple of float
        Ball radii used, in the order of the passes.
    radius_rule : str
        How the radii were chosen (given by the caller, or ``c·d`` with the values).
    seeds : int
        Seed triangles found.
    pivots : int
        Successful pivots (faces added by pivoting).
    seed_candidates : int
        Points tried as seeds.
    reactivated : int
        Boundary edges re-opened by a larger radius.
    boundary_edge_count : int
        Directed edges used by exactly one face at the end (whose reverse is no edge): the
        boundary of the mesh, each edge counted once.
    rejections : dict of str -> int
        Failed pivots by reason: ``no_hit`` (the ball found no point, or only came back to the
        edge's opposite vertex), ``normal`` (the landed triangle disagrees with a vertex normal),
        ``interior_vertex`` (the landed point is already surrounded by faces),
        ``non_manifold`` (a directed edge of the new face exists already) and ``degenerate``.
    normals_estimated : bool
        True when normals were estimated from the points (PCA, oriented by MST or viewpoints).
    timings : dict of str -> float
        Seconds per phase (``validate``, ``duplicates``, ``normals``, ``spacing``,
        ``local_origin``, ``grid``, ``pivot_and_seed``, ``seams``, ``later_radii`` or the
        ``sweep_*`` phases, ``finish``; the distributed path has ``cluster``, ``ship``,
        ``sample``, ``tiles_and_seams``); the phases sum to ``total``.
    reason : str
        Why the mesh is empty or small, when it is; "" otherwise.
    faces_per_radius : tuple of int
        Faces added by each radius pass.
    workers : int
        Threads that ran the first pass side by side.
    seam_pivots : int
        Pivots that crossed from one thread's slab into another's and were finished by the
        serial stitch (or, in the sweep, by a seam's stitch).
    slabs : int
        Slabs of the out-of-core sweep (``bpa.reconstruct(max_memory=...)``); 0 when the whole
        cloud was reconstructed at once.
    duplicates : int
        Input points that repeat an earlier point exactly and were merged into it (left
        unused by the faces).
    low_confidence : int
        Input points left out because their sigma exceeded ``max_sigma``
        (``bpa.reconstruct(sigma=..., max_sigma=...)``); they belong to no face. 0 when unused.
    """

    radii: tuple = ()
    radius_rule: str = ""
    seeds: int = 0
    pivots: int = 0
    seed_candidates: int = 0
    reactivated: int = 0
    boundary_edge_count: int = 0
    rejections: dict = field(default_factory=dict)
    normals_estimated: bool = False
    timings: dict = field(default_factory=dict)
    reason: str = ""
    faces_per_radius: tuple = ()
    workers: int = 1
    seam_pivots: int = 0
    slabs: int = 0
    duplicates: int = 0
    low_confidence: int = 0

    def as_dict(self) -> dict:
        return {
            "radii": [float(r) for r in self.radii], "radius_rule": self.radius_rule,
            "seeds": self.seeds, "pivots": self.pivots, "seed_candidates": self.seed_candidates,
            "reactivated": self.reactivated, "boundary_edge_count": self.boundary_edge_count,
            "rejections": dict(self.rejections), "normals_estimated": self.normals_estimated,
            "timings": {k: float(v) for k, v in self.timings.items()}, "reason": self.reason,
            "faces_per_radius": list(self.faces_per_radius), "workers": self.workers,
            "seam_pivots": self.seam_pivots, "slabs": self.slabs, "duplicates": self.duplicates,
            "low_confidence": self.low_confidence,
        }


@dataclass
class Mesh:
    """A triangle mesh over the caller's points.

    Attributes
    ----------
    vertices : (n, 3) ndarray
        The caller's points, unchanged and in the caller's order (unused points included).
    faces : (m, 3) int64
        Indices into ``vertices``, counter-clockwise seen from the normal side.
    normals : (n, 3) float64
        The unit vertex normals used (given by the caller or estimated).
    stats : ReconstructionStats
    face_radius : (m,) float64
        The ball radius of the pass that made each face: its empty ball has that radius.
    colors : (n, 3) float64 or None
        RGB in [0, 1] per vertex, when the input cloud carried colours (see
        :func:`bpa.as_cloud`); None otherwise.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    stats: ReconstructionStats
    face_radius: np.ndarray
    colors: np.ndarray | None = None

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def boundary_edges(self) -> np.ndarray:
        """(b, 2) int64 undirected edges used by exactly one face, as (low, high) vertex
        indices in lexicographic order (:func:`bpa.audit.boundary_edges`)."""
        return boundary_edges(self.faces)

    def _exported(self, drop_unused: bool):
        """(vertices, faces, normals, colours or None) as float64/int64, unused points dropped
        (and the faces remapped) when asked."""
        vertices = np.asarray(self.vertices, dtype=np.float64)
        faces = np.asarray(self.faces, dtype=np.int64)
        normals = np.asarray(self.normals, dtype=np.float64)
        colors = None if self.colors is None else np.asarray(self.colors, dtype=np.float64)
        if drop_unused and len(faces):
            used = np.unique(faces)
            remap = np.full(len(vertices), -1, dtype=np.int64)
            remap[used] = np.arange(len(used))
            vertices, normals, faces = vertices[used], normals[used], remap[faces]
            colors = None if colors is None else colors[used]
        return vertices, faces, normals, colors

    def to_trimesh(self, *, drop_unused: bool = False):
        """A :class:`trimesh.Trimesh` with the vertex normals and, when present, vertex colours.

        ``process=False``: the vertices keep the caller's order. With ``drop_unused=True``
        points that no face uses are removed (the faces are remapped).

        Returns
        -------
        trimesh.Trimesh
            ``vertices`` (n, 3) float64, ``faces`` (m, 3) int64, ``vertex_normals`` (n, 3) and,
            when :attr:`colors` is set, 8-bit RGBA ``visual.vertex_colors`` (n, 4) uint8.
        """
        import trimesh  # slow to import (0.7 s measured): paid only by callers who want one

        vertices, faces, normals, colors = self._exported(drop_unused)
        if colors is not None:
            colors = np.round(colors * 255.0).astype(np.uint8)
        # copies: trimesh marks the arrays it caches read-only, which would change this Mesh's
        vertices, faces, normals = vertices.copy(), faces.copy(), normals.copy()
        return trimesh.Trimesh(vertices=vertices, faces=faces, vertex_normals=normals,
                               vertex_colors=colors, process=False, validate=False)

    def to_open3d(self, *, drop_unused: bool = False):
        """An ``open3d.geometry.TriangleMesh`` with vertex normals and, when present, colours.

        Needs Open3D (the ``compare`` extra). With ``drop_unused=True`` points that no face
        uses are removed (the faces are remapped).

        Returns
        -------
        open3d.geometry.TriangleMesh
            ``vertices`` (n, 3), ``triangles`` (m, 3) in the order of :attr:`faces`,
            ``vertex_normals`` (n, 3) and, when :attr:`colors` is set, ``vertex_colors``
            (n, 3) in [0, 1].

        Raises
        ------
        ImportError
            Open3D is not installed.
        """
        try:
            import open3d  # optional and slow to import: paid only by callers who want one
        except ImportError as exc:
            raise ImportError("Mesh.to_open3d needs Open3D: pip install open3d "
                              "(or the compare extra)") from exc

        vertices, faces, normals, colors = self._exported(drop_unused)
        utility = open3d.utility
        mesh = open3d.geometry.TriangleMesh(utility.Vector3dVector(vertices),
                                            utility.Vector3iVector(faces.astype(np.int32)))
        mesh.vertex_normals = utility.Vector3dVector(normals)
        if colors is not None:
            mesh.vertex_colors = utility.Vector3dVector(colors)
        return mesh

    def save(self, path, *, force: bool = False):
        """Write the mesh with its vertex normals and, when :attr:`colors` is set, its colours.

        The format follows the suffix (:func:`bpa.io.write_mesh`). Vertex colours are written
        as 8-bit sRGB where the format has them: PLY ``red green blue`` (and ``alpha`` = 255)
        uchar properties; OBJ ``v x y z r g b`` with the colour as floats 0..1, the extension
        that MeshLab, trimesh and Open3D read; GLB the ``COLOR_0`` vertex attribute. STL and OFF
        have no vertex colours and are written without them.

        Parameters
        ----------
        path : str or Path
            ``.ply``, ``.obj``, ``.stl``, ``.off`` or ``.glb``.
        force : bool
            Overwrite an existing file.

        Returns
        -------
        Path
            ``path``.

        Raises
        ------
        ValueError
            An unknown suffix.
        FileExistsError
            ``path`` exists and ``force`` is False.
        """
        return write_mesh(path, self.vertices, self.faces, vertex_normals=self.normals,
                          vertex_colors=self.colors, force=force)
