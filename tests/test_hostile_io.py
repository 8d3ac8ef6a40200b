"""Hostile and unusual files: the PLY reader, the writers, and the outputs of ``bpa reconstruct``.

Every bad file or output path gets a clear ``ValueError``/``TypeError`` or ``OSError`` subclass
naming what was wrong, before any work; nothing of the user's is overwritten or replaced.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from fractions import Fraction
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
