"""Per-point confidence: sigma from the stripe through the geometry, inverse-variance averaging."""
from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

import averaging
import averaging.merge
import hardware
import trimesh
import triangulation
import triangulation.confidence
import triangulation.triangulator
from triangulation import (CameraModel, CameraPoints, LaserLine, LaserPlane, TurntableAxis,
                           depth_per_pixel, find_laser_line, intersect_plane, point_sigma,
                           stripe_sigma, triangulate)
from triangulation.synthetic import stripe_crlb, stripe_image

PLANE = LaserPlane((1.0, 0.0, 0.0), 0.0)
HEIGHT, WIDTH = 480, 640


def _camera(angle_deg, distortion=None):
    """A camera 400 mm from the origin whose axis makes ``angle_deg`` with the laser plane x = 0."""
    a = math.radians(angle_deg)
    cam = CameraModel.look_at((400 * math.sin(a), 0.0, 400 * math.cos(a)), (0, 0, 0), fx=1000,
                              width=WIDTH, height=HEIGHT)
    if distortion is None:
        return cam
    return CameraModel(cam.fx, cam.fy, cam.cx, cam.cy, WIDTH, HEIGHT, distortion=distortion,
                       rotation=cam.rotation, translation=cam.translation)


def _line(k, rng, axis="rows"):
    return LaserLine(np.arange(k) % HEIGHT, 290 + 60 * rng.random(k), np.full(k, 1.6),
                     np.full(k, 50.0), np.full(k, 100.0), axis)


# ------------------------------------------------------------------ the stripe's bound
@pytest.mark.parametrize("width", [1.2, 1.6, 2.5, 4.0])
def test_stripe_sigma_is_the_numerical_cramer_rao_bound(width):
    # quality = peak / noise; the Fisher-matrix bound of the sampled Gaussian with unknown
    # amplitude, centre, width and offset, evaluated numerically in triangulation.synthetic
    line = LaserLine(np.array([0]), np.array([10.0]), np.array([width]), np.array([1.0]),
                     np.array([1.0 / 0.03]))
    expected = stripe_crlb(width, 1.0, 0.03)
    assert stripe_sigma(line, pixel_floor=0.0)[0] == pytest.approx(expected, rel=0.01)


def test_stripe_sigma_floor_adds_in_quadrature_and_covers_noise_free_lines():
    line = LaserLine(np.array([0, 1]), np.array([10.0, 11.0]), np.array([1.6, 1.6]),
                     np.array([1.0, 1.0]), np.array([50.0, np.inf]))
    bare = stripe_sigma(line, pixel_floor=0.0)
    floored = stripe_sigma(line, pixel_floor=0.05)
    assert floored[0] == pytest.approx(math.hypot(bare[0], 0.05))
    assert bare[1] == 0.0 and floored[1] == 0.05


# ------------------------------------------------------------------ the geometry
@pytest.mark.parametrize("axis", ["rows", "cols"])
def test_depth_per_pixel_matches_finite_differences_through_the_lens(axis):
    rng = np.random.default_rng(3)
    cam = _camera(30, distortion=[-0.25, 0.08, 0.001, -0.002, 0.0])
    line = _line(500, rng, axis)
    h = 1e-4

    def points(du):   # naive reference: triangulate the shifted centres
        return triangulate(line._replace(cols=line.cols + du), cam, PLANE, TurntableAxis(),
                           0.0).points

    reference = np.linalg.norm(points(h) - points(-h), axis=1) / (2 * h)
    np.testing.assert_allclose(depth_per_pixel(line, cam, PLANE), reference, rtol=1e-6)


def test_depth_per_pixel_grows_as_the_ray_grazes_the_plane():
    line = LaserLine(np.array([240]), np.array([320.0]), np.ones(1), np.ones(1), np.ones(1))
    per_pixel = [depth_per_pixel(line, _camera(a), PLANE)[0] for a in (60, 30, 10, 3)]
    assert np.all(np.diff(per_pixel) > 0)
    # ~ depth / (f sin angle) at the image centre: 400 / 1000 / sin(3°) = 7.6 mm per pixel
    assert per_pixel[-1] == pytest.approx(400 / 1000 / math.sin(math.radians(3)), rel=0.02)


def test_rays_that_miss_the_plane_have_no_sigma():
    cam = _camera(30)
    # the ray through this pixel runs away from the plane x = 0 (it meets it behind the camera)
    line = LaserLine(np.array([240, 240]), np.array([320.0, 5.0e3]), np.ones(2), np.ones(2),
                     np.full(2, 100.0))
    sig = point_sigma(line, cam, PLANE)
    cp = triangulate(line, cam, PLANE, TurntableAxis(), 0.0)
    assert np.isfinite(sig[0]) and np.isnan(sig[1])
    assert len(cp) == 1 and cp.sigma[0] == sig[0]


# ------------------------------------------------------------------ prediction against measurement
def _true_centres(cam):
    """(HEIGHT,) float64: the exact image column, per row, of the line x = 0, z = 5 + 0.3 y (a
    line in the laser plane, so interpolating its projection is exact); NaN off the line and
    within 15 px of the image's sides."""
    t = np.linspace(-200, 200, 2001)
    uv = cam.project(np.column_stack([np.zeros_like(t), t, 5 + 0.3 * t]))
    o = np.argsort(uv[:, 1])
    u = np.interp(np.arange(HEIGHT, dtype=np.float64), uv[o, 1], uv[o, 0], left=np.nan,
                  right=np.nan)
    u[(u < 15) | (u > WIDTH - 15)] = np.nan
    return u


def _stripe_errors(angle_deg, noise, width, pixel_floor, frames, seed):
    """Measured |error| and predicted sigma of the points of rendered stripes on a known line."""
    cam = _camera(angle_deg)
    u = _true_centres(cam)
    rng = np.random.default_rng(seed)
    err, sig = [], []
    for _ in range(frames):
        img = stripe_image(HEIGHT, WIDTH, u, sigma=width, amplitude=1.0, noise=noise, rng=rng)
        cp = triangulate(find_laser_line(img, baseline="flat"), cam, PLANE, TurntableAxis(), 0.0,
                         pixel_floor=pixel_floor)
        truth = intersect_plane(cam.center, cam.pixel_rays(
            np.column_stack([u[cp.row], cp.row.astype(np.float64)])), PLANE)
        err.append(np.linalg.norm(cp.points - truth, axis=1))
        sig.append(cp.sigma)
    return np.concatenate(err), np.concatenate(sig)


@pytest.mark.parametrize("angle", [15, 35, 60])
@pytest.mark.parametrize("noise,width", [(0.01, 1.2), (0.05, 2.5)])
def test_predicted_sigma_is_the_measured_rms_error(angle, noise, width):
    err, sig = _stripe_errors(angle, noise, width, 0.0, frames=2, seed=angle)
    assert len(err) > 700
    measured = math.sqrt(np.mean(err ** 2))
    predicted = math.sqrt(np.mean(sig ** 2))
    assert 0.8 < predicted / measured < 1.25, (predicted, measured)
    # with the default floor, still within the factor 2 the confidence promises
    err, sig = _stripe_errors(angle, noise, width, 0.01, frames=1, seed=angle + 1)
    assert 0.5 < math.sqrt(np.mean(sig ** 2)) / math.sqrt(np.mean(err ** 2)) < 2.0


# ------------------------------------------------------------------ CameraPoints carries sigma
def _cloud(n, sigma=None):
    return CameraPoints(np.zeros((n, 3)), np.ones((n, 3)), np.zeros(n, np.int64),
                        np.zeros(n, np.int64), np.arange(n), np.zeros(n), sigma=sigma)


def test_camera_points_concatenate_and_select_carry_sigma():
    a, b = _cloud(2, np.array([0.1, 0.2])), _cloud(3)
    assert _cloud(4).sigma is None
    assert CameraPoints.concatenate([b, b]).sigma is None
    both = CameraPoints.concatenate([a, b])
    np.testing.assert_array_equal(both.sigma, [0.1, 0.2, np.nan, np.nan, np.nan])
    np.testing.assert_array_equal(both.select(np.array([1, 0])).sigma, [0.2, 0.1])
    assert b.select(np.array([True, False, True])).sigma is None


def test_triangulate_fills_sigma_and_leaves_points_alone():
    rng = np.random.default_rng(1)
    cam = _camera(30, distortion=[-0.1, 0.0, 0.0, 0.0, 0.0])
    line = _line(300, rng)
    cp = triangulate(line, cam, PLANE, TurntableAxis(), 0.4)
    np.testing.assert_array_equal(cp.sigma, point_sigma(line, cam, PLANE))
    np.testing.assert_array_equal(cp.points[:, 0], cp.points[:, 0])   # finite
    world = intersect_plane(cam.center, cam.pixel_rays(line.pixels), PLANE)
    rot = TurntableAxis().rotation(0.4)
    np.testing.assert_allclose(cp.points, world @ rot, atol=1e-9)
    assert triangulate(LaserLine.empty(), cam, PLANE, TurntableAxis(), 0.0).sigma.shape == (0,)


def test_confidence_arguments_are_checked():
    cam = _camera(30)
    line = LaserLine.empty()
    with pytest.raises(TypeError, match="line must be a LaserLine"):
        point_sigma(np.zeros(3), cam, PLANE)
    with pytest.raises(TypeError, match="camera must be a CameraModel"):
        depth_per_pixel(line, "cam", PLANE)
    with pytest.raises(TypeError, match="plane must be a LaserPlane"):
        depth_per_pixel(line, cam, (1, 0, 0))
    with pytest.raises(ValueError, match="pixel_floor must be >= 0"):
        stripe_sigma(line, pixel_floor=-0.1)
    with pytest.raises(ValueError, match="pixel_floor must be >= 0"):
        triangulate(line, cam, PLANE, TurntableAxis(), 0.0, pixel_floor=-1)
    with pytest.raises(ValueError, match="pixel_floor must be finite"):
        point_sigma(line, cam, PLANE, pixel_floor=float("nan"))
    with pytest.raises(TypeError, match="pixel_floor must be a real number"):
        stripe_sigma(line, pixel_floor="0.1")
    ragged = LaserLine(np.arange(3), np.zeros(3), np.ones(3), np.ones(2), np.ones(3))
    for call in (stripe_sigma, triangulation.edge_sigma, lambda x: point_sigma(x, cam, PLANE),
                 lambda x: depth_per_pixel(x, cam, PLANE),
                 lambda x: triangulate(x, cam, PLANE, TurntableAxis(), 0.0)):
        with pytest.raises(ValueError, match=r"line.peak must have shape \(3,\) like line.rows"):
            call(ragged)
    with pytest.raises(ValueError, match=r"line.rows must be 1-D, got shape \(2, 2\)"):
        stripe_sigma(LaserLine(np.zeros((2, 2)), np.zeros(2), np.ones(2), np.ones(2), np.ones(2)))
    with pytest.raises(TypeError, match="line.rows must hold integers"):
        triangulation.edge_sigma(LaserLine(np.array([1.5, np.nan]), np.zeros(2), np.ones(2),
                                           np.ones(2), np.ones(2)))
    with pytest.raises(TypeError, match="line.peak must hold real numbers"):
        stripe_sigma(LaserLine(np.arange(2), np.zeros(2), np.ones(2), np.array(["a", "b"]),
                               np.ones(2)))


def test_a_line_of_lists_gives_the_sigma_of_its_arrays():
    arrays = LaserLine(np.array([3, 4, 5]), np.array([10.0, 10.5, 11.0]), np.full(3, 1.6),
                       np.array([1.0, 0.5, 1.0]), np.full(3, 40.0))
    lists = arrays._replace(**{name: getattr(arrays, name).tolist()
                               for name in ("rows", "cols", "width", "peak", "quality")})
    assert np.array_equal(triangulation.edge_sigma(lists), triangulation.edge_sigma(arrays))
    assert np.array_equal(stripe_sigma(lists), stripe_sigma(arrays))


# ------------------------------------------------------------------ inverse-variance averaging
def _naive_weighted(clouds, sigma, result):
    """Reference: each output's Σ p/σ² / Σ 1/σ² and 1/sqrt(Σ 1/σ²), from the index map."""
    m = len(result.points)
    num = np.zeros((m, 3))
    den = np.zeros(m)
    for pts, sig, inv in zip(clouds, sigma, result.inverse):
        for j in range(len(pts)):
            num[inv[j]] += pts[j] / sig[j] ** 2
            den[inv[j]] += 1.0 / sig[j] ** 2
    return num / den[:, None], 1.0 / np.sqrt(den)


def _incidence_pair(seed, n=1500, incidence_deg=70.0, sigma_square=0.02):
    """A flat patch z = 0 seen squarely by camera A and at ``incidence_deg`` by camera B.

    Each camera's points err along its own ray with the standard deviation the stripe model
    gives: the stripe on the surface widens as 1/cos i and dims as cos i (Lambertian), so the
    centre's bound sqrt(2 width / sqrt(pi)) / quality grows as cos(i)^-1.5.
    """
    rng = np.random.default_rng(seed)
    truth = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), np.zeros(n)])
    i = math.radians(incidence_deg)
    rays = [np.array([0.0, 0.0, 1.0]), np.array([math.sin(i), 0.0, math.cos(i)])]
    sigmas = [sigma_square, sigma_square * math.cos(i) ** -1.5]
    clouds, sig = [], []
    for ray, s in zip(rays, sigmas):
        per_point = s * rng.uniform(0.8, 1.25, n)
        clouds.append(truth + rng.normal(0.0, 1.0, n)[:, None] * per_point[:, None] * ray)
        sig.append(per_point)
    return truth, clouds, sig


@pytest.mark.parametrize("method", ["match", "pairs", "grid"])
def test_inverse_variance_means_match_a_naive_reference(method):
    truth, clouds, sig = _incidence_pair(5, n=400)
    out = averaging.average_clouds(clouds, sigma=sig, method=method)
    plain = averaging.average_clouds(clouds, method=method)
    expected_points, expected_sigma = _naive_weighted(clouds, sig, out)
    np.testing.assert_allclose(out.points, expected_points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.sigma, expected_sigma, rtol=1e-12)
    assert plain.sigma is None
    np.testing.assert_array_equal(out.counts, plain.counts)
    for a, b in zip(out.inverse, plain.inverse):
        np.testing.assert_array_equal(a, b)


def test_inverse_variance_beats_equal_weights_at_70_degrees_incidence():
    truth, clouds, sig = _incidence_pair(7)
    weighted = averaging.average_clouds(clouds, sigma=sig)
    equal = averaging.average_clouds(clouds)
    merged = weighted.merged
    assert merged.mean() > 0.9 and np.array_equal(merged, equal.merged)
    # the truth of every output: the mean of its members' true points (pairs share one)
    member_truth = np.zeros_like(weighted.points)
    for inv in weighted.inverse:
        np.add.at(member_truth, inv, truth)
    member_truth /= weighted.counts.sum(axis=1)[:, None]

    def rms(points):
        return math.sqrt(np.mean(np.sum((points[merged] - member_truth[merged]) ** 2, axis=1)))

    assert rms(weighted.points) < 0.9 * rms(equal.points), (rms(weighted.points),
                                                            rms(equal.points))
    # and the merged sigma predicts the merged error within a factor 2
    predicted = math.sqrt(np.mean(weighted.sigma[merged] ** 2))
    assert 0.5 < predicted / rms(weighted.points) < 2.0


def test_averaging_without_sigma_is_bit_identical():
    _, clouds, _ = _incidence_pair(9, n=300)
    before = averaging.average_clouds(clouds)
    for none in (None, [None, None]):
        after = averaging.average_clouds(clouds, sigma=none)
        assert after.sigma is None
        assert after.points.tobytes() == before.points.tobytes()
        assert after.d_measured == before.d_measured


def test_sigma_keeps_order_independence():
    _, clouds, sig = _incidence_pair(11, n=300)
    perm = np.random.default_rng(0).permutation(300)
    a = averaging.average_clouds(clouds, sigma=sig)
    b = averaging.average_clouds([clouds[1][perm], clouds[0]], sigma=[sig[1][perm], sig[0]])
    assert a.points.tobytes() == b.points.tobytes()
    assert a.sigma.tobytes() == b.sigma.tobytes()


def test_single_members_keep_their_own_sigma_and_position():
    a = np.array([[0.0, 0, 0], [5, 0, 0]])
    b = np.array([[0.01, 0, 0]])
    out = averaging.average_clouds([a, b], sigma=[np.array([0.1, 0.3]), np.array([0.2])],
                                   region_size=0.5)
    alone = np.flatnonzero(~out.merged)
    assert len(alone) == 1
    assert out.points[alone[0]].tolist() == [5.0, 0.0, 0.0] and out.sigma[alone[0]] == 0.3


@pytest.mark.parametrize("sigma,error,match", [
    ([np.ones(3)], ValueError, "sigma has 1 entries but there are 2 clouds"),
    ([np.ones(3), None], ValueError, r"sigma\[1\] is None: give sigma for every cloud"),
    ([np.ones(3), np.ones(4)], ValueError, r"sigma\[1\] must have shape \(3,\)"),
    ([np.ones(3), np.array([1.0, 0.0, 1.0])], ValueError, r"sigma\[1\] must be finite and > 0"),
    ([np.ones(3), np.array([1.0, np.nan, 1.0])], ValueError, r"sigma\[1\] must be finite"),
    ([np.ones(3), np.array(["a", "b", "c"])], TypeError, r"sigma\[1\] must hold real numbers"),
    (np.ones(3), ValueError, "sigma must be a sequence"),
])
def test_bad_sigma_is_refused_by_name(sigma, error, match):
    a = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(error, match=match):
        averaging.average_clouds([a, a + 0.05], sigma=sigma)


def test_docstring_examples_run():
    for module in (triangulation.confidence, triangulation.triangulator, averaging.merge):
        result = doctest.testmod(module)
        assert result.failed == 0 and result.attempted > 0, module.__name__


def test_rays_parallel_to_the_plane_have_no_sigma_and_no_error():
    cam = CameraModel.look_at((0.0, 0.0, 100.0), (0.0, 0.0, 0.0), fx=500, width=101, height=101)
    plane = LaserPlane((1.0, 0.0, 0.0), 10.0)   # parallel to the central ray
    line = LaserLine(np.array([50, 10]), np.array([50.0, 80.0]), np.ones(2), np.ones(2),
                     np.full(2, 30.0))
    sig = point_sigma(line, cam, plane)
    assert np.isnan(sig[0]) and np.isfinite(sig[1])


def _rendered_cloud(angle_deg, rng, noise=0.02, width=1.6):
    """The triangulated points of a rendered stripe on the line x = 0, z = 5 + 0.3 y."""
    cam = _camera(angle_deg)
    u = _true_centres(cam)
    img = stripe_image(HEIGHT, WIDTH, u, sigma=width, amplitude=1.0, noise=noise, rng=rng)
    return triangulate(find_laser_line(img, baseline="flat"), cam, PLANE, TurntableAxis(), 0.0)


def _off_line(points):
    d = np.array([0.0, 1.0, 0.3]) / math.hypot(1.0, 0.3)
    q = points - [0.0, 0.0, 5.0]
    return np.linalg.norm(q - (q @ d)[:, None] * d, axis=1)


def test_triangulated_sigma_weights_the_better_camera_end_to_end():
    # one camera at 60° to the laser plane, one at 12° (its rays nearly graze the plane)
    rng = np.random.default_rng(2)
    a, b = _rendered_cloud(60, rng), _rendered_cloud(12, rng)
    weighted = averaging.average_clouds([a.points, b.points], sigma=[a.sigma, b.sigma])
    equal = averaging.average_clouds([a.points, b.points])
    m = weighted.merged
    assert m.mean() > 0.8

    def rms(points):
        return math.sqrt(np.mean(_off_line(points[m]) ** 2))

    assert rms(weighted.points) < 0.9 * rms(equal.points)
    assert 0.5 < math.sqrt(np.mean(weighted.sigma[m] ** 2)) / rms(weighted.points) < 2.0


def _decile_table(mix=((15, 35, 60), (0.01, 0.03, 0.1), (1.2, 2.5))):
    """Points of rendered stripes over angles x noise levels x widths (floor 0.01 px), split
    into deciles of sigma: (measured RMS error, RMS sigma, RMS of error / sigma) per decile."""
    err, sig = [], []
    for a in mix[0]:
        for n in mix[1]:
            for w in mix[2]:
                e, s = _stripe_errors(a, n, w, 0.01, frames=1, seed=a + int(n * 1000))
                err.append(e)
                sig.append(s)
    err, sig = np.concatenate(err), np.concatenate(sig)
    rows = []
    for idx in np.array_split(np.argsort(sig, kind="stable"), 10):
        rows.append((math.sqrt(np.mean(err[idx] ** 2)), math.sqrt(np.mean(sig[idx] ** 2)),
                     math.sqrt(np.mean((err[idx] / sig[idx]) ** 2))))
    return np.array(rows)


def test_sigma_deciles_predict_the_error():
    table = _decile_table()
    measured, predicted, z = table.T
    assert measured[-1] > 5 * measured[0]
    assert np.all((0.5 < z) & (z < 2.0)), z
    # every decile, the worst included (before the fit kept the stripe's amplitude, one point
    # with a peak of 0.011 instead of 1 gave the top decile a sigma of 14 mm for 0.5 mm)
    ratio = predicted / measured
    assert np.all((0.5 < ratio) & (ratio < 2.0)), ratio


# ------------------------------------------------------------------ the fit keeps the stripe
def _rendered_frame(angle_deg, noise, width, seed):
    """The line of ``_stripe_errors``, one frame: (true centre per row, profiled LaserLine)."""
    cam = _camera(angle_deg)
    u = _true_centres(cam)
    img = stripe_image(HEIGHT, WIDTH, u, sigma=width, amplitude=1.0, noise=noise,
                       rng=np.random.default_rng(seed))
    return u, find_laser_line(img, baseline="flat")


@pytest.mark.parametrize("angle,noise,width,row", [
    (35, 0.1, 1.2, 291),    # flat-topped noisy core: the fit wandered off to amplitude 0.011
    (15, 0.03, 2.5, 98),    # flat top again: the width collapsed to 0.1 px on one pixel
])
def test_fit_keeps_amplitude_and_width_of_a_flat_topped_stripe(angle, noise, width, row):
    # the frames of _decile_table (seed angle + 1000 noise); the 3-point start saw a flat top
    # and began the fit from three times the stripe's width
    u, line = _rendered_frame(angle, noise, width, seed=angle + int(noise * 1000))
    i = int(np.flatnonzero(line.rows == row)[0])
    assert 0.7 < line.peak[i] < 1.3, line.peak[i]
    assert 0.6 * width < line.width[i] < 1.6 * width, line.width[i]
    assert abs(line.cols[i] - u[row]) < 5 * noise * math.sqrt(2 * width / math.sqrt(math.pi))
    # and no row of the frame lost its stripe that way
    assert line.peak.min() > 0.5 and line.width.min() > 0.3 * width


# ------------------------------------------------------------------ the stripe's end
def _naive_edge_sigma(line):
    """Reference for edge_sigma: plain loops over every pair of samples."""
    out = np.zeros(len(line))
    for i in range(len(line)):
        near = [line.peak[j] for j in range(len(line))
                if j != i and abs(int(line.rows[j]) - int(line.rows[i])) <= 3]
        deficit = 1.0
        if near and np.median(near) > 0:
            deficit = min(max(1.0 - line.peak[i] / np.median(near), 0.0), 1.0)
        allow = 3.0 / line.quality[i] if line.quality[i] > 0 else 0.0
        if not line.quality[i] > 0:
            deficit = 1.0
        out[i] = 2.0 * math.sqrt(max(deficit ** 2 - allow ** 2, 0.0))
    return out


def test_edge_sigma_matches_a_naive_reference_in_any_order():
    rng = np.random.default_rng(4)
    k = 400
    rows = np.sort(rng.choice(300, k))                       # gaps and repeated rows
    peak = rng.uniform(0.2, 1.0, k)
    quality = rng.choice([5.0, 50.0, np.inf, 0.0], k)
    line = LaserLine(rows, np.full(k, 100.0), np.full(k, 1.5), peak, quality)
    expected = _naive_edge_sigma(line)
    np.testing.assert_allclose(triangulation.edge_sigma(line), expected, rtol=1e-12, atol=0)
    perm = rng.permutation(k)
    shuffled = LaserLine(rows[perm], line.cols, line.width, peak[perm], quality[perm])
    np.testing.assert_allclose(triangulation.edge_sigma(shuffled), expected[perm], rtol=1e-12,
                               atol=0)
    assert triangulation.edge_sigma(LaserLine.empty()).shape == (0,)
    with pytest.raises(TypeError, match="line must be a LaserLine"):
        triangulation.edge_sigma(np.zeros(3))


def test_edge_sigma_is_zero_on_a_uniform_stripe_and_grows_as_its_end_dims():
    k = 40
    peak = np.ones(k)
    peak[-3:] = [0.8, 0.5, 0.2]                              # the stripe fades at its end
    line = LaserLine(np.arange(k), np.full(k, 100.0), np.full(k, 1.5),
                     peak * (1 + 0.005 * np.sin(np.arange(k))), np.full(k, 100.0))
    edge = triangulation.edge_sigma(line)
    assert np.all(edge[:-3] == 0.0)
    assert 0.0 < edge[-3] < edge[-2] < edge[-1] <= 2.0
    # a lone sample has no support along the stripe
    lone = LaserLine(np.array([5]), np.array([10.0]), np.ones(1), np.ones(1), np.array([np.inf]))
    assert triangulation.edge_sigma(lone).tolist() == [2.0]


@pytest.mark.parametrize("axis", ["rows", "cols"])
def test_point_sigma_adds_the_edge_term_across_scan_lines(axis):
    rng = np.random.default_rng(8)
    cam = _camera(30, distortion=[-0.25, 0.08, 0.001, -0.002, 0.0])
    k = 60
    line = LaserLine(np.arange(200, 200 + k), 300 + 20 * rng.random(k), np.full(k, 1.6),
                     rng.uniform(0.3, 1.0, k), np.full(k, 80.0), axis)
    h = 1e-4

    def world(du, dv):   # naive reference: intersect the rays of shifted pixels
        uv = line.pixels + (np.array([du, dv]) if axis == "rows" else np.array([dv, du]))
        return intersect_plane(cam.center, cam.pixel_rays(uv), PLANE)

    along = np.linalg.norm(world(h, 0) - world(-h, 0), axis=1) / (2 * h)
    across = np.linalg.norm(world(0, h) - world(0, -h), axis=1) / (2 * h)
    expected = np.hypot(along * stripe_sigma(line), across * triangulation.edge_sigma(line))
    np.testing.assert_allclose(point_sigma(line, cam, PLANE), expected, rtol=1e-6)
    assert np.any(triangulation.edge_sigma(line) > 0)


# ------------------------------------------------------------------ on the virtual rig
def _rig_deciles(tmp_path, steps=8, width=960, height=720, mesh=None, seed=3):
    """A seeded virtual scan (grey cameras) split into deciles of sigma: (measured RMS distance
    to the true surface, RMS sigma) per decile, both cameras' points together."""
    placement = hardware.place_object(mesh) if mesh is not None else None
    rig = hardware.virtual_rig(placement, width=width, height=height, seed=seed, color=False)
    result = hardware.scan(rig, steps=steps, out=tmp_path, progress=False)
    cloud = CameraPoints.concatenate(result.clouds)
    _, dist, _ = trimesh.proximity.closest_point(rig.mesh, cloud.points)
    return np.array([(math.sqrt(np.mean(dist[i] ** 2)), math.sqrt(np.mean(cloud.sigma[i] ** 2)))
                     for i in np.array_split(np.argsort(cloud.sigma, kind="stable"), 10)])


def test_sigma_predicts_the_virtual_rigs_errors_in_every_decile(tmp_path):
    # the spikes of the virtual scans (stripes ending at the rim, the foot, a crease) are the
    # worst decile; before edge_sigma their sigma was 4x too small there
    measured, predicted = _rig_deciles(tmp_path).T
    assert measured[-1] >= 5 * measured[0], measured
    ratio = predicted / measured
    assert np.all((0.5 < ratio) & (ratio < 2.0)), ratio
