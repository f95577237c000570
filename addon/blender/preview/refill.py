"""The preview's refills, as generators of (fraction, stage) the owner steps (owner.work):

- `sweep`: sample the inputs a few frames a step (the animator's frame restored after each),
  then simulate them (the stages "sampling", then the solver's, "pose out", "keys");
- `resimulate`: simulate the kept inputs with new settings, and make the action to show (or
  rewrite the keys of the one shown in place when the same curves are keyed).

They fill the rider's cache (a RiderPreview's inputs, solution, channels, action) when they end,
and never decide what happens next: the owner does, from the stage they yield and their end.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ...solver.steps import stages
from ...solver.timeline import simulate_steps
from .. import channels, job, keys, record
from ..edit import RiderEdit, authored_of
from . import show

STEP = 0.02  # seconds a step of the sweep aims at
POSE_BLOCK = 32  # frames of the pose out a step (about 8 ms for the metarig rider)
SAMPLING = "sampling"  # the stage of the steps that change the scene (see owner.work)


def sweep(p, scene, rider, start, end, made_from, objects):
    """Sample the inputs a few frames a step, then simulate them with the refill's target
    settings. The rider is in its bake's sampling state (the authored action, its constraints
    on) until the sampling ends or the generator is closed, which puts it back."""
    arm = rider.armature
    edit = None
    try:
        show.give_back(arm)
        # The preview shows the deform bones as the simulation puts them; a bake onto the controls
        # writes their keys from the same simulation (within controls.LIMIT of it).
        jobs, start, end, frames, view_layer = job.prepare(scene, [replace(rider, onto="deform")], start, end)
        the_job = jobs[0]
        if the_job.loop:  # a loop's check reads the next cycle's first frames
            frames = np.arange(frames[0], end + 1 + job.LOOP_PAST)
        parts = []
        whole = _unbaked_rigid_body(scene)  # its frames must be stepped in one sweep
        yield 0.0, SAMPLING
        edit = RiderEdit(arm)
        edit.begin()
        the_job.analyse()
        yield 0.0, SAMPLING
        c, chunk = 0, len(frames) if whole else 1
        while c < len(frames):
            part = frames[c : c + chunk]
            t = time.perf_counter()
            parts.append(job.sweep_part(scene, the_job, part, view_layer))
            took = time.perf_counter() - t
            c += len(part)
            # As many frames a step as fit in about STEP seconds with the animator's frame
            # restored after them (the values do not depend on it).
            if took < STEP / 2:
                chunk = min(2 * chunk, 32)
            elif took > STEP and chunk > 1:
                chunk //= 2
            yield c / len(frames) * 0.5, SAMPLING
    finally:
        if edit is not None:
            _put_back(edit)
    sampled = job.inputs_of(the_job, job.joined(parts), frames, start)
    p.job, p.inputs, p.made_from, p.closure = the_job, sampled, made_from, set(objects)
    p.frames = (start, end, scene.render.fps / scene.render.fps_base)
    p.settings = p.solution = None
    yield 0.5, "simulating"
    yield from resimulate(p, p.target.settings, 0.5)


def _put_back(edit):
    """Undo a sweep's begin(): the rider's action and constraints as they were, unless the
    animator assigned another action meanwhile (then that one stays)."""
    try:
        current = keys.assigned(edit.armature)[0]
    except ReferenceError:
        return
    if current == edit.authored:
        edit.rollback()


def resimulate(p, settings, offset=0.0, in_place=False):
    """Simulate the kept inputs with these settings, then make the channels to show (in the
    action shown, when `in_place` and it has their curves: see _same_curves)."""
    arm = p.rider()
    sampled = p.inputs
    start, end, fps = p.frames
    t = time.perf_counter()
    if p.job.loop:
        # A loop's cycles in one step (they are a few plain solves of the range), shown over the
        # range; the frames sampled past it were for the check that the shot repeats.
        yield offset, "simulating the loop"
        got, _seconds = p.job.solve_loop(sampled.inputs, end - start + 1, fps, start, settings)
        result, sampled = got.result, job.trimmed(sampled, job.LOOP_PAST)
    else:
        steps = simulate_steps(p.job.body, settings, sampled.inputs, fps, start, pose_block=POSE_BLOCK)
        while True:
            try:
                fraction, stage = next(steps)
            except StopIteration as done:
                result = done.value
                break
            yield offset + (1 - offset) * 0.95 * fraction, stage
    solution = p.job.solution(result, sampled, time.perf_counter() - t)
    made = yield from stages(p.job.channel_steps(solution), 0.96, "pose out")
    plan = None
    if in_place:
        plan = yield from stages(_timed(_plan_steps(arm, made), STEP), 0.97, "keys")
        yield 0.98, "keys"
    curves = _same_curves(p, arm, made) if plan is not None else None
    if curves is not None:
        # Only a setting changed and the same curves are keyed: their keys are rewritten in
        # place in the last step, which the owner ends by evaluating the scene as its own
        # change (no curve is added, so Blender rebuilds no relations; the pose shown is the
        # old one until this step, the new one after it).
        _rewrite(p.action, curves, plan, p.frames)
        action = p.action
    else:
        # The new action is made while the old one is shown; the owner shows it when this
        # ends. Every step that adds curves makes Blender rebuild the scene's relations once:
        # a few long steps rather than one per bone.
        action = yield from stages(_timed(action_steps(arm, made, p.frames), STEP), 0.98, "keys")
    p.channels, p.action, p.action_inputs = made, action, p.inputs
    p.solution = solution
    p.settings = settings
    p.bone_count = len(arm.pose.bones)
    if curves is None:
        yield 1.0, "done"  # showing the new action is a step of its own


def action_steps(arm, made, frames):
    """The temporary action of these channels, made a few curves a step."""
    authored, slot = authored_of(arm)
    start, end, _fps = frames
    action = yield from channels.write_action_steps(
        arm, np.arange(start, end + 1), authored, slot, made, f"{arm.name}_ridealong_preview", show.ACTION_TAG
    )
    action[show.ACTION_TAG] = arm.name
    action.use_fake_user = False
    return action


def _plan_steps(arm, made):
    """[((data path, index), float32 values per frame)] of the curves a bake keys for these
    channels, a bone a step."""
    plan = []
    for bone, loc, quat, scale in made:
        base = keys.bone_path(bone)
        for path, vals in channels.keyed_values(arm, bone, loc, quat, scale):
            plan.extend(((base + path, i), vals[:, i]) for i in range(vals.shape[1]))
        yield
    return plan


def _curve_keys(arm, made) -> set:
    """The (data path, index) of the curves a bake keys for these channels."""
    width = dict(record.CHANNEL_LAYOUT)
    out = set()
    for bone, _loc, _quat, scale in made:
        base = keys.bone_path(bone)
        for path in channels.keyed_channels(arm, bone, scale):
            out.update((base + path, i) for i in range(width[path]))
    return out


def _same_curves(p, arm, made):
    """{(data path, index): F-curve} of the preview's action, when the curves a bake keys for
    these channels are exactly those it was made with (the same paths, a key per frame); else
    None (a bone's scale came to be keyed or stopped, an undo took the action)."""
    if not show.action_ok(p.action) or p.channels is None or p.action_inputs is not p.inputs:
        return None  # (made before a sweep: its copies of the authored curves may be old)
    want = _curve_keys(arm, made)
    if want != _curve_keys(arm, p.channels):
        return None
    start, end, _fps = p.frames
    slot = p.action.slots[0] if keys.SLOTTED and len(p.action.slots) else None
    have = {(fc.data_path, fc.array_index): fc for fc in keys.fcurves_of(p.action, slot)}
    if not want <= have.keys() or any(len(have[k].keyframe_points) != end - start + 1 for k in want):
        return None
    return have


def _rewrite(action, curves, plan, frames):
    """New values for the keys of these curves (one per frame, as keys.write_curve writes;
    linear, so their handles do not count), and the action tagged for its users' animation."""
    start, end, _fps = frames
    co = np.empty(2 * (end - start + 1), dtype=np.float32)
    co[0::2] = np.arange(start, end + 1)
    for k, vals in plan:
        co[1::2] = vals
        curves[k].keyframe_points.foreach_set("co", co)
    action.update_tag(refresh={"TIME"})


def _timed(gen, budget):
    """A generator of bare yields, yielding only once `budget` seconds have passed."""
    t = time.perf_counter()
    while True:
        try:
            next(gen)
        except StopIteration as done:
            return done.value
        if time.perf_counter() - t >= budget:
            yield
            t = time.perf_counter()


def _unbaked_rigid_body(scene) -> bool:
    world = scene.rigidbody_world
    return world is not None and world.enabled and not world.point_cache.is_baked
