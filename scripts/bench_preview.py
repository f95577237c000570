"""Benchmark the live preview, every figure measured in the same run as its baseline.

    .venv/bin/python scripts/bench_preview.py [--frames 250] [--repeats 2] [--rounds 5]

Shots: the stop-and-go car of bench.py with one Rigify-metarig rider (--frames frames at 24 fps),
and the generated Rigify rig of the rigify_driver sample. For each:

- showing a cached frame: what a frame change costs with the preview on against the same frame
  change with it off (the authored animation), in --rounds rounds that take turns (off, on, off,
  on, ...) after one untimed pass of each, so that the machine's drift falls on both alike; the
  median and the least of the rounds' differences. The preview shows a temporary action: on an
  NLA strip while playback is stopped, as the active action while it plays (the playback
  handlers are called as Blender calls them); the other way the issue named, a frame-change
  handler writing the cached channels into the pose bones, is measured too (against the
  authored frame change of the same round), and the seconds a refill spends writing the
  temporary action;
- refilling: the whole cache (sweep and simulation) and the simulation alone (a setting
  changed), against a fresh bake of the same rider; and the longest and the median step of the
  refill (a step is what the UI's worker runs between two timer events, about 30 ms at most).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from contextlib import contextmanager, nullcontext

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def frame_costs(scene, frames, repeats):
    """Median seconds of one frame_set over these frames."""
    times = []
    for _ in range(repeats):
        for f in frames:
            t = time.perf_counter()
            scene.frame_set(int(f))
            times.append(time.perf_counter() - t)
    return statistics.median(times)


def refill():
    """Run the pending refill in the worker's smallest steps: (seconds, [seconds per step])."""
    from addon.blender import preview

    steps = []
    t = time.perf_counter()
    while True:
        s = time.perf_counter()
        more = preview.work(0.0)
        steps.append(time.perf_counter() - s)
        if not more:
            return time.perf_counter() - t, steps


@contextmanager
def handler_way(arm, p, frames, own):
    """The way not taken: the preview's action off, the bake's constraints muted, and a
    frame_change_post handler writing the cached channels into the pose bones (Blender then
    evaluates the rider a second time). The handler's own seconds are appended to `own`."""
    import bpy

    from addon.blender import channels, preview, record

    widths = {"location": 3, "rotation_quaternion": 4, "rotation_euler": 3, "rotation_axis_angle": 4, "scale": 3}
    index = {pb.name: i for i, pb in enumerate(arm.pose.bones)}
    table = {}
    for name, loc, quat, scale in p.channels:
        for path, vals in channels.keyed_values(arm, name, loc, quat, scale):
            table.setdefault(path, []).append((index[name], vals))
    table = [(path, np.array([i for i, _ in v]), np.stack([x for _, x in v], 1)) for path, v in table.items()]
    start = int(frames[0])

    def write(scene_, depsgraph=None):
        t = time.perf_counter()
        f = min(max(scene_.frame_current - start, 0), len(frames) - 1)
        pbones = arm.pose.bones
        n = len(pbones)
        for path, idx, vals in table:
            buf = np.empty(n * widths[path], dtype=np.float32)
            pbones.foreach_get(path, buf)
            buf.reshape(n, -1)[idx] = vals[f]
            pbones.foreach_set(path, buf)
        arm.update_tag(refresh={"DATA"})
        own.append(time.perf_counter() - t)

    with preview.suspended([arm]):
        muted = record.active_constraints(arm, p.job.keyed_names())
        record.set_mutes(arm, muted, True)
        bpy.app.handlers.frame_change_post.append(write)
        try:
            yield
        finally:
            bpy.app.handlers.frame_change_post.remove(write)
            record.set_mutes(arm, muted, False)


@contextmanager
def playing():
    """The preview during playback (the handlers Blender calls when it starts and stops): its
    action is then the rider's active action, as a bake's is."""
    from addon.blender import preview

    preview.PREVIEWS.post("playing")
    try:
        yield
    finally:
        preview.PREVIEWS.post("stopped")


def rounds(scene, arm, frames, repeats, count, way):
    """[(off, on)] seconds of one frame change, `count` rounds taking turns: the preview given
    back (the authored animation) and then `way` (a context manager). One untimed pass of each
    first."""
    from addon.blender import preview

    out = []
    for r in range(count + 1):
        with preview.suspended([arm]):
            off = frame_costs(scene, frames, repeats if r else 1)
        with way():
            on = frame_costs(scene, frames, repeats if r else 1)
        if r:
            out.append((off, on))
    return out


def extra(pairs):
    """'+median ms (least +x, median xN)' of what `on` costs over `off` in these rounds."""
    d = [on - off for off, on in pairs]
    x = [on / off for off, on in pairs]
    return f"+{1e3 * statistics.median(d):.3f} ms (least +{1e3 * min(d):.3f}; x{statistics.median(x):.2f})"


def measure(label, scene, arm, repeats, count, log=print):
    import bpy

    from addon.blender import bake as bake_mod
    from addon.blender import preview
    from addon.blender.operators import _rider_job
    from addon.blender.preview.refill import action_steps
    from addon.solver.steps import drain

    bpy.context.view_layer.objects.active = arm
    frames = np.arange(scene.frame_start, scene.frame_end + 1)
    n = len(frames)

    t = time.perf_counter()
    bpy.ops.ridealong.preview()
    t_fill = time.perf_counter() - t
    p = preview.get(arm)
    strip = rounds(scene, arm, frames, repeats, count, nullcontext)
    active = rounds(scene, arm, frames, repeats, count, playing)
    own = []
    handler = rounds(scene, arm, frames, repeats, count, lambda: handler_way(arm, p, frames, own))
    t = time.perf_counter()
    drain(action_steps(arm, p.channels, p.frames))
    t_action = time.perf_counter() - t
    scene.frame_set(int(frames[0]))

    # Settings only: the kept inputs simulated again, in the worker's smallest steps; the
    # second time the same curves are keyed (the first may key a bone's scale or stop), so
    # the action shown is rewritten in place.
    arm.ridealong.stiffness_spine = 0.5
    t_resolve, steps = refill()
    action = p.action
    arm.ridealong.stiffness_spine = 0.3
    t_again, again_steps = refill()
    in_place = p.action == action
    # The whole cache: an edit of the authored action sweeps the inputs again.
    preview.PREVIEWS.post("evaluated", updates=(("object", arm.session_uid, True, False),))
    t_refill, sweep_steps = refill()
    preview.disable(arm)

    t = time.perf_counter()
    rep = bake_mod.bake(scene, [_rider_job(arm)])[0]
    t_bake = time.perf_counter() - t
    bake_mod.clear(arm)

    all_steps = steps + again_steps + sweep_steps
    authored = statistics.median(off for pairs in (strip, active, handler) for off, _on in pairs)
    log(f"\n{label}: {n} frames, {len(arm.pose.bones)} pose bones, {rep.bones_keyed} bones keyed")
    log(f"  showing a cached frame: ms more per frame change than the authored one ({1e3 * authored:.3f} ms),")
    log(f"  median of {count} rounds taking turns with it:")
    log(f"    preview on, stopped (its action on an NLA strip) {extra(strip)}")
    log(f"    preview on, playing (its action the active one)  {extra(active)}")
    log(
        f"    a frame handler writing the channels            {extra(handler)}"
        f"; the handler itself {1e3 * statistics.median(own):.3f} ms"
    )
    log(f"    writing the preview's action at each refill (s) {t_action:8.3f}")
    log("  refilling (s):")
    log(f"    preview on (sweep + simulation)                 {t_fill:8.3f}  x{t_fill / t_bake:.2f} of a fresh bake")
    log(f"    whole cache again (an animation edit)           {t_refill:8.3f}  x{t_refill / t_bake:.2f}")
    log(f"    simulation only (a setting changed)             {t_resolve:8.3f}  x{t_resolve / t_bake:.2f}")
    log(
        f"    and another setting changed                     {t_again:8.3f}  x{t_again / t_bake:.2f}"
        f" ({'the action rewritten in place' if in_place else 'a new action'})"
    )
    log(f"    a fresh bake of the same rider                  {t_bake:8.3f}")
    log(
        f"  steps of the refills: {len(all_steps)}, longest {1e3 * max(all_steps):.1f} ms, "
        f"median {1e3 * statistics.median(all_steps):.2f} ms; of the one in place: longest "
        f"{1e3 * max(again_steps):.1f} ms"
    )
    return {
        "strip": [on - off for off, on in strip],
        "playing": [on - off for off, on in active],
        "authored": authored,
        "handler": [on - off for off, on in handler],
        "longest_step": max(all_steps),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=250)
    ap.add_argument("--repeats", type=int, default=2, help="passes over the frames in a timing")
    ap.add_argument("--rounds", type=int, default=5, help="rounds taking turns with the authored frame change")
    args = ap.parse_args(argv)
    import bpy
    from bench import build

    import addon

    addon.register()
    try:
        import bpy as _bpy  # noqa: F401

        _car, arms = build(args.frames, 1)
        measure("metarig rider, stop-and-go car", bpy.context.scene, arms[0], args.repeats, args.rounds)
        bpy.ops.wm.open_mainfile(filepath=os.path.join(ROOT, "blend_samples", "rigify_driver.blend"))
        arm = bpy.data.objects["rider"]
        measure("generated Rigify rig (rigify_driver sample)", bpy.context.scene, arm, args.repeats, args.rounds)
    finally:
        addon.unregister()
    return 0


if __name__ == "__main__":
    sys.exit(main())
