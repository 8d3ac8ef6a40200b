"""Hostile and unusual files: the PLY reader, the writers, and the outputs of ``bpa reconstruct``.

Every bad file or output path gets a clear ``ValueError``/``TypeError`` or ``OSError`` subclass
naming what was wrong, before any work; nothing of the user's is overwritten or replaced.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bpa
from bpa.io import read_points, write_mesh, write_points
from naive import empty_ball_violations
from surfaces import fibonacci_sphere

REPO = Path(__file__).resolve().parents[1]


def _ascii_ply(path, n_declared, rows, extra_header=""):
    head = f"ply\nformat ascii 1.0\nelement vertex {n_declared}\nproperty float x\nproperty float y\n" \
           f"property float z\n{extra_header}end_header\n"
    path.write_text(head + "".join(rows))
    return path


def _rows(n):
    return [f"{i} {2 * i} {3 * i}\n" for i in range(n)]


# --- the PLY reader ------------------------------------------------------------------------

def test_ascii_ply_with_fewer_rows_than_declared_is_refused(tmp_path):
    path = _ascii_ply(tmp_path / "short.ply", 500, _rows(250))
    with pytest.raises(ValueError, match="declares 500 'vertex' rows, holds 250"):
        read_points(path)


def test_ply_with_a_negative_count_is_refused(tmp_path):
    path = _ascii_ply(tmp_path / "neg.ply", -5, _rows(3))
    with pytest.raises(ValueError, match="element 'vertex' count -5"):
        read_points(path)


def test_ascii_ply_blank_lines_are_skipped_not_taken_as_rows(tmp_path):
    rows = _rows(6)
    path = _ascii_ply(tmp_path / "blank.ply", 6, rows[:2] + ["\n", "   \n"] + rows[2:])
    pts = read_points(path).points
    assert pts.shape == (6, 3) and pts[:, 0].tolist() == [0, 1, 2, 3, 4, 5]


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_ply_declaring_more_rows_than_the_file_can_hold_is_refused_before_allocating(tmp_path, fmt):
    path = tmp_path / "huge.ply"
    path.write_bytes(f"ply\nformat {fmt} 1.0\nelement vertex 100000000000000\nproperty double x\n"
                     "property double y\nproperty double z\nend_header\n".encode() + b"0 0 0\n" * 4)
    with pytest.raises(ValueError, match="declares 100000000000000 'vertex' rows"):
        read_points(path)


def test_binary_ply_face_index_out_of_range_is_refused(tmp_path):
    path = tmp_path / "m.ply"
    write_mesh(path, np.eye(3), [[0, 1, 2]])
    data = path.read_bytes().replace(b"element face 1", b"element face 1")
    # corrupt the last face index (int32 little-endian at the end of the file)
    path.write_bytes(data[:-4] + np.int32(7).tobytes())
    with pytest.raises(ValueError, match="face index 7 is not below the 3 vertices"):
        read_points(path)


@pytest.mark.parametrize("name", ["cloud.pcd", "cloud"])
def test_unknown_input_suffix_names_the_supported_ones(tmp_path, name):
    path = tmp_path / name
    path.write_text("0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(ValueError, match=r"unsupported point file suffix .*\.ply.*\.xyz"):
        read_points(path)


def test_corrupt_mesh_file_is_a_value_error(tmp_path):
    path = tmp_path / "bad.stl"
    path.write_bytes(b"\x00\x01garbage" * 7)
    with pytest.raises(ValueError, match=r"bad\.stl'"):
        read_points(path)


# --- the writers ---------------------------------------------------------------------------

def test_write_points_refuses_int64_properties_outside_32_bits(tmp_path):
    pts = np.zeros((3, 3))
    with pytest.raises(ValueError, match="property 'id'.*outside the int32 range"):
        write_points(tmp_path / "a.ply", pts, properties={"id": np.array([0, 1, 2**31 + 5])})
    assert not (tmp_path / "a.ply").exists()
    write_points(tmp_path / "b.ply", pts, properties={"id": np.array([0, -1, 2**31 - 1])})
    assert read_points(tmp_path / "b.ply").properties["id"].tolist() == [0, -1, 2**31 - 1]


def test_write_points_writes_float16_as_float_and_refuses_strings(tmp_path):
    pts = np.zeros((3, 3))
    half = np.array([0.5, 1.25, -2.0], dtype=np.float16)
    write_points(tmp_path / "h.ply", pts, properties={"w": half})
    got = read_points(tmp_path / "h.ply").properties["w"]
    assert got.dtype == np.float32 and got.tolist() == [0.5, 1.25, -2.0]
    with pytest.raises(TypeError, match="property 'label' has dtype <U1"):
        write_points(tmp_path / "s.ply", pts, properties={"label": np.array(["a", "b", "c"])})
    with pytest.raises(TypeError, match="property 'z2' has dtype complex128"):
        write_points(tmp_path / "c.ply", pts, properties={"z2": np.ones(3, complex)})
    with pytest.raises(ValueError, match="property name 'x' clashes"):
        write_points(tmp_path / "x.ply", pts, properties={"x": np.ones(3)})
    with pytest.raises(ValueError, match="property name 'a b' is not a PLY name"):
        write_points(tmp_path / "ab.ply", pts, properties={"a b": np.ones(3)})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.ply"]


@pytest.mark.parametrize("bad", [99, -1])
def test_write_mesh_refuses_face_indices_outside_the_vertices(tmp_path, bad):
    verts = np.random.default_rng(0).random((10, 3))
    with pytest.raises(ValueError, match=f"faces hold vertex index {bad}, not in 0..9"):
        write_mesh(tmp_path / "m.ply", verts, [[0, 1, 2], [3, 4, bad]])
    assert not (tmp_path / "m.ply").exists()


def test_write_mesh_refuses_an_unknown_suffix_before_writing(tmp_path):
    with pytest.raises(ValueError, match=r"unknown mesh format 'pcd'.*\.ply"):
        write_mesh(tmp_path / "m.pcd", np.eye(3), [[0, 1, 2]])
    assert list(tmp_path.iterdir()) == []


def test_force_onto_a_symlink_writes_through_it_and_keeps_the_link(tmp_path):
    target = tmp_path / "real" / "mesh.ply"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "link.ply"
    link.symlink_to(target)
    write_mesh(link, np.eye(3), [[0, 1, 2]], force=True)
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert read_points(target).faces.tolist() == [[0, 1, 2]]
    pts_link = tmp_path / "pts.ply"
    pts_link.symlink_to(target)
    write_points(pts_link, np.ones((4, 3)), force=True)
    assert pts_link.is_symlink() and read_points(target).points.shape == (4, 3)
    assert sorted(p.name for p in target.parent.iterdir()) == ["mesh.ply"]


# --- bpa reconstruct's outputs -------------------------------------------------------------

def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "bpa.app.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.fixture
def cloud_file(tmp_path):
    pts, nrm = fibonacci_sphere(300)
    return write_points(tmp_path / "in.ply", pts, nrm)


def test_reconstruct_refuses_stats_onto_the_mesh_output(tmp_path, cloud_file):
    out = tmp_path / "m.ply"
    res = _cli("reconstruct", str(cloud_file), "-o", str(out), "--stats", str(out), cwd=tmp_path)
    assert res.returncode != 0 and "--stats and -o name the same file" in res.stderr
    assert "Traceback" not in res.stderr and not out.exists()


@pytest.mark.parametrize("name", ["m.pcd", "mesh"])
def test_reconstruct_refuses_an_unknown_output_suffix_before_any_work(tmp_path, cloud_file, name):
    res = _cli("reconstruct", str(cloud_file), "-o", str(tmp_path / name), cwd=tmp_path)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert "unknown mesh format" in res.stderr and ".ply" in res.stderr
    assert not (tmp_path / name).exists()


def test_reconstruct_refuses_an_unknown_input_suffix(tmp_path):
    src = tmp_path / "cloud.pcd"
    src.write_text("0 0 0\n")
    res = _cli("reconstruct", str(src), "-o", str(tmp_path / "m.ply"), cwd=tmp_path)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert "unsupported point file suffix" in res.stderr


def test_reconstruct_of_coincident_points_reports_without_timings(tmp_path):
    src = write_points(tmp_path / "same.ply", np.ones((20, 3)))
    out, stats = tmp_path / "m.ply", tmp_path / "s.json"
    res = _cli("reconstruct", str(src), "-o", str(out), "--stats", str(stats), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr and "20 points -> 0 faces" in res.stderr
    assert out.exists() and "radii" in json.loads(stats.read_text())


# --- bpa.audit: as exact as the algorithm it judges ----------------------------------------

def _exact_bad_faces(points, faces, radius, which, rtol=1e-7, no_ball_rtol=1e-9):
    """Faces among ``which`` without an empty ball, at 100 digits (mpmath): an independent check.

    The ball of ``radius`` through the face, on its normal side (the circumsphere where the
    circumradius lies in (r, r·sqrt(1 + no_ball_rtol)]), holds another input point when
    |p - c|² < r²(1 - rtol); a face has no ball when degenerate or when ρ² > r²(1 + no_ball_rtol).
    """
    mpmath = pytest.importorskip("mpmath")
    mp = mpmath.mp
    mp.dps = 100
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(faces),))
    bad = set()
    for f in which:
        a, b, c = ([mpmath.mpf(float(x)) for x in points[faces[f, k]]] for k in range(3))
        r2 = mpmath.mpf(float(radius[f])) ** 2
        u = [b[i] - a[i] for i in range(3)]
        v = [c[i] - a[i] for i in range(3)]
        n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
        nn = sum(x * x for x in n)
        if nn == 0:
            bad.add(int(f))
            continue
        uu, vv = sum(x * x for x in u), sum(x * x for x in v)
        nxu = [n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]]
        vxn = [v[1] * n[2] - v[2] * n[1], v[2] * n[0] - v[0] * n[2], v[0] * n[1] - v[1] * n[0]]
        o = [(vv * nxu[i] + uu * vxn[i]) / (2 * nn) for i in range(3)]
        rho2 = sum(x * x for x in o)
        if rho2 > r2 * (1 + mpmath.mpf(no_ball_rtol)):
            bad.add(int(f))
            continue
        h = mpmath.sqrt(max(r2 - rho2, 0)) / mpmath.sqrt(nn)
        centre = [a[i] + o[i] + h * n[i] for i in range(3)]
        near = np.flatnonzero(((points - points[faces[f, 0]]) ** 2).sum(1) <= 9 * float(radius[f]) ** 2)
        lim = r2 * (1 - mpmath.mpf(rtol))
        for p in set(near.tolist()) - set(faces[f].tolist()):
            if sum((mpmath.mpf(float(points[p, i])) - centre[i]) ** 2 for i in range(3)) < lim:
                bad.add(int(f))
                break
    return bad


def _audit_agrees_with_exact(points, faces, radius, extra=()):
    """bpa.audit on every face; checked against the 100-digit reference on the faces it flags,
    the faces the float brute force flags, ``extra`` and 150 random others."""
    from bpa.audit import faces_with_nonempty_ball
    got = set(np.flatnonzero(faces_with_nonempty_ball(points, faces, radius)).tolist())
    float_flags = set(empty_ball_violations(points, faces, float(np.max(radius))).tolist()) \
        if np.ndim(radius) == 0 else set()
    rng = np.random.default_rng(0)
    which = sorted(got | set(list(float_flags)[:150]) | set(extra)
                   | set(rng.choice(len(faces), min(150, len(faces)), replace=False).tolist()))
    exact = _exact_bad_faces(points, faces, radius, which)
    assert got & set(which) == exact, (sorted(got - exact)[:10], sorted(exact - got)[:10])
    return got, exact, float_flags


def test_audit_raises_no_false_alarm_far_from_the_origin():
    pts, nrm = fibonacci_sphere(1500)
    points = pts * 1e-3 + 1e8
    mesh = bpa.reconstruct(points, normals=nrm)
    r = mesh.stats.radii[0]
    _audit_agrees_with_exact(points, mesh.faces, r)


def test_audit_finds_a_point_pushed_into_balls_far_from_the_origin():
    pts, nrm = fibonacci_sphere(1500)
    mesh = bpa.reconstruct(pts, normals=nrm)
    points = pts * 1e-3 + 1e8
    points[0] = (pts[0] * 0.97) * 1e-3 + 1e8
    r = mesh.stats.radii[0] * 1e-3
    near = np.linalg.norm(pts[mesh.faces[:, 0]] - pts[0], axis=1) < 3 * mesh.stats.radii[0]
    got, exact, _ = _audit_agrees_with_exact(points, mesh.faces, r, extra=np.flatnonzero(near))
    assert len(exact) > 0


def test_audit_raises_no_false_alarm_on_slivers():
    pts, nrm = fibonacci_sphere(2000)
    rng = np.random.default_rng(1)
    points = np.vstack([pts, pts[:500] + rng.normal(scale=1e-12, size=(500, 3))])
    normals = np.vstack([nrm, nrm[:500]])
    mesh = bpa.reconstruct(points, normals=normals)
    _audit_agrees_with_exact(points, mesh.faces, mesh.face_radius)


def test_audit_decides_ties_and_degenerate_faces_exactly():
    from bpa.audit import empty_ball_check, faces_with_nonempty_ball
    # a unit square's corners lie on every ball through three of them: a tie, not a violation;
    # a copy of a vertex under another index lies on the sphere; a point just inside counts
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 0, 0]], dtype=np.float64) + 1e12
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 1, 1], [0, 1, 4]])
    assert faces_with_nonempty_ball(sq, faces, 1.0).tolist() == [False, False, True, True]
    assert empty_ball_check(sq, faces[:2], 0.7072, sample=10)["violations"] == 0
    assert empty_ball_check(sq, faces[:2], 0.7)["no_ball"] == 2
    inner = np.vstack([sq, [[1e12 + 0.5, 1e12 + 0.5, 1e12 + 1e-4]]])
    assert faces_with_nonempty_ball(inner, faces[:2], 0.7072).tolist() == [True, True]
    with pytest.raises(ValueError, match="radius must be finite and > 0"):
        faces_with_nonempty_ball(sq, faces, 0.0)


@pytest.mark.parametrize("offset", [0.0, 1e8, 1e13])
def test_audit_matches_the_exact_reference_on_random_faces(offset):
    from bpa.audit import faces_with_nonempty_ball
    rng = np.random.default_rng(int(offset) % 97)
    points = rng.random((60, 3)) * max(1e-2, offset * 1e-12) + offset   # thousands of ulps wide
    faces = np.array([rng.choice(60, 3, replace=False) for _ in range(300)])
    a, b, c = (points[faces[:, k]] - points[faces[:, 0]] for k in range(3))
    rho = np.linalg.norm(b, axis=1) * np.linalg.norm(c, axis=1) * np.linalg.norm(b - c, axis=1) \
        / (2 * np.linalg.norm(np.cross(b, c), axis=1))
    rho = np.where(np.isfinite(rho) & (rho > 0), rho, 1.0)   # degenerate: no ball of any radius
    # radii around the circumradius (no ball, the circumsphere itself, small caps) and larger
    radius = rho * rng.choice([1 - 1e-12, 1 + 1e-12, 1.01, 1.5, 4.0], size=len(faces))
    got = set(np.flatnonzero(faces_with_nonempty_ball(points, faces, radius)).tolist())
    assert got == _exact_bad_faces(points, faces, radius, range(len(faces)))
