"""The first run: the kernel cache, its cold check, the warm-up before a command's work.

The expensive facts (a fresh cache compiles, the warm-up covers what ``bpa demo`` runs) are
checked on the smallest unit and on small inputs; the timings themselves are in
docs/first-run.md.
"""
from __future__ import annotations

import io
import itertools
import json
import os
import subprocess
import sys
from argparse import Namespace
from pathlib import Path

import pytest

from bpa.app import benchmarking, cli, warmup
from bpa.app.commands import devices, reconstruct
from bpa.app.commands import warmup as warmup_command

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    full = dict(os.environ, PYTHONPATH=str(ROOT), **env)
    return subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True,
                          timeout=timeout, check=False)


# ----------------------------------------------------------------------------------------------
# no compile on import

def test_importing_the_packages_compiles_nothing(tmp_path):
    code = ("import bpa, averaging, triangulation, hardware, bpa.app.warmup as w, bpa.app.pipeline; "
            "import json; print(json.dumps(sum(len(k.overloads) for k in w._our_kernels().values())))")
    res = _python(code, {"NUMBA_CACHE_DIR": str(tmp_path)}, timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1]) == 0
    assert list(tmp_path.rglob("*.nbi")) == [], "a kernel was compiled (and cached) on import"


# ----------------------------------------------------------------------------------------------
# where the cache is, by Numba's rules

def test_cache_location_in_this_process_follows_numba():
    loc = warmup.cache_location()
    if os.environ.get("NUMBA_CACHE_DIR"):
        assert loc.rule == "NUMBA_CACHE_DIR"
        assert loc.path == Path(os.environ["NUMBA_CACHE_DIR"])
    else:  # a writable checkout: __pycache__ beside each module, under the folder holding bpa
        assert loc.rule == "beside the modules"
        assert (loc.path / "bpa" / "__init__.py").exists()
        assert "__pycache__" in loc.describe()


def test_cache_location_numba_cache_dir(tmp_path):
    code = "import bpa.app.warmup as w; l = w.cache_location(); print(l.rule); print(l.path)"
    res = _python(code, {"NUMBA_CACHE_DIR": str(tmp_path / "kernels")}, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[:2] == ["NUMBA_CACHE_DIR", str(tmp_path / "kernels")]


def test_cache_location_user_cache_when_the_package_is_read_only(tmp_path):
    # Numba's own fallback for a read-only site-packages, forced through its locator setting
    # (the tests run as a user who can write everywhere, so a chmod would not do).
    env = {"NUMBA_CACHE_LOCATOR_CLASSES": "UserWideCacheLocator", "XDG_CACHE_HOME": str(tmp_path),
           "NUMBA_CACHE_DIR": ""}
    code = "import bpa.app.warmup as w; l = w.cache_location(); print(l.rule); print(l.path)"
    res = _python(code, env, timeout=300)
    assert res.returncode == 0, res.stderr
    rule, path = res.stdout.split("\n")[:2]
    assert rule == "user cache"
    assert Path(path) == tmp_path / "numba"


# ----------------------------------------------------------------------------------------------
# the cold check

@pytest.mark.slow
def test_a_fresh_cache_is_cold_and_a_warmed_unit_is_warm(tmp_path):
    """The smallest unit, compiled in a fresh cache: cold before, warm after, cold again when
    its cache files go (the manifest alone does not make a unit warm)."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    check = "import bpa.app.warmup as w; print(','.join(w.cold_units()))"
    before = _python(check, env, timeout=300)
    assert before.returncode == 0, before.stderr
    assert before.stdout.strip() == ",".join(warmup.UNITS)
    res = _python("import bpa.app.warmup as w; import sys; sys.exit(w._child(['average']))", env)
    assert res.returncode == 0, res.stderr
    compiled = json.loads(res.stdout.strip().splitlines()[-1])
    assert compiled["unit"] == "average" and compiled["kernels"] > 0
    after = _python(check, env, timeout=300)
    assert after.stdout.strip().split(",") == [u for u in warmup.UNITS if u != "average"]
    for index in tmp_path.rglob("*.nbi"):
        index.unlink()
    gone = _python(check, env, timeout=300)
    assert "average" in gone.stdout.strip().split(",")


@pytest.mark.slow
def test_side_by_side_on_a_fresh_cache(tmp_path):
    """Two processes for real: this one compiles the longer unit, a started one the other; both
    are warm afterwards and the kernels of both are counted."""
    code = ("import json, bpa.app.warmup as w; r = w.warm(('average', 'reconstruct'), processes=2); "
            "mine = sorted({m for (m, n), k in w._our_kernels().items() if k.overloads}); "
            "print(json.dumps([r.processes, r.kernels, w._misses(), mine, w.cold_units(r.units)]))")
    res = _python(code, {"NUMBA_CACHE_DIR": str(tmp_path)})
    assert res.returncode == 0, res.stderr
    processes, kernels, here, modules, cold = json.loads(res.stdout.strip().splitlines()[-1])
    assert warmup._plan(("average", "reconstruct"), 2)[0][0] == ("reconstruct",)
    assert processes == 2 and cold == []
    assert 0 < here < kernels                       # the other process's kernels are counted too
    assert "bpa._kernels" in modules and "averaging._kernels" not in modules   # averaged elsewhere


def test_a_manifest_naming_a_missing_kernel_is_cold(monkeypatch, tmp_path):
    monkeypatch.setattr(warmup, "_manifest_path", lambda unit: tmp_path / f"{unit}.json")
    (tmp_path / "average.json").write_text(json.dumps(
        {"unit": "average", "numba": warmup.numba.__version__, "kernels": [["bpa.audit", "_no_such_kernel"]]}))
    assert warmup.cold_units("average") == ("average",)
    (tmp_path / "average.json").write_text("{not json")
    assert warmup.cold_units("average") == ("average",)


def test_units_and_processes_are_checked():
    with pytest.raises(ValueError, match=r"units must be among .*'cast'"):
        warmup.cold_units(["scan", "cast"])
    with pytest.raises(ValueError, match="processes must be a positive integer, got 0"):
        warmup.estimate_seconds("scan", processes=0)
    with pytest.raises(ValueError, match="processes must be a positive integer, got True"):
        warmup.warm("scan", processes=True)


def _naive_makespan(units, processes):
    """The shortest possible longest share, by trying every assignment of the groups (this
    process starts at 0, every other one at the start-up seconds)."""
    groups = warmup._groups(tuple(units))
    best = float("inf")
    for owners in itertools.product(range(processes), repeat=len(groups)):
        loads = [0.0] + [warmup._START_SECONDS] * (processes - 1)
        for (_, seconds), k in zip(groups, owners):
            loads[k] += seconds
        best = min(best, max(load for k, load in enumerate(loads) if k == 0 or k in owners))
    return best


@pytest.mark.parametrize("units", [("mesh", "scan", "average"), warmup.UNITS, ("average", "reconstruct"),
                                   ("mesh", "reconstruct")])
@pytest.mark.parametrize("processes", [1, 2, 3, 4])
def test_plan_shares_every_unit_out_once(units, processes):
    plan = warmup._plan(units, processes)
    shares = [u for share, _ in plan for u in share]
    assert sorted(shares) == sorted(units)                 # each unit once
    assert 1 <= len(plan) <= processes
    for share, _ in plan:                                   # a follower after its unit, in its process
        for unit, first in warmup._AFTER.items():
            if unit in units and first in units and unit in share:
                assert first in share and share.index(first) < share.index(unit)
    start = warmup._START_SECONDS
    for k, (share, seconds) in enumerate(plan):
        own = sum(s for g, s in warmup._groups(tuple(units)) if g[0] in share)
        assert seconds == pytest.approx(own + (start if k else 0.0))
    # longest group first onto the least loaded process: within 4/3 of the best assignment
    longest = max(s for _, s in plan)
    assert longest <= 4 / 3 * _naive_makespan(units, processes) + 1e-9
    assert warmup.estimate_seconds(units, processes=processes) == pytest.approx(longest)


def test_estimate_follows_the_plan():
    s, start = warmup.COMPILE_SECONDS, warmup._START_SECONDS
    units = ("mesh", "scan", "average")
    assert warmup.estimate_seconds(units, processes=1) == pytest.approx(sum(s[u] for u in units))
    top = max(units, key=s.get)   # compiled here, the others each in a process of its own
    assert warmup.estimate_seconds(units, processes=8) == pytest.approx(
        max([s[top]] + [s[u] + start for u in units if u != top]))
    both = warmup.estimate_seconds(("mesh", "reconstruct"), processes=2)
    assert both == pytest.approx(s["mesh"] + warmup._AFTER_SECONDS["reconstruct"])   # one process
    assert warmup.estimate_seconds((), processes=8) == 0.0


# ----------------------------------------------------------------------------------------------
# the warm-up covers the work

_COVERS = """
import json, sys
from pathlib import Path
import bpa
from bpa.app import warmup
from bpa.app.pipeline import scan_to_mesh
from bpa.samples import sample_cloud

def signatures():
    return {key: set(k.overloads) for key, k in warmup._our_kernels().items()}

tmp, units, work = Path(sys.argv[1]), sys.argv[2].split(","), sys.argv[3]
for unit in units:
    warmup._RUNNERS[unit](tmp)
before = signatures()
if work == "demo":
    res = scan_to_mesh(steps=24, width=320, height=240, out=tmp / "demo", samples=500)
    made = [res.mesh.n_faces, (tmp / "demo" / "preview.png").exists()]
else:
    points, normals = sample_cloud("spot", 4000, seed=3)
    made = [bpa.reconstruct(points, normals=normals).n_faces, bpa.reconstruct(points).n_faces]
new = {f"{m}.{n}": sorted(map(str, sigs - before.get((m, n), set())))
       for (m, n), sigs in signatures().items() if sigs - before.get((m, n), set())}
print(json.dumps({"made": made, "new": new}))
"""


def _covers(tmp_path, units, work) -> dict:
    """In a fresh process (nothing loaded by other tests): run ``units``, then ``work``; the
    kernel specialisations the work needed beyond what the units compiled or loaded."""
    full = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, "-c", _COVERS, str(tmp_path), ",".join(units), work], env=full,
                         capture_output=True, text=True, timeout=900, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_warm_up_covers_what_the_demo_runs(tmp_path):
    """After the demo's units, a small demo (scan, average, Ball-Pivoting, audit, preview)
    needs no kernel specialisation the warm-up did not already compile or load."""
    out = _covers(tmp_path, warmup.COMMAND_UNITS["demo"], "demo")
    assert out["made"][0] > 0 and out["made"][1]
    assert out["new"] == {}


@pytest.mark.slow
def test_without_the_mesh_unit_the_demo_needs_more(tmp_path):
    """The check above can fail: leave out a unit and the demo needs kernels it did not warm."""
    out = _covers(tmp_path, ("scan", "average"), "demo")
    assert "bpa.app.preview._raster" in out["new"]


@pytest.mark.slow
def test_the_warm_up_covers_reconstruct_with_and_without_normals(tmp_path):
    out = _covers(tmp_path, warmup.COMMAND_UNITS["reconstruct"], "reconstruct")
    assert min(out["made"]) > 0
    assert out["new"] == {}


# ----------------------------------------------------------------------------------------------
# the message, the CLI, bpa warmup

def test_prepare_says_once_what_it_compiles_and_where(monkeypatch):
    calls = []
    monkeypatch.setattr(warmup, "_busy", lambda idle=None: False)
    monkeypatch.setattr(warmup, "_unit_is_warm", lambda unit: unit != "scan")
    monkeypatch.setattr(warmup, "_run_processes",
                        lambda units, processes, stream: calls.append((units, processes)) or 7)
    err = io.StringIO()
    result = warmup.prepare("demo", stream=err)
    line = err.getvalue()
    assert line.count("\n") == 1
    assert line.startswith("bpa: compiling kernels once for this machine (about ")
    assert f"about {warmup.estimate_seconds(('scan',)):.0f} s), cached in " in line
    assert warmup.cache_location().describe() in line
    assert calls == [(("scan",), 1)]
    assert result.compiled == ("scan",) and result.kernels == 7
    quiet = io.StringIO()
    warmup.prepare("demo", quiet=True, stream=quiet)
    assert quiet.getvalue() == ""
    monkeypatch.setattr(warmup, "_busy", lambda idle=None: True)
    busy = io.StringIO()
    warmup.prepare("demo", stream=busy)
    assert " s, longer while other work keeps the CPUs busy), cached in " in busy.getvalue()


@pytest.mark.parametrize("idle, processes", [(1.9, 2), (0.2, 1)])
def test_prepare_looks_at_the_cpus_once_and_says_the_plan_it_runs(monkeypatch, idle, processes):
    looks, calls = [], []
    monkeypatch.setattr(warmup, "idle_cpus", lambda: looks.append(1) or idle)
    monkeypatch.setattr(warmup, "_usable_cpus", lambda: 2)
    monkeypatch.setattr(warmup, "_unit_is_warm", lambda unit: False)
    monkeypatch.setattr(warmup, "_run_processes",
                        lambda units, n, stream: calls.append((units, n)) or 1)
    err = io.StringIO()
    result = warmup.prepare("demo", stream=err)
    assert looks == [1]
    assert calls == [(warmup.COMMAND_UNITS["demo"], processes)]
    expected = warmup.estimate_seconds(warmup.COMMAND_UNITS["demo"], processes=processes)
    assert f"(about {expected:.0f} s" in err.getvalue()
    assert ("2 processes side by side" in err.getvalue()) == (processes == 2)
    assert ("longer while other work keeps the CPUs busy" in err.getvalue()) == (idle < 0.5)
    assert result.processes == processes


def test_prepare_is_silent_when_warm_or_for_a_command_without_kernels(monkeypatch):
    monkeypatch.setattr(warmup, "_unit_is_warm", lambda unit: True)
    err = io.StringIO()
    assert warmup.prepare("demo", stream=err) is None
    monkeypatch.setattr(warmup, "_unit_is_warm", lambda unit: False)
    assert warmup.prepare("devices", stream=err) is None
    assert err.getvalue() == ""


def test_one_process_compiles_here(monkeypatch):
    compiled = []
    monkeypatch.setattr(warmup.subprocess, "Popen", lambda *a, **k: pytest.fail("started a process"))
    monkeypatch.setattr(warmup, "_compile_unit", lambda unit: compiled.append(unit) or 2)
    assert warmup._run_processes(("average", "mesh"), 1, None) == 4
    assert compiled == ["mesh", "average"]  # longest first


_STAT = "cpu  {busy} 0 0 {idle} 0 0 0 0 0 0\ncpu0 1 2 3 4 5 6 7 8 0 0\ncpu1 1 2 3 4 5 6 7 8 0 0\nintr 5\n"


def test_idle_cpus_reads_what_the_cpus_do_now(monkeypatch, tmp_path):
    """Two readings of /proc/stat: 300 busy and 100 idle ticks between them on 2 CPUs is half
    a CPU idle, whatever the load average says."""
    stat = tmp_path / "stat"
    readings = iter([(1000, 5000), (1300, 5100)])

    def advance(seconds):
        assert 0 < seconds < 1
        busy, idle = next(readings)
        stat.write_text(_STAT.format(busy=busy, idle=idle))

    advance(0.1)
    monkeypatch.setattr(warmup, "_PROC_STAT", stat)
    monkeypatch.setattr(warmup.time, "sleep", advance)
    monkeypatch.setattr(warmup, "_usable_cpus", lambda: 2)
    monkeypatch.setattr(warmup.os, "getloadavg", lambda: pytest.fail("read the load average"))
    assert warmup.idle_cpus() == pytest.approx(0.5)


def test_idle_cpus_falls_back_to_the_load_average(monkeypatch, tmp_path):
    monkeypatch.setattr(warmup, "_PROC_STAT", tmp_path / "no-such-file")
    monkeypatch.setattr(warmup, "_usable_cpus", lambda: 8)
    monkeypatch.setattr(warmup.os, "getloadavg", lambda: (4.5, 0.0, 0.0))
    assert warmup.idle_cpus() == pytest.approx(4.5)      # 8 less the load beyond this process
    (tmp_path / "no-such-file").write_text("garbage\n")
    monkeypatch.setattr(warmup.os, "getloadavg", lambda: (30.0, 0.0, 0.0))
    assert warmup.idle_cpus() == 0.0


def test_free_cpus_rounds_the_idle_ones(monkeypatch):
    monkeypatch.setattr(warmup, "_usable_cpus", lambda: 8)
    assert warmup.free_cpus(8.0) == 8
    assert warmup.free_cpus(1.6) == 2
    assert warmup.free_cpus(1.4) == 1
    assert warmup.free_cpus(0.0) == 1
    monkeypatch.setattr(warmup, "idle_cpus", lambda: 3.7)
    assert warmup.free_cpus() == 4


def test_the_real_cpu_reading_is_in_range():
    idle = warmup.idle_cpus()
    assert 0.0 <= idle <= warmup._usable_cpus()


def test_a_failed_warm_up_process_is_compiled_in_this_process(monkeypatch):
    compiled = []
    monkeypatch.setattr(warmup.sys, "executable", "/bin/false")
    monkeypatch.setattr(warmup, "_compile_unit", lambda unit: compiled.append(unit) or 3)
    err = io.StringIO()
    assert warmup._run_processes(("average", "scan"), 2, err) == 6
    assert compiled == ["scan", "average"]   # its own share first, then the failed process's
    assert "the warm-up process for 'average' failed" in err.getvalue()


def test_side_by_side_this_process_compiles_its_share_and_counts_the_others(monkeypatch, tmp_path):
    """A stand-in for the Python of the warm-up processes prints what a real one prints (one JSON
    line per unit, among other output); this process compiles only its own share."""
    fake = tmp_path / "python"
    fake.write_text('#!/bin/sh\nshift 2\necho "some warning"\n'
                    'for u in "$@"; do echo "{\\"unit\\": \\"$u\\", \\"kernels\\": 5, \\"seconds\\": 1.0}"; done\n')
    fake.chmod(0o755)
    compiled = []
    monkeypatch.setattr(warmup.sys, "executable", str(fake))
    monkeypatch.setattr(warmup, "_compile_unit", lambda unit: compiled.append(unit) or 2)
    err = io.StringIO()
    plan = warmup._plan(warmup.UNITS, 2)
    assert warmup._run_processes(warmup.UNITS, 2, err) == 2 * len(plan[0][0]) + 5 * len(plan[1][0])
    assert compiled == list(plan[0][0])
    assert err.getvalue() == ""


def test_a_warm_up_process_compiles_its_units_in_order(monkeypatch, capsys):
    monkeypatch.setattr(warmup, "_compile_unit", lambda unit: len(unit))
    assert warmup._child(["mesh", "reconstruct"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(e["unit"], e["kernels"]) for e in lines] == [("mesh", 4), ("reconstruct", 11)]


def test_the_cli_warms_a_command_before_its_work(monkeypatch):
    order = []
    monkeypatch.setattr(warmup, "prepare", lambda command, quiet: order.append(("prepare", command, quiet)))
    monkeypatch.setattr(devices, "run", lambda args: order.append(("run", "devices")) or 0)
    assert cli.main(["devices"]) == 0
    assert order == [("run", "devices")]  # no kernels: no warm-up
    monkeypatch.setattr(reconstruct, "run", lambda args: order.append(("run", "reconstruct")) or 0)
    assert cli.main(["reconstruct", "--sample", "bunny", "-o", "x.ply", "--quiet"]) == 0
    assert order[1:] == [("prepare", "reconstruct", True), ("run", "reconstruct")]


def test_every_compiling_command_has_units():
    assert set(cli.COMPILING_COMMANDS) == set(warmup.COMMAND_UNITS) - {"warmup"}
    for units in warmup.COMMAND_UNITS.values():
        assert set(units) <= set(warmup.UNITS)


def test_bpa_warmup_reports_the_cache(monkeypatch, capsys):
    monkeypatch.setattr(warmup, "_unit_is_warm", lambda unit: True)
    assert warmup_command.run(Namespace(quiet=False)) == 0
    out = capsys.readouterr().out
    assert "compiled: nothing, every kernel was already cached" in out
    assert f"cache   : {warmup.cache_location().describe()}" in out
    assert warmup_command.run(Namespace(quiet=True)) == 0
    assert capsys.readouterr().out == ""


def test_bpa_warmup_reports_what_it_compiled(monkeypatch, capsys):
    monkeypatch.setattr(warmup, "_unit_is_warm", lambda unit: unit != "average")
    monkeypatch.setattr(warmup, "_run_processes", lambda units, processes, stream: 11)
    assert warmup_command.run(Namespace(quiet=False)) == 0
    captured = capsys.readouterr()
    assert "compiled: 11 kernel specialisations (average) in " in captured.out
    assert "bpa warmup: average: compiling kernels once for this machine (about " in captured.err


# ----------------------------------------------------------------------------------------------
# the compile profiler behind docs/first-run.md

def test_compile_table_sums_own_time_per_module():
    rows = [benchmarking.KernelCompile("bpa._kernels.advance", "(...)", 3.0, 10.0, 0),
            benchmarking.KernelCompile("bpa._kernels._pivot", "(...)", 5.0, 7.0, 1),
            benchmarking.KernelCompile("bpa._kernels._ball", "(...)", 2.0, 2.0, 2),
            benchmarking.KernelCompile("numba.np.arrayobj.impl", "(...)", 0.5, 0.5, 1)]
    table = benchmarking.format_compile_table(benchmarking.CompileProfile(["demo"], 0, 12.0, 10.0, rows))
    assert table.splitlines()[0] == "bpa demo: 12.0 s, of which 10.0 s compiling 4 specialisations"
    assert "  10.00  bpa._kernels" in table
    assert "   0.50  numba (library)" in table
    assert table.index("_pivot") < table.index("advance") < table.index("_ball")  # by own time


def test_compile_table_names_kernels_compiled_more_than_once():
    rows = [benchmarking.KernelCompile("triangulation._k._bridge", "(int64,)", 0.5, 0.5, 1),
            benchmarking.KernelCompile("triangulation._k._bridge", "(Literal[int](0),)", 0.4, 0.4, 1),
            benchmarking.KernelCompile("bpa._kernels.advance", "(int64,)", 3.0, 4.0, 0),
            benchmarking.KernelCompile("numba.np.arrayobj.impl", "(int64,)", 0.1, 0.1, 1),
            benchmarking.KernelCompile("numba.np.arrayobj.impl", "(bool,)", 0.1, 0.1, 1)]
    profile = benchmarking.CompileProfile(["demo"], 0, 6.0, 4.0, rows)
    assert benchmarking.repeated_compiles(profile) == {
        "triangulation._k._bridge": ["(int64,)", "(Literal[int](0),)"]}   # Numba's own: not ours
    table = benchmarking.format_compile_table(profile)
    assert "  2 x  triangulation._k._bridge\n         (int64,)\n         (Literal[int](0),)" in table
    assert "advance" not in table.split("compiled more than once")[1]


def test_options_before_the_double_dash_are_the_profiler_own(monkeypatch, capsys):
    """``first-run --rounds 2 -- demo ...``: --rounds is ours, the rest is bpa's (argparse's
    REMAINDER used to swallow --rounds into the bpa command line)."""
    calls = []
    monkeypatch.setattr(benchmarking, "first_run_times",
                        lambda argv, rounds: calls.append((list(argv), rounds)) or [])
    assert benchmarking.main(["first-run", "--rounds", "2", "--", "demo", "--steps", "2"]) == 0
    assert calls == [(["demo", "--steps", "2"], 2)]
    capsys.readouterr()


def test_profiler_arguments_are_checked():
    with pytest.raises(ValueError, match="rounds must be a positive integer, got 0"):
        benchmarking.first_run_times(["demo"], rounds=0)
    with pytest.raises(SystemExit, match="2"):
        benchmarking.main(["compile"])


def test_compile_profile_runs_the_command_in_a_fresh_process(tmp_path):
    prof = benchmarking.compile_profile(["devices", "--max-cameras", "0"], cache_dir=tmp_path)
    assert prof.returncode == 0
    assert prof.kernels == [] and prof.compile_s == 0.0
    assert prof.wall_s > 0
    assert benchmarking.compile_profile(["no-such-command"], cache_dir=tmp_path).returncode == 2
