"""bake(scene, riders) -> [BakeReport]: the one bake path.

The command line, the operators and the tests all call `bake` (or its generator `bake_steps`). It samples the authored
animation (with any previous bake taken off first), runs the solver, and writes the result into
a new action with its own slot, assigned to the armature:

- simulated bones get rotation keys on every frame in their own rotation mode (quaternions
  sign-continuous, Euler angles compatible frame to frame), and location keys where their head
  is free to move (not connected);
- every other curve of the authored action (unsimulated bones such as fingers and face,
  custom properties, the object's own transform) is copied over unchanged, so those bones keep
  their authored motion and stay editable. NLA tracks are left as they are: the baked action
  plays on top of them, as the authored one did;
- constraints on simulated bones are muted (their effect is already in the sampled pose) and
  named in a warning; revert unmutes them.

The authored action is never modified. It gets a fake user while a bake is assigned, so it is
not lost on save. A re-bake replaces the previous baked action. revert() restores the authored
action and keeps the bake for comparison (show_bake() shows it again); clear() deletes it. On any
error, or a cancelled modal bake, the scene is left as it was.
"""

from __future__ import annotations

import time

import numpy as np

from ..solver import loop as loop_mod
from ..solver.steps import drain
from . import channels as channels_mod
from . import controls as controls_mod
from . import preview, record
from . import report as report_mod
from .edit import RiderEdit, authored_of, clear, has_bake, is_baked, revert, show_bake  # noqa: F401
from .job import LOOP_PAST, prepare, run_steps, sample_jobs, scaled, trimmed
from .report import BakeReport  # noqa: F401
from .request import BakeError, Rider, default_vehicle  # noqa: F401

BAKED_TAG = record.BAKED_TAG


def bake(scene, riders, frame_start=None, frame_end=None, progress=None) -> list[BakeReport]:
    """Bake riders (a Rider, or a list of them: a bus of passengers) over [frame_start,
    frame_end] (the scene range by default) with one frame sweep; each gets the keys a bake of
    it alone would. progress(fraction, stage) is called along the way. Returns one BakeReport
    per rider. Raises BakeError (or another RidealongError) with the scene unchanged."""
    return run_steps(bake_steps(scene, riders, frame_start, frame_end), progress)


def bake_steps(scene, riders, frame_start=None, frame_end=None):
    """`bake` as a generator of (fraction, stage) whose return value is the reports. Closing it
    before it ends (a cancelled modal bake) leaves the scene as it was.

    A rider shown by the live preview (preview.py) is taken out of it for the bake and put back
    after; when the preview holds a complete, valid simulation of exactly this request (same
    settings, mapping, vehicle, colliders, frames, authored animation), its solution is written
    without sampling or simulating again: the same keys, bit for bit."""
    riders = [riders] if isinstance(riders, Rider) else list(riders)
    if not riders or not all(isinstance(r, Rider) for r in riders):
        raise BakeError("bake() takes a Rider or a list of Riders")
    with preview.suspended([r.armature for r in riders]):
        return (yield from _bake_steps(scene, riders, frame_start, frame_end, preview.solution))


def _bake_steps(scene, riders, frame_start, frame_end, cached):
    """The bake: the request's jobs, each rider's edit begun and its job analysed, the kept
    solutions taken (`cached(job, start, end, fps)`: the live preview's), the others sampled in
    one sweep and simulated, the actions written; then every edit committed at once, or every
    edit rolled back on any error (or when the generator is closed)."""
    t0 = time.perf_counter()
    jobs, start, end, frames, view_layer = prepare(scene, riders, frame_start, frame_end)
    fps = scene.render.fps / scene.render.fps_base
    edits = [RiderEdit(j.armature) for j in jobs]
    solutions = [None] * len(jobs)
    from_cache = [False] * len(jobs)
    started, written = [], []
    try:
        for j, e in zip(jobs, edits):
            e.begin()
            started.append(e)
            j.analyse()
        for n, j in enumerate(jobs):
            solutions[n] = None if j.loop else cached(j, start, end, fps)  # the preview does not loop
            from_cache[n] = solutions[n] is not None
        todo = [n for n in range(len(jobs)) if solutions[n] is None]
        # A loop samples the next cycle's first frames too, to check that the shot repeats.
        past = LOOP_PAST if any(jobs[n].loop for n in todo) else 0
        yield 0.0, "sampling"
        t1 = time.perf_counter()
        if todo:
            swept = np.arange(frames[0], end + 1 + past)
            sweep = sample_jobs(scene, [jobs[n] for n in todo], swept, start, view_layer)
            sampled = yield from scaled(sweep, 0.0, 0.7)
        t2 = time.perf_counter()
        for i, n in enumerate(todo):
            yield 0.7 + 0.2 * i / len(todo), "simulating"
            s = sampled[i]  # the baked frames, every sampled bone
            if jobs[n].loop:
                got, seconds = jobs[n].solve_loop(s.inputs, end - start + 1, fps, start)
                solutions[n] = jobs[n].solution(got.result, trimmed(s, past), seconds)
                solutions[n].loop = got
            else:
                result, seconds = jobs[n].solve(trimmed(s, past).inputs, fps, start)
                solutions[n] = jobs[n].solution(result, trimmed(s, past), seconds)
        t3 = time.perf_counter()
        yield 0.9, "writing keys"
        for n, (j, e, solution) in enumerate(zip(jobs, edits, solutions)):
            constrained = record.active_constraints(j.armature, j.keyed_names())
            channels = drain(j.channel_steps(solution))
            out = np.arange(start, end + 1)
            result, basis = solution.result, solution.authored_basis
            if j.loop:  # the cycle closed: a key at end + 1 equal to the first, the curves cyclic
                out, channels = np.arange(start, end + 2), channels_mod.closed(channels)
                result, basis = loop_mod.closed(result), np.concatenate([basis, basis[:1]])
            keep = None
            if j.onto == "controls":
                # The controls' keys found with the rig's own evaluation; nothing muted.
                at = 0.9 + 0.1 * n / len(jobs)
                channels, bases, solution.controls_error, baked = yield from scaled(
                    controls_mod.channel_steps(scene, view_layer, j, result, out, basis, j.loop), at, 0.1 / len(jobs)
                )
                constrained = []
                if j.reduce is not None:
                    keep = yield from scaled(
                        controls_mod.reduced_steps(scene, view_layer, j, result, channels, baked, out, j.loop),
                        at,
                        0.1 / len(jobs),
                    )
                if j.layer:
                    basis = bases
            elif j.reduce is not None:
                keep = channels_mod.reduced_frames(j.armature, j.body, result, channels, j.reduce, j.loop)
            if j.layer:
                if j.onto == "controls":
                    bases = basis
                else:
                    bases = {c[0]: basis[:, j.sampled_index[c[0]]] for c in channels}
                e.new_action, keyed = channels_mod.write_layer(
                    j.armature, out, e.authored, e.authored_slot, channels, bases, keep=keep, cyclic=j.loop
                )
                # The whole result as one action too, for exporters that write each action as a
                # clip (glTF's default) and so would miss the layer.
                e.whole_action = drain(
                    channels_mod.write_action_steps(
                        j.armature,
                        out,
                        e.authored,
                        e.authored_slot,
                        channels,
                        tag=record.WHOLE_TAG,
                        keep=keep,
                        cyclic=j.loop,
                    )
                )
            else:
                e.new_action, keyed = channels_mod.write_action(
                    j.armature, out, e.authored, e.authored_slot, channels, keep=keep, cyclic=j.loop
                )
            written.append((e.new_action, keyed, constrained))
        t4 = time.perf_counter()
    except BaseException:
        for e in started:
            e.rollback()
        raise
    for j, e, w in zip(jobs, edits, written):  # commit: nothing below can fail on good data
        e.commit(w[2], j.pose_channels, start if j.layer else None)
    yield 1.0, "done"
    share = 1.0 / len(jobs)
    seconds = {"sampling": (t2 - t1) * share, "keys": (t4 - t3) * share, "total": (time.perf_counter() - t0) * share}
    return [
        report_mod.build(j, s, w, start, end, dict(seconds, solver=0.0 if c else s.solver_seconds), c)
        for j, s, w, c in zip(jobs, solutions, written, from_cache)
    ]
