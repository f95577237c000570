"""The subcommands, one function each: bake, detect, batch, shot, gather, settings, presets.

Each takes the parsed options (an argparse namespace with every option, see
options.with_defaults) and returns the exit code; bad input raises CliError (exit 2), a signal
Interrupted. Blender (bpy and the add-on's Blender layer) is imported only by the subcommands
that read a .blend file, so batch, gather, settings and presets start without it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from ..solver.body import ROLES
from ..solver.errors import RidealongError
from ..solver.settings import PRESETS, describe_fields
from .atomic import Interrupted, OutputFile, check_output_path, checkpoint, signals_held
from .errors import NAMES, CliError
from .manifest import Manifest, launcher
from .options import build_settings, parse_frames, parse_map, with_defaults
from .progress import Progress


def settings(args) -> int:
    """List every settings field."""
    for f in describe_fields():
        rng = (
            f"one of {', '.join(f['choices'])}"
            if f["choices"]
            else (f"{f['min']}..{f['max']}" if f["min"] is not None else f["type"])
        )
        print(f"{f['name']:24} {f['unit']:9} default {str(f['default']):10} {rng:18} {f['doc']}")
    return 0


def presets(args) -> int:
    """List the presets."""
    for name, changes in sorted(PRESETS.items()):
        print(f"{name:12} " + (", ".join(f"{k}={v}" for k, v in changes.items()) or "the defaults"))
    return 0


def detect(args) -> int:
    """Open the file, print the rider's mapping, write nothing."""
    import bpy

    from ..blender import rig_mapping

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
    if m.decided:
        print(f"decided by {m.decided}")
    for role in ROLES:
        if role in m.found:
            print(f"  {role}: {', '.join(m.found[role])}")
    print("missing: " + (", ".join(m.missing) if m.missing else "none"))
    for note in m.notes:
        print("note: " + note)
    return 0


def bake(args) -> int:
    """Bake the riders of one file; prints a line per rider and its warnings."""
    data = _bake(args)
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


def _bake(args) -> dict:
    """Do the bake described by parsed args; returns the report as a dict."""
    import bpy

    from ..blender import properties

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
        return _bake_file(args, start, end, path, out, report, found, manual)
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
        from ..blender import rig_mapping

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


def _bake_file(args, start, end, path, out, report, found, manual=None):
    """found: what was found on the way (the armature, the vehicle's name, the manual map),
    for the report of a failed bake. manual: the role map of --map / --map-file, which
    replaces the one saved on the rider."""
    import bpy

    if args.input:
        try:
            bpy.ops.wm.open_mainfile(filepath=path)
        except RuntimeError as e:
            raise CliError(f"cannot open {args.input}: {str(e).strip().splitlines()[-1]}") from None
    from ..blender.request import rider_request, to_settings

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
        sets = list(args.sets) + ([f"amount={args.amount!r}"] if args.amount is not None else [])
        try:
            settings = build_settings(args.preset, sets, to_settings(props) if props else None)
        except RidealongError as e:
            raise CliError(str(e)) from None
        colliders = _colliders(args.colliders, props, arm)
        if args.reduce is not None and not (0.0 <= args.reduce <= 45.0):
            raise CliError(f"--reduce takes an angle from 0 to 45 degrees, not {args.reduce:g}")
        rider = rider_request(
            arm,
            veh,
            args.vehicle_bone,
            settings,
            manual,
            colliders,
            args.allow_partial,
            args.reduce,
            True if args.layer else None,
            True if args.loop else None,
            onto=getattr(args, "onto", None),
        )
        if rider.vehicle is None:
            raise CliError(f"--vehicle NAME is required: {name!r} has no vehicle saved and is parented to nothing")
        found.setdefault("vehicle", rider.vehicle.name)
        found.setdefault("manual", rider.manual_map)
        riders.append(rider)
    scene = choose_scene(bpy, riders[0].armature, riders[0].vehicle, args.scene)
    if scene != bpy.context.scene:
        bpy.context.window.scene = scene
    shown = Progress.for_run(args.quiet, ", ".join(r.armature.name for r in riders))

    def progress(fraction, stage):
        checkpoint(stage)
        shown.update(fraction, stage)

    try:
        return _write(scene, riders, start, end, progress, out, report)
    finally:
        shown.clear()


def _write(scene, riders, start, end, progress, out, report):
    """The bake, the baked file and the report saved under their temporary names, then renamed
    into place with the signals held."""
    import bpy

    from ..blender.bake import bake

    try:
        results = bake(scene, riders, start, end, progress=progress)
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
    progress(1.0, "saved")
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
    from ..blender import colliders, request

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


def shot(args) -> int:
    """Bake shot N (1-based) of the manifest in this process: a farm task."""
    manifest = Manifest.load(args.batch)
    number = args.shot
    if not 1 <= number <= len(manifest):
        raise CliError(f"--shot {number}: the manifest has shots 1 to {len(manifest)}")
    manifest.check_outputs()
    if args.reports:
        os.makedirs(args.reports, exist_ok=True)
    options = manifest.shot(number - 1, args.reports).options()
    return bake(with_defaults(argparse.Namespace(**options, quiet=args.quiet)))


def gather(args) -> int:
    """The shots' reports into DIR/summary.json and a table; 1 if any shot failed or left no
    report."""
    manifest, reports = Manifest.load(args.batch), args.gather
    rows = []
    for i in range(len(manifest)):
        table = manifest.tables[i]
        path = manifest.report_of(i, reports)
        name = (table.get("name") if isinstance(table, dict) else None) or f"shot {i + 1}"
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
                "output": table.get("output") if isinstance(table, dict) else None,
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


def batch(args) -> int:
    """Bake the manifest's shots, each in its own process (--jobs N at once); a line per shot,
    on past a failed one, and a summary; 1 if any shot failed."""
    if args.jobs < 1:
        raise CliError("--jobs must be 1 or more")
    manifest, reports = Manifest.load(args.batch), args.reports
    if reports:
        os.makedirs(reports, exist_ok=True)
    manifest.check_outputs()
    start = launcher()  # (refused before any shot when there is nothing to run them with)
    n = len(manifest)
    running, lock, stopping = set(), threading.Lock(), threading.Event()
    shown = Progress.for_run(args.quiet, "batch")

    def one(i):
        t0 = time.perf_counter()
        try:
            cmd = start + manifest.shot(i, reports).argv()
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
        msg = [ln for ln in err.splitlines() if ln.startswith(f"{NAMES.prog}: ") or ln.startswith("bake.py: ")]
        text = msg[-1].split(": ", 2)[-1] if msg else (err.strip().splitlines() or [f"exit {p.returncode}"])[-1]
        return i, p.returncode == 0, "" if p.returncode == 0 else text, time.perf_counter() - t0

    results = {}
    pool = ThreadPoolExecutor(max_workers=max(1, args.jobs))
    try:
        shown.update(0.0, f"0 of {n} shots")
        for i, ok, text, seconds in pool.map(one, range(n)):
            results[i] = (ok, text)
            status = f"ok in {seconds:.1f} s -> {manifest.tables[i].get('output')}" if ok else f"FAILED: {text}"
            shown.clear()
            print(f"[{i + 1}/{n}] {manifest.label(i)}: {status}", flush=True)
            shown.update(len(results) / n, f"{len(results)} of {n} shots")
    except Interrupted:
        # Stop the shots that are baking (each cleans up its own temporary files) and start none.
        stopping.set()
        with lock:
            for p in running:
                p.terminate()
        raise
    finally:
        shown.clear()
        pool.shutdown(wait=True, cancel_futures=True)
    failed = [manifest.label(i) for i in range(n) if not results[i][0]]
    print(f"batch: {n - len(failed)} baked, {len(failed)} failed" + (f" ({', '.join(failed)})" if failed else ""))
    return 1 if failed else 0


FUNCTIONS = {
    "bake": bake,
    "detect": detect,
    "batch": batch,
    "shot": shot,
    "gather": gather,
    "settings": settings,
    "presets": presets,
}
