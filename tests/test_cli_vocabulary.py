"""One vocabulary on the command line: every sub-command's parser, walked option by option.

The same thing has the same option name (and short form) in every command; every option that
takes a length, a duration or a factor says its unit in its help; scripts get ``--quiet`` and
``--json`` where they would parse a result; an old spelling still works, with a warning.
"""
from __future__ import annotations

import argparse
import importlib.util
import re
from collections import defaultdict

import pytest

from bpa.app import options
from bpa.app.cli import build_parser, main
from bpa.app.errors import CommandError


def _commands() -> dict:
    """Sub-command name -> its parser."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _options(parser) -> list:
    """The visible optional arguments of ``parser`` (no --help, no deprecated spelling)."""
    return [a for a in parser._actions if a.option_strings and a.help is not argparse.SUPPRESS
            and not isinstance(a, argparse._HelpAction)]


COMMANDS = _commands()

#: Short options that mean "where the command writes" in every command: a folder (--out) in
#: demo, scan and experiment, a file (--output) in average, reconstruct and bench.
_SHARED_SHORT = {"-o": {"out", "output"}}


def test_every_command_of_the_table_has_a_parser_and_a_module():
    assert list(COMMANDS) == list(options.COMMANDS)
    for name in COMMANDS:
        if name == "warmup" and importlib.util.find_spec("bpa.app.commands.warmup") is None:
            continue  # its run(args) lives in its own module, written beside the kernels' warm-up
        assert importlib.util.find_spec(f"bpa.app.commands.{name}") is not None, name


def test_one_destination_has_one_set_of_option_names():
    flags = defaultdict(dict)           # dest -> {command: option strings}
    for name, parser in COMMANDS.items():
        for action in _options(parser):
            flags[action.dest][name] = tuple(sorted(action.option_strings))
    mixed = {dest: seen for dest, seen in flags.items() if len(set(seen.values())) > 1}
    assert not mixed, mixed


#: Options that take a comma-separated list of what another command takes one of (a benchmark
#: sweeps them).
_SWEEPS = {("bench", "workers")}


def test_one_destination_has_one_metavar():
    metavars = defaultdict(dict)        # dest -> {command: metavar}
    for name, parser in COMMANDS.items():
        for action in _options(parser):
            if action.nargs != 0 and (name, action.dest) not in _SWEEPS:
                metavars[action.dest][name] = action.metavar
    mixed = {dest: seen for dest, seen in metavars.items() if len(set(seen.values())) > 1}
    assert not mixed, mixed


def test_one_option_name_has_one_destination():
    dests = defaultdict(set)            # option string -> dests
    for parser in COMMANDS.values():
        for action in parser._actions:
            for flag in action.option_strings:
                dests[flag].add(action.dest)
    mixed = {flag: d for flag, d in dests.items() if len(d) > 1 and d != _SHARED_SHORT.get(flag)}
    assert not mixed, mixed


#: Unit words a number's help may name (or "dimensionless" for a factor).
_UNITS = re.compile(r"\b(mm|millimetres|units|pixels|degrees|seconds|bytes|dimensionless)\b")
_NUMBER_TYPES = (float, options._length, options._radius, options._seconds, options._size)


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_measured_number_states_its_unit(name):
    missing = [a.option_strings[0] for a in _options(COMMANDS[name])
               if a.type in _NUMBER_TYPES and not _UNITS.search(" ".join(a.help.split()))]
    assert not missing, f"bpa {name}: options whose help names no unit: {missing}"


@pytest.mark.parametrize("name, dest, unit", [
    ("demo", "radius", "in mm"), ("reconstruct", "radius", "in the point file's units"),
    ("average", "region_size", "in the clouds' units"), ("average", "match_radius", "in the clouds' units"),
    ("scan", "platform_deg", "in degrees"), ("bench", "timeout", "seconds"),
    ("reconstruct", "max_memory", "in bytes"), ("demo", "width", "in pixels"),
    ("fuse", "max_distance", "in the scans' units"),
])
def test_lengths_name_the_unit_of_their_command(name, dest, unit):
    (action,) = [a for a in _options(COMMANDS[name]) if a.dest == dest]
    assert unit in " ".join(action.help.split())


def test_the_rig_image_options_are_one_group_shared_by_every_rig_command():
    rig = {n: {a.dest: a for a in _options(p) if a.dest in ("width", "height", "seed")}
           for n, p in COMMANDS.items()}
    users = [n for n, found in rig.items() if found]
    assert users == ["demo", "scan", "experiment"]
    for dest in ("width", "height", "seed"):
        assert len({id(rig[n][dest]) for n in users}) == 1, dest     # one action, one help text


@pytest.mark.parametrize("name", ["demo", "scan", "fuse", "average", "reconstruct", "experiment", "bench"])
def test_commands_with_a_result_offer_quiet_and_json(name):
    flags = {f for a in _options(COMMANDS[name]) for f in a.option_strings}
    assert {"--quiet", "-q", "--json"} <= flags


@pytest.mark.parametrize("argv, dest, value, old, new", [
    (["demo", "--c", "3"], "radius_factor", 3.0, "--c", "--radius-factor"),
    (["average", "a.ply", "-o", "b.ply", "--c", "3"], "radius_factor", 3.0, "--c", "--radius-factor"),
    (["demo", "--scale", "1000"], "mesh_scale", 1000.0, "--scale", "--mesh-scale"),
])
def test_old_spellings_parse_to_the_new_option_with_a_warning(capsys, argv, dest, value, old, new):
    args = build_parser().parse_args(argv)
    assert getattr(args, dest) == value and args.spelling == {dest: old}
    assert f"warning: {old} is deprecated and will be removed; use {new}" in capsys.readouterr().err
    assert build_parser().parse_args(argv[:-2] + [new, argv[-1]]).spelling == {}
    assert capsys.readouterr().err == ""


def test_old_spellings_are_hidden_from_help(capsys):
    for name in ("demo", "average", "reconstruct"):
        with pytest.raises(SystemExit, match="^0$"):
            main([name, "--help"])
        text = capsys.readouterr().out
        assert "--radius-factor" in text and not re.search(r"--c\b|--scale\b", text), name


def test_defaults_of_shared_options_agree():
    defaults = defaultdict(set)
    for name, parser in COMMANDS.items():
        for action in _options(parser):
            if action.dest in ("radius_factor", "mesh_scale", "quiet", "json", "force", "seed",
                               "width", "height", "unit", "columns"):
                defaults[action.dest].add(repr(action.default))
    assert {d: v for d, v in defaults.items() if len(v) > 1} == {}


# ------------------------------------------------------------------ check(args): before any work

@pytest.mark.parametrize("argv, message", [
    (["reconstruct", "{t}/in.ply", "-o", "{t}/m.vtk"], "unknown mesh format 'vtk'"),
    (["reconstruct", "{t}/in.ply", "-o", "{t}/in.ply", "--force"], "is the input INPUT"),
    (["reconstruct", "{t}/in.ply", "-o", "{t}/m.ply", "--stats", "{t}/m.ply"],
     "--stats and -o name the same file"),
    (["average", "{t}/in.ply", "{t}/in.ply", "-o", "{t}/a.xyz"], "must be a .ply file"),
    (["average", "{t}/in.ply", "-o", "{t}/in.ply", "--force"], "is the input CLOUD 1"),
    (["bench", "-o", "{t}/b.csv"], "must be a .json file"),
    (["bench", "--cases", "teapot"], "unknown case 'teapot'"),
    (["demo", "--out", "{t}", "--mesh", "{t}/mesh.ply", "--force"], "is the input --mesh"),
    (["demo", "--out", "{t}/d", "--radius-factor", "0"], "--radius-factor must be > 0"),
    (["scan", "--out", "{t}", "--mesh", "{t}/camera1.ply", "--force"], "is the input --mesh"),
    (["scan", "--out", "{t}/s", "--steps", "0"], "--steps must be > 0"),
    (["fuse", "{t}", "-o", "{t}/camera1.ply", "--force"], "is the input SCAN_DIR"),
    (["fuse", "{t}/nothing", "-o", "{t}/m.ply"], "does not exist"),
    (["experiment", "--out", "{t}", "--page", "{t}/in.ply.md", "--samples", "10"],
     "--samples must be >= 100"),
    (["experiment", "--out", "{t}/e", "--page", "{t}/page.txt"], "must be a .md file"),
])
def test_check_refuses_before_any_work(tmp_path, argv, message):
    """Each command's check(args) refuses what its run would refuse, and touches nothing."""
    for name in ("in.ply", "mesh.ply", "camera1.ply"):
        (tmp_path / name).write_bytes(b"the user's file")
    args = build_parser().parse_args([a.format(t=tmp_path) for a in argv])
    command = importlib.import_module(f"bpa.app.commands.{args.command}")
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises((ValueError, OSError, CommandError), match=re.escape(message)):
        command.check(args)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert all((tmp_path / n).read_bytes() == b"the user's file" for n in ("in.ply", "mesh.ply"))


@pytest.mark.parametrize("argv", [["reconstruct", "{t}/in.ply", "-o", "{t}/new/m.ply"],
                                  ["average", "{t}/in.ply", "-o", "{t}/new/a.ply"],
                                  ["demo", "--out", "{t}/new"], ["scan", "--out", "{t}/new"],
                                  ["experiment", "--out", "{t}/new"], ["bench", "-o", "{t}/new/b.json"]])
def test_check_passes_good_arguments_and_creates_nothing(tmp_path, argv):
    (tmp_path / "in.ply").write_bytes(b"ply")
    args = build_parser().parse_args([a.format(t=tmp_path) for a in argv])
    importlib.import_module(f"bpa.app.commands.{args.command}").check(args)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply"]
