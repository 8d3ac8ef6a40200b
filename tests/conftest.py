"""Shared fixtures: the folder of the bundled test meshes."""
from __future__ import annotations

from pathlib import Path

import pytest

MESHES = Path(__file__).resolve().parent.parent / "bpa" / "data" / "meshes"


@pytest.fixture(scope="session")
def mesh_dir() -> Path:
    return MESHES

