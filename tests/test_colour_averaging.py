"""Colours through averaging.average_clouds: linear-light means weighted by incidence, invalid
colours left out, geometry untouched bit for bit, and the Dask twin identical to the serial call."""
from __future__ import annotations

import math

import numpy as np
import pytest

import averaging
from averaging import average_clouds
from bpa.samples import sample_cloud

METHODS = ("match", "pairs", "grid")


def naive_decode(code):
    c = code / 255.0
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def naive_encode(linear):
    v = min(max(linear, 0.0), 1.0)
    s = 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055
    return int(math.floor(s * 255.0 + 0.5))


def naive_colour_means(colours, valid, normals, view_dirs, inverse, m):
    """Per output, point by point with dictionaries: the |cos|-weighted mean in linear light."""
    members = {}
    for i in range(len(colours)):
        for j, o in enumerate(inverse[i]):
            if colours[i] is None or not valid[i][j]:
                continue
            if normals is None or view_dirs is None:
                w = 1.0
            else:
                n, v = normals[i][j], view_dirs[i][j]
                w = abs(float(np.dot(n, v))) / (np.linalg.norm(n) * np.linalg.norm(v))
            members.setdefault(int(o), []).append((w, [naive_decode(int(c)) for c in colours[i][j]]))
    out = np.zeros((m, 3), np.uint8)
    ok = np.zeros(m, bool)
    for o, ms in members.items():
        total = sum(w for w, _ in ms)
        if total > 0:
            mean = [sum(w * lin[c] for w, lin in ms) / total for c in range(3)]
        else:
            mean = [sum(lin[c] for _, lin in ms) / len(ms) for c in range(3)]
        out[o] = [naive_encode(x) for x in mean]
        ok[o] = True
    return out, ok


@pytest.fixture(scope="module")
def two_cameras():
    """Two noisy samplings of the bunny with normals, colours, some invalid, and view directions."""
    rng = np.random.default_rng(15)
    clouds, normals, colours, valid, views = [], [], [], [], []
    centres = [np.array([0.5, 0.0, 0.3]), np.array([-0.5, 0.0, 0.3])]
    for seed, n in ((1, 3000), (2, 2500)):
        p, q = sample_cloud("bunny", n, seed=seed)
        d = 1e-3
        clouds.append(p + rng.normal(scale=d, size=p.shape))
        normals.append(q)
        colours.append(rng.integers(0, 256, (n, 3)).astype(np.uint8))
        valid.append(rng.random(n) > 0.1)
        views.append(clouds[-1] - centres[len(views)])
    return clouds, normals, colours, valid, views


def test_a_filtered_camera_and_a_clear_one_average_in_linear_light_weighted_by_incidence():
    # One surface point, its normal along +z. Camera 1 sees it at 60 degrees from the normal
    # (|cos| = 0.5), camera 2 through a magenta filter squarely (|cos| = 1).
    point = np.array([[0.0, 0.0, 0.0]])
    normal = np.array([[0.0, 0.0, 1.0]])
    seen_clear = np.array([[200, 160, 40]], np.uint8)
    filter_transmission = np.array([0.9, 0.2, 0.7])
    filtered = np.array([[naive_encode(naive_decode(c) * t)
                          for c, t in zip(seen_clear[0], filter_transmission)]], np.uint8)
    view1 = np.array([[math.sin(math.pi / 3), 0.0, -math.cos(math.pi / 3)]]) * 7.0
    view2 = np.array([[0.0, 0.0, -2.0]])
    for method in METHODS:
        out = average_clouds([point, point + 1e-9], normals=[normal, normal],
                             colors=[seen_clear, filtered], view_dirs=[view1, view2],
                             region_size=0.01, method=method)
        assert len(out.points) == 1 and out.merged.all()
        lin1 = np.array([naive_decode(int(c)) for c in seen_clear[0]])
        lin2 = np.array([naive_decode(int(c)) for c in filtered[0]])
        expected = [naive_encode(x) for x in (0.5 * lin1 + 1.0 * lin2) / 1.5]
        assert out.colors[0].tolist() == expected
        srgb_mean = np.rint((0.5 * seen_clear[0] + 1.0 * filtered[0].astype(float)) / 1.5)
        assert np.abs(out.colors[0].astype(int) - srgb_mean).max() >= 3   # not the sRGB mean
        assert out.color_valid.tolist() == [True]


def test_equal_weights_without_view_dirs_and_without_normals():
    point = np.array([[0.0, 0.0, 0.0]])
    black, white = np.array([[0, 0, 0]], np.uint8), np.array([[255, 255, 255]], np.uint8)
    out = average_clouds([point, point], colors=[black, white], region_size=0.01)
    assert out.colors.tolist() == [[188, 188, 188]]          # linear 0.5, not sRGB 128
    # view_dirs without normals: checked, and the weights stay equal
    out = average_clouds([point, point], colors=[black, white], region_size=0.01,
                         view_dirs=[[1.0, 0, 0], [0, 0, 1.0]])
    assert out.colors.tolist() == [[188, 188, 188]]


def test_members_seen_edge_on_by_every_camera_take_the_plain_mean():
    point = np.array([[0.0, 0.0, 0.0]])
    normal = np.array([[0.0, 0.0, 1.0]])
    out = average_clouds([point, point], normals=[normal, normal],
                         colors=[np.array([[0, 0, 0]], np.uint8), np.array([[255, 0, 0]], np.uint8)],
                         view_dirs=[[1.0, 0, 0], [0, 1.0, 0]], region_size=0.01)
    assert out.colors.tolist() == [[188, 0, 0]]


@pytest.mark.parametrize("method", METHODS)
def test_matches_the_naive_reference_on_two_coloured_scans(two_cameras, method):
    clouds, normals, colours, valid, views = two_cameras
    out = average_clouds(clouds, normals=normals, colors=colours, color_valid=valid,
                         view_dirs=views, method=method)
    expected, ok = naive_colour_means(colours, valid, normals, views, out.inverse, len(out.points))
    np.testing.assert_array_equal(out.color_valid, ok)
    np.testing.assert_array_equal(out.colors, expected)
    assert out.colors.dtype == np.uint8 and out.colors.shape == (len(out.points), 3)
    assert 0 < np.count_nonzero(~out.color_valid) < len(out.points)
    assert (out.colors[~out.color_valid] == 0).all()
    # and the weights matter: equal weights give other colours for many merged points
    flat = average_clouds(clouds, normals=normals, colors=colours, color_valid=valid,
                          method=method)
    assert np.count_nonzero((flat.colors != out.colors).any(axis=1)) > 0.1 * out.merged.sum()


@pytest.mark.parametrize("with_normals", [True, False])
@pytest.mark.parametrize("method", METHODS)
def test_colours_leave_points_normals_counts_and_inverse_bit_identical(two_cameras, method,
                                                                      with_normals):
    clouds, normals, colours, valid, views = two_cameras
    normals = normals if with_normals else None
    plain = average_clouds(clouds, normals=normals, method=method)
    coloured = average_clouds(clouds, normals=normals, colors=colours, color_valid=valid,
                              view_dirs=views, method=method)
    assert plain.colors is None and plain.color_valid is None
    assert coloured.colors is not None
    np.testing.assert_array_equal(coloured.points, plain.points)
    if with_normals:
        np.testing.assert_array_equal(coloured.normals, plain.normals)
    else:
        assert coloured.normals is None and plain.normals is None
    np.testing.assert_array_equal(coloured.counts, plain.counts)
    for a, b in zip(coloured.inverse, plain.inverse):
        np.testing.assert_array_equal(a, b)
    assert coloured.d_measured == plain.d_measured


@pytest.mark.parametrize("method", METHODS)
def test_colours_do_not_depend_on_the_order_of_the_points(two_cameras, method):
    clouds, normals, colours, valid, views = two_cameras
    ref = average_clouds(clouds, normals=normals, colors=colours, color_valid=valid,
                         view_dirs=views, method=method)
    rng = np.random.default_rng(4)
    perms = [rng.permutation(len(c)) for c in clouds]
    got = average_clouds([c[p] for c, p in zip(clouds, perms)],
                         normals=[q[p] for q, p in zip(normals, perms)],
                         colors=[c[p] for c, p in zip(colours, perms)],
                         color_valid=[v[p] for v, p in zip(valid, perms)],
                         view_dirs=[v[p] for v, p in zip(views, perms)], method=method)
    np.testing.assert_array_equal(got.points, ref.points)
    np.testing.assert_array_equal(got.colors, ref.colors)
    np.testing.assert_array_equal(got.color_valid, ref.color_valid)


def test_a_cloud_without_colour_and_invalid_colours_give_uncoloured_outputs():
    a = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    red = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    out = average_clouds([a, a + 0.01], colors=[red, None], color_valid=[[True, False, True], None],
                         region_size=0.5)
    assert out.color_valid.tolist() == [True, False, True]
    assert out.colors.tolist() == [[255, 0, 0], [0, 0, 0], [0, 0, 255]]
    # a cloud seen by the uncoloured camera only: its output has no colour
    lone = np.array([[5.0, 5, 5]])
    out = average_clouds([a, np.vstack([a, lone])], colors=[red, None], region_size=0.5)
    assert out.color_valid.sum() == 3 and not out.color_valid[out.inverse[1][3]]
    assert average_clouds([a, a], colors=[None, None]).colors is None


def test_float_colours_average_like_their_8_bit_codes():
    a = np.array([[0.0, 0, 0], [1, 0, 0]])
    codes = np.array([[10, 20, 30], [250, 128, 0]], np.uint8)
    other = np.array([[90, 0, 255], [3, 4, 5]], np.uint8)
    by_code = average_clouds([a, a], colors=[codes, other], region_size=0.5)
    by_float = average_clouds([a, a], colors=[codes / 255.0, other / 255.0], region_size=0.5)
    np.testing.assert_array_equal(by_code.colors, by_float.colors)


def test_the_callers_colours_are_not_modified(two_cameras):
    clouds, normals, colours, valid, views = two_cameras
    before = [c.copy() for c in colours], [v.copy() for v in valid], [v.copy() for v in views]
    average_clouds(clouds, normals=normals, colors=colours, color_valid=valid, view_dirs=views)
    for a, b in zip(before, (colours, valid, views)):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


P = np.array([[0.0, 0, 0], [1, 0, 0]])
RGB = np.zeros((2, 3), np.uint8)


@pytest.mark.parametrize("kwargs, error, match", [
    ({"colors": RGB}, ValueError, r"colors must be a sequence .*wrap a single cloud's array"),
    ({"colors": [RGB]}, ValueError, r"colors has 1 entries but there are 2 clouds"),
    ({"colors": [RGB, RGB[:1]]}, ValueError, r"colors\[1\] must have shape \(2, 3\)"),
    ({"colors": [RGB, RGB + 1.5]}, ValueError, r"colors\[1\] as floats must lie in \[0, 1\]"),
    ({"colors": [RGB, RGB.astype(int) - 1]}, ValueError, r"colors\[1\] as integers must lie in"),
    ({"colors": [RGB, np.full((2, 3), np.nan)]}, ValueError, r"colors\[1\] holds NaN"),
    ({"colors": [RGB, np.full((2, 3), "a")]}, TypeError, r"colors\[1\] must hold integers"),
    ({"colors": [[[1, 2, 3], [1, 2]], RGB]}, ValueError, r"colors\[0\] must be an \(2, 3\) array"),
    ({"color_valid": [None, None]}, ValueError, r"color_valid needs colors"),
    ({"colors": [RGB, None], "color_valid": [None, [True, True]]}, ValueError,
     r"color_valid\[1\] is given but colors\[1\] is None"),
    ({"colors": [RGB, RGB], "color_valid": [[1, 0], None]}, TypeError,
     r"color_valid\[0\] must be a bool array"),
    ({"colors": [RGB, RGB], "color_valid": [[True], None]}, ValueError,
     r"color_valid\[0\] must have shape \(2,\)"),
    ({"view_dirs": [[1.0, 0, 0]]}, ValueError, r"view_dirs has 1 entries"),
    ({"view_dirs": [[1.0, 0, 0], [[1.0, 0, 0], [1.0]]]}, ValueError,
     r"view_dirs\[1\] must be a \(3,\) or \(2, 3\) array"),
    ({"view_dirs": [[1.0, 0, 0], None]}, ValueError, r"view_dirs\[1\] is None"),
    ({"view_dirs": [[1.0, 0, 0], [0.0, 0, 0]]}, ValueError, r"view_dirs\[1\] contains zero-length"),
    ({"view_dirs": [[1.0, 0, 0], [[1.0, 0]]]}, ValueError, r"view_dirs\[1\] must have shape \(3,\)"),
    ({"view_dirs": [[1.0, 0, np.inf], [1.0, 0, 0]]}, ValueError, r"view_dirs\[0\] contains NaN"),
    ({"view_dirs": [[True, False, False], [1.0, 0, 0]]}, TypeError,
     r"view_dirs\[0\] must hold real numbers"),
])
def test_bad_colour_arguments_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        average_clouds([P, P], **kwargs)


def test_the_docstring_example_runs():
    import doctest

    import averaging.merge
    result = doctest.testmod(averaging.merge, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted >= 4


# ------------------------------------------------------------------------------ on Dask


@pytest.mark.parametrize("method", METHODS)
def test_the_dask_twin_gives_the_same_colours_bit_for_bit(client, two_cameras, method):
    import averaging.distributed as dav

    clouds, normals, colours, valid, views = two_cameras
    ref = average_clouds(clouds, normals=normals, colors=colours, color_valid=valid,
                         view_dirs=views, method=method)
    got = dav.average_clouds(clouds, normals=normals, colors=colours, color_valid=valid,
                             view_dirs=views, method=method, client=client, tiles=3)
    np.testing.assert_array_equal(got.points, ref.points)
    np.testing.assert_array_equal(got.counts, ref.counts)
    np.testing.assert_array_equal(got.colors, ref.colors)
    np.testing.assert_array_equal(got.color_valid, ref.color_valid)
    plain = dav.average_clouds(clouds, normals=normals, method=method, client=client, tiles=3)
    assert plain.colors is None
    np.testing.assert_array_equal(plain.points, ref.points)


def test_the_dask_twin_checks_colours_before_starting_a_cluster():
    import averaging.distributed as dav

    with pytest.raises(ValueError, match=r"colors\[0\] must have shape \(2, 3\)"):
        dav.average_clouds([P, P], colors=[RGB[:1], RGB], client=object())


def test_averaging_exports_nothing_new_but_the_fields():
    assert "colors" in averaging.AveragedCloud.__dataclass_fields__
    assert "color_valid" in averaging.AveragedCloud.__dataclass_fields__


@pytest.mark.parametrize("method", METHODS)
def test_every_output_colour_lies_between_its_members_colours(two_cameras, method):
    """A weighted mean in linear light, encoded by a monotonic curve, lies channel by channel
    within the range of the members' valid sRGB codes (brute force over the index map)."""
    clouds, normals, colours, valid, views = two_cameras
    out = average_clouds(clouds, normals=normals, colors=colours, color_valid=valid,
                         view_dirs=views, method=method)
    lo = np.full((len(out.points), 3), 255)
    hi = np.zeros((len(out.points), 3), dtype=int)
    for c, v, inv in zip(colours, valid, out.inverse):
        np.minimum.at(lo, inv[v], c[v].astype(int))
        np.maximum.at(hi, inv[v], c[v].astype(int))
    got = out.colors[out.color_valid].astype(int)
    assert (got >= lo[out.color_valid]).all() and (got <= hi[out.color_valid]).all()


def test_weights_do_not_depend_on_the_lengths_of_normals_and_view_dirs(two_cameras):
    clouds, normals, colours, valid, views = two_cameras
    ref = average_clouds(clouds, normals=normals, colors=colours, view_dirs=views)
    huge = average_clouds(clouds, normals=[q * 1e300 for q in normals], colors=colours,
                          view_dirs=[v * 1e300 for v in views])
    tiny = average_clouds(clouds, normals=normals, colors=colours,
                          view_dirs=[v * 1e-300 for v in views])
    np.testing.assert_array_equal(huge.colors, ref.colors)
    np.testing.assert_array_equal(tiny.colors, ref.colors)
