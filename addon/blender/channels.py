"""What a bake keys on a rider's bones, as arrays per frame, and the baked action written from
them: the keyed bones' channels, every other curve copied from the authored action."""

from __future__ import annotations

import numpy as np

from ..solver import pose as posemod
from ..solver.steps import drain
from . import keys, record


def bone_channels(body, result, followers=()):
    """(bone, location, quaternions, scale) per frame of the simulated bones (from the result)
    and of the followers (from their (name, (F, 4, 4)) bases)."""
    channels = [
        (body.names[int(b)], result.location[:, int(b)], result.rotation[:, int(b)], result.scale[:, int(b)])
        for b in body.sim_bones
    ]
    for name, basis in followers:
        loc, quat, scale = posemod.decompose_keyable(basis)
        channels.append((name, loc, posemod.make_continuous(quat, axis=0), scale))
    return channels


def keyed_channels(armature, name, scale) -> list:
    """The channels a bake keys on one bone: the rotation in the bone's own mode, the location
    where its head is free, the scale where it scales (scale: (F, 3) per frame)."""
    out = [keys.rotation_path(armature.pose.bones[name].rotation_mode)]
    if not armature.data.bones[name].use_connect:
        out.append("location")
    if np.abs(scale - 1.0).max() > 1e-6:
        out.append("scale")
    return out


def keyed_values(armature, name, loc, quat, scale):
    """What a bake keys on one bone (keyed_channels), as float32 per frame: [(channel, (F, n)
    values)]."""
    out = []
    for path in keyed_channels(armature, name, scale):
        if path == "location":
            vals = loc
        elif path == "scale":
            vals = scale
        else:
            vals = keys.rotation_channels(armature.pose.bones[name].rotation_mode, quat)[1]
        out.append((path, np.asarray(vals, dtype=np.float32)))
    return out


def write_action(armature, frames, authored, authored_slot, channels):
    """The baked action: the keyed bones' channels ((name, loc, quat, scale), bone_channels),
    the rest copied from `authored`; returns (action, bones keyed)."""
    action = drain(write_action_steps(armature, frames, authored, authored_slot, channels))
    return action, len(channels)


def write_action_steps(armature, frames, authored, authored_slot, channels, name=None, tag=record.BAKED_TAG):
    """write_action as a generator that yields after each bone and every 20 copied curves;
    its value is the action (named `name`, tagged `tag`)."""
    action, bag = keys.new_action(armature, name or f"{armature.name}_ridealong")
    action[tag] = True
    done_paths = set()
    ff = frames.astype(np.float32)
    for bone, loc, quat, scale in channels:
        done_paths |= _write_bone(armature, bag, bone, ff, loc, quat, scale)
        yield
    slot = None
    if authored is not None and keys.SLOTTED:
        slot = next((s for s in authored.slots if s.identifier == authored_slot), None)
    for n, fc in enumerate(keys.fcurves_of(authored, slot)):
        if fc.data_path not in done_paths:
            keys.copy_curve(fc, bag)
        if n % 20 == 19:
            yield
    return action


def _write_bone(armature, bag, name, frames, loc, quat, scale) -> set:
    """The keys of keyed_values; returns the data paths written (and the other rotation
    modes', which the baked action must not copy from the authored one)."""
    base = keys.bone_path(name)
    done = {base + p for p in ("rotation_quaternion", "rotation_euler", "rotation_axis_angle")}
    for path, vals in keyed_values(armature, name, loc, quat, scale):
        for i in range(vals.shape[1]):
            keys.write_curve(bag, base + path, i, name, frames, vals[:, i])
        done.add(base + path)
    return done
