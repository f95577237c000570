"""The command line's options (one table), and how their values are read."""

from __future__ import annotations

import argparse
import json
import re

from ..solver.errors import SettingsError
from ..solver.settings import Settings, parse_value, preset
from .errors import NAMES, CliError


def normalise_argv(argv):
    """`--frames -71:0` as `--frames=-71:0`: argparse takes a value starting with '-' for an
    option."""
    out = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--frames" and i + 1 < len(argv) and re.fullmatch(r"-?\d+:-?\d+", argv[i + 1]):
            out.append(f"--frames={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not usage + error
        raise CliError(message)


# The options, as (flags, keywords of ArgumentParser.add_argument), in the order --help lists them.
_REPEATED = dict(action="append", default=[])
OPTIONS = (
    (("input",), dict(nargs="?", help="the .blend file to read (omit when Blender already opened it)")),
    (
        ("--armature",),
        dict(
            action="append",
            help="name of the rider's armature object; repeat it to bake several riders in one frame sweep (a bus of "
            "passengers)",
        ),
    ),
    (
        ("--vehicle",),
        dict(
            help="name of the vehicle object (default: the rider's saved vehicle, else what it is parented to or "
            "follows)"
        ),
    ),
    (
        ("--vehicle-bone",),
        dict(
            help="the bone of the vehicle armature that carries its motion (a car rig's body bone); default: the bone "
            "of that armature the rider is parented to or follows"
        ),
    ),
    (
        ("--colliders",),
        dict(
            metavar="NAME[,NAME...]",
            help="objects or collections the body is kept out of (default: the rider's saved collider collection); "
            "'none' bakes without colliders",
        ),
    ),
    (("--output",), dict(help="where to save the baked file")),
    (("--scene",), dict(help="the scene to bake (default: the one that holds the rider and the vehicle)")),
    (("--in-place",), dict(action="store_true", help="save over the input file")),
    (("--frames",), dict(metavar="START:END", help="frame range (default: the scene's)")),
    (("--preset",), dict(help="settings preset (default: the rider's saved settings)")),
    (
        ("--set",),
        dict(dest="sets", metavar="FIELD=VALUE", help="override one settings field (repeatable)", **_REPEATED),
    ),
    (("--report",), dict(metavar="FILE.json", help="write the bake report as JSON")),
    (
        ("--quiet",),
        dict(
            action="store_true",
            help="show no progress (it is shown only when stderr is a terminal: sampling, solving, writing, the time "
            "left)",
        ),
    ),
    (
        ("--map",),
        dict(
            dest="maps",
            metavar="ROLE=BONE[,BONE...]",
            help="map a role by hand (repeatable); replaces the automatic mapping",
            **_REPEATED,
        ),
    ),
    (("--map-file",), dict(metavar="FILE.json", help="a role map as JSON: {role: bone or [bones]}")),
    (
        ("--layer",),
        dict(
            action="store_true",
            help="bake a correction on an NLA track ('Ridealong layer') combined with the authored action, which "
            "stays the active action and editable, instead of an action that replaces it",
        ),
    ),
    (
        ("--onto",),
        dict(
            choices=("controls", "deform"),
            help="where the keys go: 'controls' keys the controls the deform bones follow (a Rigify rig's, a "
            "CTRL- rig's) and mutes nothing, so the rig stays live; 'deform' keys the deform bones and mutes what "
            "drives them. Default: controls where the rider is animated through controls (its action keys other "
            "bones than the simulated ones, or it is a generated Rigify rig), else deform",
        ),
    ),
    (
        ("--loop",),
        dict(
            action="store_true",
            help="the frame range is one cycle of a repeating ride: bake its periodic solution with cyclic keys "
            "(refused, saying what differs, when the shot does not repeat)",
        ),
    ),
    (
        ("--amount",),
        dict(
            metavar="X",
            type=float,
            help="how much of the secondary motion to bake, 0 to 1 (the setting amount; the contacts hold at any "
            "amount; default: the rider's saved amount or the preset's)",
        ),
    ),
    (
        ("--reduce",),
        dict(
            metavar="DEG",
            type=float,
            help="Bezier keys only where needed to rebuild the motion within DEG degrees (locations: the arc of "
            "that angle at a quarter of the rider's size; the hands and feet in contact within 0.5 mm), instead of "
            "a key per frame; 0: a key per frame whatever the rider's saved choice (default: the rider's saved "
            "choice)",
        ),
    ),
    (
        ("--allow-partial",),
        dict(
            action="store_true",
            help="bake a mapping that lacks roles the settings need (the trunk to the head, the arms whose hands hold "
            "contacts, the legs whose feet do); without it such a bake is refused (exit 2)",
        ),
    ),
    (("--detect",), dict(action="store_true", help="print the rider's mapping and exit without baking")),
    (("--batch",), dict(metavar="MANIFEST", help="bake the shots listed in a JSON or TOML file")),
    (("--jobs",), dict(type=int, default=1, help="shots baked at once in --batch (default 1)")),
    (
        ("--shot",),
        dict(
            type=int, metavar="N", help="with --batch: bake only shot N (1 = the first), in this process: one farm task"
        ),
    ),
    (
        ("--reports",),
        dict(
            metavar="DIR",
            help="with --batch: write each shot's report to DIR/shot-N.json (unless the shot names its own)",
        ),
    ),
    (
        ("--gather",),
        dict(
            metavar="DIR",
            help="with --batch: read the shots' reports from DIR (as --reports wrote them) into DIR/summary.json and a "
            "table; exit 1 if a shot failed or left no report",
        ),
    ),
    (("--list-settings",), dict(action="store_true", help="list every settings field and exit")),
    (("--list-presets",), dict(action="store_true", help="list the presets and exit")),
)


def parser() -> argparse.ArgumentParser:
    """The flat parser of scripts/bake.py: every option, the mode chosen by --detect, --batch
    and the others."""
    ap = _Parser(prog=NAMES.prog, description="Bake Ridealong secondary motion into a .blend file.")
    for flags, keywords in OPTIONS:
        ap.add_argument(*flags, **keywords)
    return ap


_BAKE = ("input", "--armature", "--vehicle", "--vehicle-bone", "--colliders", "--output", "--scene", "--in-place")
_BAKE += (
    "--frames",
    "--preset",
    "--set",
    "--report",
    "--quiet",
    "--map",
    "--map-file",
    "--allow-partial",
    "--reduce",
    "--layer",
    "--onto",
    "--loop",
    "--amount",
)

# The subcommands of `ridealong SUBCOMMAND` (and of scripts/bake.py SUBCOMMAND): what each does,
# its positional arguments (as the option they stand for), and the options it takes.
SUBCOMMANDS = {
    "bake": ("bake riders into a .blend file", (), _BAKE),
    "detect": ("print a rider's mapping", (), ("input", "--armature", "--map", "--map-file")),
    "batch": ("bake a manifest's shots, each in its own process", ("--batch",), ("--jobs", "--reports", "--quiet")),
    "shot": ("bake one shot of a manifest here (a farm task)", ("--batch", "--shot"), ("--reports", "--quiet")),
    "gather": ("sum up the shots' reports", ("--batch", "--gather"), ()),
    "settings": ("list every settings field", (), ()),
    "presets": ("list the presets", (), ()),
}
_POSITIONAL = {"--batch": "MANIFEST", "--shot": "N", "--gather": "DIR"}


def subcommand_parser() -> argparse.ArgumentParser:
    """The parser of `ridealong SUBCOMMAND ...`: one subparser per subcommand, with its own
    options from the table (so `ridealong gather` takes no --armature)."""
    table = {flags[0]: (flags, keywords) for flags, keywords in OPTIONS}
    ap = _Parser(prog=NAMES.prog, description="Ridealong: bake riders' secondary motion.")
    subs = ap.add_subparsers(dest="subcommand", parser_class=_Parser, metavar="SUBCOMMAND")
    for name, (doc, positional, options) in SUBCOMMANDS.items():
        sub = subs.add_parser(name, help=doc, description=doc)
        for flag in positional:
            keywords = {k: v for k, v in table[flag][1].items() if k != "metavar"}
            sub.add_argument(flag.lstrip("-"), metavar=_POSITIONAL[flag], **keywords)
        for flag in options:
            flags, keywords = table[flag]
            sub.add_argument(*flags, **keywords)
    return ap


def with_defaults(args):
    """A subcommand's namespace with every other option at its default (what the flat parser
    would give), so one function serves both ways in."""
    for k, v in vars(parser().parse_args([])).items():
        if not hasattr(args, k):
            setattr(args, k, v)
    return args


def script_args(argv):
    """Arguments meant for this script: after '--' under a Blender binary, else argv[1:]."""
    if "--" in argv:
        return argv[argv.index("--") + 1 :]
    return argv[1:]


def build_settings(preset_name, sets, base=None):
    """Settings from a preset (or `base`, the rider's saved settings, when no preset is named),
    with --set overrides on top."""
    changes = {}
    try:
        for item in sets:
            if "=" not in item:
                raise CliError(f"--set needs FIELD=VALUE, got {item!r}")
            name, value = item.split("=", 1)
            changes[name.strip()] = parse_value(name.strip(), value)
        if preset_name is not None:
            return preset(preset_name, **changes)
        return (base or Settings()).replace(**changes)
    except SettingsError as e:
        raise CliError(str(e)) from None


def parse_frames(text):
    if text is None:
        return None, None
    try:
        a, b = text.split(":")
        start, end = int(a), int(b)
    except ValueError:
        raise CliError(f"--frames must be START:END with whole numbers, got {text!r}") from None
    if end < start:
        raise CliError(f"--frames {text} is empty or reversed: the end must not come before the start")
    return start, end


def parse_map(maps, map_file):
    """The role map of --map ROLE=BONE[,BONE...] (repeatable) and --map-file, or None."""
    out = {}
    if map_file:
        try:
            with open(map_file) as fh:
                data = json.load(fh)
        except (OSError, ValueError) as e:
            raise CliError(f"cannot read the role map {map_file}: {e}") from None
        if not isinstance(data, dict):
            raise CliError(f"the role map {map_file} must be a JSON object of role: bone or [bones]")
        for role, bones in data.items():
            out[str(role)] = [bones] if isinstance(bones, str) else [str(b) for b in bones]
    for item in maps:
        role, eq, bones = item.partition("=")
        if not eq or not role.strip() or not bones.strip():
            raise CliError(f"--map needs ROLE=BONE[,BONE...], got {item!r}")
        out[role.strip()] = [b.strip() for b in bones.split(",") if b.strip()]
    return out or None
