"""Bad arguments and numeric limits: every one gets a clear error naming the argument, before any
work or allocation, or a documented meaning; valid input keeps its exact result."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import bpa
from averaging import average_clouds, average_minimum_distance
from bpa.app.cli import main


def _cloud(n=400, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


# ------------------------------------------------------------------ CLI: sizes and counts

def _limited(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter with 3 GiB of address space at most, so that a
    limit that fails to hold ends in a MemoryError there, not in this process's swap."""
    prelude = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30)); "
               "from bpa.app.cli import main; ")
    return subprocess.run([sys.executable, "-c", prelude + code], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("command", ["demo", "scan", "experiment"])
@pytest.mark.parametrize("steps", ["1000000000", "100000000000000000000"])
def test_steps_beyond_the_limit_are_refused_before_any_work(tmp_path, command, steps):
    out = tmp_path / "o"
    r = _limited(f"sys.exit(main({[command, '--out', str(out), '-q', '--steps', steps]!r}))")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "--steps must be <= 100000" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("command", ["demo", "scan", "experiment"])
@pytest.mark.parametrize("size", [["--width", "100000"], ["--height", "100000"]])
def test_image_sizes_beyond_the_limit_are_refused_before_any_work(tmp_path, command, size):
    out = tmp_path / "o"
    r = _limited(f"sys.exit(main({[command, '--out', str(out), '-q', '--steps', '2', *size]!r}))")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "--width and --height must be <= 8192" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("call, match", [
    ("scan_to_mesh(steps=10**9)", "steps must be an integer <= 100000, got 1000000000"),
    ("virtual_scan(steps=2, out=None, width=100_000)", "width must be an integer <= 8192, got 100000"),
    ("virtual_scan(steps=2, out=None, height=10**20)", "height must be an integer <= 8192"),
])
def test_pipeline_refuses_steps_and_sizes_beyond_the_limits(call, match):
    r = _limited("from bpa.app.pipeline import scan_to_mesh, virtual_scan\n"
                 f"try:\n    {call}\nexcept ValueError as e:\n    print(e); sys.exit(5)")
    assert r.returncode == 5, r.stderr[-2000:]
    assert match in r.stdout


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf"])
def test_bench_timeout_must_be_positive(capsys, value):
    with pytest.raises(SystemExit, match="^2$"):     # argparse's usage exit
        main(["bench", "--timeout", value, "--no-compile-time", "--sizes", "10"])
    assert "argument --timeout: must be a positive, finite number of seconds" in capsys.readouterr().err


@pytest.mark.parametrize("extra", [["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:1"]])
def test_distributed_options_need_distributed(tmp_path, capsys, extra):
    out = tmp_path / "m.ply"
    with pytest.raises(SystemExit, match="^2$"):
        main(["reconstruct", "--sample", "bunny", "-o", str(out), "-q", *extra])
    err = capsys.readouterr().err
    assert f"{extra[0]} applies to --distributed only" in err and "usage: bpa reconstruct" in err
    assert not out.exists()


def test_workers_and_scheduler_together_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit, match="^2$"):
        main(["reconstruct", "--sample", "bunny", "-o", str(tmp_path / "m.ply"), "--distributed",
              "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"])
    assert "--workers starts a local cluster" in capsys.readouterr().err


def test_scan_resume_with_force_is_refused(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["scan", "--out", str(out), "--steps", "2", "--width", "160", "--height", "120",
                 "-q"]) == 0
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    with pytest.raises(SystemExit, match="^2$"):
        main(["scan", "--out", str(out), "--steps", "2", "--width", "160", "--height", "120",
              "-q", "--resume", "--force"])
    assert "--resume and --force cannot be combined" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()} == before


def test_scan_platform_angle_needs_resume(tmp_path, capsys):
    """--platform-deg answers a refused resume; on a new scan it means nothing, so it is refused."""
    with pytest.raises(SystemExit, match="^2$"):
        main(["scan", "--out", str(tmp_path / "s"), "--steps", "2", "-q", "--platform-deg", "10"])
    assert "--platform-deg applies to --resume only" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


# ------------------------------------------------------------------ bpa demo's exit status

class _Failed:
    """What scan_to_mesh returns, with an acceptance check that failed."""
    report = {"mesh": {"acceptance": {"mesh_to_truth": False}}}


def test_demo_exits_3_when_its_acceptance_check_fails(tmp_path, capsys, monkeypatch):
    import bpa.app.commands.demo as demo

    monkeypatch.setattr(demo, "scan_to_mesh", lambda *a, **k: _Failed())
    assert main(["demo", "--out", str(tmp_path / "d"), "-q"]) == 3
    assert "the mesh misses the target" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / "d"), "-q", "--warn-only"]) == 0
    assert "the mesh misses the target" in capsys.readouterr().err


class _Passed:
    """What scan_to_mesh returns, with an acceptance check that passed."""
    report = {"mesh": {"acceptance": {"mesh_to_truth": True}}}
    radius = 1.0
    paths = {}


@pytest.fixture()
def demo_calls(monkeypatch):
    """The keyword arguments of every scan_to_mesh call that ``bpa demo`` makes (none runs)."""
    import bpa.app.commands.demo as demo

    calls = []
    monkeypatch.setattr(demo, "scan_to_mesh", lambda *a, **k: calls.append(k) or _Passed())
    return calls


def test_demo_old_spellings_still_work_with_a_warning(tmp_path, capsys, demo_calls):
    assert main(["demo", "--out", str(tmp_path / "d"), "-q", "--c", "3", "--scale", "1000"]) == 0
    err = capsys.readouterr().err
    assert "bpa demo: warning: --c is deprecated and will be removed; use --radius-factor" in err
    assert "bpa demo: warning: --scale is deprecated and will be removed; use --mesh-scale" in err
    assert main(["demo", "--out", str(tmp_path / "d"), "-q", "-c", "3", "--mesh-scale", "1000"]) == 0
    assert main(["demo", "--out", str(tmp_path / "d"), "-q", "--radius-factor", "3"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert [(k["c"], k["scale"]) for k in demo_calls] == [(3.0, 1000.0), (3.0, 1000.0), (3.0, None)]


@pytest.mark.parametrize("args, radius", [([], None), (["--radius", "auto"], "auto"),
                                          (["--radius", "paper"], "paper"), (["-r", "1.5"], 1.5)])
def test_demo_passes_its_radius_to_the_pipeline(tmp_path, demo_calls, args, radius):
    assert main(["demo", "--out", str(tmp_path / "d"), "-q", *args]) == 0
    assert demo_calls[0]["radius"] == radius


@pytest.mark.parametrize("args, message", [
    (["--radius", "0"], "argument --radius/-r: must be a positive, finite length, 'auto' or 'paper'"),
    (["--radius", "wide"], "argument --radius/-r: must be a positive length, 'auto' or 'paper', got 'wide'"),
    (["--c", "x"], "argument --c: invalid float value: 'x'"),
])
def test_demo_refuses_a_bad_radius_in_the_parser(tmp_path, capsys, demo_calls, args, message):
    with pytest.raises(SystemExit, match="^2$"):
        main(["demo", "--out", str(tmp_path / "d"), "-q", *args])
    assert message in capsys.readouterr().err and not demo_calls


@pytest.mark.parametrize("args, message", [
    (["--radius-factor", "0"], "--radius-factor must be > 0, got 0"),
    (["--mesh-scale", "-1"], "--mesh-scale must be > 0, got -1"),
    (["--mesh-scale", "nan"], "--mesh-scale must be > 0, got nan"),
])
def test_demo_refuses_bad_factors_before_any_work(tmp_path, capsys, demo_calls, args, message):
    assert main(["demo", "--out", str(tmp_path / "d"), "-q", *args]) == 2
    assert message in capsys.readouterr().err and not demo_calls


def test_demo_refuses_to_overwrite_its_mesh(tmp_path, capsys, demo_calls):
    import trimesh

    out = tmp_path / "d"
    out.mkdir()
    trimesh.creation.box(extents=(50, 50, 50)).export(out / "mesh.ply")
    before = (out / "mesh.ply").read_bytes()
    assert main(["demo", "--out", str(out), "--mesh", str(out / "mesh.ply"), "--force", "-q"]) == 2
    assert "is the input --mesh" in capsys.readouterr().err
    assert not demo_calls and (out / "mesh.ply").read_bytes() == before


def test_demo_json_is_the_report(tmp_path, capsys, demo_calls):
    assert main(["demo", "--out", str(tmp_path / "d"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"radius": 1.0, "report": _Passed.report, "paths": {}}


def test_demo_help_documents_the_exit_status(capsys):
    with pytest.raises(SystemExit, match="^0$"):
        main(["demo", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--warn-only" in out and "exits with status 3" in out


# ------------------------------------------------------------------ bpa.reconstruct arguments

@pytest.mark.parametrize("radii", [True, False, np.True_, "0.1", b"0.1", ["0.1"], [0.1, True],
                                   np.array([1], dtype=bool), 0.1 + 0j, [0.1j]])
def test_reconstruct_refuses_radii_that_are_not_numbers(radii):
    with pytest.raises(TypeError, match=r"radii must be a positive number or a sequence of them"):
        bpa.reconstruct(_cloud(), radii)


def test_reconstruct_keeps_radii_given_as_numbers():
    p = _cloud()
    a = bpa.reconstruct(p, 0.3).faces
    for radii in (np.float32(0.3).item(), [0.3], (0.3,), np.array([0.3])):
        assert np.array_equal(bpa.reconstruct(p, radii).faces, a)


def test_normals_above_1e154_keep_their_direction():
    p = _cloud()
    n = p.copy()
    base = bpa.reconstruct(p, 0.3, normals=n)
    for scale in (1e154, 1e200, 1e300, 1.7e308):
        m = bpa.reconstruct(p, 0.3, normals=n * scale)
        assert m.n_faces > 0 and np.array_equal(m.faces, base.faces), scale


@pytest.mark.parametrize("scale", [1e51, 1e150, 1e300])
def test_coordinates_beyond_the_limit_are_refused(scale):
    p = _cloud()
    p[7] *= scale
    with pytest.raises(ValueError, match=r"points have a coordinate of magnitude .* above 1e\+50 "
                                         r"\(first at row 7\)"):
        bpa.reconstruct(p, 0.3)
    with pytest.raises(ValueError, match=r"points have a coordinate of magnitude"):
        bpa.mean_spacing(p)


def test_coordinates_up_to_the_limit_give_the_same_mesh():
    p = _cloud()
    base = bpa.reconstruct(p, 0.3, normals=p)
    m = bpa.reconstruct(p * 1e50, 0.3 * 1e50, normals=p)
    assert np.array_equal(m.faces, base.faces)
    with pytest.raises(ValueError, match=r"points contain NaN or infinite coordinates \(first at row 2\)"):
        bpa.reconstruct(np.where(np.arange(400)[:, None] == 2, np.inf, p), 0.3)


# ------------------------------------------------------------------ averaging arguments

@pytest.mark.parametrize("bad, error, message", [
    (lambda p: p.astype(complex), TypeError, "must hold real numbers, got dtype complex"),
    (lambda p: p > 0, TypeError, "must hold real numbers, got dtype bool"),
    (lambda p: p.astype(str), ValueError, r"must be an \(n, 3\) array of numbers, got dtype <U"),
    (lambda p: p.astype(object), ValueError, r"must be an \(n, 3\) array of numbers, got dtype object"),
])
def test_averaging_refuses_clouds_that_are_not_real_numbers(bad, error, message):
    p = _cloud()
    with pytest.raises(error, match=rf"clouds\[1\] {message}"):
        average_clouds([p, bad(p)])
    with pytest.raises(error, match=rf"normals\[0\] {message}"):
        average_clouds([p, p], normals=[bad(p), p])
    with pytest.raises(error, match=rf"^points {message}"):
        average_minimum_distance(bad(p))


def test_averaging_keeps_normals_above_1e154():
    a = _cloud()
    b = a + 1e-3
    base = average_clouds([a, b], normals=[a, b])
    for scale in (1e154, 1e200, 1e300, 1.7e308):
        out = average_clouds([a, b], normals=[a * scale, b * scale])
        assert np.isfinite(out.normals).all(), scale
        np.testing.assert_allclose(out.normals, base.normals, rtol=0, atol=1e-15)
    for method in ("pairs", "grid"):
        out = average_clouds([a, b], normals=[a * 1e200, b], method=method)
        assert np.isfinite(out.normals).all()
        assert (np.linalg.norm(out.normals, axis=1) > 0.999).all(), method
