"""How close bpa.distributed comes to the single machine, on a LocalCluster of 2 workers.

    python benchmarks/distributed_agreement.py normals 1000000 --tile 250000 [--cloud bunny]
    python benchmarks/distributed_agreement.py averaging 1000000 --clouds 2 --tiles 8 --halo 5

``normals``: a cloud without normals through ``bpa.reconstruct`` (normals estimated on one
machine) and ``bpa.distributed.reconstruct`` (estimated tile by tile) with the same radii; prints
the share of PCA normals that are bit-identical up to sign, the share with the same sign, faces
and non-manifold edges of both meshes.

``averaging``: ``clouds`` noisy samplings (σ = 0.3·d) through ``averaging.average_clouds`` and the
tiled "match" averaging with a halo of ``halo`` match radii; prints how many tiles had to retry
with a wider halo, how many went to the whole-cloud task, and whether the result is identical.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def _normals(args, client):
    import bpa
    import bpa.distributed
    from bpa.audit import edge_report
    from bpa.samples import sample_cloud

    points, _ = sample_cloud(args.cloud, args.points, seed=0)
    t = time.perf_counter()
    single = bpa.reconstruct(points)
    t_single = time.perf_counter() - t
    t = time.perf_counter()
    tiled = bpa.distributed.reconstruct(points, single.stats.radii, client=client, tile=args.tile)
    t_tiled = time.perf_counter() - t
    a, b = single.normals, tiled.normals
    same_up_to_sign = np.all((a == b) | (a == -b), axis=1)
    same_sign = np.einsum("ij,ij->i", a, b) > 0
    print(f"{args.cloud} {args.points} points, tile={args.tile}: PCA bit-identical up to sign "
          f"{same_up_to_sign.mean():.4%}, same sign {same_sign.mean():.4%} "
          f"({int((~same_sign).sum())} flipped); faces {tiled.n_faces} / {single.n_faces}; "
          f"non-manifold {edge_report(tiled.faces)['non_manifold_edges']} / "
          f"{edge_report(single.faces)['non_manifold_edges']}; "
          f"{t_tiled:.1f} s / {t_single:.1f} s (distributed / single)")


def _averaging(args, client):
    import averaging.distributed as bda
    from averaging import average_clouds
    from bpa.spacing import mean_spacing as _mean_nn
    from bpa.samples import sample_cloud

    rng = np.random.default_rng(0)
    clouds = [sample_cloud("bunny", args.points, seed=s)[0] for s in range(1, args.clouds + 1)]
    d = _mean_nn(clouds[0])
    clouds = [p + rng.normal(scale=0.3 * d, size=p.shape) for p in clouds]
    ref = average_clouds(clouds)
    got, info = bda._average_clouds(clouds, client=client, tiles=args.tiles, halo=args.halo)
    identical = (np.array_equal(got.points, ref.points) and np.array_equal(got.counts, ref.counts)
                 and all(np.array_equal(x, y) for x, y in zip(got.inverse, ref.inverse)))
    retries = sum(a - 1 for a in info["attempts"].values())
    print(f"{args.clouds} x {args.points} points, {info['tiles']} tiles, halo {args.halo} r: "
          f"{retries} retries, {len(info['whole'])} tiles to the whole-cloud task, "
          f"identical: {identical}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["normals", "averaging"])
    ap.add_argument("points", type=int)
    ap.add_argument("--tile", type=int, default=250_000, help="normals: points per tile")
    ap.add_argument("--cloud", default="bunny", choices=["bunny", "spot", "fandisk"])
    ap.add_argument("--clouds", type=int, default=2, help="averaging: how many clouds")
    ap.add_argument("--tiles", type=int, default=8, help="averaging: slabs")
    ap.add_argument("--halo", type=float, default=8.0, help="averaging: halo in match radii")
    args = ap.parse_args(argv)

    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        (_normals if args.what == "normals" else _averaging)(args, client)


if __name__ == "__main__":
    main()
