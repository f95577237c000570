"""Arrays -> Action, and everything that differs between Blender versions.

Blender 4.4 brought slotted actions (an action holds slots; curves live in a channelbag per
slot) and 5.0 removed the old ``action.fcurves``. All version checks are here, as tuples.
Keys are written in bulk: ``keyframe_points.add`` then ``foreach_set``.
The bake record (what the armature remembers of its bake) is in record.py.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..solver import pose as posemod
from . import record

VERSION = tuple(bpy.app.version)
SLOTTED = VERSION >= (4, 4, 0)
LEGACY_FCURVES = VERSION < (5, 0, 0)


def assigned(obj):
    """(action, slot) assigned to an object, either may be None. While the live preview shows
    its action in the active slot (during playback), the action it took the place of."""
    ad = obj.animation_data
    if ad is None:
        return None, None
    action, slot = ad.action, (ad.action_slot if SLOTTED else None)
    if action is not None and action.get(record.PREVIEW_TAG) is not None:
        mark = obj.get(record.PREVIEW)
        if mark is not None and mark.get("way") == "active":
            action = obj.get(record.PREVIEW_AUTHORED)
            ident = mark.get("slot", "")
            slot = None
            if action is not None and SLOTTED:
                slot = next((s for s in action.slots if s.identifier == ident), None)
    return action, slot


def assign(obj, action, slot_identifier=None):
    """Assign an action (and its slot by identifier, or the first suitable one). Nothing is
    set when they are assigned already: an assignment rebuilds the scene's relations."""
    if action is None:
        if obj.animation_data is not None and obj.animation_data.action is not None:
            obj.animation_data.action = None
        return
    ad = obj.animation_data or obj.animation_data_create()
    if ad.action != action:
        ad.action = action
    if SLOTTED:
        slot = None
        if slot_identifier:
            slot = next((s for s in action.slots if s.identifier == slot_identifier), None)
        if slot is None:
            slot = next((s for s in action.slots if s.target_id_type in ("OBJECT", "UNSPECIFIED")), None)
        if slot is not None and ad.action_slot != slot:
            ad.action_slot = slot


def fcurves_of(action, slot=None):
    """The F-curves of an action's slot (its channelbag), or of a legacy action; may be empty."""
    if action is None:
        return []
    if not SLOTTED:
        return action.fcurves
    from bpy_extras import anim_utils

    if slot is None:
        slot = next((s for s in action.slots if s.target_id_type in ("OBJECT", "UNSPECIFIED")), None)
    if slot is None:
        return action.fcurves if LEGACY_FCURVES else []
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return bag.fcurves if bag is not None else []


def new_action(obj, name):
    """A new action with one slot for `obj`; returns (action, channelbag). Before slotted
    actions the action itself stands for the channelbag (both have .fcurves and .groups)."""
    action = bpy.data.actions.new(name)
    if not SLOTTED:
        return action, action
    slot = action.slots.new(id_type="OBJECT", name=obj.name)
    return action, _ensure_channelbag(action, slot)


def channelbag(action, slot_identifier=""):
    """The channelbag of an action's slot (by identifier, else its first object slot), made
    when it has none; a legacy action stands for its own."""
    if not SLOTTED:
        return action
    slot = next((s for s in action.slots if s.identifier == slot_identifier), None)
    if slot is None:
        slot = next((s for s in action.slots if s.target_id_type in ("OBJECT", "UNSPECIFIED")), None)
    if slot is None:
        slot = action.slots.new(id_type="OBJECT", name="Object")
    return _ensure_channelbag(action, slot)


def _ensure_channelbag(action, slot):
    from bpy_extras import anim_utils

    ensure = getattr(anim_utils, "action_ensure_channelbag_for_slot", None)
    if ensure is not None:  # 5.0 and later
        return ensure(action, slot)
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def write_curve(bag, data_path, index, group, frames, values, handles=None, cyclic=False):
    """One F-curve written in bulk: a linear key per frame (frames, values: (F,)), or with
    `handles` ((K, 2) left, (K, 2) right: frame and value) Bezier keys with those free handles;
    cyclic: a Cycles modifier repeats it (its last key closes the cycle)."""
    fc = new_curve(bag, data_path, index, group)
    n = len(frames)
    fc.keyframe_points.add(n)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    points = fc.keyframe_points
    if handles is None:
        points.foreach_set("interpolation", np.full(n, _LINEAR, dtype=np.int32))
    else:
        points.foreach_set("interpolation", np.full(n, _BEZIER, dtype=np.int32))
        free = np.full(n, _FREE, dtype=np.int32)
        points.foreach_set("handle_left_type", free)
        points.foreach_set("handle_right_type", free)
        points.foreach_set("handle_left", np.asarray(handles[0], dtype=np.float32).ravel())
        points.foreach_set("handle_right", np.asarray(handles[1], dtype=np.float32).ravel())
    points.foreach_set("co", co)
    if cyclic:
        fc.modifiers.new("CYCLES")
    fc.update()
    return fc


_ENUMS = bpy.types.Keyframe.bl_rna.properties
_LINEAR = _ENUMS["interpolation"].enum_items["LINEAR"].value
_BEZIER = _ENUMS["interpolation"].enum_items["BEZIER"].value
_FREE = _ENUMS["handle_left_type"].enum_items["FREE"].value


def new_curve(bag, data_path, index, group):
    """A new F-curve in a channelbag (or legacy action), in the named group."""
    fcurves = bag.fcurves
    params = fcurves.bl_rna.functions["new"].parameters.keys()
    if "group_name" in params:  # 5.0 and later channelbags
        return fcurves.new(data_path, index=index, group_name=group)
    if "action_group" in params:  # legacy actions
        return fcurves.new(data_path, index=index, action_group=group)
    fc = fcurves.new(data_path, index=index)  # 4.4 and 4.5 channelbags
    if group:
        fc.group = bag.groups.get(group) or bag.groups.new(group)
    return fc


# A keyframe's properties read and written in bulk (foreach_get / foreach_set): (name, dtype,
# values per key); the points, then the enums (read as their values).
KEY_POINTS = (("co", np.float32, 2), ("handle_left", np.float32, 2), ("handle_right", np.float32, 2))
KEY_ENUMS = (
    ("interpolation", np.int32, 1),
    ("handle_left_type", np.int32, 1),
    ("handle_right_type", np.int32, 1),
    ("easing", np.int32, 1),
)


def copy_curve(src, bag):
    """Copy an F-curve (keys, handles, interpolation, extrapolation) into a channelbag."""
    fc = new_curve(bag, src.data_path, src.array_index, src.group.name if src.group else "")
    n = len(src.keyframe_points)
    fc.keyframe_points.add(n)
    for prop, dtype, width in KEY_POINTS + KEY_ENUMS:
        buf = np.empty(n * width, dtype=dtype)
        src.keyframe_points.foreach_get(prop, buf)
        fc.keyframe_points.foreach_set(prop, buf)
    fc.extrapolation = src.extrapolation
    fc.update()
    return fc


def curve_keys(fc) -> np.ndarray:
    """(n, 2) frames and values of an F-curve's keys."""
    n = len(fc.keyframe_points)
    buf = np.empty(2 * n, dtype=np.float32)
    fc.keyframe_points.foreach_get("co", buf)
    return buf.reshape(n, 2)


def bone_path(name: str) -> str:
    """The data path prefix of a pose bone's channels: 'pose.bones["name"].'."""
    return f'pose.bones["{bpy.utils.escape_identifier(name)}"].'


def rotation_path(mode: str) -> str:
    """The data path suffix of a rotation mode's channel (every Euler order: rotation_euler)."""
    return {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")


def rotation_channels(mode: str, quat: np.ndarray):
    """(data_path suffix, (F, n) values) for a bone's rotation mode from quaternions (F, 4)."""
    path = rotation_path(mode)
    if mode == "QUATERNION":
        return path, quat
    if mode == "AXIS_ANGLE":
        q = quat * np.where(quat[:, :1] < 0, -1.0, 1.0)
        angle = 2.0 * np.arccos(np.clip(q[:, 0], -1.0, 1.0))
        s = np.sqrt(np.maximum(1.0 - q[:, 0] ** 2, 0.0))
        axis = np.where(s[:, None] > 1e-9, q[:, 1:] / np.maximum(s, 1e-12)[:, None], [0.0, 1.0, 0.0])
        return path, np.concatenate([angle[:, None], axis], axis=1)
    e = posemod.euler_from_matrix(posemod.matrix_from_quat(quat), mode)
    return path, posemod.compatible_eulers(e, mode)
