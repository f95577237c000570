"""One frame sweep -> numpy arrays: the vehicle, the armature and its authored pose.

Blender evaluates each frame as it would for playback (action, NLA, constraints, drivers), and
the arrays are read from the evaluated objects in bulk with ``foreach_get``. The scene's current
frame is restored in ``finally``. Nothing else of the user's scene is touched.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..solver.body import Body
from ..solver.settings import KEYABLE, describe_fields
from . import keys


def needed_bones(arm_obj, roles) -> np.ndarray:
    """Indices (armature order) of the simulated bones and their ancestors: all the solver
    needs. Other bones (fingers, face) keep their authored curves and are left out, which keeps
    the per-frame arrays small."""
    bones = arm_obj.data.bones
    index = {b.name: i for i, b in enumerate(bones)}
    keep = set()
    for i, r in enumerate(roles):
        if r:
            b = bones[i]
            while b is not None and index[b.name] not in keep:
                keep.add(index[b.name])
                b = b.parent
    return np.array(sorted(keep), dtype=np.int64)


def rest_body(arm_obj, roles, subset=None) -> Body:
    """The solver's Body from an armature's rest bones (armature space) and their roles.

    subset: bone indices to keep (closed under parents, e.g. needed_bones()); all by default.
    """
    bones = arm_obj.data.bones
    B = len(bones)
    heads = np.empty(3 * B)
    tails = np.empty(3 * B)
    bones.foreach_get("head_local", heads)
    bones.foreach_get("tail_local", tails)
    connected = np.zeros(B, dtype=bool)
    bones.foreach_get("use_connect", connected)
    rest = np.empty(16 * B)
    bones.foreach_get("matrix_local", rest)
    keep = np.arange(B) if subset is None else np.asarray(subset)
    where = {int(b): i for i, b in enumerate(keep)}
    names = [bones[int(b)].name for b in keep]
    parents = [where[bones.find(bones[int(b)].parent.name)] if bones[int(b)].parent else -1 for b in keep]
    return Body.build(
        names,
        parents,
        heads.reshape(B, 3)[keep],
        tails.reshape(B, 3)[keep],
        [roles[int(b)] for b in keep],
        connected=connected[keep],
        rest_matrices=rest.reshape(B, 4, 4).transpose(0, 2, 1)[keep],
    )


def vehicle_frame(vehicle_obj, bone_name, depsgraph) -> np.ndarray:
    """(4, 4) world matrix of a vehicle as evaluated: the object's, or for a bone of an
    armature (a car rig's body bone) the object's world matrix times the bone's motion from its
    rest (pose matrix times the inverse rest matrix), so a bone at rest gives the object's own
    frame (its axes, its up)."""
    ev = vehicle_obj.evaluated_get(depsgraph)
    m = np.array(ev.matrix_world)
    if not bone_name:
        return m
    pb = ev.pose.bones[bone_name]
    return m @ np.array(pb.matrix) @ np.linalg.inv(np.array(pb.bone.matrix_local))


def _rigid_body_start(scene, first):
    """The frame a sweep must start evaluating from for a rigid-body simulation to be right:
    its cache's start, when it is not baked and starts before the first wanted frame."""
    world = scene.rigidbody_world
    if world is None or not world.enabled or world.point_cache.is_baked:
        return first
    return min(first, int(world.point_cache.frame_start))


def sample_steps(scene, riders, frames, every=10, view_layer=None):
    """One frame sweep for several riders: riders is a list of (armature, vehicle object,
    vehicle bone name or None, bone indices to read[, collider objects]). Every frame is
    evaluated once however many riders read it; returns one (vehicle (F, 4, 4), armature
    (F, 4, 4), pose (F, n, 4, 4), user_force (F, 3) or None, colliders (F, C, 4, 4) world
    matrices, authored local bases, keyed settings (F, K) or None and their names) per rider,
    the pose being PoseBone.matrix (armature space, after constraints) of the bones asked for;
    the keyed settings are those of KEYABLE with an F-curve or a driver on the rider, read at
    every frame as the animation sets them. Yields (share of frames done, "sampling") every `every` frames,
    so a modal operator can show progress and cancel; closing it restores the current frame.

    A rigid-body simulation is only right when its frames are stepped in order from its start,
    so with an unbaked cache the sweep begins at the cache's first frame (those frames are
    evaluated, not read). view_layer: the one whose evaluation is read (the context's by
    default)."""
    F = len(frames)
    out = []
    for arm_obj, vehicle_obj, bone, subset, *more in riders:
        colliders = list(more[0]) if more else []
        B = len(arm_obj.pose.bones)
        keep = np.arange(B) if subset is None else np.asarray(subset)
        props = getattr(arm_obj, "ridealong", None)
        animated = props is not None and _is_animated(arm_obj, "ridealong.user_force")
        keyed = [
            n for n in KEYABLE if props is not None and any(_is_animated(arm_obj, path) for path in keyed_paths(n))
        ]
        out.append(
            {
                "arm": arm_obj,
                "veh": vehicle_obj,
                "bone": bone,
                "keep": keep,
                "buf": np.empty((B, 16), dtype=np.float32),
                "vehicle": np.empty((F, 4, 4)),
                "armature": np.empty((F, 4, 4)),
                "pose": np.empty((F, len(keep), 4, 4)),
                "basis": np.empty((F, len(keep), 4, 4)),
                "force": np.zeros((F, 3)) if animated else None,
                "keyed": tuple(keyed),
                "curves": np.zeros((F, len(keyed))) if keyed else None,
                "colliders": colliders,
                "collider_m": np.empty((F, len(colliders), 4, 4)),
            }
        )
    frame0, sub0 = scene.frame_current, scene.frame_subframe
    view_layer = view_layer or bpy.context.view_layer
    try:
        for f in range(_rigid_body_start(scene, int(frames[0])), int(frames[0])):
            scene.frame_set(f)
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            dg = view_layer.depsgraph
            for r in out:
                arm = r["arm"].evaluated_get(dg)
                r["vehicle"][i] = vehicle_frame(r["veh"], r["bone"], dg)
                r["armature"][i] = np.array(arm.matrix_world)
                arm.pose.bones.foreach_get("matrix", r["buf"].reshape(-1))
                r["pose"][i] = r["buf"][r["keep"]].reshape(-1, 4, 4).transpose(0, 2, 1)
                arm.pose.bones.foreach_get("matrix_basis", r["buf"].reshape(-1))
                r["basis"][i] = r["buf"][r["keep"]].reshape(-1, 4, 4).transpose(0, 2, 1)
                if r["force"] is not None:
                    r["force"][i] = tuple(r["arm"].ridealong.user_force)
                if r["curves"] is not None:
                    props = r["arm"].ridealong
                    # as request.to_settings reads a property: a flat curve is the constant setting
                    r["curves"][i] = [float(f"{float(getattr(props, n)):.7g}") for n in r["keyed"]]
                for c, obj in enumerate(r["colliders"]):
                    r["collider_m"][i, c] = np.array(obj.evaluated_get(dg).matrix_world)
            if i % every == every - 1:
                yield (i + 1) / F, "sampling"
    finally:
        scene.frame_set(frame0, subframe=sub0)
    return [
        (r["vehicle"], r["armature"], r["pose"], r["force"], r["collider_m"], r["basis"], r["curves"], r["keyed"])
        for r in out
    ]


_DEGREES = {f["name"] for f in describe_fields() if f["unit"] == "deg"}


def keyed_paths(name) -> list:
    """The F-curve paths a keyed setting may have on the rider: its own, and its angle proxy's
    (properties.ANGLE, in radians) when the panel shows it as an angle: keyed there, the proxy
    sets the setting as the animation plays."""
    return ["ridealong." + name] + (["ridealong." + name + "_angle"] if name in _DEGREES else [])


def _is_animated(obj, path) -> bool:
    ad = obj.animation_data
    if ad is None:
        return False
    action, slot = keys.assigned(obj)
    curves = list(keys.fcurves_of(action, slot)) if action is not None else []
    return any(fc.data_path == path for fc in curves) or any(d.data_path == path for d in ad.drivers)
