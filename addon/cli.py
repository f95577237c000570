"""The command line: bake a rider's secondary motion into a .blend file, detect a rig's
mapping, list settings and presets, bake a batch of shots or one farm task.

From a checkout (scripts/bake.py is the entry point; it sets SCRIPT):
    .venv/bin/python scripts/bake.py IN.blend --armature NAME --vehicle NAME --output OUT.blend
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
Exit 0 on success; on bad input a one-line message on stderr, exit 2, and no file written.

Batch: --batch MANIFEST.json|.toml bakes a list of shots, each in its own process (--jobs N at
once), prints a line per shot, goes on past a failed shot, and ends with a summary; exit 1 if
any shot failed. A shot has input, armature (or a list), output, and optionally vehicle,
vehicle_bone, colliders (names, or "none"), preset, settings (a table of field = value), frames
("START:END"), report, map, map_file, allow_partial; paths are relative to the manifest. On a farm,
--batch M --shot N --reports DIR bakes shot N alone (one task) and --batch M --gather DIR sums
up the shots' reports (farm/ridealong-bake.yaml runs both as an Open Job Description job).
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import os
import re
import signal
import socket
import sys
import tempfile
import time

# The script that runs this command line from a checkout (scripts/bake.py sets it); None when
# the command line runs from the installed extension (`blender -b --command ridealong ...`).
SCRIPT = None
PROG = "bake.py"  # how messages name the command line

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1
HOLD = "RIDEALONG_TEST_HOLD"


class CliError(Exception):
    """Bad input: printed as one line, exit 2."""


class Interrupted(BaseException):
    """SIGINT or SIGTERM: the run stops, cleans up its temporary files and exits 128 + signum.
    A BaseException, so that no `except Exception` on the way swallows it."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum
        self.written = []  # the files already in place when it came (a cancel during the commit)


def _on_signal(signum, _frame):
    raise Interrupted(signum)


def checkpoint(stage):
    """A named point of the run: the bake's stages (sampling, simulating, writing keys), saved
    (the baked file is written under its temporary name) and committed (the baked file and its
    report are in place). With RIDEALONG_TEST_HOLD=STAGE:FILE in the environment the run creates
    FILE when it first reaches STAGE and waits there (two minutes at most) for a signal, so a test
    can cancel it at a known point instead of racing the bake against a clock."""
    want, _, marker = os.environ.get(HOLD, "").partition(":")
    if want != stage or not marker:
        return
    del os.environ[HOLD]  # once per run
    open(marker, "w").close()
    end = time.monotonic() + 120.0
    while time.monotonic() < end:
        time.sleep(0.05)


@contextlib.contextmanager
def signals_held():
    """SIGINT and SIGTERM wait until the block is done (where the platform can hold signals), so
    the baked file and its report are renamed into place both or neither; a signal that arrived
    meanwhile is handled as the block ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def catch_signals():
    """SIGINT and SIGTERM end the run through Interrupted (one line, no traceback, no
    temporary file left). Blender's C code finishes the call it is in first (a save, a frame),
    then the handler runs."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)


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


class OutputFile:
    """A file of the run's (the baked .blend, the report) written through a temporary file in
    its own folder and renamed into place, so a failed or interrupted run leaves the old file
    (or nothing) there. The temporary file is made when the OutputFile is, which proves the
    folder writable before any work; it is hidden (a leading dot) and named after this host and
    process, so a later run can remove one that a killed run left behind."""

    def __init__(self, path, option):
        self.path, self.option = path, option
        folder, base = os.path.split(path)
        self.prefix = f".{base}.ridealong-{socket.gethostname()}-"
        _remove_stale(folder, self.prefix)
        ext = os.path.splitext(base)[1] or ".tmp"
        try:
            fd, self.tmp = tempfile.mkstemp(prefix=f"{self.prefix}{os.getpid()}-", suffix=ext, dir=folder)
            os.close(fd)
        except OSError as e:
            raise CliError(f"cannot write {option} {path}: its folder is not writable ({e.strerror})") from None

    def commit(self):
        os.replace(self.tmp, self.path)
        self.discard()

    def discard(self):
        """Remove the temporary file (if not committed), and the backup (.blend1) and
        in-progress (@) files Blender makes beside it when it saves over it."""
        if self.tmp is not None:
            for extra in ("", "1", "@"):
                if os.path.exists(self.tmp + extra):
                    os.remove(self.tmp + extra)
            self.tmp = None


def _remove_stale(folder, prefix):
    """Temporary files of this host's runs that were killed before they could clean up."""
    for path in glob.glob(os.path.join(glob.escape(folder), glob.escape(prefix) + "*")):
        m = re.match(r"(\d+)-", os.path.basename(path)[len(prefix) :])
        if not m:
            continue
        try:
            os.kill(int(m.group(1)), 0)
        except ProcessLookupError:
            with contextlib.suppress(OSError):
                os.remove(path)
        except OSError:
            pass  # alive, someone else's: leave it


def check_output_path(path, option, taken):
    """The absolute path of an output, refused (CliError) when it is a folder, its folder does
    not exist, or it is a file the run reads or writes already. taken: {real path: what}."""
    out = os.path.abspath(path)
    if os.path.isdir(out):
        raise CliError(f"{option} {path} is a folder; give a file name")
    folder = os.path.dirname(out)
    if not os.path.isdir(folder):
        raise CliError(f"{option} {path}: the folder {folder} does not exist")
    real = os.path.realpath(out)
    for other, what in taken.items():
        if real == other or (os.path.exists(real) and os.path.exists(other) and os.path.samefile(real, other)):
            raise CliError(f"{option} {path} is {what}; write it to another file")
    taken[real] = f"the {option} file"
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
    ap = _Parser(prog=PROG, description="Bake Ridealong secondary motion into a .blend file.")
    for flags, keywords in OPTIONS:
        ap.add_argument(*flags, **keywords)
    return ap


def script_args(argv):
    """Arguments meant for this script: after '--' under a Blender binary, else argv[1:]."""
    if "--" in argv:
        return argv[argv.index("--") + 1 :]
    return argv[1:]


def build_settings(preset_name, sets, base=None):
    """Settings from a preset (or `base`, the rider's saved settings, when no preset is named),
    with --set overrides on top."""
    from .solver.errors import SettingsError
    from .solver.settings import Settings, parse_value, preset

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


def list_settings():
    from .solver.settings import describe_fields

    for f in describe_fields():
        rng = (
            f"one of {', '.join(f['choices'])}"
            if f["choices"]
            else (f"{f['min']}..{f['max']}" if f["min"] is not None else f["type"])
        )
        print(f"{f['name']:24} {f['unit']:9} default {str(f['default']):10} {rng:18} {f['doc']}")


def list_presets():
    from .solver.settings import PRESETS

    for name, changes in sorted(PRESETS.items()):
        print(f"{name:12} " + (", ".join(f"{k}={v}" for k, v in changes.items()) or "the defaults"))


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


def detect_only(args):
    """--detect: open the file, print the rider's mapping, write nothing."""
    import bpy

    from .blender import rig_mapping
    from .solver.errors import RidealongError

    if not args.armature:
        raise CliError("--armature NAME is required")
    manual = parse_map(args.maps, args.map_file)
    if args.input:
        path = os.path.abspath(args.input)
        if not os.path.isfile(path):
            raise CliError(f"input file not found: {args.input}")
        try:
            bpy.ops.wm.open_mainfile(filepath=path)
        except RuntimeError as e:
            raise CliError(f"cannot open {args.input}: {str(e).strip().splitlines()[-1]}") from None
    arm = bpy.data.objects.get(args.armature[0])
    if arm is None or arm.type != "ARMATURE":
        raise CliError(f"no armature named {args.armature[0]!r}")
    try:
        m = rig_mapping.detect(arm, manual)
    except RidealongError as e:
        raise CliError(str(e)) from None
    print(f"mapping of {arm.name!r}: {m.family}, {sum(1 for r in m.roles if r)} bones simulated")
    from .solver.body import ROLES

    for role in ROLES:
        if role in m.found:
            print(f"  {role}: {', '.join(m.found[role])}")
    print("missing: " + (", ".join(m.missing) if m.missing else "none"))
    for note in m.notes:
        print("note: " + note)


def run(args) -> dict:
    """Do the bake described by parsed args; returns the report as a dict."""
    import bpy

    from .blender import properties

    build_settings(args.preset, args.sets)  # bad settings fail before any file is read
    manual = parse_map(args.maps, args.map_file)
    start, end = parse_frames(args.frames)
    if not args.armature:
        raise CliError("--armature NAME is required")
    path, out, report = _plan_files(args, bpy.data.filepath)
    # Register the settings properties (to read those saved on the rider) for this bake only:
    # Blender 4.5 hangs at exit if they are left registered.
    own = False
    found = {}
    try:
        own = not hasattr(bpy.types.Object, "ridealong")
        if own:
            properties.register()
        return _bake_file(args, start, end, properties, path, out, report, found, manual)
    except CliError as e:
        if report is not None:
            _write_failure(report, path, args, found, e)
        raise
    except Interrupted as e:
        if report is not None and not e.written:
            name = signal.Signals(e.signum).name
            _write_failure(
                report, path, args, found, f"interrupted by {name} before the baked file was written", "cancelled"
            )
        raise
    finally:
        out.discard()
        if report is not None:
            report.discard()
        if own:
            properties.unregister()


def _plan_files(args, opened):
    """The input path, and the baked file and the report as OutputFiles, all checked before any
    work: no output may be the input or the other output, name a folder, or sit in a folder
    that does not exist or cannot be written."""
    if args.input:
        path = os.path.abspath(args.input)
        if not os.path.isfile(path):
            raise CliError(f"input file not found: {args.input}")
    else:
        path = opened
        if not path:
            raise CliError("no input file: give IN.blend, or run inside Blender on an opened file")
    taken = {os.path.realpath(path): "the input file"}
    if args.in_place:
        if args.output and os.path.realpath(args.output) != os.path.realpath(path):
            raise CliError("--in-place writes to the input file; drop --output or --in-place")
        out = path
        taken = {os.path.realpath(path): "the input file, which --in-place overwrites"}
    else:
        if not args.output:
            raise CliError("--output OUT.blend is required (or --in-place to overwrite the input)")
        if os.path.realpath(os.path.abspath(args.output)) == os.path.realpath(path):
            raise CliError("--output is the input file; pass --in-place to overwrite it")
        out = check_output_path(args.output, "--output", taken)
    report = check_output_path(args.report, "--report", taken) if args.report else None
    blend = OutputFile(out, "--output")
    try:
        report_file = OutputFile(report, "--report") if report else None
    except BaseException:
        blend.discard()
        raise
    return path, blend, report_file


def choose_scene(bpy, arm, veh, name):
    """The scene to bake: --scene, else the active one if it holds the rider and the vehicle,
    else the only scene that holds both."""
    if name is not None:
        scene = bpy.data.scenes.get(name)
        if scene is None:
            raise CliError(f"no scene named {name!r}; scenes are: {', '.join(s.name for s in bpy.data.scenes)}")
        return scene
    both = [s for s in bpy.data.scenes if s.objects.get(arm.name) == arm and s.objects.get(veh.name) == veh]
    active = bpy.context.scene
    if active in both:
        return active
    if len(both) == 1:
        return both[0]
    if both:
        raise CliError(
            f"the rider {arm.name!r} and the vehicle {veh.name!r} are in several scenes "
            f"({', '.join(s.name for s in both)}); choose one with --scene"
        )
    where = {o.name: [s.name for s in bpy.data.scenes if s.objects.get(o.name) == o] for o in (arm, veh)}
    raise CliError(
        f"no scene holds both the rider {arm.name!r} (in {', '.join(where[arm.name]) or 'no scene'}) "
        f"and the vehicle {veh.name!r} (in {', '.join(where[veh.name]) or 'no scene'}); "
        "link them into one scene"
    )


def _write_failure(report, path, args, found, error, status="failed"):
    """The report of a failed (or cancelled) bake: the error, and the mapping when the rider was
    found, so a farm log shows what the bake saw."""
    data = {
        "status": status,
        "error": str(error),
        "input": path,
        "armature": ", ".join(args.armature or []),
        "vehicle": found.get("vehicle"),
    }
    arm = found.get("armature")
    if arm is not None and arm.type == "ARMATURE":
        from .blender import rig_mapping

        try:
            m = rig_mapping.detect(arm, found.get("manual"))
            data.update(family=m.family, roles={r: list(b) for r, b in m.found.items()}, missing_roles=list(m.missing))
        except rig_mapping.MappingError as e:
            data["mapping_error"] = str(e)
    try:
        with open(report.tmp, "w") as fh:
            json.dump(data, fh, indent=2)
        report.commit()
    except OSError:
        pass  # the error itself is what the user needs


def _bake_file(args, start, end, properties, path, out, report, found, manual=None):
    """found: what was found on the way (the armature, the vehicle's name, the manual map),
    for the report of a failed bake. manual: the role map of --map / --map-file, which
    replaces the one saved on the rider."""
    import bpy

    from .solver.errors import RidealongError

    if args.input:
        try:
            bpy.ops.wm.open_mainfile(filepath=path)
        except RuntimeError as e:
            raise CliError(f"cannot open {args.input}: {str(e).strip().splitlines()[-1]}") from None
    from .blender.bake import bake
    from .blender.request import rider_request, to_settings

    riders = []
    for name in args.armature:
        arm = bpy.data.objects.get(name)
        if arm is None:
            raise CliError(f"no object named {name!r} in {os.path.basename(path)}")
        found.setdefault("armature", arm)
        props = arm.ridealong if arm.type == "ARMATURE" else None
        veh = None
        if args.vehicle:
            veh = bpy.data.objects.get(args.vehicle)
            if veh is None:
                raise CliError(f"no object named {args.vehicle!r} in {os.path.basename(path)}")
        try:
            settings = build_settings(args.preset, args.sets, to_settings(props) if props else None)
        except RidealongError as e:
            raise CliError(str(e)) from None
        colliders = _colliders(args.colliders, props, arm)
        rider = rider_request(arm, veh, args.vehicle_bone, settings, manual, colliders, args.allow_partial)
        if rider.vehicle is None:
            raise CliError(f"--vehicle NAME is required: {name!r} has no vehicle saved and is parented to nothing")
        found.setdefault("vehicle", rider.vehicle.name)
        found.setdefault("manual", rider.manual_map)
        riders.append(rider)
    scene = choose_scene(bpy, riders[0].armature, riders[0].vehicle, args.scene)
    if scene != bpy.context.scene:
        bpy.context.window.scene = scene
    try:
        results = bake(scene, riders, start, end, progress=lambda _fraction, stage: checkpoint(stage))
    except RidealongError as e:
        raise CliError(str(e)) from None
    try:
        bpy.ops.wm.save_as_mainfile(filepath=out.tmp, copy=True, compress=True)
    except RuntimeError as e:
        raise CliError(f"cannot save {out.path}: {str(e).strip().splitlines()[-1]}") from None
    if len(results) == 1:
        data = {"status": "ok", **results[0].to_dict(), "output": out.path}
    else:
        data = {"status": "ok", "output": out.path, "riders": [r.to_dict() for r in results]}
    if report is not None:
        with open(report.tmp, "w") as fh:
            json.dump(data, fh, indent=2)
    checkpoint("saved")
    try:
        with signals_held():
            out.commit()
            if report is not None:
                report.commit()
        checkpoint("committed")
    except Interrupted as e:
        # Too late to cancel: the bake is complete and in place, and the report says ok.
        e.written = [out.path] + ([report.path] if report is not None else [])
        raise
    return data


def _colliders(option, props, arm) -> tuple:
    """The collider objects of one rider: --colliders (object or collection names, 'none'), else
    the rider's saved collection."""
    from .blender import colliders, request

    if option is None:
        return request.colliders_of(arm) if props is not None else ()
    names = [n.strip() for n in option.split(",") if n.strip()]
    if [n.lower() for n in names] == ["none"]:
        return ()
    if not names:
        raise CliError("--colliders needs object or collection names (or 'none')")
    try:
        return tuple(colliders.find(names))
    except colliders.ColliderError as e:
        raise CliError(str(e)) from None


def load_manifest(path):
    """The shots of a batch manifest: a JSON list (or {"shots": [...]}) or TOML [[shots]]."""
    if not os.path.isfile(path):
        raise CliError(f"batch manifest not found: {path}")
    try:
        if path.lower().endswith(".toml"):
            import tomllib

            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        else:
            with open(path) as fh:
                data = json.load(fh)
    except (ValueError, OSError) as e:
        raise CliError(f"cannot read batch manifest {path}: {e}") from None
    shots = data.get("shots") if isinstance(data, dict) else data
    if not isinstance(shots, list) or not shots:
        raise CliError(f"batch manifest {path} lists no shots (expected a list, or 'shots')")
    return shots


def shot_report(shot, index, base, reports):
    """Where shot `index` (0-based) writes its report: its own `report`, else reports/shot-N.json
    with --reports, else nowhere (None)."""
    if isinstance(shot, dict) and shot.get("report"):
        r = str(shot["report"])
        return r if os.path.isabs(r) else os.path.join(base, r)
    return os.path.join(reports, f"shot-{index + 1}.json") if reports else None


def shot_command(shot, base, report=None):
    """The command line baking one shot, or a CliError naming what the shot lacks. report:
    where its report goes when the shot names none."""
    if not isinstance(shot, dict):
        raise CliError("a shot must be a table of input, armature, output ...")
    missing = [k for k in ("input", "armature", "output") if not shot.get(k)]
    if missing:
        raise CliError("the shot has no " + ", ".join(missing))
    here = lambda p: p if os.path.isabs(p) else os.path.join(base, p)  # noqa: E731
    armatures = shot["armature"] if isinstance(shot["armature"], list) else [shot["armature"]]
    args = [here(shot["input"]), "--output", here(shot["output"])]
    for a in armatures:
        args += ["--armature", str(a)]
    if shot.get("vehicle"):
        args += ["--vehicle", str(shot["vehicle"])]
    if shot.get("vehicle_bone"):
        args += ["--vehicle-bone", str(shot["vehicle_bone"])]
    if shot.get("colliders") is not None:
        c = shot["colliders"]
        args += ["--colliders", ",".join(c) if isinstance(c, list) else str(c) or "none"]
    if shot.get("preset"):
        args += ["--preset", str(shot["preset"])]
    if shot.get("frames"):
        args += [f"--frames={shot['frames']}"]
    if shot.get("report") or report:
        args += ["--report", here(shot["report"]) if shot.get("report") else report]
    for k, v in (shot.get("settings") or {}).items():
        args += ["--set", f"{k}={str(v).lower() if isinstance(v, bool) else v}"]
    for role, bones in (shot.get("map") or {}).items():
        args += ["--map", f"{role}={bones if isinstance(bones, str) else ','.join(bones)}"]
    if shot.get("map_file"):
        args += ["--map-file", here(shot["map_file"])]
    if shot.get("allow_partial"):
        args += ["--allow-partial"]
    return launcher() + args


def launcher():
    """The start of a command line that runs this one again in a new process: the checkout's
    script with this Python, or under a Blender binary Blender with the script (or, from the
    installed extension, Blender with its command)."""
    if SCRIPT is not None and "--" not in sys.argv:
        return [sys.executable, SCRIPT]
    import bpy

    if SCRIPT is not None:
        return [bpy.app.binary_path, "-b", "--factory-startup", "--python", SCRIPT, "--"]
    return [bpy.app.binary_path, "-b", "--command", "ridealong", "bake"]


def check_batch_outputs(shots, base):
    """Refuse a manifest whose shots would write over an input or each other's files, before
    any shot runs (each shot's own run checks the rest of its paths)."""
    here = lambda p: os.path.realpath(p if os.path.isabs(p) else os.path.join(base, p))  # noqa: E731
    taken = {}
    for i, shot in enumerate(shots):
        if isinstance(shot, dict) and shot.get("input"):
            taken.setdefault(here(str(shot["input"])), f"the input of shot {i + 1}")
    for i, shot in enumerate(shots):
        if not isinstance(shot, dict):
            continue
        for key in ("output", "report"):
            if shot.get(key):
                real = here(str(shot[key]))
                if real in taken:
                    raise CliError(
                        f"shot {i + 1}'s {key} {shot[key]} is {taken[real]}; give every shot "
                        "its own output and report files"
                    )
                taken[real] = f"the {key} of shot {i + 1}"


def run_one_shot(manifest, number, reports):
    """Bake shot `number` (1-based) of the manifest in this process: a farm task."""
    shots = load_manifest(manifest)
    base = os.path.dirname(os.path.abspath(manifest))
    if not 1 <= number <= len(shots):
        raise CliError(f"--shot {number}: the manifest has shots 1 to {len(shots)}")
    check_batch_outputs(shots, base)
    if reports:
        os.makedirs(reports, exist_ok=True)
    cmd = shot_command(shots[number - 1], base, shot_report(shots[number - 1], number - 1, base, reports))
    return main([PROG, *cmd[len(launcher()) :]])


def gather(manifest, reports):
    """The shots' reports into reports/summary.json and a table; 1 if any shot failed or left
    no report."""
    shots = load_manifest(manifest)
    base = os.path.dirname(os.path.abspath(manifest))
    rows = []
    for i, shot in enumerate(shots):
        path = shot_report(shot, i, base, reports)
        name = (shot.get("name") if isinstance(shot, dict) else None) or f"shot {i + 1}"
        try:
            with open(path) as fh:
                data = json.load(fh)
            status, error = data.get("status", "failed"), data.get("error", "")
        except (OSError, ValueError, TypeError):
            status, error = "missing", f"no report at {path}"
        rows.append(
            {
                "shot": i + 1,
                "name": name,
                "status": status,
                "error": error,
                "report": path,
                "output": shot.get("output") if isinstance(shot, dict) else None,
            }
        )
    os.makedirs(reports, exist_ok=True)
    out = OutputFile(os.path.join(reports, "summary.json"), "--gather")
    try:
        with open(out.tmp, "w") as fh:
            json.dump({"shots": rows, "failed": sum(r["status"] != "ok" for r in rows)}, fh, indent=2)
        out.commit()
    finally:
        out.discard()
    for r in rows:
        print(f"{r['shot']:4d}  {r['status']:8}  {r['name']}" + (f": {r['error']}" if r["error"] else ""))
    bad = [r for r in rows if r["status"] != "ok"]
    print(f"gather: {len(rows) - len(bad)} baked, {len(bad)} failed or missing")
    return 1 if bad else 0


def run_batch(manifest, jobs, reports=None):
    import subprocess
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    shots = load_manifest(manifest)
    base = os.path.dirname(os.path.abspath(manifest))
    check_batch_outputs(shots, base)
    n = len(shots)
    running, lock, stopping = set(), threading.Lock(), threading.Event()

    def label(i, shot):
        name = shot.get("name") if isinstance(shot, dict) else None
        return name or (
            os.path.basename(str(shot.get("input", f"shot {i + 1}"))) if isinstance(shot, dict) else f"shot {i + 1}"
        )

    def one(i):
        shot = shots[i]
        t0 = time.perf_counter()
        try:
            cmd = shot_command(shot, base, shot_report(shot, i, base, reports))
        except CliError as e:
            return i, False, str(e), 0.0
        if stopping.is_set():
            return i, False, "not started: the batch was interrupted", 0.0
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        with lock:
            running.add(p)
        try:
            _out, err = p.communicate()
        finally:
            with lock:
                running.discard(p)
        msg = [ln for ln in err.splitlines() if ln.startswith(f"{PROG}: ")]
        text = msg[-1].split(": ", 2)[-1] if msg else (err.strip().splitlines() or [f"exit {p.returncode}"])[-1]
        return i, p.returncode == 0, "" if p.returncode == 0 else text, time.perf_counter() - t0

    results = {}
    pool = ThreadPoolExecutor(max_workers=max(1, jobs))
    try:
        for i, ok, text, seconds in pool.map(one, range(n)):
            results[i] = (ok, text)
            status = f"ok in {seconds:.1f} s -> {shots[i].get('output')}" if ok else f"FAILED: {text}"
            print(f"[{i + 1}/{n}] {label(i, shots[i])}: {status}", flush=True)
    except Interrupted:
        # Stop the shots that are baking (each cleans up its own temporary files) and start none.
        stopping.set()
        with lock:
            for p in running:
                p.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    failed = [label(i, shots[i]) for i in range(n) if not results[i][0]]
    print(f"batch: {n - len(failed)} baked, {len(failed)} failed" + (f" ({', '.join(failed)})" if failed else ""))
    return 1 if failed else 0


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    catch_signals()
    try:
        args = parser().parse_args(normalise_argv(script_args(argv)))
        if args.list_settings:
            list_settings()
            return 0
        if args.list_presets:
            list_presets()
            return 0
        if args.detect:
            detect_only(args)
            return 0
        if args.batch:
            if args.jobs < 1:
                raise CliError("--jobs must be 1 or more")
            if args.gather:
                return gather(args.batch, args.gather)
            if args.shot is not None:
                return run_one_shot(args.batch, args.shot, args.reports)
            if args.reports:
                os.makedirs(args.reports, exist_ok=True)
            return run_batch(args.batch, args.jobs, args.reports)
        data = run(args)
    except CliError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Interrupted as e:
        name = signal.Signals(e.signum).name
        if e.written:
            done = "it came after the bake was written: " + " and ".join(e.written) + " are complete"
        elif "--batch" in argv:
            done = "shots already baked are kept, the others were not written"
        else:
            done = "nothing was written"
        print(f"{PROG}: interrupted by {name}; {done}", file=sys.stderr)
        return 128 + e.signum
    except Exception as e:  # noqa: BLE001 - the CLI's last line of defence: one line, no traceback
        print(f"{PROG}: error: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_FAILED
    for r in data.get("riders", [data]):
        s = r["seconds"]
        on = r["vehicle"] + (f" bone {r['vehicle_bone']}" if r.get("vehicle_bone") else "")
        print(
            f"baked {r['armature']} on {on}: frames {r['frame_start']}-{r['frame_end']}, "
            f"{r['bones_keyed']} bones, {r['family']} mapping, {s['total']:.2f} s "
            f"(sampling {s['sampling']:.2f}, solver {s['solver']:.2f}, keys {s['keys']:.2f}) -> {data['output']}"
        )
        for w in r["warnings"]:
            print(f"warning: {w}" if "riders" not in data else f"warning: {r['armature']}: {w}")
    return 0


# `blender --command ridealong SUBCOMMAND ...`: each subcommand and the options it stands for.
SUBCOMMANDS = {
    "bake": [],  # IN.blend --armature NAME ... (the options above)
    "detect": ["--detect"],  # IN.blend --armature NAME
    "batch": ["--batch"],  # MANIFEST [--jobs N] [--reports DIR]
    "shot": ["--batch"],  # MANIFEST N [--reports DIR]
    "gather": ["--batch"],  # MANIFEST DIR
    "settings": ["--list-settings"],
    "presets": ["--list-presets"],
}


def subcommand_args(argv):
    """The options of bake.py that `ridealong SUBCOMMAND ARGS` stands for, or a CliError."""
    if not argv or argv[0] not in SUBCOMMANDS:
        raise CliError("give a subcommand: " + ", ".join(SUBCOMMANDS) + " (then the options of bake.py)")
    name, rest = argv[0], list(argv[1:])
    if name == "shot":
        if len(rest) < 2:
            raise CliError("shot needs MANIFEST N")
        return ["--batch", rest[0], "--shot", rest[1], *rest[2:]]
    if name == "gather":
        if len(rest) < 2:
            raise CliError("gather needs MANIFEST DIR")
        return ["--batch", rest[0], "--gather", rest[1], *rest[2:]]
    if name == "detect":
        return [*rest, "--detect"]
    return [*SUBCOMMANDS[name], *rest]


def command(argv) -> int:
    """Blender's command line command 'ridealong' (bpy.utils.register_cli_command): argv are
    the arguments after it; returns the exit code."""
    global PROG
    PROG = "ridealong"
    try:
        args = subcommand_args(list(argv))
    except CliError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return main([PROG, *args])
