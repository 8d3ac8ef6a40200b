"""Compile the Numba kernels once per machine, before a command's work and its progress bars.

Every kernel is compiled on its first call and cached on disk (``cache=True``), so only the
first run on a machine pays the compile time. This module makes that wait honest and shorter:

* :func:`cold_units` tells, in milliseconds and without compiling anything, whether the
  kernels a command needs are in the cache;
* :func:`prepare` (called by the CLI before a command's work) prints one line, ``compiling
  kernels once for this machine (about N s), cached in DIR``, and compiles them on tiny inputs,
  in separate processes side by side where CPUs are free, so that no progress bar counts
  compile time;
* :func:`warm` does the same for every unit (``bpa warmup``), and :func:`cache_location`
  says where Numba keeps the cache, by Numba's own rules.

A *unit* is what one warm-up process compiles, on the same public calls and argument types
as the real work (types, not sizes, decide what Numba compiles):

``scan``        the virtual rig and the scan loop: rendering, the laser-line profiler, the
                camera model, triangulation, the scan's normals
``average``     the averaging routine (with and without colours) and d(P)
``mesh``        Ball-Pivoting with given normals, the mesh audit, the preview renderer
``reconstruct`` Ball-Pivoting with given and with estimated normals (``bpa reconstruct``)

A unit is warm when a manifest written by its last warm-up process lists kernels that all
have a fresh cache entry (Numba's index matches the kernel's source file); editing a kernel's
file, another Numba version or a removed cache makes it cold again.
"""
from __future__ import annotations

import importlib
import json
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
           "cache_location", "cold_units", "estimate_seconds", "free_cpus", "warm", "prepare"]

#: Every warm-up unit, longest compile first.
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

#: Seconds one process takes to compile each unit on a cold cache, for the estimate in the
#: message: the per-kernel compile times of ``bpa demo --steps 60`` (2026-12-16, commit
#: adb1873, a 2-core Linux machine at low load; ``python -m bpa.app.benchmarking compile --
#: demo --steps 60``, see docs/first-run.md) summed over the kernels each unit compiles.
COMPILE_SECONDS = {"mesh": 27.0, "scan": 15.0, "reconstruct": 25.0, "average": 4.0}

#: Seconds a warm-up process takes to start (imports), added to the estimate.
_START_SECONDS = 3.0

#: Our packages: kernels of these are the ones a manifest lists.
_PACKAGES = ("bpa", "averaging", "triangulation", "hardware")

_MANIFEST = "bpa-warmup-{unit}.json"

#: A unit that compiles mostly what another one does starts after it, and then loads that
#: part from the cache instead of compiling it a second time side by side.
_AFTER = {"reconstruct": "mesh"}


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
    # camera's view directions to weight them)
    rng = np.random.default_rng(1)
    colors = [rng.integers(0, 256, size=(len(c), 3), dtype=np.uint8) for c in clouds]
    average_clouds(clouds, normals=normals, colors=colors,
                   color_valid=[np.ones(len(c), dtype=bool) for c in clouds],
                   view_dirs=[-nrm for nrm in normals])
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


def free_cpus() -> int:
    """CPUs not busy with other work now: the CPU count less the 1-minute load beyond one
    process (ours), at least 1. Compiling side by side on a machine that is already busy only
    adds the processes' start-up and the kernels they share."""
    cpus = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # no load average on this platform
        return cpus
    return max(1, min(cpus, int(cpus - max(0.0, load - 1.0))))


def _busy() -> bool:
    """Whether other work already keeps every CPU busy (the 1-minute load above the CPU count)."""
    try:
        return os.getloadavg()[0] > (os.cpu_count() or 1)
    except (AttributeError, OSError):
        return False


def _processes(n_units: int, processes) -> int:
    if processes is None:
        processes = free_cpus()
    if not isinstance(processes, (int, np.integer)) or isinstance(processes, bool) or processes < 1:
        raise ValueError(f"processes must be a positive integer, got {processes!r}")
    return max(1, min(int(processes), n_units))


def _schedule(units, processes: int) -> float:
    """Wall seconds of running ``units`` longest first on ``processes`` processes."""
    loads = [0.0] * processes
    for u in sorted(units, key=lambda u: -COMPILE_SECONDS[u]):
        i = loads.index(min(loads))
        loads[i] += COMPILE_SECONDS[u] + _START_SECONDS
    return max(loads) if loads else 0.0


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
        From :data:`COMPILE_SECONDS` (a 2-core machine's figures; faster machines compile
        faster).
    """
    units = _units(units)
    return _schedule(units, _processes(len(units), processes)) if units else 0.0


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
    """Entry point of a warm-up process: compile one unit, print what it compiled as JSON."""
    t = time.perf_counter()
    kernels = _compile_unit(argv[0])
    print(json.dumps({"unit": argv[0], "kernels": kernels, "seconds": time.perf_counter() - t}))
    return 0


def _run_processes(units, processes: int, stream) -> int:
    """Compile each unit in its own process, ``processes`` at a time; the kernels compiled.

    With one process at a time the units are compiled in this process instead (no start-up,
    no kernel compiled twice, and this process then holds them loaded)."""
    if processes == 1:
        return sum(_compile_unit(unit) for unit in sorted(units, key=lambda u: -COMPILE_SECONDS[u]))
    code = "import sys; from bpa.app.warmup import _child; sys.exit(_child(sys.argv[1:]))"
    todo = sorted(units, key=lambda u: -COMPILE_SECONDS[u])
    running, kernels = {}, 0
    with tempfile.TemporaryDirectory(prefix="bpa-warmup-log-") as logs:
        while todo or running:
            busy = set(todo) | set(running)
            ready = [u for u in todo if _AFTER.get(u) not in busy]
            while ready and len(running) < processes:
                unit = ready.pop(0)
                todo.remove(unit)
                log = open(Path(logs) / f"{unit}.log", "w+")  # a file, not a pipe: never blocks
                running[unit] = (subprocess.Popen([sys.executable, "-c", code, unit], stdout=log,
                                                  stderr=subprocess.STDOUT, text=True), log)
            done = [u for u, (proc, _) in running.items() if proc.poll() is not None]
            if not done:
                time.sleep(0.05)
                continue
            for unit in done:
                proc, log = running.pop(unit)
                log.seek(0)
                lines = log.read().strip().splitlines()
                log.close()
                if proc.returncode == 0:
                    kernels += json.loads(lines[-1])["kernels"]
                    continue
                # A process that failed (killed, out of memory ...): compile the unit here instead.
                if stream is not None:
                    print(f"bpa: the warm-up process for {unit!r} failed "
                          f"({(lines or ['no output'])[-1]}); compiling it here", file=stream, flush=True)
                kernels += _compile_unit(unit)
    return kernels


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
    n = _processes(max(1, len(units)), processes)
    cold = cold_units(units)
    n = min(n, len(cold))
    kernels = _run_processes(cold, n, stream) if cold else 0
    return WarmupResult(units, cold, kernels, time.perf_counter() - t, n, cache_location())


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
    if not quiet:
        busy = ", longer while other work keeps the CPUs busy" if _busy() else ""
        print(f"bpa: compiling kernels once for this machine (about {estimate_seconds(cold):.0f} s{busy}), "
              f"cached in {cache_location().describe()}", file=stream, flush=True)
    return warm(cold, stream=stream)
