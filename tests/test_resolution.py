"""Resolution that cannot fail silently: the bridging condition, the measured resting radii
(against a brute-force reference), auto radii, the scan's recorded line gap and the pipeline's
warning before meshing."""
from __future__ import annotations

import doctest
import math
import warnings

import numpy as np
import pytest
import trimesh

import bpa.radii as R
from bpa import reconstruct
from bpa.app import pipeline as P
from bpa.radii import (MAX_RADIUS_FACTOR, RADIUS_STEP, ResolutionWarning, auto_radii, bridged_gap,
                       bridging_radius, normal_neighbours, normal_reach, resting_radii)
from hardware.scan_loop import STEPS_MARGIN, ScanResolution, scan_resolution
from triangulation import CameraPoints, TurntableAxis


def _circumradius(a, b, c) -> float:
    ab, ac, bc = np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b)
    twice_area = np.linalg.norm(np.cross(b - a, c - a))
    return math.inf if twice_area == 0 else ab * ac * bc / (2.0 * twice_area)


def naive_resting_radii(pts: np.ndarray) -> np.ndarray:
    """Brute force: nearest neighbour by scanning all points, then every third point."""
    out = np.full(len(pts), math.inf)
    for i, p in enumerate(pts):
        dist = np.linalg.norm(pts - p, axis=1)
        dist[i] = math.inf
        a = int(np.argmin(dist))
        u = pts[a] - p
        for j, q in enumerate(pts):
            if j in (i, a):
                continue
            v = q - p
            sine = np.linalg.norm(np.cross(u, v)) / (np.linalg.norm(u) * np.linalg.norm(v))
            if sine >= 0.5:
                out[i] = min(out[i], _circumradius(p, pts[a], q))
    return out


def _lines(gap: float, spacing: float, n_lines: int = 6, length: float = 12.0, phase: float = 0.0):
    """Parallel lines in the plane z = 0: x = k * gap, points ``spacing`` apart along y."""
    return np.array([(k * gap, y + (phase if k % 2 else 0.0), 0.0) for k in range(n_lines)
                     for y in np.arange(0.0, length, spacing)])


# ---------------------------------------------------------------- the bridging condition

@pytest.mark.parametrize("phase", [0.0, 0.1, 0.25, 0.4])
def test_bridging_radius_is_the_smallest_ball_over_any_offset_of_the_next_line(phase):
    gap, s = 2.0, 0.5
    pts = _lines(gap, s, n_lines=2, length=4.0, phase=phase * s)
    a = pts[pts[:, 0] == 0.0]
    b = pts[pts[:, 0] == gap]
    # brute force: the smallest circle through two neighbours of one line and a point of the next
    best = min(_circumradius(a[i], a[i + 1], q) for i in range(len(a) - 1) for q in b)
    assert best <= bridging_radius(gap, s) + 1e-12
    if phase == 0.0:   # the next line's points straight across: the cell's diagonal
        assert best == pytest.approx(bridging_radius(gap, s), rel=1e-12)


def test_bridged_gap_inverts_bridging_radius():
    for gap, s in ((4.0, 3.0), (0.63, 0.184), (10.0, 0.01)):
        assert bridged_gap(bridging_radius(gap, s), s) == pytest.approx(gap, rel=1e-12)
    assert bridged_gap(0.1, 0.5) == 0.0   # smaller than half the in-line spacing: nothing


def test_normal_reach_and_neighbours():
    assert normal_reach(16, 0.2) == pytest.approx(1.5)
    k = normal_neighbours(4.0, 0.2)
    assert normal_reach(k, 0.2) >= 2 * 4.0 - 0.2   # twice the gap, to rounding of k
    assert normal_neighbours(0.2, 0.2) == 16 and normal_neighbours(1e3, 0.2) == 256


@pytest.mark.parametrize("call, match", [
    (lambda: bridging_radius(0.0, 1.0), "line_gap must be a finite number > 0"),
    (lambda: bridging_radius(1.0, float("nan")), "line_spacing must be a finite number > 0"),
    (lambda: bridging_radius("1", 1.0), "line_gap must be a number"),
    (lambda: bridged_gap(-1.0, 1.0), "radius must be a finite number > 0"),
    (lambda: normal_reach(2, 1.0), "k must be an integer >= 3"),
    (lambda: normal_neighbours(1.0, 1.0, least=True), "least must be an integer >= 3"),
])
def test_bad_arguments_are_named(call, match):
    with pytest.raises((ValueError, TypeError), match=match):
        call()


# ---------------------------------------------------------------- resting radii

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_resting_radii_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    pts = rng.random((60, 3)) * [10.0, 10.0, 1.0]
    np.testing.assert_allclose(resting_radii(pts), naive_resting_radii(pts), rtol=1e-10)


def test_resting_radii_of_lines_are_the_bridging_radius():
    gap, s = 4.0, 0.5   # the next line lies 8 in-line spacings away: beyond the first 16 neighbours
    pts = _lines(gap, s, length=30.0)
    got = resting_radii(pts)
    inner = (pts[:, 1] > 5.0) & (pts[:, 1] < 25.0)   # away from the lines' ends
    np.testing.assert_allclose(got[inner], bridging_radius(gap, s), rtol=1e-9)


def test_resting_radii_of_duplicates_collinear_points_and_bad_input():
    pts = _lines(1.0, 0.25, n_lines=3, length=3.0)
    twice = np.vstack([pts, pts])
    np.testing.assert_array_equal(resting_radii(twice), np.tile(resting_radii(pts), 2))
    line = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    assert np.isinf(resting_radii(line)).all()
    with pytest.raises(ValueError, match="points"):
        resting_radii(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="points"):
        resting_radii(np.full((5, 3), np.nan))


def test_resting_radii_do_not_change_the_input():
    pts = _lines(1.0, 0.25, n_lines=3, length=3.0)
    before = pts.copy()
    resting_radii(pts)
    np.testing.assert_array_equal(pts, before)


# ---------------------------------------------------------------- auto radii

def test_auto_radii_of_an_even_sampling_is_the_papers_radius():
    g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0), [0.0]), -1).reshape(-1, 3)
    assert auto_radii(g) == (2.5,)   # d(P) = 1, r = 2.5 * 1, which bridges everything
    assert auto_radii(g, c=1.5) == (1.5,)


@pytest.mark.parametrize("gap", [3.0, 4.0, 8.0])
def test_auto_radii_of_lines_climb_to_the_bridging_radius(gap):
    s = 0.5
    pts = _lines(gap, s, length=30.0)
    radii = auto_radii(pts)
    first = 2.5 * s
    assert radii[0] == pytest.approx(first)
    ratios = np.array(radii[1:]) / np.array(radii[:-1])
    assert (ratios > 1.0).all() and (ratios <= RADIUS_STEP * (1 + 1e-12)).all()
    # up to the gap LOST_LINE_GAP_FACTOR times as wide (a lost line), measured or recorded
    assert radii[-1] == pytest.approx(bridging_radius(R.LOST_LINE_GAP_FACTOR * gap, s), rel=1e-9)
    recorded = auto_radii(pts, line_gap=gap, line_spacing=s)
    assert recorded == pytest.approx(radii, rel=1e-9)


def _lines_with_a_lost_line(gap: float = 2.0, spacing: float = 0.25, length: float = 6.0):
    """Lines ``gap`` apart in the plane z = 0 at x = 0, g, 2g, 4g, 5g, 6g: the line at 3g is
    lost (an occlusion), so that one gap is twice the recorded one. The lines beyond the lost
    one are shifted by half a spacing, so no four points lie on one circle across it."""
    xs = [k * gap for k in (0, 1, 2, 4, 5, 6)]
    return np.array([(x, y + (0.5 * spacing if x > 3 * gap else 0.0), 0.0) for x in xs
                     for y in np.arange(0.0, length, spacing)])


def test_auto_radii_from_a_recorded_gap_bridge_a_lost_line():
    gap, s = 2.0, 0.25
    pts = _lines_with_a_lost_line(gap, s)
    radii = auto_radii(pts, line_gap=gap, line_spacing=s)
    # the widest circle across the lost line: two neighbours of one line, the next line's
    # point half a spacing off, 2 g away
    across = ((2 * gap) ** 2 + (s / 2) ** 2) / (2 * (2 * gap))
    assert radii[-1] > across
    mesh = reconstruct(pts, radii, normals=np.tile([0.0, 0.0, 1.0], (len(pts), 1)))
    x = pts[mesh.faces, 0]
    spans = (x.min(axis=1) == 2 * gap) & (x.max(axis=1) == 4 * gap)
    tri = pts[mesh.faces[spans]]
    area = 0.5 * np.abs(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]).sum()
    # the strip between the lines at 2g and 4g is covered but for its two end cells
    assert area >= 2 * gap * (pts[:, 1].max() - s - pts[:, 1].min()), area


def test_auto_radii_from_a_recorded_gap_start_where_the_papers_ball_falls_short():
    s, first = 0.5, 2.5   # d = 1: the paper's ball 2.5, a gain under 10 % adds no radius
    pts = _lines(1.0, s, n_lines=3, length=3.0)   # not read: d, gap and spacing are given
    # 1.5 gaps of 3.5 need a ball of 2.64 (no more than 2.75): the paper's radius alone,
    # although a lost line (2 gaps, 3.51) would need more
    assert bridging_radius(R.OBLIQUE_GAP_FACTOR * 3.5, s) <= 1.1 * first
    assert auto_radii(pts, d=1.0, line_gap=3.5, line_spacing=s) == (first,)
    # 1.5 gaps of 3.7 need 2.79: the radii go on to bridge 2 gaps (3.71, one step of 1.48)
    radii = auto_radii(pts, d=1.0, line_gap=3.7, line_spacing=s)
    assert radii[0] == first and len(radii) == 2
    assert radii[-1] == pytest.approx(0.5 * math.hypot(2 * 3.7, s))


# A ribbed cylinder as the demo's pencil holder has it: a wall 36 mm from the axis and eight
# ribs out to 40 mm, 8 degrees wide with flanks of 0.6 degrees, scanned along vertical lines.
_WALL, _RIB, _RIB_DEG, _FLANK_DEG, _RIBS = 36.0, 40.0, 8.0, 0.6, 8


def _rib_profile(theta_deg):
    """Distance from the axis of the ribbed cylinder's surface at ``theta_deg`` (degrees)."""
    u = np.mod(theta_deg, 360.0 / _RIBS)    # a rib from 0 to _RIB_DEG
    rise = np.where(u < _RIB_DEG / 2, np.clip(u / _FLANK_DEG, 0.0, 1.0),
                    np.clip((_RIB_DEG - u) / _FLANK_DEG, 0.0, 1.0))
    return _WALL + (_RIB - _WALL) * rise


def _on_profile(theta_deg, y):
    t = np.radians(theta_deg)
    r = _rib_profile(theta_deg)
    return np.stack([r * np.cos(t), y, r * np.sin(t)], -1)


def _ribbed_line_scan(steps: int, spacing: float = 0.2, height: float = 6.0, phase: float = 1.7):
    """One vertical line per step, points ``spacing`` apart along it, with outward normals."""
    angles = phase + np.arange(steps) * 360.0 / steps
    t, y = (a.ravel() for a in np.meshgrid(angles, np.arange(0.0, height, spacing), indexing="ij"))
    pts = _on_profile(t, y)
    h = 1e-4   # the profile's tangent in the x-z plane, by central differences
    tangent = _on_profile(t + h, y) - _on_profile(t - h, y)
    normals = np.stack([tangent[:, 2], np.zeros(len(t)), -tangent[:, 0]], -1)
    return pts, normals / np.linalg.norm(normals, axis=1)[:, None], angles


def _ribbed_samples(n: int, height: float, rng):
    """``n`` points uniform over the ribbed surface's middle (by arc length, rejection)."""
    t = rng.uniform(0.0, 360.0, 40 * n)
    h = 1e-4
    length = np.linalg.norm(_on_profile(t + h, 0.0 * t) - _on_profile(t - h, 0.0 * t), axis=1)
    t = t[rng.uniform(0.0, length.max(), len(t)) < length][:n]
    return _on_profile(t, rng.uniform(0.3 * height, 0.7 * height, len(t))), t


def _chord_covered(samples, sample_angles, line_angles, tol):
    """Naive reference: whether each sample lies within ``tol`` of the chord between the lines
    on either side of it. Every triangle between two vertical lines lies in the vertical plane
    through both, so this is what any mesh with its vertices on the lines can cover here."""
    step = line_angles[1] - line_angles[0]
    k = np.floor((sample_angles - line_angles[0]) / step)
    a = _on_profile(line_angles[0] + k * step, 0.0 * k)[:, [0, 2]]
    b = _on_profile(line_angles[0] + (k + 1) * step, 0.0 * k)[:, [0, 2]]
    q = samples[:, [0, 2]]
    u = np.clip(np.einsum("ij,ij->i", q - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0.0, 1.0)
    return np.linalg.norm(q - (a + u[:, None] * (b - a)), axis=1) <= tol


@pytest.mark.parametrize("steps", [60, 90])
def test_auto_radii_cover_what_any_mesh_on_the_lines_can_on_a_ribbed_cylinder(steps):
    pts, normals, angles = _ribbed_line_scan(steps)
    gap = _RIB * math.radians(360.0 / steps)   # as a scanner records it: at the farthest points
    samples, sample_angles = _ribbed_samples(3000, 6.0, np.random.default_rng(steps))
    best = _chord_covered(samples, sample_angles, angles, 0.5)
    covered = {}
    for name, radii in (("auto", auto_radii(pts, line_gap=gap, line_spacing=0.2)),
                        ("measured", auto_radii(pts)),
                        ("to one gap", auto_radii(pts, line_gap=gap / R.LOST_LINE_GAP_FACTOR,
                                                  line_spacing=0.2))):
        mesh = reconstruct(pts, radii, normals=normals).to_trimesh(drop_unused=True)
        _, distance, _ = trimesh.proximity.closest_point(mesh, samples)
        covered[name] = np.mean(distance <= 0.5)
    # the corners between a rib and the wall hold no line: no mesh on the lines covers them
    assert 0.6 < best.mean() < 0.9
    assert covered["auto"] >= best.mean() - 0.005, (covered, best.mean())
    assert covered["measured"] >= best.mean() - 0.005, (covered, best.mean())
    # radii that only bridge the gap itself leave the flanks' triangles out
    assert covered["to one gap"] < best.mean() - 0.05, (covered, best.mean())


def test_auto_radii_stop_at_the_largest_factor():
    radii = auto_radii(np.zeros((3, 3)) + np.eye(3), d=0.1, line_gap=100.0, line_spacing=0.1)
    assert radii[0] == pytest.approx(0.25) and radii[-1] == pytest.approx(MAX_RADIUS_FACTOR * 0.25)


def test_auto_radii_bad_arguments():
    pts = _lines(1.0, 0.25, n_lines=3, length=3.0)
    with pytest.raises(ValueError, match="line_spacing is used with line_gap only"):
        auto_radii(pts, line_spacing=0.1)
    with pytest.raises(ValueError, match="c must be a finite number > 0"):
        auto_radii(pts, c=0.0)
    with pytest.raises(TypeError, match="d must be a number"):
        auto_radii(pts, d="0.1")
    with pytest.raises(ValueError, match="points all coincide"):
        auto_radii(np.ones((5, 3)))


def test_radii_docstring_examples():
    result = doctest.testmod(R, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 5


# ---------------------------------------------------------------- the scan's record

def _cylinder_scan(steps: int, radius: float = 40.0, rows: int = 50, spacing: float = 0.2,
                   angles=None):
    """One camera's cloud of a cylinder about the y axis: one line per step, one point per row."""
    angles = np.arange(steps) * 360.0 / steps if angles is None else np.asarray(angles, float)
    pts, frame, row = [], [], []
    for k, a in enumerate(np.radians(angles)):
        for j in range(rows):
            pts.append((radius * math.cos(a), j * spacing, radius * math.sin(a)))
            frame.append(k)
            row.append(j)
    pts = np.array(pts)
    n = len(pts)
    return CameraPoints(pts, np.tile([1.0, 0.0, 0.0], (n, 1)), np.zeros(n, np.int64),
                        np.array(frame), np.array(row), np.zeros(n)), angles


def test_scan_resolution_of_a_cylinder():
    cloud, angles = _cylinder_scan(90)
    res = scan_resolution([cloud], angles, TurntableAxis())
    assert res.step_deg == pytest.approx(4.0)
    assert res.line_spacing_mm == pytest.approx(0.2)
    assert res.axis_distance_mm == pytest.approx(40.0)
    assert res.line_gap_mm == pytest.approx(40.0 * math.radians(4.0))
    assert res.bridging_radius_mm == pytest.approx(bridging_radius(res.line_gap_mm, 0.2))
    assert res.normals_reach_mm == pytest.approx(1.5) and not res.normals_reach_next_line
    d = res.as_dict()
    assert d["cameras"][0]["points"] == len(cloud) and d["steps"] == 90


def test_scan_resolution_takes_the_widest_step_and_the_shifted_axis():
    cloud, angles = _cylinder_scan(4, angles=[0.0, 90.0, 100.0, 270.0])
    res = scan_resolution([cloud], angles, TurntableAxis())
    assert res.step_deg == pytest.approx(170.0)
    moved = cloud._replace(points=cloud.points + [5.0, 0.0, 0.0])
    res = scan_resolution([moved], angles, TurntableAxis(axis_point=(5.0, 0.0, 0.0)))
    assert res.axis_distance_mm == pytest.approx(40.0)
    with pytest.raises(ValueError, match="angles_deg must hold"):
        scan_resolution([cloud], [], TurntableAxis())


def test_steps_for_bridges_with_a_little_to_spare():
    cloud, angles = _cylinder_scan(60)
    res = scan_resolution([cloud], angles, TurntableAxis())
    for radius, k in ((1.0, None), (1.0, 16), (3.0, 16)):
        steps = res.steps_for(radius, k)
        reach = bridged_gap(radius, 0.2) if k is None else min(bridged_gap(radius, 0.2), normal_reach(k, 0.2))
        exact = 2 * math.pi * 40.0 / reach
        assert steps == math.ceil(STEPS_MARGIN * exact)
        for n, ok in ((steps, True), (math.floor(exact), False)):
            finer = scan_resolution([_cylinder_scan(n)[0]], _cylinder_scan(n)[1], TurntableAxis())
            bridged = finer.line_gap_mm <= bridged_gap(radius, 0.2) + 1e-9
            reached = k is None or finer.line_gap_mm <= normal_reach(k, 0.2) + 1e-9
            assert (bridged and reached) == ok, (radius, k, n)
    assert res.steps_for(0.05) is None   # smaller than half the spacing: no step count helps


# ---------------------------------------------------------------- the pipeline's check

def _resolution(gap: float, spacing: float = 0.2, steps: int = 60, k: int = 16) -> ScanResolution:
    rho = gap * steps / (2 * math.pi)
    return ScanResolution(steps=steps, step_deg=360.0 / steps, points=1000, line_spacing_mm=spacing,
                          axis_distance_mm=rho, line_gap_mm=gap, line_gap_median_mm=gap,
                          bridging_radius_mm=bridging_radius(gap, spacing), normals_k=k,
                          normals_reach_mm=normal_reach(k, spacing))


def test_resolution_check_passes_close_lines_and_names_the_steps_for_far_ones():
    ok = P.resolution_check(_resolution(0.6), 1.0)
    assert ok["warning"] is None and ok["ball_bridges"] and ok["normals_reach_next_line"]
    far = P.resolution_check(_resolution(4.0), 1.0)
    assert not far["ball_bridges"] and not far["normals_reach_next_line"]
    steps = far["steps_needed"]
    assert steps == math.ceil(STEPS_MARGIN * 60 * 4.0 / min(bridged_gap(1.0, 0.2), normal_reach(16, 0.2)))
    assert f"--steps {steps}" in far["warning"] and "4 mm apart" in far["warning"]
    # a ball that bridges, with normals that do not reach: still a warning, naming the normals
    normals_only = P.resolution_check(_resolution(1.8), 1.0)
    assert normals_only["ball_bridges"] and "16-neighbour normals reach" in normals_only["warning"]
    assert P.resolution_check(_resolution(1.8), 1.0, normals_k=64)["warning"] is None
    with pytest.raises(ValueError, match="radius must be a positive"):
        P.resolution_check(_resolution(1.8), -1.0)


def test_scan_to_mesh_warns_before_meshing_on_a_coarse_scan(monkeypatch):
    meshed = []
    real = P.reconstruct

    def spy(*args, **kwargs):
        meshed.append(len(caught))   # how many warnings had been given when meshing began
        return real(*args, **kwargs)

    monkeypatch.setattr(P, "reconstruct", spy)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = P.scan_to_mesh(steps=10, width=320, height=240, samples=500, preview=False)
    ours = [w for w in caught if issubclass(w.category, ResolutionWarning)]
    assert len(ours) == 1 and meshed == [len(caught)]
    check = res.report["resolution"]["check"]
    assert f"--steps {check['steps_needed']}" in str(ours[0].message)
    assert res.report["resolution"]["scan"]["steps"] == 10


def test_scan_to_mesh_refuses_a_bad_radius():
    with pytest.raises(ValueError, match="radius must be a positive number or 'auto'"):
        P.scan_to_mesh(steps=4, radius="big")
    with pytest.raises(ValueError, match="radius must be a positive"):
        P.scan_to_mesh(steps=4, radius=-1.0)
