"""Naive references and the synthetic two-camera experiment for the averaging tests.

``python tests/naive_averaging.py`` prints the error-reduction table quoted in
docs/averaging.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def brute_nn_distances(points):
    """Nearest-neighbour distance of every point by brute force, O(n^2); 0 for a single point."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 1:
        return np.zeros(1)
    diff = p[:, None, :] - p[None, :, :]
    dist = np.sqrt((diff ** 2).sum(-1))
    np.fill_diagonal(dist, np.inf)
    return dist.min(axis=1)


def brute_grid_average(clouds, s, origin=(0.0, 0.0, 0.0)):
    """The paper's fixed grid, by dictionary: {cell (ix, iy, iz): (mean point, counts per cloud)}."""
    cells = {}
    for ci, c in enumerate(clouds):
        for p in np.asarray(c, dtype=np.float64):
            key = tuple(np.floor((p - np.asarray(origin)) / s).astype(int))
            cells.setdefault(key, []).append((ci, p))
    out = {}
    for key, members in cells.items():
        counts = np.zeros(len(clouds), dtype=int)
        for ci, _ in members:
            counts[ci] += 1
        out[key] = (np.mean([p for _, p in members], axis=0), counts)
    return out


def fibonacci_sphere(n, radius=1.0):
    """n nearly evenly spaced points on a sphere (deterministic)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0 ** 0.5) * i
    return radius * np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])


@dataclass
class TwoCameras:
    """Two noisy clouds sampled at the same sphere locations, each missing a different tenth."""

    locations: np.ndarray   # (n, 3) true surface locations on the unit sphere
    clouds: list            # [A, B], noisy samples of the locations they see
    seen: list              # [la, lb]: location index of every point of A and of B
    sigma: float            # noise standard deviation per axis
    d: float                # the d that sigma is relative to


def two_cameras(n=20000, noise=0.3, seed=0, relative_to="cloud"):
    """The issue's experiment: sigma = noise * d, independent per axis and per camera.

    ``relative_to="cloud"``: d is the measured d(P1) of the noisy clouds themselves (the d
    the library reports; found by fixed-point iteration). ``"spacing"``: d is the spacing
    of the noise-free locations (a harder test: sigma about 25 % larger).
    """
    from averaging import average_minimum_distance

    rng = np.random.default_rng(seed)
    loc = fibonacci_sphere(n)
    perm = rng.permutation(n)
    miss_a, miss_b = perm[: n // 10], perm[n // 10: n // 5]
    la = np.setdiff1d(np.arange(n), miss_a)
    lb = np.setdiff1d(np.arange(n), miss_b)
    za = rng.standard_normal((len(la), 3))
    zb = rng.standard_normal((len(lb), 3))
    d = average_minimum_distance(loc)
    for _ in range(6 if relative_to == "cloud" else 0):
        d = average_minimum_distance(loc[la] + noise * d * za)
    sigma = noise * d
    return TwoCameras(loc, [loc[la] + sigma * za, loc[lb] + sigma * zb], [la, lb], sigma, d)


def surface_rms(points):
    """RMS distance of points to the unit sphere."""
    return float(np.sqrt(np.mean((np.linalg.norm(points, axis=1) - 1.0) ** 2)))


def error_reduction(result, cams):
    """The issue's four measures for an AveragedCloud of ``cams.clouds``.

    Returns a dict: ``pair_rms`` (RMS surface distance of outputs averaging one point of each
    cloud, in units of sigma), ``pairs_per_both`` (such outputs per location seen by both
    cameras), ``true_pairs_per_both`` (those whose two points come from the same location),
    ``ratio`` (RMS of the whole averaged cloud over RMS of the union), ``singles_kept`` (share of
    points of one-camera locations left unmerged), ``singles_within`` (largest distance from a
    one-camera point to the output it went into, in units of d).
    """
    la, lb = cams.seen
    pair = (result.counts[:, 0] == 1) & (result.counts[:, 1] == 1)
    n_both = len(np.intersect1d(la, lb))
    # which location each output's A and B point came from
    loc_a = np.full(len(result.points), -1)
    loc_b = np.full(len(result.points), -2)
    loc_a[result.inverse[0]] = la
    loc_b[result.inverse[1]] = lb
    only_a = ~np.isin(la, lb)
    only_b = ~np.isin(lb, la)
    ia, ib = result.inverse[0][only_a], result.inverse[1][only_b]
    kept = (np.count_nonzero(result.counts[ia].sum(1) == 1) + np.count_nonzero(result.counts[ib].sum(1) == 1))
    within = max(np.linalg.norm(result.points[ia] - cams.clouds[0][only_a], axis=1).max(),
                 np.linalg.norm(result.points[ib] - cams.clouds[1][only_b], axis=1).max())
    from scipy.spatial import cKDTree

    one_cam = np.concatenate([la[only_a], lb[only_b]])
    gap = cKDTree(result.points).query(cams.locations[one_cam])[0].max()
    union_gap = cKDTree(np.concatenate(cams.clouds)).query(cams.locations[one_cam])[0].max()
    return {
        "singles_gap": gap / cams.d,
        "union_gap": union_gap / cams.d,
        "pair_rms": surface_rms(result.points[pair]) / cams.sigma,
        "pairs_per_both": np.count_nonzero(pair) / n_both,
        "true_pairs_per_both": np.count_nonzero(pair & (loc_a == loc_b)) / n_both,
        "ratio": surface_rms(result.points) / surface_rms(np.concatenate(cams.clouds)),
        "singles_kept": kept / (only_a.sum() + only_b.sum()),
        "singles_within": within / cams.d,
    }


def _table(n=20000, seeds=(0, 1, 2)):
    import time

    from averaging import average_clouds

    settings = [("grid", None), ("pairs", None), ("pairs", np.sqrt(3)), ("match", 1.0), ("match", 1.5),
                ("match", np.sqrt(3)), ("match", 2.0), ("match", 2.5)]
    for relative_to in ("cloud", "spacing"):
        print(f"\nsigma = 0.3 d, d = {'d(P1) of the noisy cloud' if relative_to == 'cloud' else 'location spacing'}; "
              f"n = {n} locations, mean over seeds {seeds}")
        print("method  radius/s  pair_rms/sigma  pairs/both  true_pairs/both  rms ratio  singles_kept  "
              "singles_within/d  gap/d (union)  time_s")
        cams = [two_cameras(n, 0.3, seed, relative_to) for seed in seeds]
        for method, f in settings:
            rows = []
            t = time.perf_counter()
            for c in cams:
                s = min(average_minimum_distance_(c.clouds[0]), average_minimum_distance_(c.clouds[1]))
                kw = {} if f is None else {"match_radius": f * s}
                rows.append(error_reduction(average_clouds(c.clouds, method=method, **kw), c))
            t = (time.perf_counter() - t) / len(cams)
            m = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
            fr = {"grid": "1 (cell)", "pairs": "1"}.get(method, "") if f is None else f"{f:.3g}"
            print(f"{method:6s}  {fr:8s}  {m['pair_rms']:14.3f}  {m['pairs_per_both']:10.3f}  "
                  f"{m['true_pairs_per_both']:15.3f}  {m['ratio']:9.3f}  {m['singles_kept']:12.3f}  "
                  f"{m['singles_within']:16.2f}  {m['singles_gap']:5.2f} ({m['union_gap']:.2f})  {t:6.2f}")


def average_minimum_distance_(p):
    from averaging import average_minimum_distance

    return average_minimum_distance(p)


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the checkout's averaging/
    _table()
