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


def sample(scene, arm_obj, vehicle_obj, frames, progress=None):
    """Evaluate each frame and return (vehicle (F, 4, 4), armature (F, 4, 4), pose (F, B, 4, 4)).

    pose holds PoseBone.matrix (armature space, after constraints). progress(i, n) is called
    every few frames.
    """
    F = len(frames)
    B = len(arm_obj.pose.bones)
    vehicle = np.empty((F, 4, 4))
    armature = np.empty((F, 4, 4))
    pose = np.empty((F, B, 16), dtype=np.float32)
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
            if progress is not None and i % 25 == 0:
                progress(i, F)
    finally:
        scene.frame_set(frame0, subframe=sub0)
    return vehicle, armature, pose.reshape(F, B, 4, 4).transpose(0, 1, 3, 2).astype(np.float64)
