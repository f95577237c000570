"""The command line: bake a rider's secondary motion into a .blend file, detect a rig's
mapping, list settings and presets, bake a batch of shots or one farm task.

From a checkout (scripts/bake.py is the entry point; it sets NAMES.script), with the options
alone or with a subcommand first:
    .venv/bin/python scripts/bake.py IN.blend --armature NAME --vehicle NAME --output OUT.blend
    .venv/bin/python scripts/bake.py bake IN.blend --armature NAME --output OUT.blend
With a Blender binary and a checkout:
    PYTHONPATH=CHECKOUT blender -b --python-use-system-env IN.blend --python scripts/bake.py -- --armature NAME ...
With a Blender binary and the installed extension (`command`, registered as Blender's command
line command 'ridealong'):
    blender -b --command ridealong bake IN.blend --armature NAME --output OUT.blend
    blender -b --command ridealong detect|batch|shot|gather|settings|presets ...

Options: --armature repeatable (riders baked in one sweep), --vehicle-bone NAME (a car rig's
body bone), --colliders NAME[,NAME...] (objects or collections the body is kept out of; 'none'),
--frames START:END, --preset NAME, --set FIELD=VALUE (repeatable), --report FILE.json,
--in-place (write back to IN.blend), --map, --map-file, --allow-partial, --detect, --list-settings,
--list-presets.
--vehicle defaults to the rider's saved vehicle, else what it is parented to; --colliders to the
rider's saved collider collection.
--quiet: no progress line (it is shown on stderr only when that is a terminal).
Exit 0 on success; on bad input a one-line message on stderr, exit 2, and no file written.

Batch: --batch MANIFEST.json|.toml bakes a list of shots, each in its own process (--jobs N at
once), prints a line per shot, goes on past a failed shot, and ends with a summary; exit 1 if
any shot failed. manifest.py says what a shot holds. On a farm,
--batch M --shot N --reports DIR bakes shot N alone (one task) and --batch M --gather DIR sums
up the shots' reports (farm/ridealong-bake.yaml runs both as an Open Job Description job).

The package: errors.py (CliError, exit codes, the names), options.py (the option table, the
parsers), commands.py (one function per subcommand), manifest.py (the manifest and its shots as
dataclasses), atomic.py (outputs renamed into place, signals), progress.py (the terminal line).
"""

from __future__ import annotations

import signal
import sys

from .atomic import Interrupted, catch_signals
from .commands import FUNCTIONS
from .errors import EXIT_BAD_INPUT, EXIT_FAILED, NAMES, CliError
from .manifest import Manifest  # noqa: F401 - for the scripts
from .options import SUBCOMMANDS, build_settings, normalise_argv, parser, script_args, subcommand_parser, with_defaults  # noqa: F401


def _guarded(work, batch=False) -> int:
    """Run a subcommand: bad input as one line and exit 2, a signal as one line and 128 +
    signum, anything else as one line and exit 1 (no traceback)."""
    catch_signals()
    try:
        return work()
    except CliError as e:
        print(f"{NAMES.prog}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Interrupted as e:
        name = signal.Signals(e.signum).name
        if e.written:
            done = "it came after the bake was written: " + " and ".join(e.written) + " are complete"
        elif batch:
            done = "shots already baked are kept, the others were not written"
        else:
            done = "nothing was written"
        print(f"{NAMES.prog}: interrupted by {name}; {done}", file=sys.stderr)
        return 128 + e.signum
    except Exception as e:  # noqa: BLE001 - the command line's last line of defence
        print(f"{NAMES.prog}: error: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_FAILED


def _flat(argv):
    """scripts/bake.py's options alone: the mode chosen by --list-settings, --list-presets,
    --detect, --batch (with --gather or --shot), else a bake."""
    args = parser().parse_args(normalise_argv(argv))
    if args.list_settings:
        return FUNCTIONS["settings"](args)
    if args.list_presets:
        return FUNCTIONS["presets"](args)
    if args.detect:
        return FUNCTIONS["detect"](args)
    if args.batch:
        if args.jobs < 1:
            raise CliError("--jobs must be 1 or more")
        if args.gather:
            return FUNCTIONS["gather"](args)
        if args.shot is not None:
            return FUNCTIONS["shot"](args)
        return FUNCTIONS["batch"](args)
    return FUNCTIONS["bake"](args)


def _subcommand(argv):
    if argv and argv[0] in ("-h", "--help"):
        subcommand_parser().print_help()
        return 0
    if not argv or argv[0] not in SUBCOMMANDS:
        raise CliError(
            "give a subcommand: " + ", ".join(SUBCOMMANDS) + " (then its options; --help, or SUBCOMMAND --help)"
        )
    try:
        args = subcommand_parser().parse_args(normalise_argv(argv))
    except SystemExit as e:  # --help
        return int(e.code or 0)
    return FUNCTIONS[args.subcommand](with_defaults(args))


def run(argv) -> int:
    """The arguments of scripts/bake.py (or of `ridealong`): a subcommand and its options, or
    the options alone; returns the exit code."""
    argv = list(argv)
    if argv and argv[0] in SUBCOMMANDS:
        return _guarded(lambda: _subcommand(argv), argv[0] == "batch")
    return _guarded(lambda: _flat(argv), "--batch" in argv)


def main(argv=None) -> int:
    """scripts/bake.py: sys.argv (after '--' under a Blender binary)."""
    return run(script_args(sys.argv if argv is None else argv))


def command(argv) -> int:
    """Blender's command line command 'ridealong' (bpy.utils.register_cli_command): argv are
    the arguments after it, a subcommand first; returns the exit code."""
    NAMES.prog = "ridealong"
    return _guarded(lambda: _subcommand(list(argv)), bool(argv) and argv[0] == "batch")
