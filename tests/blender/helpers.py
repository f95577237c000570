"""Reading results back from Blender for the tests."""

import bpy
import numpy as np

from addon.blender import keys


def world_joints(arm, frames, names=None):
    """(F, n, 2, 3) world heads and tails of the named bones (all bones by default) per frame,
    as Blender evaluates them."""
    scene = bpy.context.scene
    names = names or [b.name for b in arm.pose.bones]
    out = np.empty((len(frames), len(names), 2, 3))
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        m = np.array(arm.matrix_world)
        for j, n in enumerate(names):
            pb = arm.pose.bones[n]
            for k, p in enumerate((pb.head, pb.tail)):
                out[i, j, k] = (m @ np.append(np.array(p), 1.0))[:3]
    return out


def relative_to(obj, frames, points):
    """Express (F, n, 2, 3) world points in the object's frame at each frame."""
    scene = bpy.context.scene
    out = np.empty_like(points)
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        inv = np.linalg.inv(np.array(obj.matrix_world))
        out[i] = points[i] @ inv[:3, :3].T + inv[:3, 3]
    return out


def action_keys(action, obj=None):
    """{(data_path, index): (n, 2) keys} of an action's curves."""
    return {(fc.data_path, fc.array_index): keys.curve_keys(fc) for fc in keys.fcurves_of(action)}


def baked_actions():
    from addon.blender.bake import BAKED_TAG

    return [a for a in bpy.data.actions if a.get(BAKED_TAG)]


def build_armature(name, bones):
    """An armature object from (name, parent, head, tail, connected) tuples, linked to the scene."""
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    made = {}
    for bname, parent, head, tail, conn in bones:
        eb = data.edit_bones.new(bname)
        eb.head, eb.tail = head, tail
        if parent:
            eb.parent = made[parent]
            eb.use_connect = conn
        made[bname] = eb
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def start_held(args, stage, tmp_path, **kw):
    """Start `args` (a bake.py run, or a farm runner that starts one) in its own process, told
    to stop and wait at `stage` (scripts/bake.py's checkpoint), and return the process once the
    run has reached it: a signal sent then lands at that point, however fast the machine."""
    import os
    import subprocess
    import time

    marker = tmp_path / f"held-at-{stage.replace(' ', '-')}"
    env = dict(os.environ, RIDEALONG_TEST_HOLD=f"{stage}:{marker}")
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, **kw)
    while not marker.exists():  # the event: the run made the marker at its checkpoint
        if p.poll() is not None:
            out, err = p.communicate()
            raise AssertionError(f"the run ended (exit {p.returncode}) before it reached {stage!r}: {out[-1500:]}{err}")
        time.sleep(0.02)
    return p
