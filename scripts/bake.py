"""Bake a rider's secondary motion from the command line.

With the bpy module:
    .venv/bin/python scripts/bake.py IN.blend --armature NAME --vehicle NAME --output OUT.blend
With a Blender binary:
    blender -b IN.blend --python scripts/bake.py -- --armature NAME --vehicle NAME --output OUT.blend

Options: --frames START:END, --preset NAME, --set FIELD=VALUE (repeatable), --report FILE.json,
--in-place (write back to IN.blend), --list-settings, --list-presets.
Exit 0 on success; on bad input a one-line message on stderr, exit 2, and no file written.

Batch: --batch MANIFEST.json|.toml bakes a list of shots, each in its own process (--jobs N at
once), prints a line per shot, goes on past a failed shot, and ends with a summary; exit 1 if
any shot failed. A shot has input, armature, output, and optionally vehicle, preset, settings
(a table of field = value), frames ("START:END"), report; paths are relative to the manifest.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


class CliError(Exception):
    """Bad input: printed as one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, not usage + error
        raise CliError(message)


def parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="bake.py", description="Bake Ridealong secondary motion into a .blend file.")
    ap.add_argument("input", nargs="?", help="the .blend file to read (omit when Blender already opened it)")
    ap.add_argument("--armature", help="name of the rider's armature object")
    ap.add_argument("--vehicle", help="name of the vehicle object (default: the rider's saved vehicle)")
    ap.add_argument("--output", help="where to save the baked file")
    ap.add_argument("--in-place", action="store_true", help="save over the input file")
    ap.add_argument("--frames", metavar="START:END", help="frame range (default: the scene's)")
    ap.add_argument("--preset", help="settings preset (default: the rider's saved settings)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="FIELD=VALUE",
                    help="override one settings field (repeatable)")
    ap.add_argument("--report", metavar="FILE.json", help="write the bake report as JSON")
    ap.add_argument("--batch", metavar="MANIFEST", help="bake the shots listed in a JSON or TOML file")
    ap.add_argument("--jobs", type=int, default=1, help="shots baked at once in --batch (default 1)")
    ap.add_argument("--list-settings", action="store_true", help="list every settings field and exit")
    ap.add_argument("--list-presets", action="store_true", help="list the presets and exit")
    return ap


def script_args(argv):
    """Arguments meant for this script: after '--' under a Blender binary, else argv[1:]."""
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    return argv[1:]


def build_settings(preset_name, sets, base=None):
    """Settings from a preset (or `base`, the rider's saved settings, when no preset is named),
    with --set overrides on top."""
    from addon.solver.errors import SettingsError
    from addon.solver.settings import Settings, parse_value, preset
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
    from addon.solver.settings import describe_fields
    for f in describe_fields():
        rng = f"one of {', '.join(f['choices'])}" if f["choices"] else (
            f"{f['min']}..{f['max']}" if f["min"] is not None else f["type"])
        print(f"{f['name']:24} {f['unit']:9} default {str(f['default']):10} {rng:18} {f['doc']}")


def list_presets():
    from addon.solver.settings import PRESETS
    for name, changes in sorted(PRESETS.items()):
        print(f"{name:12} " + (", ".join(f"{k}={v}" for k, v in changes.items()) or "the defaults"))


def run(args) -> dict:
    """Do the bake described by parsed args; returns the report as a dict."""
    import bpy

    from addon.blender import properties
    build_settings(args.preset, args.sets)          # bad settings fail before any file is read
    start, end = parse_frames(args.frames)
    if not args.armature:
        raise CliError("--armature NAME is required")
    # Register the settings properties (to read those saved on the rider) for this bake only:
    # Blender 4.5 hangs at exit if they are left registered.
    own = not hasattr(bpy.types.Object, "ridealong")
    if own:
        properties.register()
    try:
        return _bake_file(args, start, end, properties)
    finally:
        if own:
            properties.unregister()


def _bake_file(args, start, end, properties):
    import bpy

    from addon.blender.bake import bake
    from addon.solver.errors import RidealongError

    if args.input:
        path = os.path.abspath(args.input)
        if not os.path.isfile(path):
            raise CliError(f"input file not found: {args.input}")
        try:
            bpy.ops.wm.open_mainfile(filepath=path)
        except RuntimeError as e:
            raise CliError(f"cannot open {args.input}: {str(e).strip().splitlines()[-1]}") from None
    else:
        path = bpy.data.filepath
        if not path:
            raise CliError("no input file: give IN.blend, or run inside Blender on an opened file")
    if args.in_place:
        if args.output and os.path.abspath(args.output) != path:
            raise CliError("--in-place writes to the input file; drop --output or --in-place")
        out = path
    else:
        if not args.output:
            raise CliError("--output OUT.blend is required (or --in-place to overwrite the input)")
        out = os.path.abspath(args.output)
        if out == path:
            raise CliError("--output is the input file; pass --in-place to overwrite it")
        if not os.path.isdir(os.path.dirname(out)):
            raise CliError(f"output folder does not exist: {os.path.dirname(out)}")

    arm = bpy.data.objects.get(args.armature)
    if arm is None:
        raise CliError(f"no object named {args.armature!r} in {os.path.basename(path)}")
    if args.vehicle:
        veh = bpy.data.objects.get(args.vehicle)
        if veh is None:
            raise CliError(f"no object named {args.vehicle!r} in {os.path.basename(path)}")
    else:
        veh = arm.ridealong.vehicle if arm.type == "ARMATURE" else None
        if veh is None:
            raise CliError(f"--vehicle NAME is required: {args.armature!r} has no vehicle saved")
    scene = bpy.context.scene
    try:
        saved = properties.to_settings(arm.ridealong) if arm.type == "ARMATURE" else None
        settings = build_settings(args.preset, args.sets, saved)
        report = bake(scene, arm, veh, settings, start, end,
                      manual_map=properties.manual_map(arm.ridealong) if arm.type == "ARMATURE" else None)
    except (RidealongError, ValueError) as e:
        raise CliError(str(e)) from None

    # Save through a temporary file in the same folder, so a failed save leaves nothing behind.
    fd, tmp = tempfile.mkstemp(suffix=".blend", dir=os.path.dirname(out))
    os.close(fd)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=True)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
        for extra in (tmp + "1",):
            if os.path.exists(extra):
                os.remove(extra)
    data = report.to_dict()
    data["output"] = out
    if args.report:
        with open(args.report, "w") as fh:
            json.dump(data, fh, indent=2)
    return data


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


def shot_command(shot, base):
    """The command line baking one shot, or a CliError naming what the shot lacks."""
    if not isinstance(shot, dict):
        raise CliError("a shot must be a table of input, armature, output ...")
    missing = [k for k in ("input", "armature", "output") if not shot.get(k)]
    if missing:
        raise CliError("the shot has no " + ", ".join(missing))
    here = lambda p: p if os.path.isabs(p) else os.path.join(base, p)  # noqa: E731
    args = [here(shot["input"]), "--armature", str(shot["armature"]), "--output", here(shot["output"])]
    if shot.get("vehicle"):
        args += ["--vehicle", str(shot["vehicle"])]
    if shot.get("preset"):
        args += ["--preset", str(shot["preset"])]
    if shot.get("frames"):
        args += ["--frames", str(shot["frames"])]
    if shot.get("report"):
        args += ["--report", here(shot["report"])]
    for k, v in (shot.get("settings") or {}).items():
        args += ["--set", f"{k}={str(v).lower() if isinstance(v, bool) else v}"]
    if "--" in sys.argv:                      # under a Blender binary: run Blender again
        import bpy
        return [bpy.app.binary_path, "-b", "--factory-startup", "--python", os.path.abspath(__file__), "--", *args]
    return [sys.executable, os.path.abspath(__file__), *args]


def run_batch(manifest, jobs):
    import subprocess
    import time
    from concurrent.futures import ThreadPoolExecutor
    shots = load_manifest(manifest)
    base = os.path.dirname(os.path.abspath(manifest))
    n = len(shots)

    def label(i, shot):
        name = shot.get("name") if isinstance(shot, dict) else None
        return name or (os.path.basename(str(shot.get("input", f"shot {i + 1}"))) if isinstance(shot, dict) else f"shot {i + 1}")

    def one(i):
        shot = shots[i]
        t0 = time.perf_counter()
        try:
            cmd = shot_command(shot, base)
        except CliError as e:
            return i, False, str(e), 0.0
        p = subprocess.run(cmd, capture_output=True, text=True)
        msg = [ln for ln in p.stderr.splitlines() if ln.startswith("bake.py: error:")]
        text = msg[-1][len("bake.py: error: "):] if msg else (p.stderr.strip().splitlines() or ["exit %d" % p.returncode])[-1]
        return i, p.returncode == 0, "" if p.returncode == 0 else text, time.perf_counter() - t0

    results = {}
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for i, ok, text, seconds in pool.map(one, range(n)):
            results[i] = (ok, text)
            status = f"ok in {seconds:.1f} s -> {shots[i].get('output')}" if ok else f"FAILED: {text}"
            print(f"[{i + 1}/{n}] {label(i, shots[i])}: {status}", flush=True)
    failed = [label(i, shots[i]) for i in range(n) if not results[i][0]]
    print(f"batch: {n - len(failed)} baked, {len(failed)} failed" + (f" ({', '.join(failed)})" if failed else ""))
    return 1 if failed else 0


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    try:
        args = parser().parse_args(script_args(argv))
        if args.list_settings:
            list_settings()
            return 0
        if args.list_presets:
            list_presets()
            return 0
        if args.batch:
            if args.jobs < 1:
                raise CliError("--jobs must be 1 or more")
            return run_batch(args.batch, args.jobs)
        data = run(args)
    except CliError as e:
        print(f"bake.py: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as e:  # noqa: BLE001 - the CLI's last line of defence: one line, no traceback
        from addon.solver.errors import RidealongError
        print(f"bake.py: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT if isinstance(e, RidealongError) else EXIT_FAILED
    s = data["seconds"]
    print(f"baked {data['armature']} on {data['vehicle']}: frames {data['frame_start']}-{data['frame_end']}, "
          f"{data['bones_keyed']} bones, {data['family']} mapping, {s['total']:.2f} s "
          f"(sampling {s['sampling']:.2f}, solver {s['solver']:.2f}, keys {s['keys']:.2f}) -> {data['output']}")
    for w in data["warnings"]:
        print(f"warning: {w}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
