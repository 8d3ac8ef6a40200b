"""bpa.distributed with normals=None: tile-wise PCA normals, oriented across tiles."""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import bpa  # noqa: E402
import bpa.distributed as bd  # noqa: E402
from bpa._tiles import join_components, tile_normals  # noqa: E402
from bpa.distributed import _run  # noqa: E402
from bpa.samples import sample_cloud  # noqa: E402
from naive import normal_disagreements  # noqa: E402


@pytest.fixture(scope="module")
def bunny():
    points, _ = sample_cloud("bunny", 80_000, seed=11)
    return points, bpa.estimate_normals(points)


def _same_up_to_sign(a, b):
    """Per point ±1 with a == ±b exactly (0 where neither)."""
    s = np.sign(np.einsum("ij,ij->i", a, b))
    return np.where((a == b * s[:, None]).all(axis=1), s, 0)


def _edge_checks(faces, n):
    d = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = np.unique(d[:, 0] * n + d[:, 1], return_counts=True)[1]
    s = np.sort(d, axis=1)
    undirected = np.unique(s[:, 0] * n + s[:, 1], return_counts=True)[1]
    return int((undirected > 2).sum()), int((directed > 1).sum())


def test_estimated_normals_are_the_single_machine_ones_and_mesh_is_oriented(client, bunny):
    points, ref = bunny
    mesh = bd.reconstruct(points, client=client, tile=16_000)
    assert mesh.stats.normals_estimated and mesh.stats.workers >= 4
    # PCA: bit for bit the single machine's normal, up to sign, for every point
    s = _same_up_to_sign(mesh.normals, ref)
    assert (s != 0).all()
    # orientation: the same sign as the single machine's MST almost everywhere, and
    # neighbouring points agree (as often as on the single machine)
    assert (s > 0).mean() > 0.99
    from scipy.spatial import cKDTree

    _, idx = cKDTree(points).query(points, k=8)
    flips = lambda n: (np.einsum("ij,ikj->ik", n, n[idx[:, 1:]]) < 0).mean()  # noqa: E731
    assert flips(mesh.normals) <= flips(ref) + 1e-3
    # the mesh: edge-manifold, consistently oriented, faces agree with the estimated normals
    nonmanifold, repeated_directed = _edge_checks(mesh.faces, len(points))
    assert nonmanifold == 0 and repeated_directed == 0
    assert len(normal_disagreements(points, mesh.normals, mesh.faces)) == 0
    single = bpa.reconstruct(points, mesh.stats.radii)
    assert abs(mesh.n_faces - single.n_faces) <= 0.01 * single.n_faces
    # the same mesh as from the gathered normals given back
    again = bd.reconstruct(points, mesh.stats.radii, normals=mesh.normals, client=client,
                           tile=16_000)
    np.testing.assert_array_equal(again.faces, mesh.faces)


def test_viewpoint_orientation_is_exact(client, bunny):
    points, _ = bunny
    vp = np.array([0.3, 0.5, 1.0])
    ref = bpa.estimate_normals(points, viewpoints=vp)
    mesh = bd.reconstruct(points, 0.003, viewpoints=vp, client=client, tile=20_000)
    np.testing.assert_array_equal(mesh.normals, ref)


def test_narrow_halo_is_widened_per_tile_to_the_same_normals(client, bunny, tmp_path):
    points, ref = bunny
    r = (0.003,)
    got = _run._reconstruct(points[:40_000], r, client=client, tile=10_000, gather=False,
                          out=tmp_path / "t", _normals_halo=1e-4)
    m = json.loads((tmp_path / "t" / "manifest.json").read_text())
    assert got.manifest["normals_rounds"] >= 2
    assert any(t.get("round", 0) > 0 for t in m["tasks"] if "normals_tile" in t)
    nrm = np.empty((40_000, 3))
    for f, g in zip(m["normals_files"], m["vertex_ids_files"]):
        nrm[np.load(tmp_path / "t" / g)] = np.load(tmp_path / "t" / f)
    want = bpa.estimate_normals(points[:40_000])
    assert (_same_up_to_sign(nrm, want) != 0).all()
    default = bd.reconstruct(points[:40_000], r, client=client, tile=10_000)
    np.testing.assert_array_equal(np.abs(default.normals), np.abs(nrm))


def test_tile_normals_flag_points_without_their_neighbours():
    p, _ = sample_cloud("bunny", 5_000, seed=3)
    x = p[:, 0]
    lo, hi = np.quantile(x, [0.3, 0.6])
    keep = (x >= lo) & (x < hi)
    own = keep & (x >= lo + 0.02) & (x < hi - 0.02)
    r = tile_normals(p[keep], own[keep], 0, lo, hi)
    assert r.grow == 0.0 and r.exact[own[keep]].all() and not r.exact.all()
    r = tile_normals(p[keep], keep[keep], 0, lo, hi)   # owned up to the edge: too narrow
    assert r.grow > 0 and len(r.normals) == 0


def _best_signs(nodes, votes):
    """Brute force: the ±1 per node (node 0 fixed at +1) agreeing with the most shared points."""
    best = None
    for bits in itertools.product((1, -1), repeat=nodes - 1):
        s = (1,) + bits
        score = sum(ag if s[u] == s[w] else dis for u, w, ag, dis in votes)
        if best is None or score > best[0]:
            best = (score, np.array(s, float))
    return best[1]


def test_join_components_against_brute_force():
    # tiles 0, 1, 2 with 2, 2, 1 components; a cycle 0a-1a-2a-1b-0a with one weak contradiction
    ncomp = [2, 2, 1]
    votes = [(0, 0, 1, 0, 90, 2), (1, 0, 2, 0, 1, 50), (1, 1, 2, 0, 40, 0),
             (0, 1, 1, 1, 3, 30), (0, 0, 1, 1, 4, 5)]
    offs, parity, group = join_components(ncomp, votes)
    assert (group == 0).all()
    flat = [(offs[a] + ca, offs[b] + cb, ag, dis) for a, ca, b, cb, ag, dis in votes]
    want = _best_signs(int(offs[-1]), flat)
    np.testing.assert_array_equal(parity * parity[0], want)
    # no votes: every component its own group, unflipped
    offs, parity, group = join_components([1, 3], [])
    np.testing.assert_array_equal(group, np.arange(4))
    np.testing.assert_array_equal(parity, np.ones(4))


def test_cli_reconstruct_distributed_estimates_normals(tmp_path):
    from bpa.app.cli import main
    from bpa.io import write_points

    points, _ = sample_cloud("bunny", 30_000, seed=0)
    src = write_points(tmp_path / "cloud.ply", points)
    out = tmp_path / "m.ply"
    rc = main(["reconstruct", str(src), "--distributed", "--workers", "2", "-o", str(out), "-q",
               "--radius", "0.004"])
    assert rc == 0
    import trimesh

    mesh = trimesh.load(out, process=False)
    ref = bpa.reconstruct(points, 0.004)
    assert abs(len(mesh.faces) - ref.n_faces) <= 0.01 * ref.n_faces


def test_validation(client, tmp_path):
    p, n = sample_cloud("bunny", 5_000, seed=0)
    with pytest.raises(ValueError, match=r"viewpoints must be one finite \(3,\) point"):
        bd.reconstruct(p, 0.01, viewpoints=np.zeros((len(p), 3)), client=client)
    with pytest.raises(ValueError, match=r"viewpoints must be one finite \(3,\) point"):
        bd.reconstruct(p, 0.01, viewpoints=[0.0, np.nan, 1.0], client=client)
    with pytest.raises(ValueError, match="viewpoints must be one"):
        bd.reconstruct(p, 0.01, viewpoints="camera", client=client)
    folder = tmp_path / "mixed"
    folder.mkdir()
    np.save(folder / "a.npy", p[:2000])
    np.save(folder / "b.npy", np.hstack([p, n])[2000:])
    with pytest.raises(ValueError, match="some chunks carry normals and some do not"):
        bd.reconstruct(folder, 0.01, client=client)
    bad = p.copy()
    bad[7, 1] = np.inf
    with pytest.raises(ValueError, match="NaN or infinite"):
        bd.reconstruct(bad, 0.01, client=client)
