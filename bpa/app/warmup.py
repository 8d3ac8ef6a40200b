"""Compile the Numba kernels once per machine, before a command's work and its progress bars.

Every kernel is compiled on its first call and cached on disk (``cache=True``), so only the
first run on a machine pays the compile time. This module makes that wait honest and shorter:

* :func:`cold_units` tells, in milliseconds and without compiling anything, whether the
  kernels a command needs are in the cache;
* :func:`prepare` (called by the CLI before a command's work) prints one line, ``compiling
  kernels once for this machine (about N s), cached in DIR``, and compiles them on tiny inputs,
  side by side on as many processes as CPUs are idle now (:func:`free_cpus`), so that no
  progress bar counts compile time;
* :func:`warm` does the same for every unit (``bpa warmup``), and :func:`cache_location`
  says where Numba keeps the cache, by Numba's own rules.

A *unit* is a share of the warm-up, on the same public calls and argument types as the real
work (types, not sizes, decide what Numba compiles); the units are shared out between the
processes longest first (:func:`_plan`), this process taking one share itself:

``scan``        the virtual rig and the scan loop: rendering, the laser-line profiler, the
                camera model, triangulation, the scan's normals
``average``     the averaging routine (with and without colours and sigma) and d(P)
``mesh``        Ball-Pivoting with given normals, the mesh audit, the preview renderer
``reconstruct`` Ball-Pivoting with given and with estimated normals (``bpa reconstruct``)

A unit is warm when a manifest written by its last warm-up process lists kernels that all
have a fresh cache entry (Numba's index matches the kernel's source file); editing a kernel's
file, another Numba version or a removed cache makes it cold again.
"""
from __future__ import annotations

import importlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numba.core.dispatcher import Dispatcher

import bpa.audit
import bpa.normals
import bpa.pivoting
from averaging import average_clouds
from bpa import reconstruct
from bpa.app import preview
from bpa.app.report import mesh_report
from bpa.samples import sample_cloud
from bpa.spacing import mean_spacing
from hardware import place_object, scan, virtual_rig

__all__ = ["UNITS", "COMMAND_UNITS", "COMPILE_SECONDS", "CacheLocation", "WarmupResult",
           "announcement", "cache_location", "cold_units", "estimate_seconds", "free_cpus", "idle_cpus",
           "warm", "prepare"]

#: Every warm-up unit.
UNITS = ("mesh", "scan", "reconstruct", "average")

#: The units each ``bpa`` sub-command needs (commands not listed compile nothing).
COMMAND_UNITS = {
    "demo": ("mesh", "scan", "average"),
    "experiment": ("mesh", "scan", "average"),
    "scan": ("scan",),
    "fuse": ("mesh", "average"),
    "average": ("average",),
    "reconstruct": ("reconstruct",),
    "bench": ("reconstruct",),
    "warmup": UNITS,
}

#: CPU seconds one process takes to compile each unit alone on a fresh cache, for the estimate
#: in the message and for sharing the units out between processes (2026-12-16, commit
#: 48832bc, a 2-core Linux machine; user + system CPU seconds of ``_compile_unit``, which a
#: busy machine inflates far less than wall seconds; see docs/first-run.md).
COMPILE_SECONDS = {"mesh": 14.5, "scan": 16.0, "reconstruct": 13.0, "average": 6.5}

#: Seconds a warm-up process takes to start (interpreter and imports), added to the estimate
#: of each process started (not of this one, which compiles its share itself).
_START_SECONDS = 1.5

#: Our packages: kernels of these are the ones a manifest lists.
_PACKAGES = ("bpa", "averaging", "triangulation", "hardware")

_MANIFEST = "bpa-warmup-{unit}.json"

#: A unit that compiles mostly what another one does is compiled after it in the same
#: process, which then holds that part compiled instead of compiling it a second time side by
#: side ...
_AFTER = {"reconstruct": "mesh"}
#: ... and then compiles only the rest (CPU seconds, measured as :data:`COMPILE_SECONDS`).
_AFTER_SECONDS = {"reconstruct": 1.0}


@dataclass(frozen=True)
class CacheLocation:
    """Where Numba keeps the compiled kernels of this installation.

    Attributes
    ----------
    rule : str
        ``"NUMBA_CACHE_DIR"`` (the environment variable is set), ``"beside the modules"``
        (a ``__pycache__`` folder next to each kernel module, Numba's default where the package
        folder is writable) or ``"user cache"`` (Numba's fallback for a read-only installation,
        e.g. a system site-packages: the user's cache folder, ``~/.cache/numba`` on Linux).
    path : Path
        The root of the cache: the ``NUMBA_CACHE_DIR`` folder, the folder that holds the
        packages (each kernel module's folder has its ``__pycache__``), or the user's Numba
        cache folder.
    """

    rule: str
    path: Path

    def describe(self) -> str:
        """One line for people, e.g. ``/home/me/.cache/numba (user cache)``."""
        if self.rule == "beside the modules":
            return f"the __pycache__ folders under {self.path}"
        return f"{self.path} ({self.rule})"


@dataclass(frozen=True)
class WarmupResult:
    """What :func:`warm` did.

    Attributes
    ----------
    units : tuple of str
        The units asked for.
    compiled : tuple of str
        Those that were cold and were compiled.
    kernels : int
        Kernel specialisations compiled (Numba cache misses) in the warm-up processes.
    seconds : float
        Wall-clock seconds of the whole warm-up.
    processes : int
        Warm-up processes run side by side (0 when everything was warm).
    location : CacheLocation
    """

    units: tuple
    compiled: tuple
    kernels: int
    seconds: float
    processes: int
    location: CacheLocation


# ----------------------------------------------------------------------------------------------
# the tiny inputs of each unit: the same public calls, with the same argument types, as the work

def _warm_scan(folder: Path) -> None:
    """A two-step scan of the pencil holder at 160 x 120 pixels."""
    placement = place_object(None)
    rig = virtual_rig(mesh=placement.mesh, width=160, height=120, seed=0)
    scan(rig, steps=2, out=folder / "scan", progress=False)


def _two_cameras(n: int = 600):
    """Two noisy samplings of the bunny with normals, as the two cameras' clouds."""
    rng = np.random.default_rng(0)
    clouds, normals = [], []
    for k in range(2):
        points, nrm = sample_cloud("bunny", n, seed=k)
        clouds.append(points + rng.normal(scale=0.2, size=points.shape))
        normals.append(nrm)
    return clouds, normals


def _warm_average(folder: Path) -> None:
    clouds, normals = _two_cameras()
    average_clouds(clouds, normals=normals)
    # a scan with colour averages the colours too (sRGB uint8, a validity mask, and each
    # camera's view directions to weight them), and its points by their sigma (inverse-variance
    # means), as the demo does
    rng = np.random.default_rng(1)
    colors = [rng.integers(0, 256, size=(len(c), 3), dtype=np.uint8) for c in clouds]
    average_clouds(clouds, normals=normals, colors=colors,
                   color_valid=[np.ones(len(c), dtype=bool) for c in clouds],
                   view_dirs=[-nrm for nrm in normals],
                   sigma=[rng.uniform(0.01, 0.05, size=len(c)) for c in clouds])
    mean_spacing(np.concatenate(clouds))


def _bunny_mesh(n: int = 3000, normals: bool = True):
    points, nrm = sample_cloud("bunny", n, seed=0)
    radius = 2.5 * mean_spacing(points)
    return reconstruct(points, radius, normals=nrm if normals else None)


def _warm_mesh(folder: Path) -> None:
    """Ball-Pivoting, the audit against a true surface and the preview, as ``bpa demo`` calls them."""
    mesh = _bunny_mesh()
    truth = place_object("bunny").mesh
    mesh_report(mesh, truth, samples=200, seed=0)
    preview.save_preview(mesh, folder / "preview.png", title=["warm-up"], views=((30.0, 25.0),),
                         width=64, height=64, force=True)


def _warm_reconstruct(folder: Path) -> None:
    _bunny_mesh(normals=True)
    _bunny_mesh(normals=False)


_RUNNERS = {"scan": _warm_scan, "average": _warm_average, "mesh": _warm_mesh,
            "reconstruct": _warm_reconstruct}


# ----------------------------------------------------------------------------------------------
# Numba's cache, by Numba's rules

def _our_kernels() -> dict:
    """Every cached Numba kernel of our packages loaded in this process: (module, name) -> dispatcher."""
    out = {}
    for name, module in list(sys.modules.items()):
        if module is None or name.split(".")[0] not in _PACKAGES:
            continue
        for attr, value in list(vars(module).items()):
            if (isinstance(value, Dispatcher) and value.py_func.__module__ == name
                    and value.py_func.__name__ == attr and _cache_of(value) is not None):
                out[(name, attr)] = value
    return out


def _cache_of(kernel):
    """The kernel's on-disk cache (Numba's FunctionCache), or None when it has none."""
    cache = getattr(kernel, "_cache", None)
    return cache if hasattr(cache, "_cache_file") else None


def _is_cached(kernel) -> bool:
    """Whether Numba's index for ``kernel`` is fresh (matches its source file) and not empty."""
    try:
        return bool(_cache_of(kernel)._cache_file._load_index())
    except (AttributeError, OSError, EOFError, ValueError):
        return False


def _anchor():
    """The kernel whose cache folder holds the manifests: the preview's, this package's own."""
    return preview._raster


def cache_location() -> CacheLocation:
    """Where Numba caches our kernels here, as Numba decided it (not as we guess it).

    Numba tries, in order: ``NUMBA_CACHE_DIR`` when set; a ``__pycache__`` folder beside each
    module when that folder can be written; else the user's cache folder (``~/.cache/numba``
    on Linux, by ``appdirs``), which is where an installed, read-only site-packages ends up.

    Returns
    -------
    CacheLocation
    """
    locator = _cache_of(_anchor())._impl.locator
    kind = type(locator).__name__
    if kind == "UserProvidedCacheLocator":
        return CacheLocation("NUMBA_CACHE_DIR", Path(numba.config.CACHE_DIR))
    if kind == "InTreeCacheLocator":
        # bpa/app/__pycache__ -> the folder that holds the bpa package
        return CacheLocation("beside the modules", Path(locator.get_cache_path()).parents[2])
    return CacheLocation("user cache", Path(locator.get_cache_path()).parent)


def _manifest_path(unit: str) -> Path:
    return Path(_cache_of(_anchor())._cache_path) / _MANIFEST.format(unit=unit)


def _write_manifest(unit: str, kernels) -> None:
    path = _manifest_path(unit)
    data = {"unit": unit, "numba": numba.__version__, "kernels": sorted(list(k) for k in kernels)}
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=0) + "\n")
    os.replace(tmp, path)


def _unit_is_warm(unit: str) -> bool:
    try:
        data = json.loads(_manifest_path(unit).read_text())
    except (OSError, ValueError):
        return False
    if data.get("numba") != numba.__version__ or not data.get("kernels"):
        return False
    for module_name, name in data["kernels"]:
        try:
            kernel = getattr(importlib.import_module(module_name), name)
        except (ImportError, AttributeError):
            return False  # a kernel was renamed or removed since: compile again
        if not isinstance(kernel, Dispatcher) or not _is_cached(kernel):
            return False
    return True


def _units(units) -> tuple:
    if isinstance(units, str):
        units = (units,)
    units = tuple(units)
    unknown = [u for u in units if u not in _RUNNERS]
    if unknown:
        raise ValueError(f"units must be among {UNITS}, got {unknown}")
    return units


def cold_units(units=UNITS) -> tuple:
    """The units whose kernels are not all in the cache (compiles nothing).

    Parameters
    ----------
    units : str or sequence of str
        Among :data:`UNITS`.

    Returns
    -------
    tuple of str
        In the order given.
    """
    return tuple(u for u in _units(units) if not _unit_is_warm(u))


#: Where Linux counts each CPU's busy and idle time since boot (ticks).
_PROC_STAT = Path("/proc/stat")

#: Seconds between the two readings of :data:`_PROC_STAT`: long enough for a few hundred
#: ticks on two cores, short enough not to be felt before a command starts.
_SAMPLE_SECONDS = 0.15


def _cpu_ticks():
    """(idle, total) ticks of all CPUs together and the number of CPUs, from /proc/stat; None
    where it cannot be read (not Linux)."""
    try:
        lines = _PROC_STAT.read_text().splitlines()
    except OSError:
        return None
    try:
        # cpu  user nice system idle iowait irq softirq steal guest guest_nice
        ticks = [int(v) for v in lines[0].split()[1:9]]
    except (IndexError, ValueError):
        return None
    if len(ticks) < 5:
        return None
    n = sum(1 for line in lines if line.startswith("cpu") and line[3:4].isdigit())
    return ticks[3] + ticks[4], sum(ticks), max(n, 1)


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def idle_cpus(interval: float = _SAMPLE_SECONDS) -> float:
    """How many CPUs sit idle now: /proc/stat read twice, ``interval`` seconds apart.

    What the CPUs do now, not the 1-minute load average, which trails a minute behind (the
    load of a job that has just ended still reads as busy). Where /proc/stat is missing, the
    CPU count less the 1-minute load average beyond one process (this one), and where that is
    missing too, every CPU.

    Returns
    -------
    float
        Between 0 and the number of CPUs this process may run on.
    """
    cpus = _usable_cpus()
    first = _cpu_ticks()
    if first is not None:
        time.sleep(interval)
        second = _cpu_ticks()
        if second is not None and second[1] > first[1]:
            idle = second[2] * (second[0] - first[0]) / (second[1] - first[1])
            return float(min(cpus, max(0.0, idle)))
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # no load average on this platform
        return float(cpus)
    return float(min(cpus, max(0.0, cpus - max(0.0, load - 1.0))))


def free_cpus(idle=None) -> int:
    """CPUs free for compiling side by side: the idle CPUs (:func:`idle_cpus`, or ``idle`` when
    given) rounded to the nearest whole one, at least 1. Compiling side by side on CPUs that
    other work keeps busy only adds the processes' start-up and the kernels they share."""
    idle = idle_cpus() if idle is None else float(idle)
    return max(1, min(_usable_cpus(), int(math.floor(idle + 0.5))))


def _processes(n_units: int, processes) -> int:
    if processes is None:
        processes = free_cpus()
    if not isinstance(processes, (int, np.integer)) or isinstance(processes, bool) or processes < 1:
        raise ValueError(f"processes must be a positive integer, got {processes!r}")
    return max(1, min(int(processes), n_units))


def _groups(units) -> list:
    """``units`` in groups that one process compiles one after the other: a unit of
    :data:`_AFTER` joins the unit it follows (it then compiles only what that one did not);
    each group with its estimated seconds, longest first."""
    groups = {u: [u] for u in units if _AFTER.get(u) not in units}
    for u in units:
        if _AFTER.get(u) in units:
            groups[_AFTER[u]].append(u)

    def seconds(group):
        return sum(_AFTER_SECONDS[u] if u in _AFTER and _AFTER[u] in group else COMPILE_SECONDS[u]
                   for u in group)
    return sorted(((tuple(g), seconds(g)) for g in groups.values()), key=lambda gs: -gs[1])


def _plan(units, processes: int) -> list:
    """The units of each process, longest group first onto the least loaded process; process
    0 is this one (no start-up), the others are started. Returns ``[(units, seconds), ...]``,
    this process first, without processes left empty."""
    plan = [([], 0.0)] + [([], _START_SECONDS) for _ in range(processes - 1)]
    for group, seconds in _groups(tuple(units)):
        i = min(range(len(plan)), key=lambda k: plan[k][1])
        plan[i] = (plan[i][0] + list(group), plan[i][1] + seconds)
    return [(tuple(u), s) for k, (u, s) in enumerate(plan) if u or k == 0]


def estimate_seconds(units, processes=None) -> float:
    """About how long compiling ``units`` takes here, side by side on ``processes`` processes.

    Parameters
    ----------
    units : str or sequence of str
    processes : int, optional
        Default: :func:`free_cpus`.

    Returns
    -------
    float
        The longest process of the plan (:data:`COMPILE_SECONDS`, a 2-core machine's figures;
        faster machines compile faster).
    """
    units = _units(units)
    if not units:
        return 0.0
    return max(s for _, s in _plan(units, _processes(len(units), processes)))


# ----------------------------------------------------------------------------------------------
# warming

def _compile_unit(unit: str) -> int:
    """Run ``unit``'s tiny inputs in this process; write its manifest; the kernels compiled."""
    misses_before = _misses()
    with tempfile.TemporaryDirectory(prefix="bpa-warmup-") as tmp:
        _RUNNERS[unit](Path(tmp))
    used = [key for key, kernel in _our_kernels().items() if kernel.overloads]
    _write_manifest(unit, used)
    return _misses() - misses_before


def _misses() -> int:
    return sum(sum(k.stats.cache_misses.values()) for k in _our_kernels().values())


def _child(argv) -> int:
    """Entry point of a warm-up process: compile the units of ``argv`` one after the other,
    printing one JSON line per unit (its name, kernels compiled, seconds) as each is done."""
    for unit in argv:
        t = time.perf_counter()
        kernels = _compile_unit(unit)
        print(json.dumps({"unit": unit, "kernels": kernels, "seconds": time.perf_counter() - t}), flush=True)
    return 0


def _finished(log) -> dict:
    """unit -> kernels compiled, from a warm-up process's JSON lines (other output skipped)."""
    log.seek(0)
    done = {}
    for line in log.read().splitlines():
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict) and "unit" in entry:
            done[entry["unit"]] = int(entry["kernels"])
    return done


def _run_processes(units, processes: int, stream) -> int:
    """Compile ``units`` on ``processes`` processes side by side (:func:`_plan`); the kernels compiled.

    This process compiles its share itself while the others run (one start-up fewer, and it
    then holds those kernels loaded); with one process, everything is compiled here."""
    plan = _plan(units, processes)
    code = "import sys; from bpa.app.warmup import _child; sys.exit(_child(sys.argv[1:]))"
    kernels = 0
    with tempfile.TemporaryDirectory(prefix="bpa-warmup-log-") as logs:
        started = []
        for k, (share, _) in enumerate(plan[1:], start=1):
            log = open(Path(logs) / f"process-{k}.log", "w+")  # a file, not a pipe: never blocks
            started.append((share, log, subprocess.Popen([sys.executable, "-c", code, *share], stdout=log,
                                                         stderr=subprocess.STDOUT, text=True)))
        kernels += sum(_compile_unit(unit) for unit in plan[0][0])
        for share, log, proc in started:
            proc.wait()
            done = _finished(log)
            kernels += sum(done.values())
            left = [u for u in share if u not in done]
            if left and stream is not None:
                # a process that failed (killed, out of memory ...): its units are compiled here
                log.seek(0)
                last = (log.read().strip().splitlines() or ["no output"])[-1]
                print(f"bpa: the warm-up process for {', '.join(map(repr, left))} failed ({last}); "
                      f"compiling {'it' if len(left) == 1 else 'them'} here", file=stream, flush=True)
            kernels += sum(_compile_unit(unit) for unit in left)
            log.close()
    return kernels


def _busy(idle=None) -> bool:
    """Whether other work keeps the CPUs busy: less than half a CPU idle (now, or ``idle``)."""
    return (idle_cpus() if idle is None else idle) < 0.5


def announcement(units, processes: int, idle=None) -> str:
    """``compiling kernels once for this machine (about N s[, ...])``: the line said before a
    warm-up of ``units`` on ``processes`` processes; ``idle`` is the CPUs found idle (measured
    now when None)."""
    side = f", {processes} processes side by side" if processes > 1 else ""
    busy = ", longer while other work keeps the CPUs busy" if _busy(idle) else ""
    return (f"compiling kernels once for this machine (about {estimate_seconds(units, processes):.0f} s"
            f"{side}{busy})")


def warm(units=UNITS, *, processes=None, stream=None) -> WarmupResult:
    """Compile the kernels of the cold ``units``, in separate processes side by side.

    Parameters
    ----------
    units : str or sequence of str
        Among :data:`UNITS` (default all of them: what ``bpa warmup`` does).
    processes : int, optional
        Processes side by side (default :func:`free_cpus`, at most one per cold unit); with
        one, the units are compiled in this process.
    stream : file, optional
        Where to say that a warm-up process failed (it is then compiled in this process).

    Returns
    -------
    WarmupResult

    Raises
    ------
    ValueError
        An unknown unit, or ``processes`` not a positive integer.
    """
    units = _units(units)
    t = time.perf_counter()
    if processes is not None:
        _processes(1, processes)  # checked even when nothing is cold
    cold = cold_units(units)
    if not cold:
        return WarmupResult(units, cold, 0, time.perf_counter() - t, 0, cache_location())
    # one unit needs one process: no need to look at the CPUs
    n = _processes(len(cold), processes if processes is not None or len(cold) > 1 else 1)
    kernels = _run_processes(cold, n, stream)
    return WarmupResult(units, cold, kernels, time.perf_counter() - t, len(_plan(cold, n)), cache_location())


def prepare(command: str, *, quiet: bool = False, stream=None):
    """Before ``bpa COMMAND`` works: compile what it needs if the cache is cold, and say so.

    Prints ``bpa: compiling kernels once for this machine (about N s), cached in DIR`` on
    ``stream`` (default stderr) unless ``quiet``, then :func:`warm`. Nothing happens when the
    command needs no kernels or they are all cached.

    Parameters
    ----------
    command : str
        A ``bpa`` sub-command (see :data:`COMMAND_UNITS`).
    quiet : bool
    stream : file, optional

    Returns
    -------
    WarmupResult or None
        None when nothing was compiled.
    """
    stream = sys.stderr if stream is None else stream
    cold = cold_units(COMMAND_UNITS.get(command, ()))
    if not cold:
        return None
    idle = idle_cpus() if len(cold) > 1 else None  # one look at the CPUs, for the plan and the line
    processes = free_cpus(idle) if idle is not None else 1
    if not quiet:
        print(f"bpa: {announcement(cold, processes, idle)}, cached in {cache_location().describe()}",
              file=stream, flush=True)
    return warm(cold, processes=processes, stream=stream)
