"""Seeded, analytic test surfaces with exact normals (shared by the BPA tests)."""
from __future__ import annotations

import numpy as np


def fibonacci_sphere(n, radius=1.0, centre=(0.0, 0.0, 0.0)):
    """n near-uniform points on a sphere (golden-angle spiral) and their outward normals."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5 ** 0.5) * i
    u = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
    return u * radius + np.asarray(centre), u


def random_ellipsoid(n, axes, rng):
    """n random points on an ellipsoid with semi-axes ``axes`` (closed surface) and normals."""
    axes = np.asarray(axes, dtype=np.float64)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    points = u * axes
    normals = points / axes ** 2
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return points, normals


def blue_noise_ellipsoid(n, axes, rng, oversample=6):
    """Well-spaced samples on an ellipsoid (greedy farthest-point thinning of a dense sample)."""
    from scipy.spatial import cKDTree

    dense, dn = random_ellipsoid(n * oversample, axes, rng)
    keep = np.zeros(len(dense), dtype=bool)
    area = 4 * np.pi * (np.prod(axes) ** (2 / 3))
    r = 0.7 * np.sqrt(area / n)
    tree = cKDTree(dense)
    taken = np.zeros(len(dense), dtype=bool)
    for i in rng.permutation(len(dense)):
        if taken[i]:
            continue
        keep[i] = True
        taken[tree.query_ball_point(dense[i], r)] = True
    return dense[keep], dn[keep]


def height_field(n, rng, amplitude=0.15, frequency=1.5):
    """An open, smooth sheet z = f(x, y) over the unit square, jittered-grid sampled."""
    side = int(np.ceil(np.sqrt(n)))
    g = (np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2) + 0.5) / side
    xy = g + rng.uniform(-0.3, 0.3, size=g.shape) / side
    x, y = xy[:, 0], xy[:, 1]
    z = amplitude * np.sin(frequency * 2 * x) * np.cos(frequency * 2 * y)
    dzdx = amplitude * 2 * frequency * np.cos(frequency * 2 * x) * np.cos(frequency * 2 * y)
    dzdy = -amplitude * 2 * frequency * np.sin(frequency * 2 * x) * np.sin(frequency * 2 * y)
    normals = np.stack([-dzdx, -dzdy, np.ones_like(x)], 1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return np.stack([x, y, z], 1), normals


def bunny_with_radii(n, seed, factors=(2.5, 4.0)):
    """The bundled bunny sampled at n points (seeded), its normals, and radii factors·d(P)."""
    from bpa import mean_spacing
    from bpa.samples import sample_cloud

    points, normals = sample_cloud("bunny", n, seed=seed)
    d = mean_spacing(points)
    return points, normals, tuple(f * d for f in factors)
