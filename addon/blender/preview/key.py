"""The preview's cache key: what a simulation is made from, so that one comparison decides
whether the cache still holds it (for the refill, and for a bake written from the cache).

- `inputs`: what the sampled inputs depend on. The request's vehicle (and bone), colliders,
  manual map, frames, fps and preroll, the rig's rest pose and bone names (`spec`), and a hash
  of the animation of every object whose motion reaches the rider (`digest` over `closure`).
- `settings`: the solver settings of the simulation.

A key is made from a request (request.request_of: what Bake would do now) or from a bake's job
(the request it was made from, resolved): both go through `make`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import bpy
import numpy as np

from .. import keys, record
from .show import TRACK


@dataclass(frozen=True)
class CacheKey:
    inputs: tuple  # (spec, digest)
    settings: object  # solver.Settings


def make(scene, armature, vehicle, vehicle_bone, colliders, manual_map, settings, start, end, loop=False):
    """(CacheKey, the objects whose motion reaches the rider: {session_uid: object}); loop: the
    range is a loop's cycle (sampled past its end and solved as a loop)."""
    objects = closure([armature, vehicle, *colliders])
    spec = _spec(scene, armature, vehicle, vehicle_bone, colliders, manual_map, settings, start, end) + (bool(loop),)
    return CacheKey((spec, digest(objects)), settings), objects


def of_request(scene, rider, start, end):
    """The key of a request (request.Rider, frames or None for the scene's range)."""
    return make(
        scene,
        rider.armature,
        rider.vehicle,
        rider.vehicle_bone,
        rider.colliders,
        rider.manual_map,
        rider.settings,
        start,
        end,
        rider.loop,
    )


def _spec(scene, arm, vehicle, vehicle_bone, colliders, manual_map, settings, start, end):
    bones = arm.data.bones
    rest = np.empty(16 * len(bones), dtype=np.float32)
    bones.foreach_get("matrix_local", rest)
    shapes = tuple(
        (o.session_uid, o.type, str(o.get("ridealong_shape", "")), getattr(o, "empty_display_type", ""))
        for o in colliders
    )
    return (
        vehicle.session_uid if vehicle is not None else None,
        vehicle_bone or "",
        shapes,
        tuple(sorted((k, tuple(v)) for k, v in (manual_map or {}).items())),
        scene.frame_start if start is None else int(start),
        scene.frame_end if end is None else int(end),
        scene.render.fps / scene.render.fps_base,
        settings.preroll_frames,
        hashlib.sha1(rest.tobytes()).hexdigest(),
        tuple(b.name for b in bones),
    )


def closure(objects) -> dict:
    """The objects whose motion can reach these: parents, constraint targets (the bones'
    too), driver targets, found recursively; {session_uid: object}."""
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


def digest(objects) -> str:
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
        mark = obj.get(record.PREVIEW)
        # The curves the preview mutes while it shows (show.install) count as they were.
        quiet = {tuple(q.split("\t")) for q in str(mark.get("quiet", "")).split("\n") if q} if mark else set()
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
                mute = fc.mute and (fc.data_path, str(fc.array_index)) not in quiet
                h.update(f"{fc.data_path}[{fc.array_index}]{mute}{len(fc.modifiers)}".encode())
                h.update(buf.tobytes())
                h.update(interp.tobytes())
        for d in ad.drivers:
            h.update(f"{d.data_path}[{d.array_index}]{d.driver.expression}{d.mute}".encode())
    return h.hexdigest()
