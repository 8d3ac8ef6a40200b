"""Built-in sample data: the bundled test meshes and clouds sampled from them."""
from __future__ import annotations

from pathlib import Path

import numpy as np

MESH_DIR = Path(__file__).resolve().parent / "data" / "meshes"

#: Short names for the bundled meshes (see ``bpa/data/meshes/README.md`` for their sources).
MESHES = {"bunny": "stanford-bunny.obj", "spot": "spot.obj", "fandisk": "fandisk.obj"}


def mesh_path(name: str) -> Path:
    """Path of a bundled mesh by short name (``bunny``, ``spot``, ``fandisk``)."""
    if name not in MESHES:
        raise ValueError(f"unknown sample {name!r}; choose one of {sorted(MESHES)}")
    return MESH_DIR / MESHES[name]


def sample_cloud(name: str = "bunny", n: int = 100_000, *, seed: int = 0):
    """A seeded uniform sample of a bundled mesh: points (n, 3) and face normals (n, 3)."""
    import trimesh  # slow to import (0.7 s measured): kept out of ``import bpa.samples``

    if n < 3:
        raise ValueError(f"n must be at least 3, got {n}")
    mesh = trimesh.load(mesh_path(name), process=False, force="mesh")
    points, face_index = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points, dtype=np.float64), np.asarray(mesh.face_normals[face_index], dtype=np.float64)
