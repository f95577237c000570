"""One frame sweep -> numpy arrays: the vehicle, the armature and its authored pose.

Blender evaluates each frame as it would for playback (action, NLA, constraints, drivers), and
the arrays are read from the evaluated objects in bulk with ``foreach_get``. The scene's current
frame is restored in ``finally``. Nothing else of the user's scene is touched.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..solver.body import Body


def rest_body(arm_obj, roles) -> Body:
    """The solver's Body from an armature's rest bones (armature space) and their roles."""
    bones = arm_obj.data.bones
    B = len(bones)
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    parents = [index[b.parent.name] if b.parent else -1 for b in bones]
    heads = np.empty(3 * B)
    tails = np.empty(3 * B)
    bones.foreach_get("head_local", heads)
    bones.foreach_get("tail_local", tails)
    connected = np.zeros(B, dtype=bool)
    bones.foreach_get("use_connect", connected)
    rest = np.empty(16 * B)
    bones.foreach_get("matrix_local", rest)
    return Body.build(names, parents, heads.reshape(B, 3), tails.reshape(B, 3), roles,
                      connected=connected, rest_matrices=rest.reshape(B, 4, 4).transpose(0, 2, 1))


def sample(scene, arm_obj, vehicle_obj, frames):
    """Evaluate each frame and return (vehicle (F, 4, 4), armature (F, 4, 4), pose (F, B, 4, 4),
    user_force (F, 3) or None). pose holds PoseBone.matrix (armature space, after constraints)."""
    gen = sample_steps(scene, arm_obj, vehicle_obj, frames)
    while True:
        try:
            next(gen)
        except StopIteration as done:
            return done.value


def sample_steps(scene, arm_obj, vehicle_obj, frames, every=10):
    """`sample` as a generator that yields the share of frames done every `every` frames, so a
    modal operator can show progress and cancel; closing it restores the current frame."""
    F = len(frames)
    B = len(arm_obj.pose.bones)
    vehicle = np.empty((F, 4, 4))
    armature = np.empty((F, 4, 4))
    pose = np.empty((F, B, 16), dtype=np.float32)
    props = getattr(arm_obj, "ridealong", None)
    force = np.zeros((F, 3)) if props is not None and _is_animated(arm_obj, "ridealong.user_force") else None
    frame0, sub0 = scene.frame_current, scene.frame_subframe
    view_layer = bpy.context.view_layer
    try:
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            dg = view_layer.depsgraph
            veh = vehicle_obj.evaluated_get(dg)
            arm = arm_obj.evaluated_get(dg)
            vehicle[i] = np.array(veh.matrix_world)
            armature[i] = np.array(arm.matrix_world)
            arm.pose.bones.foreach_get("matrix", pose[i].reshape(-1))
            if force is not None:
                force[i] = tuple(arm_obj.ridealong.user_force)
            if i % every == every - 1:
                yield (i + 1) / F
    finally:
        scene.frame_set(frame0, subframe=sub0)
    return vehicle, armature, pose.reshape(F, B, 4, 4).transpose(0, 1, 3, 2).astype(np.float64), force


def _is_animated(obj, path) -> bool:
    ad = obj.animation_data
    if ad is None:
        return False
    from . import keys
    action, slot = keys.assigned(obj)
    curves = list(keys.fcurves_of(action, slot)) if action is not None else []
    return any(fc.data_path == path for fc in curves) or any(d.data_path == path for d in ad.drivers)
