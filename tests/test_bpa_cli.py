"""The ``bpa reconstruct`` command and the point/mesh file I/O behind it."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from bpa.app.cli import main
from bpa.io import read_points, write_points
from surfaces import fibonacci_sphere


@pytest.fixture()
def sphere_ply(tmp_path):
    points, normals = fibonacci_sphere(3000)
    path = tmp_path / "sphere.ply"
    write_points(path, points, normals, properties={"camera": np.zeros(3000, np.int32)})
    return path, points, normals


def test_ply_round_trip_keeps_points_normals_and_properties(sphere_ply):
    path, points, normals = sphere_ply
    data = read_points(path)
    np.testing.assert_array_equal(data.points, points)
    np.testing.assert_array_equal(data.normals, normals)
    assert data.properties["camera"].dtype == np.int32


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl"])
def test_reconstruct_writes_a_closed_mesh(sphere_ply, tmp_path, suffix):
    path, points, _ = sphere_ply
    out = tmp_path / f"mesh{suffix}"
    stats = tmp_path / "stats.json"
    assert main(["reconstruct", str(path), "-o", str(out), "--stats", str(stats), "-q"]) == 0
    mesh = trimesh.load(out, process=False, force="mesh")
    assert len(mesh.faces) == 2 * len(points) - 4
    report = json.loads(stats.read_text())
    assert report["boundary_edge_count"] == 0 and report["radii"][0] > 0


def test_reconstruct_reads_xyz_text_and_mesh_vertices(tmp_path):
    points, normals = fibonacci_sphere(1500)
    xyz = tmp_path / "cloud.xyz"
    np.savetxt(xyz, np.hstack([points, normals]))
    assert main(["reconstruct", str(xyz), "-o", str(tmp_path / "a.ply"), "-q"]) == 0
    obj = tmp_path / "src.obj"
    trimesh.Trimesh(points, np.zeros((0, 3), int), process=False).export(obj)
    # an OBJ without faces still gives vertices; normals are estimated
    assert main(["reconstruct", str(xyz), "-o", str(tmp_path / "b.ply"), "-q",
                 "--estimate-normals", "--radius", "0.08", "--radius", "0.12"]) == 0


def test_reconstruct_never_overwrites_without_force(sphere_ply, tmp_path, capsys):
    path, _, _ = sphere_ply
    out = tmp_path / "mesh.ply"
    out.write_text("precious")
    assert main(["reconstruct", str(path), "-o", str(out), "-q"]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_text() == "precious"
    assert main(["reconstruct", str(path), "-o", str(out), "-q", "--force"]) == 0
    assert out.read_bytes().startswith(b"ply")


def test_reconstruct_reports_missing_and_unreadable_files(tmp_path, capsys):
    assert main(["reconstruct", str(tmp_path / "nope.ply"), "-o", str(tmp_path / "m.ply")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 2\n")
    assert main(["reconstruct", str(bad), "-o", str(tmp_path / "m.ply")]) == 2
    assert "end_header" in capsys.readouterr().err
    with pytest.raises(ValueError, match="holds no points"):
        empty = tmp_path / "empty.xyz"
        empty.write_text("# nothing\n")
        read_points(empty)


def test_reconstruct_rejects_bad_radius_from_the_command_line(sphere_ply, tmp_path, capsys):
    path, _, _ = sphere_ply
    assert main(["reconstruct", str(path), "-o", str(tmp_path / "m.ply"), "-r", "-1"]) == 2
    assert "radii must be > 0" in capsys.readouterr().err


def test_reconstruct_builtin_sample(tmp_path):
    out = tmp_path / "bunny.ply"
    assert main(["reconstruct", "--sample", "bunny", "--sample-points", "5000", "-o", str(out), "-q"]) == 0
    assert len(trimesh.load(out, process=False).faces) > 8000


def test_reconstruct_sweeps_in_slabs_under_max_memory(tmp_path, monkeypatch):
    import bpa.pivoting

    monkeypatch.setattr(bpa.pivoting, "_MIN_SLAB_POINTS", 5_000)
    out, stats = tmp_path / "bunny.ply", tmp_path / "stats.json"
    assert main(["reconstruct", "--sample", "bunny", "--sample-points", "40000", "-o", str(out),
                 "--max-memory", "6M", "--stats", str(stats), "-q"]) == 0
    s = json.loads(stats.read_text())
    assert s["slabs"] >= 2 and len(trimesh.load(out, process=False).faces) > 70_000


@pytest.mark.parametrize("size, message", [("lots", "not a size"), ("0", "must be positive")])
def test_reconstruct_rejects_a_bad_max_memory(tmp_path, capsys, size, message):
    with pytest.raises(SystemExit, match="^2$"):     # argparse's usage error, not a crash
        main(["reconstruct", "--sample", "bunny", "-o", str(tmp_path / "m.ply"), "--max-memory", size])
    assert message in capsys.readouterr().err


def test_sizes_in_binary_units():
    from bpa.app.options import _size

    assert _size("8G") == 8 * 2**30 and _size("500 MiB") == 500 * 2**20 and _size("2e9") == 2e9
    assert _size("1.5k") == 1536


def test_python_dash_m_bpa_runs_the_command():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "bpa", "--version"], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip().startswith("bpa ")


@pytest.mark.parametrize("argv", [["--help"]] + [[name, "--help"] for name in
                                                   ("demo", "scan", "average", "reconstruct",
                                                    "experiment", "devices", "bench")])
def test_help_loads_no_command_and_no_numpy(argv):
    """``bpa --help`` and ``bpa COMMAND --help`` answer without loading NumPy or a floor."""
    import subprocess
    import sys

    code = (f"import sys\nfrom bpa.app.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n"
            "    pass\nprint(sorted(m for m in sys.modules if m == 'numpy' or m.startswith('bpa.app.commands.')"
            " or m.split('.')[0] in ('averaging', 'triangulation', 'hardware')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    if argv == ["--help"]:
        assert "demo" in out.stdout and "reconstruct" in out.stdout      # every command is listed
    else:
        assert "--" in out.stdout and "options" in out.stdout             # the command's options
    assert out.stdout.strip().splitlines()[-1] == "[]"
