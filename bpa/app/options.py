"""The options of every ``bpa`` sub-command, and nothing else.

Only :mod:`argparse` is imported here, so that ``bpa --help`` and ``bpa COMMAND --help`` answer
at once: a command's module (:mod:`bpa.app.commands`), which loads NumPy, Numba and the floors it
needs, is imported by the CLI only when that command runs. Each ``_name(p)`` below adds the
description and options of one command to its sub-parser ``p``.

One vocabulary: an option has the same name, the same short form and the same meaning in every
command that takes it (a test walks every parser to keep it so). Options several commands share
come from one parent parser each (:data:`PARENTS`): the virtual rig's image (``--width``,
``--height``, ``--seed``), ``--quiet`` and ``--json``. Every length states its unit: millimetres
on the rig (``bpa demo``), the input file's own units for a point file (``bpa reconstruct``,
``bpa average``). Results go to stdout (text, or one JSON object with ``--json``), progress,
warnings and errors to stderr. An old spelling of a renamed option still works, with a warning
(:data:`DEPRECATED`).
"""
from __future__ import annotations

import argparse
import math
import re
import sys

from bpa.app._config import DEFAULT_STEPS

__all__ = ["AVERAGING_METHODS", "COMMANDS", "DEPRECATED", "PARENTS", "add_commands"]

# The averaging package's methods (averaging._config.METHODS, which it does not export); a test
# keeps the two in step.
AVERAGING_METHODS = ("match", "pairs", "grid")

#: Old spelling -> the option that replaced it (the old one still works, with a warning).
DEPRECATED = {"--c": "--radius-factor", "--scale": "--mesh-scale"}

#: Help of the ball-radius constant c, shared by every command that takes it.
_FACTOR_HELP = "the constant c in the ball radius r = c*d (dimensionless; default 2.5, the paper's best)"


# ------------------------------------------------------------------ value types

def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _seconds(text: str) -> float:
    """A positive, finite number of seconds."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive, finite number of seconds, got {text!r}")
    return value


def _length(text: str) -> float:
    """A positive, finite length."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive, finite length, got {text!r}")
    return value


def _length_or_word(text: str, words: dict, spelled: str):
    """A positive, finite length, or one of ``words`` (the word's value); ``spelled`` names the
    words in the error after "length" (``" or 'auto'"``, ``", 'auto' or 'none'"``)."""
    word = text.strip().lower()
    if word in words:
        return words[word]
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive length{spelled}, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive, finite length{spelled}, got {text!r}")
    return value


def _radius(text: str):
    """A ball radius: a positive, finite length, or ``'auto'``."""
    return _length_or_word(text, {"auto": "auto"}, " or 'auto'")


def _demo_radius(text: str):
    """``bpa demo --radius``: a positive, finite length, ``'auto'`` or ``'paper'``."""
    return _length_or_word(text, {"auto": "auto", "paper": "paper"}, ", 'auto' or 'paper'")


def _max_sigma(text: str):
    """``bpa demo --max-sigma``: a positive, finite length, ``'auto'`` or ``'none'`` (None)."""
    return _length_or_word(text, {"auto": "auto", "none": None}, ", 'auto' or 'none'")


def _counts(minimum: int):
    """A comma-separated list of whole numbers >= ``minimum`` (``'100000,1000000'``)."""
    def parse(text: str) -> list:
        words = [w.strip() for w in text.split(",") if w.strip()]
        if not words:
            raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers, got {text!r}")
        values = []
        for w in words:
            try:
                value = int(w)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"{w!r} is not a whole number (expected comma-separated whole numbers such as "
                    f"'100000,1000000')") from None
            if value < minimum:
                raise argparse.ArgumentTypeError(f"every number must be >= {minimum}, got {w!r}")
            values.append(value)
        return values
    parse.__name__ = "counts"
    return parse


def _names(text: str) -> list:
    """A comma-separated list of names (``'bunny,five-scans'``); the command checks each one."""
    words = [w.strip() for w in text.split(",") if w.strip()]
    if not words:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return words


def _columns(text: str) -> str:
    """Column names of a text point file, comma-separated (``'x,y,z,nx,ny,nz'``)."""
    words = [w.strip() for w in text.split(",")]
    bad = [w for w in words if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", w)]
    if bad:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated column names such as 'x,y,z,nx,ny,nz', got {text!r}")
    return ",".join(words)


_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def _size(text: str) -> float:
    """Bytes from '8G', '500M', '1.5T', '2e9' (binary units, an optional trailing B)."""
    m = re.fullmatch(r"\s*([0-9.]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:i?B)?\s*", text, re.I)
    if m is None:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (examples: 8G, 500M, 2e9)")
    value = float(m.group(1)) * _UNITS[m.group(2).upper()]
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return value


# ------------------------------------------------------------------ shared options

class _Deprecated(argparse.Action):
    """The old spelling of a renamed option: stores into the new option's ``dest``, warns on
    stderr, and records the spelling used (``args.spelling[dest]``) so that a later message
    names the option as the user typed it."""

    def __call__(self, parser, namespace, values, option_string=None):
        new = DEPRECATED[option_string]
        print(f"{parser.prog}: warning: {option_string} is deprecated and will be removed; "
              f"use {new}", file=sys.stderr)
        setattr(namespace, self.dest, values)
        spelling = dict(getattr(namespace, "spelling", None) or {})
        spelling[self.dest] = option_string
        namespace.spelling = spelling


def _deprecated(p, old: str, dest: str, type) -> None:
    """Accept ``old`` as a hidden, deprecated spelling of the option stored in ``dest``."""
    p.add_argument(old, dest=dest, type=type, action=_Deprecated, default=argparse.SUPPRESS,
                   help=argparse.SUPPRESS)


def _rig_image_parent() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("virtual rig images")
    g.add_argument("--width", type=int, default=1280, metavar="PX",
                   help="camera image width in pixels (default 1280)")
    g.add_argument("--height", type=int, default=960, metavar="PX",
                   help="camera image height in pixels (default 960)")
    g.add_argument("--seed", type=int, default=0,
                   help="seed of the sensor noise and of every random sample (default 0)")
    return p


def _quiet_parent() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress and no summary (warnings and errors still go to stderr; "
                        "--json still prints its result)")
    return p


def _json_parent() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--json", action="store_true",
                   help="print the result as one JSON object on stdout instead of text "
                        "(progress still goes to stderr)")
    return p


#: Parent parsers: options several commands share, defined once.
PARENTS = {"rig": _rig_image_parent(), "quiet": _quiet_parent(), "json": _json_parent()}


def _radius_factor(p) -> None:
    p.add_argument("--radius-factor", "-c", type=float, default=2.5, metavar="C", help=_FACTOR_HELP)
    _deprecated(p, "--c", "radius_factor", float)


def _mesh_scale(p, help: str) -> None:
    p.add_argument("--mesh-scale", type=float, default=None, metavar="S", help=help)


def _close_holes(p) -> None:
    p.add_argument("--close-holes", type=int, default=None, metavar="MAX_EDGES",
                   help="close every hole of at most MAX_EDGES boundary edges with new triangles "
                        "(bpa.close_holes; a count, dimensionless); default: leave holes open")


def _weights(p) -> None:
    p.add_argument("--weights", choices=("sigma", "equal"), default="sigma",
                   help="how an averaged point weighs the points it merges: sigma (default): by "
                        "inverse variance 1/sigma^2, from the per-point sigma (predicted standard "
                        "deviation) the camera clouds carry (clouds without one are averaged with "
                        "equal weights); equal: all alike, the paper's method")


_MESH_SCALE_HELP = ("scale factor for --mesh (dimensionless, e.g. 1000 for a mesh in metres); "
                    "default the automatic unit rule (10..200 mm as it is, else scaled to 100 mm)")


# ------------------------------------------------------------------ the commands

def _demo(p) -> None:
    """The description and options of ``bpa demo`` on its sub-parser ``p``."""
    p.description = (
        "Scan an object on the virtual two-camera rig (the built-in pencil holder by default), "
        "average the two cameras' clouds (Koyuncu & Kullu, Section 5), run Ball-Pivoting with the "
        "paper's radius r = c*d(P'), d(P') = 2*min d(P_i), and measure the mesh against the true "
        "surface. Writes to DIR: camera1.ply, camera2.ply, averaged.ply, mesh.ply, report.json, "
        "preview.png (and the scan's scan.json and frames/). A mesh that already stands on the "
        "platform (lowest point at y = 0, centred on the axis, 10..200 mm) is scanned where it is; "
        "any other is moved there, and scaled to 100 mm when its size is outside 10..200 (units "
        "unknown) unless --mesh-scale is given. Lengths are in millimetres. When the mesh misses "
        "its acceptance target (mesh->truth Hausdorff distance < 1 % of the object size, "
        "edge-manifold, consistently oriented), or when its laser lines lie farther apart than "
        "the ball and the normals reach (a warning before meshing names the --steps that would "
        "bridge them), the command says so and exits with status 3 (0 with --warn-only); bad "
        "arguments exit with status 2.")
    p.add_argument("--mesh", metavar="FILE",
                   help="object to scan: a mesh file, or a bundled sample (bunny, spot, fandisk); "
                        "default the built-in pencil holder")
    _mesh_scale(p, _MESH_SCALE_HELP)
    _deprecated(p, "--scale", "mesh_scale", float)
    p.add_argument("--steps", "-n", type=int, default=DEFAULT_STEPS, metavar="N",
                   help=f"platform steps per turn (default {DEFAULT_STEPS}: about a minute of scanning)")
    p.add_argument("--out", "-o", default="demo", metavar="DIR", help="output folder (default ./demo)")
    p.add_argument("--force", action="store_true", help="overwrite a demo already in DIR (never --mesh)")
    p.add_argument("--radius", "-r", type=_demo_radius, default=None, metavar="R",
                   help="ball radius in mm; 'paper': the paper's r = c*d(P') alone; 'auto': the "
                        "default's radii, then the larger radii the gaps between laser lines need "
                        "(default: r = 1.5*d(P') first where it bridges the laser lines, for sharp "
                        "creases, then r = c*d(P'))")
    _radius_factor(p)
    p.add_argument("--measured-d", action="store_true",
                   help="take d(P') measured on the averaged cloud instead of the paper's 2*min d(P_i)")
    _weights(p)
    p.add_argument("--max-sigma", type=_max_sigma, default="auto", metavar="MM",
                   help="leave the averaged points whose merged sigma exceeds MM (in mm) out of the "
                        "mesh; 'auto' (default): 16 times the median merged sigma, with --weights sigma; "
                        "'none': keep every point")
    p.add_argument("--no-preview", action="store_true", help="do not render preview.png")
    _color_pass(p)
    p.add_argument("--warn-only", action="store_true",
                   help="exit with status 0 even when the mesh misses its acceptance target or "
                        "its laser lines are too far apart (the message is still printed)")
    g = p.add_argument_group("several poses")
    g.add_argument("--poses", type=int, default=1, metavar="N",
                   help="scan the object in N resting poses (upright, then stable poses with "
                        "another face down, see --choose), register them with no hint and "
                        "fuse them into one mesh (default 1: upright only). Writes DIR/poses/NAME/ "
                        "per pose, averaged.ply, mesh.ply, report.json and preview.png; the "
                        "target is >= 99 %% of the true surface within 0.5 mm of the mesh and "
                        "truth->mesh Hausdorff <= 1 %% of the object size (else status 3)")
    g.add_argument("--choose", choices=("coverage", "probable"), default="coverage",
                   help="which resting poses follow the upright one with --poses 2 or more: "
                        "'coverage' (default) the poses predicted to show the most surface the "
                        "earlier poses leave unseen, 'probable' the most probable stable poses")
    _close_holes(g)


def _color_pass(p) -> None:
    p.add_argument("--color-pass", action="store_true",
                   help="take each point's colour from an extra frame per step with the rig's "
                        "light on and the laser off (FabScan's lit colour pass; the virtual rig "
                        "lights its object), instead of the laser-off frame under the room's light")


def _scan(p) -> None:
    """The description and options of ``bpa scan`` on its sub-parser ``p``."""
    p.description = (
        "Turn the platform through a full turn in --steps steps; at each step every camera takes "
        "a laser-off and a laser-on frame, the stripe is profiled and triangulated, and the step "
        "is written to DIR/frames/. At the end DIR/camera1.ply, DIR/camera2.ply ... hold one "
        "cloud per camera, in millimetres (normals and per-point camera, frame, row, col). "
        "Without --port the virtual rig renders the built-in pencil holder (or --mesh FILE, "
        "placed on the platform by the same rule as in `bpa demo`).")
    p.add_argument("--out", "-o", required=True, metavar="DIR", help="output folder")
    p.add_argument("--steps", "-n", type=int, default=400, metavar="N",
                   help="platform steps per turn (default 400)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted scan in DIR")
    p.add_argument("--platform-deg", type=float, default=None, metavar="DEG",
                   help="with --resume: where the platform stands now, in degrees, when the scan "
                        "was cut off during a move (the refusal to resume names the angles it can be "
                        "at); otherwise the scan's own record is used")
    p.add_argument("--force", action="store_true",
                   help="overwrite a scan already in DIR (never --mesh or --calibration)")
    _color_pass(p)
    p.add_argument("--pose", metavar="NAME",
                   help="one pose of a scan in several poses: write it to DIR/poses/NAME/ (NAME: "
                        "letters, digits, _ . -); scan each pose with its own NAME, turning the "
                        "object by hand in between, then fuse them with `bpa fuse DIR`")
    v = p.add_argument_group("virtual rig")
    v.add_argument("--mesh", metavar="FILE",
                   help="object to scan: a mesh file trimesh reads, or a bundled sample (bunny, spot, "
                        "fandisk)")
    v.add_argument("--object", choices=["pencil-holder", "sphere"], default="pencil-holder",
                   help="built-in object when no --mesh is given (default pencil-holder)")
    _mesh_scale(v, _MESH_SCALE_HELP)
    v.add_argument("--rest-pose", type=int, default=0, metavar="K",
                   help="lay the object in its K-th most probable stable resting pose with another "
                        "face down (trimesh.poses.compute_stable_poses; default 0: upright as "
                        "placed); the upright placement fixes the scale, so the poses fit together")
    r = p.add_argument_group("real rig")
    r.add_argument("--port", metavar="P", help="serial port of the turntable/laser board")
    r.add_argument("--firmware", choices=["horus", "fabscan"], default="horus",
                   help="board firmware (default horus)")
    r.add_argument("--camera", type=int, action="append", metavar="I",
                   help="OpenCV camera index; repeat for each camera, in calibration order")
    r.add_argument("--calibration", metavar="JSON",
                   help="rig calibration (cameras, planes, turntable), e.g. a previous scan.json")


_COLUMNS_HELP = ("column names of a text point file, comma-separated, e.g. x,y,z,nx,ny,nz or "
                 "x,y,z,red,green,blue (skip or _ for a column to ignore); needed where the suffix "
                 "or header leaves the columns ambiguous")
_UNIT_HELP = ("length unit of the input coordinates, printed after every length (default mm, the "
              "unit of bpa scan's clouds); it changes no number")


def _average(p) -> None:
    """The description and options of ``bpa average`` on its sub-parser ``p``."""
    p.description = (
        "Average two (or more) cameras' clouds, given in one world frame, into the reduced cloud "
        "P' (Koyuncu & Kullu, Section 5). Writes a PLY whose vertices carry count_0, count_1, ...: "
        "how many points of each input cloud each output averages. Prints d(P_i), d(P), the region "
        "size s, d(P') and the suggested ball radius, in the clouds' units (--unit).")
    p.add_argument("clouds", nargs="+", metavar="CLOUD", help="input clouds (.ply, .xyz, ...), one per camera")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="averaged cloud to write (.ply)")
    p.add_argument("--columns", type=_columns, metavar="NAMES", help=_COLUMNS_HELP)
    p.add_argument("--region-size", type=_length, default=None, metavar="S",
                   help="region size s, in the clouds' units (default: the smallest d(P_i))")
    p.add_argument("--method", choices=AVERAGING_METHODS, default=AVERAGING_METHODS[0],
                   help="match (default): greedy one-point-per-cloud matching within s*sqrt(3); "
                        "pairs: mutual nearest neighbours within s; grid: the paper's fixed grid")
    p.add_argument("--match-radius", type=_length, default=None, metavar="R",
                   help="largest distance between averaged points, in the clouds' units (match, pairs)")
    _weights(p)
    _radius_factor(p)
    p.add_argument("--unit", default="mm", metavar="NAME", help=_UNIT_HELP)
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists (never an input)")


def _reconstruct(p) -> None:
    """The description and options of ``bpa reconstruct`` on its sub-parser ``p``."""
    p.description = ("Reconstruct a mesh from a point cloud with the Ball-Pivoting Algorithm. "
                     "Input: PLY (with or without normals), text clouds (.xyz, .xyzn, .xyzrgb, "
                     ".pts, CSV; --columns where ambiguous) or the vertices of a mesh file. "
                     "Output: PLY, OBJ, STL or OFF by suffix. Lengths are in the units of the "
                     "point file.")
    p.add_argument("input", nargs="?", help="point file; omit it and pass --sample to use a built-in cloud")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="mesh file to write (.ply, .obj, .stl, .off)")
    p.add_argument("--columns", type=_columns, metavar="NAMES", help=_COLUMNS_HELP)
    p.add_argument("--radius", "-r", type=_radius, action="append", metavar="R",
                   help="ball radius in the point file's units; repeat for several passes in "
                        "increasing order; or 'auto': r = c*d(P) first, then the larger radii the "
                        "gaps of the cloud need (default: r = c*d(P) alone, the paper's rule)")
    _radius_factor(p)
    p.add_argument("--estimate-normals", action="store_true",
                   help="ignore normals in the file and estimate them (PCA + MST orientation)")
    p.add_argument("--max-sigma", type=_length, default=None, metavar="MM",
                   help="leave out the points whose sigma (the PLY's per-point predicted standard "
                        "deviation, in the point file's units: mm for bpa's scans) exceeds this "
                        "before meshing; they belong to no face (default: keep every point)")
    p.add_argument("--sample", choices=["bunny", "spot", "fandisk"],
                   help="use a built-in cloud sampled from a bundled mesh instead of INPUT")
    p.add_argument("--sample-points", type=int, default=100_000, metavar="N",
                   help="points to sample with --sample (default 100000)")
    p.add_argument("--stats", metavar="JSON", help="also write the reconstruction statistics as JSON")
    p.add_argument("--unit", default="mm", metavar="NAME", help=_UNIT_HELP)
    p.add_argument("--force", action="store_true", help="overwrite existing output files (never the input)")
    p.add_argument("--max-memory", type=_size, metavar="SIZE",
                   help="memory the reconstruction may use beyond the cloud, in bytes, e.g. 8G or "
                        "500M (default: 80%% of what is available); below what the cloud needs in "
                        "memory (~500 bytes a point) it is swept in slabs")
    p.add_argument("--distributed", action="store_true",
                   help="run on Dask in tiles (bpa.distributed; needs the 'distributed' extra); "
                        "normals missing from the input are estimated tile by tile")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --distributed: a Dask scheduler to attach to (default: a local cluster)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="with --distributed and no --scheduler: worker processes (default: all cores)")


def _fuse(p) -> None:
    """The description and options of ``bpa fuse`` on its sub-parser ``p``."""
    p.description = (
        "Fuse scans of one object taken in several poses into one mesh. Each SCAN_DIR is a "
        "finished scan (camera1.ply, camera2.ply ...) or a scan folder whose poses/NAME/ "
        "folders hold one pose each (bpa scan --pose NAME). Every pose is registered into the "
        "frame of the first with no hint (averaging.register_poses), all the poses' camera "
        "clouds are averaged as sources of one averaging (Koyuncu & Kullu, Section 5), "
        "Ball-Pivoting runs with the paper's radius r = c*d(P'), and --close-holes fills what no "
        "pose saw. Writes OUT and a report (registration RMS and overlap per pose, each pose's "
        "share of the model, holes closed and left, watertight). A registration that fails "
        "(too little overlap, a symmetric object) is an error and writes nothing. Lengths are "
        "in the scans' units (mm for bpa scan's clouds).")
    p.add_argument("scans", nargs="+", metavar="SCAN_DIR",
                   help="scan folders, the reference pose first")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="mesh file to write (.ply, .obj, .stl, .off)")
    p.add_argument("--report", metavar="JSON",
                   help="report file to write (default report.json beside OUT)")
    _close_holes(p)
    _radius_factor(p)
    p.add_argument("--max-distance", type=_length, default=None, metavar="D",
                   help="registration correspondence distance in the scans' units (mm for bpa "
                        "scan's clouds); default the larger of 3 mean spacings and the scans' "
                        "recorded laser-line gap; raise it for noisy scans")
    p.add_argument("--force", action="store_true", help="overwrite OUT and the report (never an input)")


def _experiment(p) -> None:
    """The description and options of ``bpa experiment`` on its sub-parser ``p``."""
    p.description = (
        "Scan the pencil holder on the virtual rig (or reuse a scan with --scan), then run "
        "Ball-Pivoting for the paper's sets (a) r = c*d(P') on the averaged cloud and "
        "(b) r = c*d(P) on the plain union, c = 1, 1.5, ..., 4 (Koyuncu & Kullu, "
        "Section 6, Table 1, Figures 11 and 12). Measures faces, covered area and the "
        "distance to the true surface (in mm) of every mesh, and writes DIR/results.json and a "
        "results page (default DIR/experiment.md) with a picture grid beside it.")
    p.add_argument("--steps", "-n", type=int, default=DEFAULT_STEPS, metavar="N",
                   help=f"platform steps per turn (default {DEFAULT_STEPS})")
    p.add_argument("--out", "-o", default="experiment", metavar="DIR",
                   help="folder for the scan, results.json and the page (default ./experiment)")
    p.add_argument("--scan", metavar="DIR",
                   help="reuse the finished scan in DIR (camera1.ply, camera2.ply, e.g. a `bpa demo` "
                        "folder) instead of scanning")
    p.add_argument("--mesh", metavar="FILE",
                   help="the object (a mesh file or bundled sample; default the pencil holder, the "
                        "paper's object); with --scan, the object that scan was taken of")
    _mesh_scale(p, _MESH_SCALE_HELP)
    p.add_argument("--page", default=None, metavar="MD",
                   help="results page to write (default DIR/experiment.md, in the --out folder); "
                        "the grid goes next to it as <name>-grid.png")
    p.add_argument("--measured-d", action="store_true",
                   help="set (a) with d(P') measured on P' instead of the paper's 2*min d(P_i)")
    p.add_argument("--samples", type=int, default=10_000, metavar="K",
                   help="surface samples per direction for the distances (default 10000)")
    p.add_argument("--force", action="store_true",
                   help="overwrite the page, the grid, results.json and a scan in DIR")


def _devices(p) -> None:
    """The description and options of ``bpa devices`` on its sub-parser ``p``."""
    p.description = ("List serial ports (pyserial) and the OpenCV camera indices that deliver "
                     "frames (needs the 'camera' extra).")
    p.add_argument("--max-cameras", type=int, default=8, metavar="N",
                   help="probe camera indices 0..N-1 (default 8; 0 skips cameras)")


class _BenchJson(argparse.Action):
    """``bench --json``: print the rows as JSON; ``--json FILE``, the old spelling of
    ``--output FILE``, still writes FILE, with a warning."""

    def __call__(self, parser, namespace, values, option_string=None):
        namespace.json = True if values is None else namespace.json
        if values is not None:
            print(f"{parser.prog}: warning: --json FILE is deprecated and will be removed; "
                  f"use --output FILE (-o FILE)", file=sys.stderr)
            namespace.output = values


def _bench(p) -> None:
    """The description and options of ``bpa bench`` on its sub-parser ``p``."""
    p.description = ("Runs each implementation in a fresh process on the same cloud and prints "
                     "time, microseconds per point, peak memory, faces, boundary edges, "
                     "non-manifold edges and empty-ball violations (sampled).")
    p.add_argument("--sizes", type=_counts(1), default="100000,1000000", metavar="N,N,...",
                   help="comma-separated point counts (default 100000,1000000)")
    p.add_argument("--cases", type=_names, default="bunny,five-scans", metavar="NAME,...",
                   help="comma-separated cases: bunny, bunny-3radii, five-scans, two-cameras, "
                        "fandisk, fandisk-five-scans")
    p.add_argument("--impl", type=_names, default="bpa,ctsilva,open3d,meshlab", metavar="NAME,...",
                   help="comma-separated implementations: bpa, ctsilva (BPA_BENCH_CTSILVA: the "
                        "path of its built driver; skipped with the reason when unset), open3d, "
                        "meshlab")
    p.add_argument("--repeats", type=int, default=1, metavar="N",
                   help="runs of each implementation and thread count, interleaved round by "
                        "round; above 1 a table of medians follows (default 1)")
    p.add_argument("--workers", type=_counts(0), default="1,0", metavar="N,N,...",
                   help="comma-separated thread counts for bpa (0: all cores; default 1,0)")
    p.add_argument("--meshlab-max", type=int, default=200_000, metavar="N",
                   help="skip MeshLab above this many points (it is superlinear)")
    p.add_argument("--timeout", type=_seconds, default=600.0, metavar="SECONDS",
                   help="seconds per run before giving up (default 600)")
    p.add_argument("--no-compile-time", action="store_true",
                   help="skip measuring the first-call compile time (about a minute)")
    p.add_argument("-o", "--output", metavar="OUT", help="also write the rows as JSON to OUT (.json)")
    p.add_argument("--json", nargs="?", const=None, default=False, action=_BenchJson, metavar="FILE",
                   help="print the rows as one JSON object on stdout instead of the table "
                        "(progress still goes to stderr); --json FILE is the old spelling of -o FILE")
    p.add_argument("--force", action="store_true", help="overwrite the JSON file")


def _warmup(p) -> None:
    """The description and options of ``bpa warmup`` on its sub-parser ``p``."""
    p.description = ("Compile the Numba kernels every command uses, once for this machine, and "
                     "say where the compiled code is cached and how long it took. Later runs "
                     "start without compiling.")


#: Sub-command name -> (one-line help, the function that adds its options, the parent parsers
#: whose options it shares). Order is the order shown by ``bpa --help``: the main job first,
#: then the stages in the order data flows through them (scan -> average -> reconstruct), then
#: the tools.
COMMANDS = {
    "demo": ("scan an object on the virtual rig and turn it into a mesh, with a report and a picture",
             _demo, ("rig", "quiet", "json")),
    "scan": ("scan an object: virtual rig by default, real rig with --port/--camera", _scan,
             ("rig", "quiet", "json")),
    "fuse": ("register scans of several poses with no hint and fuse them into one mesh", _fuse,
             ("quiet", "json")),
    "average": ("average the cameras' point clouds into one reduced cloud P'", _average,
                ("quiet", "json")),
    "reconstruct": ("point cloud -> triangle mesh (Ball-Pivoting)", _reconstruct, ("quiet", "json")),
    "experiment": ("the paper's ball-radius experiment: sets (a) and (b), c = 1 ... 4, on one scan",
                   _experiment, ("rig", "quiet", "json")),
    "devices": ("list serial ports and cameras", _devices, ("json",)),
    "bench": ("benchmark Ball-Pivoting against ctsilva/bpa, Open3D and MeshLab on this machine", _bench, ("quiet",)),
    "warmup": ("compile the kernels once for this machine, so that the first real run is fast",
               _warmup, ("quiet",)),
}


def _reconstruct_conflicts(args) -> str | None:
    """Options of ``bpa reconstruct`` that contradict each other, as a message (None: none)."""
    for flag, value in (("--workers", args.workers), ("--scheduler", args.scheduler)):
        if value is not None and not args.distributed:
            return f"{flag} applies to --distributed only; add --distributed or drop {flag}"
    if args.workers is not None and args.scheduler is not None:
        return ("--workers starts a local cluster of N processes, --scheduler attaches to a "
                "running one: give one of them")
    if args.workers is not None and args.workers < 1:
        return f"--workers must be >= 1, got {args.workers}"
    if args.max_sigma is not None:
        if args.sample:
            return "--max-sigma needs an INPUT whose points carry a sigma; --sample has none"
        if args.distributed:
            return "--max-sigma is not available with --distributed"
    if args.radius and "auto" in args.radius:
        if len(args.radius) > 1:
            return "--radius auto chooses every radius: give it alone, or give numbers only"
        if args.distributed:
            return "--radius auto is not available with --distributed: give the radii as numbers"
    return None


def _scan_conflicts(args) -> str | None:
    """Options of ``bpa scan`` that contradict each other, as a message (None: none)."""
    if args.resume and args.force:
        return ("--resume and --force cannot be combined: --resume continues the scan in DIR, "
                "--force discards it and scans again from the first step")
    if args.platform_deg is not None and not args.resume:
        return "--platform-deg applies to --resume only (a new scan starts where the platform stands)"
    if args.color_pass and args.port is not None:
        return ("--color-pass needs a light the scan can switch on, and a rig opened with --port "
                "has none: in Python, give hardware.Rig(light=...) an object with on() and off()")
    if args.rest_pose != 0 and args.port is not None:
        return ("--rest-pose lays the virtual object down; on a real rig turn the object by hand "
                "and give each pose its --pose NAME")
    if args.rest_pose < 0:
        return f"--rest-pose must be >= 0, got {args.rest_pose}"
    return None


def _demo_conflicts(args) -> str | None:
    """Options of ``bpa demo`` that contradict each other, as a message (None: none)."""
    if args.poses < 1:
        return f"--poses must be >= 1, got {args.poses}"
    if args.close_holes is not None and args.poses < 2:
        return "--close-holes applies to --poses 2 or more (the fused model of several poses)"
    problem = _fuse_conflicts(args)
    if problem:
        return problem
    if isinstance(args.max_sigma, float) and args.weights == "equal":
        return "--max-sigma MM needs the merged sigma of --weights sigma; give --max-sigma none"
    if args.poses >= 2:
        for flag, given in (("--radius", args.radius is not None), ("--measured-d", args.measured_d),
                            ("--max-sigma", isinstance(args.max_sigma, float))):
            if given:
                return (f"{flag} is not available with --poses: the fused model takes the paper's "
                        f"r = c*d(P'), d(P') = 2*min d(P_i)")
        if args.color_pass:
            return ("--color-pass is not available with --poses: the poses are scanned in the "
                    "room's light")
    return None


def _fuse_conflicts(args) -> str | None:
    """Options of ``bpa fuse`` that contradict each other, as a message (None: none)."""
    if args.close_holes is not None and args.close_holes < 3:
        return f"--close-holes must be >= 3 (a hole has at least 3 edges), got {args.close_holes}"
    return None


#: Sub-command name -> a check of options that are each valid but contradict each other; the
#: parser reports them as argparse reports any bad option (usage line, exit status 2).
_CONFLICTS = {"reconstruct": _reconstruct_conflicts, "scan": _scan_conflicts,
              "demo": _demo_conflicts, "fuse": _fuse_conflicts}


class _CommandParser(argparse.ArgumentParser):
    """A sub-command's parser that refuses contradicting options (see ``_CONFLICTS``)."""

    conflicts = None

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if not hasattr(namespace, "spelling"):
            namespace.spelling = {}
        problem = self.conflicts(namespace) if self.conflicts else None
        if problem:
            self.error(problem)
        return namespace, extras


def add_commands(parser: argparse.ArgumentParser) -> None:
    """Add every sub-command, with its options, to the top-level ``bpa`` parser."""
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands",
                                parser_class=_CommandParser)
    for name, (help_line, configure, parents) in COMMANDS.items():
        p = sub.add_parser(name, help=help_line, parents=[PARENTS[k] for k in parents])
        p.conflicts = _CONFLICTS.get(name)
        configure(p)
