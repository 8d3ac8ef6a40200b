"""Shared fixtures: the folder of the bundled test meshes, a Dask cluster per test module."""
from __future__ import annotations

from pathlib import Path

import pytest

MESHES = Path(__file__).resolve().parent.parent / "bpa" / "data" / "meshes"


@pytest.fixture(scope="session")
def mesh_dir() -> Path:
    return MESHES



@pytest.fixture(scope="module")
def client():
    """A LocalCluster of 2 worker processes (one thread each) and its client, per module."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()
