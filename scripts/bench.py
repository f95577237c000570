"""Benchmark the bake against Blender's own Bake Action, every row measured in the same run.

    .venv/bin/python scripts/bench.py [--frames 250,1000,4000] [--riders 1,4] [--memory 10000] [--repeats 2]

Scenes: the Rigify-metarig driver (159 pose bones, 23 simulated) in a car doing stop-and-go
(accelerations up to 8 m/s^2), and the same car with four riders. For each, over each frame
count: Ridealong's bake split into sampling, balance IK, particles and strain limiting (the
per-tick loop), pose out and keys; the time of bpy.ops.nla.bake (visual keying, all pose bones
of the same armatures, same frames); the ratio; the solver's ms per frame and rider (balance IK,
particles and strain limiting; and with pose out added). Then how
the cost grows with frames and riders, and the extra memory of a --memory frames bake (the peak
of memory allocated during it, by tracemalloc, in a separate untimed run). Last, the samples
with colliders baked with and without them (--colliders): the solver's ms per frame and the
whole bake's seconds. The Rigify rig baked onto its controls against onto its deform bones
(--rigify frames). And whole processes (--processes): the command line (scripts/bake.py of
the tree whose `addon` is imported) baking the one-rider scene saved to a file, against a
process that opens the same file, runs bpy.ops.nla.bake as above and saves it, each started
afresh (Python, bpy, the file loaded and saved).
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def seat(i):
    """Where the i-th rider sits on the car (x, y): two abreast, a row every metre."""
    return 0.7 * (i % 2), 1.0 * (i // 2)


def build(frames, riders):
    """The stop-and-go car (a bus beyond four riders) with `riders` seated metarig riders;
    returns (car, [armatures])."""
    import bpy
    from make_samples import SEATED, key_transform

    from devkit import demo_scene

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, frames
    rows = (riders + 1) // 2
    car = demo_scene.box("car", (0, 0.5 * max(0, rows - 2), 0.05), (2.4, max(4.0, rows + 2.0), 0.1))
    arms = []
    for i in range(riders):
        arm = demo_scene.add_metarig(f"rider{i}")
        arm.parent = car
        demo_scene.pose_by_directions(arm, SEATED)
        arm.location = (*seat(i), 0.53 - arm.data.bones["spine"].head_local.z)
        for pb in arm.pose.bones:
            pb.keyframe_insert("rotation_quaternion", frame=1, group=pb.name)
        arms.append(arm)
    t = np.arange(frames) / 24.0
    d = 8.0 * t + 8.0 * np.sin(t)
    key_transform(car, np.arange(1, frames + 1), np.outer(d, [0, -1, 0]), np.zeros((frames, 3)))
    return car, arms


def ridealong(car, arms, frames, trace=False, onto="deform"):
    """Bake every rider (one frame sweep for all) onto its deform bones (or its controls);
    returns seconds per part (summed over riders), and with trace=True the
    tracemalloc peak (traced runs are much slower, so they are not timed)."""
    import bpy

    from addon.blender.bake import Rider, bake
    from addon.solver import Settings

    gc.collect()
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    parts = {"sampling": 0.0, "balance": 0.0, "particles": 0.0, "pose out": 0.0, "keys": 0.0}
    for rep in bake(bpy.context.scene, [Rider(arm, car, Settings(), onto=onto) for arm in arms], 1, frames):
        parts["sampling"] += rep.seconds["sampling"]
        parts["balance"] += rep.solver["seconds_balance"]
        parts["particles"] += rep.solver["seconds_loop"]
        parts["pose out"] += rep.solver["seconds_pose_out"]
        parts["keys"] += rep.seconds["keys"]
    parts["total"] = time.perf_counter() - t0
    peak = 0
    if trace:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return parts, peak


_RIGIFY = {}


def build_rigify(frames):
    """The generated Rigify driver (706 pose bones) over `frames` frames; the rig is generated
    once per run and reloaded from a temporary file. Returns (car, [rig])."""
    import tempfile

    import bpy
    import rigify_scene

    from addon.blender import keys

    if "path" not in _RIGIFY:
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        rigify_scene.build_rigify_driver()
        _RIGIFY["path"] = os.path.join(tempfile.mkdtemp(), "rigify.blend")
        bpy.ops.wm.save_as_mainfile(filepath=_RIGIFY["path"])
    bpy.ops.wm.open_mainfile(filepath=_RIGIFY["path"])
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    car, rig = bpy.data.objects["car"], bpy.data.objects["rider"]
    t = np.arange(frames) / 24.0
    loc, rot = rigify_scene.car_motion(t)
    loc[:, 1] = -(8.0 * t + 8.0 * np.sin(t))  # the stop-and-go of the metarig rows
    action, bag = keys.new_action(car, "car_stop_and_go")
    ff = np.arange(1, frames + 1, dtype=np.float32)
    for i in range(3):
        keys.write_curve(bag, "location", i, "Object Transforms", ff, loc[:, i])
        keys.write_curve(bag, "rotation_euler", i, "Object Transforms", ff, rot[:, i])
    keys.assign(car, action)
    return car, [rig]


def nla_bake(arms, frames):
    import bpy

    for a in bpy.context.view_layer.objects:
        a.select_set(False)
    for a in arms:
        a.select_set(True)
    bpy.context.view_layer.objects.active = arms[0]
    t0 = time.perf_counter()
    bpy.ops.nla.bake(
        frame_start=1,
        frame_end=frames,
        only_selected=False,
        visual_keying=True,
        bake_types={"POSE"},
        use_current_action=False,
    )
    return time.perf_counter() - t0


def bus(riders, frames, repeats):
    """A bus of `riders` riders: one bake of them all (one frame sweep) against one bake per
    rider, the best of `repeats` runs of each, in the same run."""
    import bpy

    from addon.blender.bake import Rider, bake
    from addon.solver import Settings

    best_one = best_each = None
    for _ in range(repeats):
        car, arms = build(frames, riders)
        gc.collect()
        t0 = time.perf_counter()
        reps = bake(bpy.context.scene, [Rider(a, car, Settings()) for a in arms], 1, frames)
        one = (time.perf_counter() - t0, sum(r.seconds["sampling"] for r in reps))
        car, arms = build(frames, riders)
        gc.collect()
        t0, sampling = time.perf_counter(), 0.0
        for a in arms:
            sampling += bake(bpy.context.scene, Rider(a, car, Settings()), 1, frames)[0].seconds["sampling"]
        each = (time.perf_counter() - t0, sampling)
        best_one = one if best_one is None or one[0] < best_one[0] else best_one
        best_each = each if best_each is None or each[0] < best_each[0] else best_each
    print(
        f"bus of {riders} riders, {frames} frames: one sweep {best_one[0]:.2f} s (sampling {best_one[1]:.2f}), "
        f"{riders} bakes {best_each[0]:.2f} s (sampling {best_each[1]:.2f}): one sweep costs "
        f"{best_one[0] / best_each[0]:.2f}x (sampling {best_one[1] / best_each[1]:.2f}x)",
        flush=True,
    )


def collider_rows(names, repeats):
    """The samples' bakes with their saved colliders and without: the solver's ms per frame
    (balance IK, particles, strain limiting and collisions) and the whole bake, best of
    `repeats` each, alternated."""
    import render_check

    manifest = render_check.load_manifest()
    print()
    head = (
        f"{'sample':>14} {'frames':>6} {'colliders':>9} | {'solver ms/f':>11} {'without':>8} {'ratio':>5} | "
        f"{'bake s':>6} {'without':>7}"
    )
    print(head)
    print("-" * len(head))
    for name in names:
        info = manifest[name]
        best = {True: None, False: None}
        for _ in range(repeats):
            for on in (True, False):
                t0 = time.perf_counter()
                reps = render_check.bake_sample(name, info, colliders=on)
                total = time.perf_counter() - t0
                frames = sum(r.frames for r in reps)
                solver = sum(r.solver["seconds_balance"] + r.solver["seconds_loop"] for r in reps)
                got = (1000 * solver / frames, total, frames, len(reps[0].colliders))
                if best[on] is None or got[0] < best[on][0]:
                    best[on] = got
        (ms, total, frames, n), (ms0, total0, _f, _n) = best[True], best[False]
        print(f"{name:>14} {frames:>6} {n:>9} | {ms:11.3f} {ms0:8.3f} {ms / ms0:5.2f} | {total:6.2f} {total0:7.2f}")


# The Bake Action process of the whole-process row: open the file, bake every pose bone of the
# armature (as nla_bake does), save.
NLA_PROCESS = r"""
import sys
import bpy
src, arm, frames, out = sys.argv[-4:]
bpy.ops.wm.open_mainfile(filepath=src)
for o in bpy.context.view_layer.objects:
    o.select_set(False)
a = bpy.data.objects[arm]
a.select_set(True)
bpy.context.view_layer.objects.active = a
bpy.ops.nla.bake(frame_start=1, frame_end=int(frames), only_selected=False, visual_keying=True,
                 bake_types={"POSE"}, use_current_action=False)
bpy.ops.wm.save_as_mainfile(filepath=out)
"""


def processes(frames, repeats):
    """The command line's bake of the one-rider scene against a Bake Action process on the same
    file, as whole processes (best of `repeats` each, alternated); prints the row."""
    import bpy

    import addon

    tree = os.path.dirname(os.path.dirname(os.path.abspath(addon.__file__)))
    build(frames, 1)
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "shot.blend")
        bpy.ops.wm.save_as_mainfile(filepath=src)
        ours = [sys.executable, os.path.join(tree, "scripts", "bake.py"), src, "--armature", "rider0"]
        ours += ["--vehicle", "car", "--output", os.path.join(tmp, "ours.blend")]
        nla = [sys.executable, "-c", NLA_PROCESS, src, "rider0", str(frames), os.path.join(tmp, "nla.blend")]
        best = {"ours": math.inf, "nla": math.inf}
        for _ in range(repeats):
            for name, cmd in (("ours", ours), ("nla", nla)):
                t0 = time.perf_counter()
                done = subprocess.run(cmd, capture_output=True, text=True)
                took = time.perf_counter() - t0
                if done.returncode != 0:
                    raise SystemExit(f"{name} process failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
                best[name] = min(best[name], took)
    print(
        f"whole processes, 1 rider, {frames} frames: the command line {best['ours']:.2f} s, "
        f"a Bake Action process {best['nla']:.2f} s, ratio {best['ours'] / best['nla']:.2f}",
        flush=True,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="250,1000,4000")
    ap.add_argument("--riders", default="1,4")
    ap.add_argument("--memory", type=int, default=10000, help="frames of the memory check (0: skip)")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each measurement; the best is shown")
    ap.add_argument("--rigify", default="250,1000", help="frame counts of the generated Rigify rig rows ('' to skip)")
    ap.add_argument(
        "--bus", type=int, default=12, help="riders of the bus row: one sweep against one bake each (0: skip)"
    )
    ap.add_argument("--bus-frames", type=int, default=250, help="frames of the bus row")
    ap.add_argument("--processes", type=int, default=1000, help="frames of the whole-process row (0: skip)")
    ap.add_argument(
        "--colliders",
        default="car_crash,city_braking,rough_terrain,speedboat",
        help="samples baked with and without their colliders ('' to skip)",
    )
    args = ap.parse_args(argv)
    frame_counts = [int(x) for x in args.frames.split(",")]
    rider_counts = [int(x) for x in args.riders.split(",")]
    import bpy

    print(f"Blender {bpy.app.version_string}, Python {sys.version.split()[0]}; times in seconds")
    head = (
        f"{'riders':>6} {'frames':>6} | {'sampling':>8} {'balance':>7} {'particles':>9} {'pose out':>8} "
        f"{'keys':>6} {'total':>7} | {'nla.bake':>8} {'ratio':>5} | {'solver ms/f/rider':>17} {'+ pose out':>10}"
    )
    print(head)
    print("-" * len(head))
    rows = {}

    def row(label, riders, frames, make):
        # The best of --repeats runs of each (a fresh scene every time): the machines are
        # shared, and one slow run would otherwise stand for the code.
        runs = []
        for _ in range(args.repeats):
            car, arms = make(frames)
            runs.append(ridealong(car, arms, frames)[0])
        parts = min(runs, key=lambda p: p["total"])
        nla = math.inf
        for _ in range(args.repeats):
            car, arms = make(frames)
            nla = min(nla, nla_bake(arms, frames))
        per = 1000 / frames / riders
        solver = (parts["balance"] + parts["particles"]) * per
        print(
            f"{label:>6} {frames:>6} | {parts['sampling']:8.3f} {parts['balance']:7.3f} "
            f"{parts['particles']:9.3f} {parts['pose out']:8.3f} {parts['keys']:6.3f} {parts['total']:7.3f} | "
            f"{nla:8.3f} {parts['total'] / nla:5.2f} | {solver:17.3f} {solver + parts['pose out'] * per:10.3f}",
            flush=True,
        )
        return parts["total"], nla, solver

    for riders in rider_counts:
        for frames in frame_counts:
            rows[(riders, frames)] = row(riders, riders, frames, lambda f, r=riders: build(f, r))
    for frames in [int(x) for x in args.rigify.split(",") if x]:
        row("rigify", 1, frames, build_rigify)
    if args.rigify:
        print(
            "rigify: a generated Rigify rig (706 pose bones, 31 simulated deform bones and 91 face and pelvis "
            "bones baked to follow them), onto its deform bones; nla.bake keys all 706"
        )
        print()
        for frames in [int(x) for x in args.rigify.split(",") if x]:
            best = {}
            for onto in ("deform", "controls"):
                for _ in range(args.repeats):
                    car, arms = build_rigify(frames)
                    t = ridealong(car, arms, frames, onto=onto)[0]["total"]
                    best[onto] = min(best.get(onto, math.inf), t)
            print(
                f"rigify {frames} frames onto its controls: {best['controls']:.3f} s against {best['deform']:.3f} s "
                f"onto its deform bones ({best['controls'] / best['deform']:.2f} times)",
                flush=True,
            )
    print()
    for riders in rider_counts:
        for a, b in zip(frame_counts[:-1], frame_counts[1:]):
            grow = rows[(riders, b)][0] / rows[(riders, a)][0]
            print(f"{riders} rider(s): {b} frames cost {grow:.2f}x {a} frames ({b / a:g}x the frames)")
    if len(rider_counts) > 1:
        for frames in frame_counts:
            a, b = rider_counts[0], rider_counts[-1]
            grow = rows[(b, frames)][0] / rows[(a, frames)][0]
            print(f"{frames} frames: {b} riders ({b * 23} simulated bones) cost {grow:.2f}x {a} rider ({a * 23} bones)")
    if args.bus:
        bus(args.bus, args.bus_frames, args.repeats)
    if args.processes:
        processes(args.processes, args.repeats)
    if args.colliders:
        collider_rows([n for n in args.colliders.split(",") if n], args.repeats)
    if args.memory:
        car, arms = build(args.memory, 1)
        _parts, peak = ridealong(car, arms, args.memory, trace=True)
        print(f"extra memory of a {args.memory}-frame bake of one rider: {peak / 2**20:.1f} MB (tracemalloc peak)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
