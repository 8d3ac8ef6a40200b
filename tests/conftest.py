"""Shared fixtures: paths to the bundled test meshes and seeded samplers."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

MESHES = Path(__file__).resolve().parent.parent / "bpa" / "data" / "meshes"


@pytest.fixture(scope="session")
def mesh_dir() -> Path:
    return MESHES


def sample_mesh(path, n, seed=0):
    """Seeded uniform surface sample of a mesh file: (points (n,3), normals (n,3), mesh)."""
    import trimesh

    mesh = trimesh.load(path, process=False, force="mesh")
    points, face_index = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = np.asarray(mesh.face_normals[face_index], dtype=np.float64)
    return np.asarray(points, dtype=np.float64), normals, mesh
