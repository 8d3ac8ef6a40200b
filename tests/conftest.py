"""Shared fixtures: the folder of the bundled test meshes, a Dask cluster per test module, and
the bunny cloud that the slab-thread tests split into slabs."""
from __future__ import annotations

from pathlib import Path

import pytest

import bpa.pivoting
from surfaces import bunny_with_radii

MESHES = Path(__file__).resolve().parent.parent / "bpa" / "data" / "meshes"


@pytest.fixture(scope="session")
def mesh_dir() -> Path:
    return MESHES


@pytest.fixture(scope="session")
def slab_cloud():
    """(points, normals, radii): 40,000 points of the bunny, for the slab threads' tests."""
    return bunny_with_radii(40_000, seed=5)


@pytest.fixture()
def small_slabs(monkeypatch):
    """Threads need 50,000 points each by default; let 40,000 points run on two and three."""
    monkeypatch.setattr(bpa.pivoting, "_MIN_POINTS_PER_WORKER", 5_000)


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
