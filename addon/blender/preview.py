"""The live preview: the bake's simulation shown on the rider while scrubbing and playing, with
no keys written and the authored action untouched.

What is kept, per previewed rider (in memory only, never in the file):

- the sampled inputs (one frame sweep of the authored animation, the vehicle and the colliders:
  what bake.sample_jobs gives), refilled when the animation, the vehicle, the colliders, the
  mapping or the frame range change;
- the solution (bake.Solution) of the current settings, simulated again from the kept inputs
  when only a setting changes, and the channel values a bake would key, per frame.

What is shown: the channels a bake would key, as a temporary action (tagged
``ridealong_preview_action``), with the constraints a bake would mute muted, in one of two ways:

- stopped (the "strip" way): the action on an NLA strip of its own at the top of the rider's
  stack, with the rider's active action (the authored one, still assigned and editable: the
  editors show it and the animator's keys go into it) at influence 0. Blender evaluates the
  strip through the NLA, which costs about a microsecond per curve more than an active action;
- playing (the "active" way, between the animation_playback_pre and _post handlers): the action
  is the rider's active action, as a bake's is, so a frame costs what a bake's frame costs; the
  action it replaced is kept in the ``ridealong_preview_authored`` property (a user, so an
  autosave keeps it), and keys.assigned() answers with it, so the add-on sees the authored
  action either way.

Renders show it either way. That is all the preview changes in the scene, and it is recorded
on the rider (the ``ridealong_preview`` property: the way, the track, the influence, blend and
extrapolation, the muted constraints and the pose channels as they were), so whatever takes the
preview away puts them back: turning it off, saving (save_pre takes it off, and the action, left
with no user, is not written; save_post puts it back), an undo step (undo_post shows it again),
a file saved by autosave or a crash (load_post repairs it), disabling the add-on.

Work is done in steps: `work(budget)` advances the pending refills until the budget (seconds)
is spent; a step is a few frames of the sweep (about 20 ms with the animator's frame restored
after them), a couple of solver ticks, or about 20 ms of writing a new action. When only a
setting changed and the same curves are keyed (a bone's scale is keyed when it scales), the
action shown has its keys rewritten in place in one step instead: no curve is added, so Blender
rebuilds no relations (see _same_curves). In the UI a
modal timer operator calls it (operators.RIDEALONG_OT_preview_worker); headless, `work()` runs
it to the end (the bpy module fires no timers). While the inputs are swept the rider shows the
authored animation; while only the solution is refilled it keeps the previous one.
"""

from __future__ import annotations

import hashlib
import time
from contextlib import contextmanager

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..solver.errors import RidealongError
from ..solver.steps import drain, stages
from ..solver.timeline import simulate_steps
from . import keys, record

MARK = record.PREVIEW  # on a rider while it shows the preview: what to put back
STEP = 0.02  # seconds a step of the sweep aims at

_PREVIEWS: dict = {}  # armature session_uid -> _Preview
_state = {
    "busy": False,
    "rendering": False,
    "playing": False,
    "suspended": 0,
    "worker": False,
    "kick": None,
    "draw": None,
}


class _Preview:
    """One rider's preview: what it was made from, its cache and its pending work."""

    def __init__(self, arm, scene):
        self.uid = arm.session_uid
        self.arm = arm
        self.scene_name = scene.name
        self.spec = None  # what the sampled inputs were made from (see _spec)
        self.digest = None  # the animation they were made from (see _digest)
        self.closure = set()  # session_uids of the objects whose motion reaches them
        self.job = None  # the bake job the inputs were sampled for (bake._Rider)
        self.inputs = None  # (FrameInputs, authored pose at the output frames)
        self.frames = None  # (start, end, fps)
        self.settings = None  # of the solution
        self.solution = None  # bake.Solution
        self.channels = None  # what a bake keys: [(bone, location, quaternions, scale)] per frame
        self.action = None  # the temporary action that shows them
        self.task = None  # the generator of the refill under way
        self.task_inputs = False  # it sweeps the inputs (else it only simulates)
        self.sampling = False  # the sweep is reading the scene
        self.progress = 0.0
        self.stage = ""
        self.error = None
        self.dirty = True  # the inputs must be swept again
        self.check = True  # something changed: compare what the inputs and solution came from
        self.held = 0  # taken off for a bake or a revert (see suspended)
        self.bone_count = 0  # of the rider when its channels were cached
        self.note = None  # a warning for the panel that does not stop the preview
        self.target = None  # (spec, digest) the sweep under way samples
        self.target_settings = None  # the settings the refill under way simulates
        self.swept = False  # the sweep under way has sampled (it simulates now)
        self.action_inputs = None  # the inputs the action shown was made with
        self.setting_changed = False  # since the last evaluation (see _on_depsgraph)

    # -- the rider --------------------------------------------------------------------------

    def rider(self):
        """The armature, found again by its session uid after an undo; None once deleted."""
        try:
            if self.arm.session_uid == self.uid:
                return self.arm
        except ReferenceError:
            pass
        for obj in bpy.data.objects:
            if obj.session_uid == self.uid:
                self.arm = obj
                return obj
        return None

    def valid(self) -> bool:
        return self.solution is not None and self.task is None and not self.dirty and not self.check

    def status(self) -> str:
        """One line for the panel."""
        if self.error:
            return f"Preview stopped: {self.error}"
        if self.task is not None:
            what = "sampling the animation" if self.task_inputs else "simulating"
            return f"Preview: {what} {100 * self.progress:.0f} %"
        if self.solution is None:
            return "Preview: waiting to simulate"
        start, end, _fps = self.frames
        return f"Preview: frames {start}-{end} simulated" + (
            " (changed: refilling)" if self.check or self.dirty else ""
        )


# -- what is shown ---------------------------------------------------------------------------


@contextmanager
def _own(flush=True):
    """Changes the preview makes itself: the handlers ignore them, and they are evaluated
    before the handlers see them (else they would read as the animator's edits)."""
    was = _state["busy"]
    _state["busy"] = True
    try:
        yield
        if flush:
            bpy.context.view_layer.update()
    finally:
        _state["busy"] = was


TRACK = "Ridealong preview"  # the NLA track (and strip) that shows the preview
LOST_KEYS = (
    "Keys set on the rider while it played went into the preview's temporary action and are "
    "dropped: set keys with playback stopped"
)
ACTION_TAG = record.PREVIEW_TAG  # on the temporary action: the rider's name


def _shown(arm) -> bool:
    return MARK in arm


def _install(p, arm):
    """Show the preview's action on the rider: record what is changed (MARK), mute the
    constraints a bake mutes, and either put the action on a track of its own at the top of the
    NLA stack with the active action at influence 0 (the "strip" way, so the editors show the
    authored action and keys go into it), or, during playback, make it the active action
    (the "active" way: Blender then evaluates it as it evaluates a bake, with no NLA cost; the
    action it replaces is kept in PREVIEW_AUTHORED). Nothing is done when it is shown already."""
    from .bake import _active_constraints, _set_mutes

    way = "active" if _state["playing"] else "strip"
    if _shown(arm) and arm[MARK].get("way", "strip") != way:
        give_back(arm)
    ad = arm.animation_data
    if _shown(arm) and ad is not None:
        if way == "active" and ad.action == p.action:
            return
        track = ad.nla_tracks.get(TRACK) if way == "strip" else None
        if track is not None and len(track.strips) and track.strips[0].action == p.action:
            return
    if not _shown(arm):
        names = [n for n in p.job.keyed_names() if n in arm.pose.bones]
        muted = _active_constraints(arm, names)
        action, slot = keys.assigned(arm)
        arm[MARK] = {
            "way": way,
            "muted": "\n".join(muted),
            "channels": record.channels_of(arm, names),
            "influence": float(ad.action_influence) if ad is not None else 1.0,
            "blend": ad.action_blend_type if ad is not None else "REPLACE",
            "extrapolation": ad.action_extrapolation if ad is not None else "HOLD",
            "slot": slot.identifier if slot is not None else "",
            "made_animation_data": ad is None,
        }
        if way == "active" and action is not None:
            arm[record.PREVIEW_AUTHORED] = action  # a user: an autosave keeps it
        _set_mutes(arm, muted, True)
        ad = ad or arm.animation_data_create()
    if way == "active":
        keys.assign(arm, p.action, p.action.slots[0].identifier if keys.SLOTTED and len(p.action.slots) else None)
        ad.action_blend_type, ad.action_extrapolation, ad.action_influence = "REPLACE", "HOLD", 1.0
        return
    _remove_track(arm)
    track = ad.nla_tracks.new()
    track.name = TRACK
    strip = track.strips.new(TRACK, int(p.frames[0]), p.action)
    strip.blend_type = "REPLACE"
    strip.extrapolation = "HOLD"
    if keys.SLOTTED and len(p.action.slots):
        strip.action_slot = p.action.slots[0]
    ad.action_influence = 0.0


def _remove_track(arm):
    ad = arm.animation_data
    track = ad.nla_tracks.get(TRACK) if ad is not None else None
    if track is not None:
        ad.nla_tracks.remove(track)


def give_back(arm) -> bool:
    """Put back what the preview changed on a rider (its NLA stack, its action's influence, its
    constraints and channels) and forget the record; False when it shows no preview. The
    preview's action is left with no user (it is not saved)."""
    mark = arm.get(MARK)
    if mark is None:
        return False
    from .bake import _set_mutes

    _remove_track(arm)
    ad = arm.animation_data
    if ad is not None and mark.get("way") == "active":
        keys.assign(arm, arm.get(record.PREVIEW_AUTHORED), str(mark.get("slot", "")))
        ad.action_blend_type = str(mark.get("blend", "REPLACE"))
        ad.action_extrapolation = str(mark.get("extrapolation", "HOLD"))
    if record.PREVIEW_AUTHORED in arm:
        del arm[record.PREVIEW_AUTHORED]
    if ad is not None:
        ad.action_influence = float(mark.get("influence", 1.0))
        if mark.get("made_animation_data") and ad.action is None and not len(ad.nla_tracks) and not len(ad.drivers):
            arm.animation_data_clear()
    muted = [e for e in str(mark.get("muted", "")).split("\n") if e]
    _set_mutes(arm, muted, False)
    pbones = arm.pose.bones
    for name, values in mark.get("channels", {}).items():
        pb = pbones.get(name)
        if pb is None:
            continue
        values = list(values)
        i = 0
        for attr, n in record.CHANNEL_LAYOUT:
            setattr(pb, attr, values[i : i + n])
            i += n
    del arm[MARK]
    arm.update_tag(refresh={"DATA"})
    return True


def _action_ok(p) -> bool:
    try:
        return p.action is not None and p.action.get(ACTION_TAG) is not None
    except ReferenceError:
        return False


def _drop_action(p):
    if _action_ok(p):
        bpy.data.actions.remove(p.action)
    p.action = None


def _show(p, scene=None):
    arm = p.rider()
    if arm is None or p.channels is None or p.error or p.held:
        return
    if len(arm.pose.bones) != p.bone_count:  # bones added or deleted: wait for the refill
        p.check = True
        return
    ad = arm.animation_data
    if ad is not None and (ad.use_tweak_mode or any(t.is_solo for t in ad.nla_tracks if t.name != TRACK)):
        _fail(p, "the rider's NLA stack is in tweak mode or has a soloed track; leave it to preview")
        return
    if not _action_ok(p):  # an undo took it: made again at once
        p.action, p.action_inputs = drain(_action_steps(arm, p.channels, p.frames)), p.inputs
    _install(p, arm)
    _orphans()


def _action_steps(arm, channels, frames):
    """The temporary action of these channels, made a few curves a step."""
    from . import bake

    authored, slot = bake.authored_of(arm)
    start, end, _fps = frames
    action = yield from bake.write_action_steps(
        arm, np.arange(start, end + 1), authored, slot, channels, f"{arm.name}_ridealong_preview", ACTION_TAG
    )
    action[ACTION_TAG] = arm.name
    action.use_fake_user = False
    return action


def _orphans():
    """Remove the preview actions no preview shows or keeps (the one replaced by a refill, one
    left half made by a refill that was stopped, those of an undo step or an autosaved file)."""
    live = set()
    for p in _PREVIEWS.values():
        if _action_ok(p):
            live.add(p.action.name)
    for action in list(bpy.data.actions):
        if action.get(ACTION_TAG) is not None and action.name not in live and action.users == 0:
            bpy.data.actions.remove(action)


# -- handlers ------------------------------------------------------------------------------


@persistent
def _on_depsgraph(scene, depsgraph):
    # A setting of the rider changed since the last evaluation: the update Blender reports
    # for the rider then is that change (its add-on properties are the object's), not an edit.
    settings_only = set()
    for p in _PREVIEWS.values():
        if p.setting_changed:
            settings_only.add(p.uid)
            p.setting_changed = False
    if _state["busy"] or not _PREVIEWS:
        return
    for p in _PREVIEWS.values():
        for u in depsgraph.updates:
            idd = u.id
            if isinstance(idd, bpy.types.Action):
                if _action_ok(p) and idd.original == p.action:
                    # Not its own change (those are under _own): keys set while it plays
                    # (auto-keying) go into the preview's action, the active one then.
                    p.note = LOST_KEYS
                else:
                    p.check = True
            elif isinstance(idd, bpy.types.Object):
                uid = idd.original.session_uid
                if uid == p.uid:
                    if u.is_updated_transform and uid not in settings_only:
                        p.dirty = True
                elif uid in p.closure and (u.is_updated_transform or u.is_updated_geometry):
                    p.dirty = True
            elif isinstance(idd, (bpy.types.Scene, bpy.types.Collection, bpy.types.Armature)):
                p.check = True
    _kick()


@persistent
def _on_save_pre(*_args):
    _abort_sweeps()
    with _own(flush=False):
        for p in _PREVIEWS.values():
            arm = p.rider()
            if arm is not None:
                give_back(arm)


@persistent
def _on_save_post(*_args):
    _show_all()


def _show_all():
    scene = bpy.context.scene
    with _own():
        for p in _PREVIEWS.values():
            if p.scene_name == scene.name and (p.task is None or not p.task_inputs):
                _show(p, scene)


@persistent
def _on_load_pre(*_args):
    _state["playing"] = False
    for p in _PREVIEWS.values():
        _close(p)
    _PREVIEWS.clear()


@persistent
def _on_undo_pre(*_args):
    _abort_sweeps()


@persistent
def _on_load_post(*_args):
    repair()


@persistent
def _on_undo_post(*_args):
    """The undo step may hold the preview of another moment (or none): it is taken off, and
    shown again from the cache with its action made anew."""
    with _own():
        for uid, p in list(_PREVIEWS.items()):
            arm = p.rider()
            if arm is None:
                _close(p)
                del _PREVIEWS[uid]
                continue
            give_back(arm)
            p.action = None
            p.check = True
        repair()
    _show_all()
    _kick()


@persistent
def _on_playback_pre(*_args):
    """Playback: the previews are shown the active way (a frame costs what a bake's does)."""
    _state["playing"] = True
    for p in _PREVIEWS.values():
        p.note = None
    _show_all()


@persistent
def _on_playback_post(*_args):
    """Playback stopped: the previews are shown the strip way again (the editors show the
    authored action, and keys go into it)."""
    _state["playing"] = False
    _show_all()


@persistent
def _on_render_init(*_args):
    _abort_sweeps()
    _state["rendering"] = True


@persistent
def _on_render_done(*_args):
    _state["rendering"] = False


_HANDLERS = (
    ("depsgraph_update_post", _on_depsgraph),
    ("save_pre", _on_save_pre),
    ("save_post", _on_save_post),
    ("load_pre", _on_load_pre),
    ("load_post", _on_load_post),
    ("undo_pre", _on_undo_pre),
    ("redo_pre", _on_undo_pre),
    ("undo_post", _on_undo_post),
    ("redo_post", _on_undo_post),
    ("animation_playback_pre", _on_playback_pre),
    ("animation_playback_post", _on_playback_post),
    ("render_init", _on_render_init),
    ("render_complete", _on_render_done),
    ("render_cancel", _on_render_done),
)


def repair():
    """Give back what a preview changed on any rider that no longer has one (a file saved by
    autosave, an undo step from while it was on)."""
    live = {p.uid for p in _PREVIEWS.values()}
    for obj in bpy.data.objects:
        if obj.type == "ARMATURE" and MARK in obj and obj.session_uid not in live:
            give_back(obj)
    _orphans()


# -- what the inputs come from -------------------------------------------------------------


def _rider_spec(arm):
    """The bake request the preview simulates: the one Bake would make for this rider."""
    from . import properties

    return properties.bake_request(arm)


def _spec(rider, scene, start, end):
    """What the sampled inputs depend on besides the animation: the vehicle, the colliders,
    the mapping, the frames, the rest pose."""
    arm = rider.armature
    bones = arm.data.bones
    rest = np.empty(16 * len(bones), dtype=np.float32)
    bones.foreach_get("matrix_local", rest)
    colliders = tuple(
        (o.session_uid, o.type, str(o.get("ridealong_shape", "")), getattr(o, "empty_display_type", ""))
        for o in rider.colliders
    )
    return (
        rider.vehicle.session_uid if rider.vehicle is not None else None,
        rider.vehicle_bone or "",
        colliders,
        tuple(sorted((k, tuple(v)) for k, v in (rider.manual_map or {}).items())),
        scene.frame_start if start is None else start,
        scene.frame_end if end is None else end,
        scene.render.fps / scene.render.fps_base,
        rider.settings.preroll_frames,
        hashlib.sha1(rest.tobytes()).hexdigest(),
    )


def _closure(objects):
    """The objects whose motion can reach these: parents, constraint targets (the bones'
    too), driver targets, found recursively."""
    seen = {}
    todo = [o for o in objects if o is not None]
    while todo:
        obj = todo.pop()
        if obj.session_uid in seen:
            continue
        seen[obj.session_uid] = obj
        more = [obj.parent]
        cons = list(obj.constraints)
        if obj.type == "ARMATURE" and obj.pose is not None:
            for pb in obj.pose.bones:
                cons.extend(pb.constraints)
        for c in cons:
            more.append(getattr(c, "target", None))
            for t in getattr(c, "targets", ()) or ():
                more.append(getattr(t, "target", None))
        ad = obj.animation_data
        if ad is not None:
            for d in ad.drivers:
                for v in d.driver.variables:
                    for t in v.targets:
                        more.append(t.id)
        todo.extend(o for o in more if isinstance(o, bpy.types.Object))
    return seen


def _digest(objects) -> str:
    """A hash of the animation of these objects: their actions' keys, NLA strips and drivers."""
    h = hashlib.sha1()
    for uid in sorted(objects):
        obj = objects[uid]
        h.update(obj.name.encode())
        ad = obj.animation_data
        if ad is None or (ad.action is None and not len(ad.nla_tracks) and not len(ad.drivers)):
            # Not animated: where it is, is the same at every frame (animated, it changes
            # with the frame shown, and the handlers see its edits).
            h.update(np.array(obj.matrix_basis, dtype=np.float64).tobytes())
            continue
        actions = []
        action, slot = keys.assigned(obj)
        if action is not None and action == obj.get(record.BAKED) and record.AUTHORED in obj:
            # A shown bake: what it was made from is the authored action (a bake with the
            # preview on does not make the preview sweep again).
            action = obj[record.AUTHORED]
            ident = obj.get(record.AUTHORED_SLOT, "")
            slot = next((s for s in action.slots if s.identifier == ident), None) if keys.SLOTTED else None
        if action is not None:
            actions.append((action, slot))
        for track in ad.nla_tracks:
            if track.name == TRACK:
                continue  # the preview's own
            h.update(f"{track.name}{track.mute}{track.is_solo}".encode())
            for strip in track.strips:
                h.update(f"{strip.name}{strip.frame_start}{strip.frame_end}{strip.influence}{strip.mute}".encode())
                if strip.action is not None:
                    actions.append((strip.action, None))
        for act, sl in actions:
            h.update(act.name.encode())
            for fc in keys.fcurves_of(act, sl):
                n = len(fc.keyframe_points)
                buf = np.empty(6 * n, dtype=np.float32)
                for i, prop in enumerate(("co", "handle_left", "handle_right")):
                    part = np.empty(2 * n, dtype=np.float32)
                    fc.keyframe_points.foreach_get(prop, part)
                    buf[2 * n * i : 2 * n * (i + 1)] = part
                interp = np.empty(n, dtype=np.int32)
                fc.keyframe_points.foreach_get("interpolation", interp)
                h.update(f"{fc.data_path}[{fc.array_index}]{fc.mute}{len(fc.modifiers)}".encode())
                h.update(buf.tobytes())
                h.update(interp.tobytes())
        for d in ad.drivers:
            h.update(f"{d.data_path}[{d.array_index}]{d.driver.expression}{d.mute}".encode())
    return h.hexdigest()


# -- the refill ------------------------------------------------------------------------------


def _refresh(p, scene):
    """Compare what the cache was made from with what a bake would use now; start the refill
    it needs (a sweep of the inputs, or only a simulation)."""
    p.check = False
    arm = p.rider()
    if arm is None:
        return
    try:
        rider, start, end = _rider_spec(arm)
        spec = _spec(rider, scene, start, end)
        objects = _closure([arm, rider.vehicle, *rider.colliders])
        digest = _digest(objects)
    except (RidealongError, ReferenceError) as e:
        _fail(p, str(e))
        return
    # A refill under way is compared by what it will give (a change it already takes in does
    # not start it again); the cache, by what it was made from.
    sweeping = p.task is not None and p.task_inputs
    spec0, digest0 = p.target if sweeping else (p.spec, p.digest)
    settings0 = p.target_settings if p.task is not None else p.settings
    if p.dirty or spec != spec0 or digest != digest0 or (p.inputs is None and not sweeping):
        _start(p, _sweep(p, scene, rider, start, end, spec, digest, objects), inputs=True)
        p.target, p.target_settings, p.swept = (spec, digest), rider.settings, False
    elif rider.settings != settings0 or p.error:
        if not sweeping or p.swept:  # (else the sweep simulates them when it has sampled)
            _start(p, _resimulate(p, rider.settings, in_place=True), inputs=False)
        p.target_settings = rider.settings


def _start(p, gen, inputs):
    if p.task is not None:
        p.task.close()
        _orphans()
    p.task, p.task_inputs, p.progress, p.stage, p.error = gen, inputs, 0.0, "", None
    p.dirty = False


def _fail(p, message):
    if p.task is not None:
        p.task.close()
        p.task = None
        _orphans()
    p.error = message
    arm = p.rider()
    if arm is not None:
        with _own():
            give_back(arm)


def _sweep(p, scene, rider, start, end, spec, digest, objects):
    """Sample the inputs a few frames a step (the animator's frame restored after each), then
    simulate. The rider is in its bake's sampling state (bake._Rider.begin: the authored
    action, its constraints on) until the sweep ends or is closed, which puts it back."""
    from . import bake

    arm = rider.armature
    p.sampling = True  # from the first step on, the sweep changes the scene (see work())
    job = None
    try:
        give_back(arm)
        jobs, start, end, frames, view_layer = bake.prepare(scene, [rider], start, end)
        parts = []
        whole = _unbaked_rigid_body(scene)  # its frames must be stepped in one sweep
        yield 0.0, "sampling"
        jobs[0].begin()
        job = jobs[0]
        yield 0.0, "sampling"
        c, chunk = 0, len(frames) if whole else 1
        while c < len(frames):
            part = frames[c : c + chunk]
            t = time.perf_counter()
            parts.append(bake.sweep_part(scene, job, part, view_layer))
            took = time.perf_counter() - t
            c += len(part)
            # As many frames a step as fit in about STEP seconds with the animator's frame
            # restored after them (the values do not depend on it).
            if took < STEP / 2:
                chunk = min(2 * chunk, 32)
            elif took > STEP and chunk > 1:
                chunk //= 2
            yield c / len(frames) * 0.5, "sampling"
    finally:
        if job is not None:
            _put_back(job)
        p.sampling = False
    inputs = bake.inputs_of(job, bake.joined(parts), frames, start)
    p.job, p.inputs, p.spec, p.digest = job, inputs, spec, digest
    p.closure = set(objects)
    p.frames = (start, end, scene.render.fps / scene.render.fps_base)
    p.settings = None
    p.solution = None
    p.swept = True
    yield from _resimulate(p, p.target_settings, 0.5)


def _put_back(job):
    """Undo a sweep's begin(): the rider's action and constraints as they were, unless the
    animator assigned another action meanwhile (then that one stays)."""
    arm = job.armature
    try:
        current = keys.assigned(arm)[0]
    except ReferenceError:
        return
    if current == job.authored:
        job.rollback()


def _abort_sweeps():
    """Close the sweeps under way (their riders put back); they start again later."""
    for p in _PREVIEWS.values():
        if p.task is not None and p.task_inputs:
            p.task.close()
            p.task = None
            p.dirty = True
    _orphans()


def _plan_steps(arm, channels):
    """[((data path, index), float32 values per frame)] of the curves a bake keys for these
    channels, a bone a step."""
    from . import bake

    plan = []
    for bone, loc, quat, scale in channels:
        base = keys.bone_path(bone)
        for path, vals in bake.keyed_values(arm, bone, loc, quat, scale):
            plan.extend(((base + path, i), vals[:, i]) for i in range(vals.shape[1]))
        yield
    return plan


def _curve_keys(arm, channels) -> set:
    """The (data path, index) of the curves a bake keys for these channels."""
    from . import bake

    width = dict(record.CHANNEL_LAYOUT)
    out = set()
    for bone, _loc, _quat, scale in channels:
        base = keys.bone_path(bone)
        for path in bake.keyed_channels(arm, bone, scale):
            out.update((base + path, i) for i in range(width[path]))
    return out


def _same_curves(p, arm, channels):
    """{(data path, index): F-curve} of the preview's action, when the curves a bake keys for
    these channels are exactly those it was made with (the same paths, a key per frame); else
    None (a bone's scale came to be keyed or stopped, an undo took the action)."""
    if not _action_ok(p) or p.channels is None or p.action_inputs is not p.inputs:
        return None  # (made before a sweep: its copies of the authored curves may be old)
    want = _curve_keys(arm, channels)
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


def _resimulate(p, settings, offset=0.0, in_place=False):
    """Simulate the kept inputs with these settings, then make the channels to show (in the
    action shown, when `in_place` and it has their curves: see _same_curves)."""
    job = p.job
    job.settings = settings
    job.armature = p.rider()  # the object again after an undo
    inputs, authored_pose = p.inputs
    start, _end, fps = p.frames
    t = time.perf_counter()
    steps = simulate_steps(job.body, settings, inputs, fps, start)
    while True:
        try:
            fraction, stage = next(steps)
        except StopIteration as done:
            result = done.value
            break
        yield offset + (1 - offset) * 0.95 * fraction, stage
    job.result, job.authored_pose = result, authored_pose
    job.solver_seconds = time.perf_counter() - t
    arm = p.rider()
    channels = yield from stages(job.keyed_channel_steps(), 0.96, "pose out")
    plan = None
    if in_place:
        plan = yield from stages(_timed(_plan_steps(arm, channels), STEP), 0.97, "keys")
        yield 0.98, "keys"
    curves = _same_curves(p, arm, channels) if plan is not None else None
    if curves is not None:
        # Only a setting changed and the same curves are keyed: their keys are rewritten in
        # place in the last step, which work() ends by evaluating the scene under _own (no
        # curve is added, so Blender rebuilds no relations; the pose shown is the old one until
        # this step, the new one after it).
        _rewrite(p.action, curves, plan, p.frames)
        action = p.action
    else:
        # The new action is made while the old one is shown; work() shows it when this ends.
        # Every step that adds curves makes Blender rebuild the scene's relations once: a few
        # long steps rather than one per bone.
        action = yield from stages(_timed(_action_steps(arm, channels, p.frames), STEP), 0.98, "keys")
    p.channels, p.action, p.action_inputs = channels, action, p.inputs
    p.solution = job.solution()
    p.settings = settings
    p.bone_count = len(arm.pose.bones)
    if curves is None:
        yield 1.0, "done"  # showing the new action is a step of its own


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


# -- the public side -------------------------------------------------------------------------


def is_on(arm) -> bool:
    return arm is not None and arm.session_uid in _PREVIEWS


def get(arm):
    return _PREVIEWS.get(arm.session_uid) if arm is not None else None


def enable(arm, scene):
    """Start previewing a rider (its refill is pending: see work())."""
    if arm.session_uid not in _PREVIEWS:
        _PREVIEWS[arm.session_uid] = _Preview(arm, scene)
    _kick()


def disable(arm) -> bool:
    """Stop previewing a rider: it shows exactly what it showed before."""
    p = _PREVIEWS.pop(arm.session_uid, None)
    if p is None:
        return False
    _close(p)
    return True


def _close(p):
    if p.task is not None:
        p.task.close()
        p.task = None
    arm = p.rider()
    with _own():
        if arm is not None:
            give_back(arm)
        _drop_action(p)
        _orphans()


def changed(arm):
    """A setting of the rider changed (the properties' update callback)."""
    p = _PREVIEWS.get(arm.session_uid)
    if p is not None:
        p.check = True
        p.setting_changed = True
        _kick()


def _waiting(p) -> bool:
    """Work is left for this preview: a refill under way or a change to look at (a stopped one
    only when something changed since)."""
    return (p.task is not None or p.check or p.dirty) and (not p.error or p.check)


def pending() -> bool:
    return any(_waiting(p) for p in _PREVIEWS.values())


def work(budget=None) -> bool:
    """Advance the pending refills for about `budget` seconds (all of them when None); returns
    whether work is left. The scene's current frame is the animator's after every step."""
    if _state["rendering"] or _state["suspended"]:
        return bool(_PREVIEWS)  # later: a render or a bake is under way
    scene = bpy.context.scene
    deadline = None if budget is None else time.perf_counter() + budget
    for uid, p in list(_PREVIEWS.items()):
        if p.rider() is None:
            _close(p)
            del _PREVIEWS[uid]
            continue
        if p.scene_name != scene.name:
            continue  # it waits for its scene to be shown again
        if p.check or (p.dirty and p.task is None):
            _refresh(p, scene)
        while p.task is not None:
            # The steps of a sweep change the scene, from the one that starts it to the one
            # that ends its sampling: they are evaluated before the handlers see them. The
            # others do not, and the action they make is the preview's own.
            sampling = p.sampling
            with _own(flush=False):
                try:
                    p.progress, p.stage = next(p.task)
                except StopIteration:
                    p.task = None
                except RidealongError as e:
                    _fail(p, str(e))
                except ReferenceError:
                    _fail(p, "an object it uses was deleted; pick the vehicle again or turn the preview off")
                except Exception as e:
                    _fail(p, f"internal error ({type(e).__name__}: {e}); please report it")
                    raise
                if sampling or p.sampling:
                    bpy.context.view_layer.update()
            if p.task is None and not p.error:
                with _own():
                    _show(p, scene)
            if deadline is not None and time.perf_counter() >= deadline:
                return True
    return any(_waiting(p) and p.scene_name == scene.name for p in _PREVIEWS.values())


def solution(job, start, end, fps):
    """The kept simulation of a bake job, when the preview holds exactly it (bake_steps)."""
    p = _PREVIEWS.get(job.armature.session_uid)
    if p is None or p.solution is None or p.task is not None or p.error:
        return None
    scene = bpy.context.scene
    p.check = True  # look again now: an edit may not have reached a handler yet
    rider, r_start, r_end = _rider_spec(job.armature)
    try:
        spec = _spec(rider, scene, r_start, r_end)
        digest = _digest(_closure([job.armature, job.vehicle, *job.collider_objects]))
    except RidealongError:
        return None
    same = (
        not p.dirty
        and spec == p.spec
        and digest == p.digest
        and p.frames == (start, end, fps)
        and p.settings == job.settings
        and job.vehicle == rider.vehicle
        and (job.vehicle_bone or "") == (rider.vehicle_bone or "")
        and [o.name for o in job.collider_objects] == [o.name for o in rider.colliders]
        and job.mapping.roles == p.job.mapping.roles
        and job.structure() == p.solution.structure
    )
    p.check = not same
    return p.solution if same else None


@contextmanager
def suspended(armatures):
    """Take the preview off these riders for a while (a bake, a revert: nothing is shown on
    them and no refill runs meanwhile), and show it again after, at the current frame."""
    _abort_sweeps()
    held = [_PREVIEWS[a.session_uid] for a in armatures if a is not None and a.session_uid in _PREVIEWS]
    with _own():
        for p in held:
            p.held += 1
            arm = p.rider()
            if arm is not None:
                give_back(arm)
    _state["suspended"] += 1
    try:
        yield
    finally:
        _state["suspended"] -= 1
        for p in held:
            p.held -= 1
            p.check = True
        scene = bpy.context.scene
        with _own():
            for p in held:
                if not p.held and (p.task is None or not p.task_inputs):
                    _show(p, scene)


def shutdown():
    """Everything off (unregister): every rider shows what it showed before the preview."""
    for p in list(_PREVIEWS.values()):
        _close(p)
    _PREVIEWS.clear()


def _kick():
    """In the UI, make sure the worker runs (it stops when it has nothing left to do, so that
    autosave is not held up); the bpy module fires no timers, and headless work() is called."""
    if bpy.app.background or _state["worker"] or not _PREVIEWS:
        return
    if _state["kick"] is None:

        def start():
            _state["kick"] = None
            if _state["worker"] or not _PREVIEWS:
                return None
            wm = bpy.context.window_manager
            for win in wm.windows:
                with bpy.context.temp_override(window=win):
                    bpy.ops.ridealong.preview_worker("INVOKE_DEFAULT")
                break
            return None

        _state["kick"] = start
        bpy.app.timers.register(start, first_interval=0.0)


# -- the timeline: the simulated frames as a bar along its bottom ------------------------------


def _draw_timeline():
    if not _PREVIEWS:
        return
    context = bpy.context
    region = context.region
    scene = context.scene
    bars = []
    for p in _PREVIEWS.values():
        if p.scene_name != scene.name or p.frames is None:
            continue
        start, end, _fps = p.frames
        upto = end if p.task is None else start + (end - start) * p.progress
        bars.append((start, upto, (0.3, 0.8, 0.4, 0.9) if p.valid() else (0.9, 0.6, 0.2, 0.9)))
    if not bars:
        return
    import gpu
    from gpu_extras.batch import batch_for_shader

    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    v2d = region.view2d
    for start, upto, color in bars:
        x0 = v2d.view_to_region(start - 0.5, 0, clip=False)[0]
        x1 = v2d.view_to_region(upto + 0.5, 0, clip=False)[0]
        verts = ((x0, 2), (x1, 2), (x1, 6), (x0, 6))
        batch = batch_for_shader(shader, "TRIS", {"pos": verts}, indices=((0, 1, 2), (0, 2, 3)))
        shader.uniform_float("color", color)
        batch.draw(shader)


def register():
    for name, fn in _HANDLERS:
        getattr(bpy.app.handlers, name).append(fn)
    if not bpy.app.background:
        _state["draw"] = bpy.types.SpaceDopeSheetEditor.draw_handler_add(_draw_timeline, (), "WINDOW", "POST_PIXEL")


def unregister():
    shutdown()
    for name, fn in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if fn in handlers:
            handlers.remove(fn)
    if _state["draw"] is not None:
        bpy.types.SpaceDopeSheetEditor.draw_handler_remove(_state["draw"], "WINDOW")
        _state["draw"] = None
    if _state["kick"] is not None and bpy.app.timers.is_registered(_state["kick"]):
        bpy.app.timers.unregister(_state["kick"])
    _state["kick"] = None
