"""Fixtures for the benchmarks; the conventions (sizes, report) live in ``benchconf``."""
from __future__ import annotations

from pathlib import Path

import pytest

from benchconf import MESHES


@pytest.fixture(scope="session")
def mesh_dir() -> Path:
    return MESHES
