"""``bpa bench`` runs each implementation in a fresh process and prints one table."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from bpa.app.benchmarking import (CTSILVA_ENV, BenchResult, ctsilva_binary, format_summary, make_cloud,
                                  read_off_faces, run_isolated, summarize)
from bpa.app.benchmarking import main as bench_main
from bpa.app.cli import main


def test_bench_prints_a_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    code = main(["bench", "--sizes", "3000", "--cases", "bunny", "--impl", "bpa", "--workers", "1",
                 "--no-compile-time", "-o", str(out)])
    assert code == 0
    text, progress = capsys.readouterr()
    assert "us/pt" in text and "bunny" in text
    assert "bunny" in progress and "us/pt" not in progress     # the rows as they finish, no header
    rows = json.loads(out.read_text())["rows"]
    assert rows[0]["faces"] > 4000 and rows[0]["nonmanifold_edges"] == 0
    assert rows[0]["empty_ball_violations"] == 0 and rows[0]["peak_mb"] >= 0
    # --json: the same rows on stdout; the old --json FILE still writes FILE, with a warning
    old = tmp_path / "old.json"
    assert main(["bench", "--sizes", "3000", "--cases", "bunny", "--impl", "bpa", "--workers", "1",
                 "--no-compile-time", "--json", "-q", "--json", str(old)]) == 0
    text, err = capsys.readouterr()
    printed = json.loads(text)
    assert printed == json.loads(old.read_text())
    assert printed["rows"][0]["faces"] == rows[0]["faces"] and printed["compile"] == {}
    assert "--json FILE is deprecated" in err and "bunny" not in err   # -q: no progress


def test_bench_rejects_unknown_cases(capsys):
    assert main(["bench", "--cases", "teapot", "--no-compile-time"]) == 2
    assert "unknown case 'teapot'" in capsys.readouterr().err


@pytest.mark.parametrize("option, value, message", [
    ("--sizes", "abc", "argument --sizes: 'abc' is not a whole number"),
    ("--sizes", "1000,1e5", "argument --sizes: '1e5' is not a whole number"),
    ("--sizes", "0", "argument --sizes: every number must be >= 1, got '0'"),
    ("--sizes", ",", "argument --sizes: expected comma-separated whole numbers"),
    ("--workers", "1,-2", "argument --workers: every number must be >= 0, got '-2'"),
    ("--workers", "two", "argument --workers: 'two' is not a whole number"),
])
def test_bench_refuses_counts_that_are_not_whole_numbers(capsys, option, value, message):
    with pytest.raises(SystemExit, match="^2$"):
        main(["bench", option, value, "--no-compile-time"])
    err = capsys.readouterr().err
    assert message in err and "invalid literal" not in err


def test_bench_output_must_be_json(tmp_path, capsys):
    assert main(["bench", "--sizes", "10", "--no-compile-time", "-o", str(tmp_path / "b.txt")]) == 2
    assert "must be a .json file" in capsys.readouterr().err


def test_benchmark_clouds_are_seeded_and_sized():
    a = make_cloud("five-scans", 1000)
    b = make_cloud("five-scans", 1000)
    assert a[0].shape == (1000, 3) and (a[0] == b[0]).all()
    assert len(make_cloud("bunny-3radii", 500)[2]) == 3
    with pytest.raises(ValueError, match="case must be one of"):
        make_cloud("teapot", 1000)


# ---- ctsilva/bpa: a stand-in driver, so that the path runs without the C++ build ------------

_FAKE_DRIVER = '''#!{python}
"""Stands in for ctsilva/bpa's driver: usage, output file and report line as the real one."""
import sys
xyz, radii, mesh = sys.argv[1:4]
rows = [line.split() for line in open(xyz) if line.strip()]
assert all(len(r) == 6 for r in rows), "x y z nx ny nz per line"
open(xyz + ".radii", "w").write(radii)
faces = {faces}
with open(mesh, "w") as fh:
    fh.write("OFF\\n%d %d 0\\n" % (len(rows), len(faces)))
    fh.writelines(" ".join(r[:3]) + "\\n" for r in rows)
    fh.writelines("3 %d %d %d\\n" % tuple(f) for f in faces)
print("{{}} points, {{}} triangles, time: 0.125 s".format(len(rows), {reported}))
sys.exit({status})
'''


def _fake_driver(tmp_path, *, faces=((0, 1, 2), (0, 2, 3)), reported=None, status=0, name="bpa"):
    path = tmp_path / name
    path.write_text(_FAKE_DRIVER.format(python=sys.executable, faces=[list(f) for f in faces],
                                        reported=len(faces) if reported is None else reported,
                                        status=status))
    path.chmod(0o755)
    return path


@pytest.fixture(scope="module")
def small_cloud():
    return make_cloud("fandisk", 400)


def test_ctsilva_row_carries_its_own_time_and_our_audit(tmp_path, monkeypatch, small_cloud):
    monkeypatch.setenv(CTSILVA_ENV, str(_fake_driver(tmp_path)))
    work = tmp_path / "work"
    work.mkdir()
    row = run_isolated("ctsilva", "fandisk", 400, cloud=small_cloud, workdir=work)
    assert row.error == ""
    assert row.seconds == 0.125 and row.impl == "ctsilva" and row.workers == 1
    assert row.wall_s > 0 and row.points == 400
    # two triangles sharing an edge: 4 boundary edges, consistently oriented
    assert (row.faces, row.boundary_edges, row.nonmanifold_edges, row.misoriented_edges) == (2, 4, 0, 0)
    # the driver got the very radius we use, and every digit of every point
    assert float((work / "cloud.xyz.radii").read_text()) == small_cloud[2][0]
    back = np.loadtxt(work / "cloud.xyz")
    assert np.array_equal(back[:, :3], small_cloud[0]) and np.array_equal(back[:, 3:], small_cloud[1])


def test_ctsilva_mesh_is_audited_for_guarantees(tmp_path, monkeypatch, small_cloud):
    points = small_cloud[0]
    far = int(np.argmax(np.linalg.norm(points - points[0], axis=1)))
    # a sliver across the whole part: no ball of radius 2.5 d touches its three vertices
    monkeypatch.setenv(CTSILVA_ENV, str(_fake_driver(tmp_path, faces=[(0, 1, far)])))
    row = run_isolated("ctsilva", "fandisk", 400, cloud=small_cloud)
    assert row.error == "" and row.empty_ball_violations == 1


@pytest.mark.parametrize("kwargs, message", [
    ({"status": 2}, "exit status 2"),
    ({"reported": 7}, "it reported 7 triangles but wrote 2"),
])
def test_ctsilva_failures_are_error_rows(tmp_path, monkeypatch, small_cloud, kwargs, message):
    monkeypatch.setenv(CTSILVA_ENV, str(_fake_driver(tmp_path, **kwargs)))
    row = run_isolated("ctsilva", "fandisk", 400, cloud=small_cloud)
    assert message in row.error and row.faces == 0


def test_ctsilva_unset_is_skipped_with_the_reason(monkeypatch, capsys, small_cloud):
    monkeypatch.delenv(CTSILVA_ENV, raising=False)
    assert ctsilva_binary() is None
    assert "BPA_BENCH_CTSILVA is not set" in run_isolated("ctsilva", "fandisk", 400, cloud=small_cloud).error
    assert main(["bench", "--sizes", "400", "--cases", "fandisk", "--impl", "ctsilva",
                 "--no-compile-time"]) == 0
    text, err = capsys.readouterr()
    assert "skipping ctsilva: BPA_BENCH_CTSILVA is not set" in err and "ctsilva " not in text


def test_ctsilva_variable_must_name_an_executable(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(CTSILVA_ENV, str(tmp_path / "missing"))
    assert main(["bench", "--sizes", "400", "--impl", "ctsilva", "--no-compile-time"]) == 2
    assert "BPA_BENCH_CTSILVA" in capsys.readouterr().err
    plain = tmp_path / "plain"
    plain.write_text("not a program")
    with pytest.raises(PermissionError, match="is not executable"):
        ctsilva_binary(plain)
    with pytest.raises(FileNotFoundError, match="is not a file"):
        ctsilva_binary(tmp_path)


def test_compare_interleaves_repeats_and_prints_medians(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(CTSILVA_ENV, str(_fake_driver(tmp_path)))
    out = tmp_path / "cmp.json"
    assert bench_main(["compare", "--repeats", "2", "--", "--sizes", "400", "--cases",
                       "fandisk,five-scans", "--impl", "ctsilva", "--no-compile-time", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "medians of 2 interleaved runs" in text
    result = json.loads(out.read_text())
    assert [r["case"] for r in result["rows"]] == ["fandisk", "fandisk", "five-scans", "five-scans"]
    assert [(s["case"], s["runs"], s["median_s"]) for s in result["summary"]] == [
        ("fandisk", 2, 0.125), ("five-scans", 2, 0.125)]
    assert bench_main(["compare", "--repeats", "0", "--", "--impl", "ctsilva", "--no-compile-time"]) == 2
    assert "--repeats: must be a whole number >= 1" in capsys.readouterr().err


def _row(impl, seconds, workers=1, error=""):
    return BenchResult(impl, "bunny", 1000, workers, seconds, seconds, 1.0, 10, 2, 0, 0, error=error)


def test_summaries_are_medians_and_ratios_against_one_thread():
    rows = [_row("bpa", 3.0), _row("ctsilva", 9.0), _row("bpa", 1.0), _row("ctsilva", 5.0),
            _row("bpa", 2.0), _row("ctsilva", float("nan"), error="did not finish in 1 s"),
            _row("bpa", 1.5, workers=2)]
    summary = {(s.impl, s.workers): s for s in summarize(rows)}
    assert (summary["bpa", 1].median_s, summary["bpa", 1].min_s, summary["bpa", 1].max_s) == (2.0, 1.0, 3.0)
    assert summary["ctsilva", 1].median_s == 7.0 and summary["ctsilva", 1].runs == 2
    assert summary["ctsilva", 1].errors == ["did not finish in 1 s"]
    table = format_summary(summarize(rows)).splitlines()
    assert table[3].split()[-1] == "3.50" and table[5].split()[-1] == "0.75"   # 7 / 2, 1.5 / 2


def test_off_faces_must_index_the_input_points(tmp_path):
    off = tmp_path / "m.off"
    off.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    assert read_off_faces(off, 3).tolist() == [[0, 1, 2]]
    with pytest.raises(ValueError, match="3 vertices, expected the 4 input points"):
        read_off_faces(off, 4)
    off.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2 0\n")
    with pytest.raises(ValueError, match="expected 1 triangles"):
        read_off_faces(off, 3)


@pytest.mark.parametrize("workers", [1, 2])
def test_the_warm_up_loads_every_kernel_the_timed_call_runs(workers, monkeypatch):
    # the thresholds lowered together, so that a small cloud takes the slab threads' path
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import bpa
    import bpa._grid
    import bpa.app.benchmarking as bench
    import bpa.pivoting
    monkeypatch.setattr(bpa.pivoting, "_MIN_POINTS_PER_WORKER", 2000)
    monkeypatch.setattr(bpa._grid, "_MIN_POINTS_PER_THREAD", 2000)
    monkeypatch.setattr(bpa._grid, "_MIN_CELLS_PER_THREAD", 100)
    monkeypatch.setattr(bench, "WARM_UP_POINTS_PER_THREAD", 5000)
    points, normals, radii = make_cloud("bunny-3radii", 30000, seed=2)
    kernels = [v for m in pkgutil.iter_modules(bpa.__path__) if m.name.startswith("_")
               and m.name != "__main__"
               for v in vars(importlib.import_module(f"bpa.{m.name}")).values()
               if isinstance(v, CPUDispatcher)]
    bench._warm_up_bpa(points, normals, radii, workers)
    before = [len(k.overloads) for k in kernels]
    mesh = bpa.reconstruct(points, radii, normals=normals, workers=workers)
    assert mesh.stats.workers == workers
    assert [len(k.overloads) for k in kernels] == before
