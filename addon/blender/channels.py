"""What a bake keys on a rider's bones, as arrays per frame, and the baked action written from
them: the keyed bones' channels, every other curve copied from the authored action."""

from __future__ import annotations

import math

import numpy as np

from ..solver import pose as posemod
from ..solver import reduce as reduce_mod
from ..solver.steps import drain
from . import keys, record
from .request import BakeError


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


# The contacts' tolerance when keys are reduced, metres: half the 1 mm a bake holds them to.
CONTACT_TOLERANCE = 0.0005


def closed(channels):
    """bone_channels of a loop's cycle with the first frame again after the last (the next
    cycle's first), the quaternions kept sign-continuous across the seam."""
    return [
        (
            name,
            np.concatenate([loc, loc[:1]]),
            posemod.make_continuous(np.concatenate([quat, quat[:1]]), axis=0),
            np.concatenate([scale, scale[:1]]),
        )
        for name, loc, quat, scale in channels
    ]


def reduced_frames(armature, body, result, channels, degrees, periodic=False) -> dict:
    """{bone: kept frame indices} for keys reduced to a tolerance of `degrees`: each keyed bone's
    rotation within it, its location within the arc of that angle at a quarter of the rider's
    size (0.5 degrees on a 1.8 m body: 3.9 mm), its scale within that share; then the contacts
    (hands, feet, pelvis) within CONTACT_TOLERANCE of the dense keys' by forward kinematics of the
    simulated bones, keys added along a contact's chain where it is not. channels as
    bone_channels gives them (the simulated bones first); periodic: a loop's closed cycle (its
    slopes across the seam)."""
    unit = float(np.linalg.norm(result.armature[0, :3, 0]))  # metres per armature unit
    frames = np.arange(len(result.armature), dtype=np.float64)
    bones = reduce_entries(armature, channels, degrees, body.size, unit)
    kept = {name: reduce_mod.keep_frames(frames, b[2], b[3], periodic=periodic) for name, b in bones.items()}
    _hold_contacts(body, result, bones, kept, frames, unit, periodic)
    return kept


def reduce_entries(armature, channels, degrees, size, unit) -> dict:
    """{bone: (rotation mode, [(channel, column slice)], (F, C) its keyed values, error(rebuilt)
    -> (F,) as a share of the tolerance)} of channels as bone_channels gives them, for keys
    reduced to `degrees` (the location within the arc of that angle at a quarter of `size`, m;
    unit: metres per armature unit)."""
    tol = math.radians(degrees)
    loc_tol = tol * size / 4.0
    bones = {}
    for name, loc, quat, scale in channels:
        mode = armature.pose.bones[name].rotation_mode
        parts, cols, at = [], [], 0
        for path, vals in keyed_values(armature, name, loc, quat, scale):
            parts.append((path, slice(at, at + vals.shape[1])))
            cols.append(np.asarray(vals, dtype=np.float64))
            at += vals.shape[1]
        values = np.concatenate(cols, axis=1)
        bones[name] = (mode, parts, values, _bone_error(mode, parts, values, tol, loc_tol, unit))
    return bones


def rebuilt_basis(entry, kept, frames, dense, periodic=False) -> np.ndarray:
    """(F, 4, 4) one bone's local basis as its reduced keys play them (entry: reduce_entries'),
    `dense` (F, 4, 4) where a channel is not keyed."""
    mode, parts, values, _err = entry
    rebuilt = reduce_mod.rebuild(frames, values, kept, reduce_mod.slopes(frames, values, periodic))
    basis = np.array(dense, dtype=np.float64)
    rot, scale, loc = None, np.linalg.norm(basis[:, :3, :3], axis=1), basis[:, :3, 3].copy()
    for path, sl in parts:
        if path == "location":
            loc = rebuilt[:, sl]
        elif path == "scale":
            scale = rebuilt[:, sl]
        else:
            rot = reduce_mod.rotation_matrices(mode, rebuilt[:, sl])
    if rot is None:
        rot = basis[:, :3, :3] / np.maximum(np.linalg.norm(basis[:, :3, :3], axis=1), 1e-12)[:, None, :]
    basis[:, :3, :3] = rot * scale[:, None, :]
    basis[:, :3, 3] = loc
    return basis


def _bone_error(mode, parts, dense, tol, loc_tol, unit):
    """error(rebuilt) -> (F,): the worst of a bone's channels off the dense ones, as a share of
    its tolerance."""
    rots = {path: reduce_mod.rotation_matrices(mode, dense[:, sl]) for path, sl in parts if path.startswith("rotation")}

    def error(rebuilt):
        worst = np.zeros(len(dense))
        for path, sl in parts:
            if path == "location":
                e = np.linalg.norm(rebuilt[:, sl] - dense[:, sl], axis=1) * unit / loc_tol
            elif path == "scale":
                e = np.abs(rebuilt[:, sl] - dense[:, sl]).max(axis=1) / tol
            else:
                e = reduce_mod.angle_between(reduce_mod.rotation_matrices(mode, rebuilt[:, sl]), rots[path]) / tol
            worst = np.maximum(worst, e)
        return worst

    return error


def _rebuilt_bases(body, dense_basis, bones, kept, frames, periodic=False):
    """(F, B, 4, 4) the local bases as the reduced keys play them: each keyed simulated bone's
    rebuilt channels, the dense basis where a channel is not keyed."""
    basis = dense_basis.copy()
    for b in body.sim_bones:
        name = body.names[int(b)]
        if name in bones:
            basis[:, b] = rebuilt_basis(bones[name], kept[name], frames, basis[:, b], periodic)
    return basis


def _hold_contacts(body, result, bones, kept, frames, unit, periodic=False):
    """Add keys along the chain of every contact that the reduced keys move more than
    CONTACT_TOLERANCE from where the dense keys put it, until none does (or every frame it is
    off at is keyed on its whole chain)."""
    dense_basis = result.basis
    dense = posemod.joint_points(body, posemod.forward_kinematics(body, dense_basis))
    chains = []
    for particles in body.contacts.values():
        b = int(np.flatnonzero(body.head_particle == particles[0])[0])
        chain = []
        while b >= 0:
            if body.names[b] in bones:
                chain.append(body.names[b])
            b = int(body.parents[b])
        chains.append((list(particles), chain))
    for _ in range(len(frames)):
        basis = _rebuilt_bases(body, dense_basis, bones, kept, frames, periodic)
        now = posemod.joint_points(body, posemod.forward_kinematics(body, basis))
        added = False
        for particles, chain in chains:
            err = np.linalg.norm(now[:, particles] - dense[:, particles], axis=2).max(axis=1)
            added |= keys_where_off(kept, chain, err * unit / CONTACT_TOLERANCE)
        if not added:
            return


def keys_where_off(kept, chain, err) -> bool:
    """Add a key on every bone of `chain` at the worst frame it does not key yet where a contact
    is off (err (F,), as a share of its tolerance, above 1); whether any was added."""
    added = False
    for name in chain:
        off = err > 1.0
        off[kept[name]] = False
        if off.any():
            kept[name] = reduce_mod.add_worst(kept[name], err, off)
            added = True
    return added


_DEFAULTS = {"location": 0.0, "scale": 1.0, "rotation_euler": 0.0}


def layer_values(armature, name, loc, quat, scale, basis, animated=frozenset()):
    """What a layer keys on one bone (the channels keyed_values keys): the correction that Blender's
    Combine mode puts together with the authored channels (basis: (F, 4, 4) their local bases,
    PoseBone.matrix_basis) into the baked ones: locations add, scales multiply, quaternions
    multiply (the layer's on the left: it lies below the active action), Euler angles add.
    animated: the (channel, index) pairs the authored action has curves for; a channel it does
    not animate adds nothing in Combine mode, so the correction is made against its default
    there. [(channel, (F, n) float32)]."""
    mode = armature.pose.bones[name].rotation_mode
    if mode == "AXIS_ANGLE":
        raise BakeError(
            f"the bone {name!r} rotates in axis and angle, which a layer cannot combine: set its rotation mode "
            "to a quaternion or Euler angles, or bake without --layer"
        )
    a_loc, a_quat, a_scale = posemod.decompose_keyable(np.asarray(basis, dtype=np.float64))

    def under(path, values):
        """The authored values of a channel where it is animated, its default elsewhere."""
        on = np.array([(path, i) in animated for i in range(values.shape[1])])
        return np.where(on[None, :], values, _DEFAULTS[path])

    out = []
    for path in keyed_channels(armature, name, scale):
        if path == "location":
            vals = loc - under(path, a_loc)
        elif path == "scale":
            below = under(path, a_scale)
            vals = scale / np.where(np.abs(below) > 1e-12, below, 1.0)
        elif mode == "QUATERNION":
            below = a_quat if all((path, i) in animated for i in range(4)) else np.array([[1.0, 0.0, 0.0, 0.0]])
            vals = posemod.make_continuous(posemod.quat_multiply(quat, below * [1.0, -1.0, -1.0, -1.0]), axis=0)
        else:
            baked = keys.rotation_channels(mode, quat)[1]
            authored = keys.rotation_channels(mode, posemod.make_continuous(a_quat, axis=0))[1]
            vals = baked - under(path, authored)
        out.append((path, np.asarray(vals, dtype=np.float32)))
    return out


def write_layer(armature, frames, authored, authored_slot, channels, bases, keep=None, cyclic=False):
    """A layer's action: the correction (layer_values) of every keyed bone, against `bases`
    ({bone: (F, 4, 4) authored local bases}) where the `authored` action animates a channel,
    and nothing else (the authored action gives the rest); keep as for write_action; returns
    (action, bones keyed)."""
    animated = set()
    if authored is not None:
        slot = None
        if keys.SLOTTED:
            slot = next((s for s in authored.slots if s.identifier == authored_slot), None)
        animated = {(fc.data_path, fc.array_index) for fc in keys.fcurves_of(authored, slot)}
    action, bag = keys.new_action(armature, f"{armature.name}_ridealong_layer")
    action[record.BAKED_TAG] = True
    ff = frames.astype(np.float32)
    for bone, loc, quat, scale in channels:
        base = keys.bone_path(bone)
        mine = {(p[len(base) :], i) for p, i in animated if p.startswith(base)}
        values = layer_values(armature, bone, loc, quat, scale, bases[bone], mine)
        _write_values(bag, bone, ff, values, None if keep is None else keep.get(bone), cyclic)
    return action, len(channels)


def write_action(armature, frames, authored, authored_slot, channels, keep=None, cyclic=False):
    """The baked action: the keyed bones' channels ((name, loc, quat, scale), bone_channels),
    the rest copied from `authored`; keep: {bone: kept frame indices} for reduced keys
    (reduced_frames), else a key per frame; cyclic: a loop's closed cycle, its curves made
    cyclic; returns (action, bones keyed)."""
    action = drain(write_action_steps(armature, frames, authored, authored_slot, channels, keep=keep, cyclic=cyclic))
    return action, len(channels)


def write_action_steps(
    armature, frames, authored, authored_slot, channels, name=None, tag=record.BAKED_TAG, keep=None, cyclic=False
):
    """write_action as a generator that yields after each bone and every 20 copied curves;
    its value is the action (named `name`, tagged `tag`)."""
    action, bag = keys.new_action(armature, name or f"{armature.name}_ridealong")
    action[tag] = True
    done_paths = set()
    ff = frames.astype(np.float32)
    for bone, loc, quat, scale in channels:
        kept = None if keep is None else keep.get(bone)
        done_paths |= _write_bone(armature, bag, bone, ff, loc, quat, scale, kept, cyclic)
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


def _write_bone(armature, bag, name, frames, loc, quat, scale, kept=None, cyclic=False) -> set:
    """The keys of keyed_values, a key per frame or (kept: frame indices) Bezier keys at the
    kept frames with the handles that rebuild the dense curve; returns the data paths written
    (and the other rotation modes', which the baked action must not copy from the authored one)."""
    base = keys.bone_path(name)
    done = {base + p for p in ("rotation_quaternion", "rotation_euler", "rotation_axis_angle")}
    values = keyed_values(armature, name, loc, quat, scale)
    _write_values(bag, name, frames, values, kept, cyclic)
    return done | {base + path for path, _v in values}


def _write_values(bag, name, frames, values, kept=None, cyclic=False):
    """One bone's curves ([(channel, (F, n))]): a key per frame, or Bezier keys at the kept
    frames with the handles that rebuild the dense curve; cyclic: a loop's closed cycle (the
    slopes across its seam, a Cycles modifier on each curve)."""
    base = keys.bone_path(name)
    for path, vals in values:
        if kept is None:
            for i in range(vals.shape[1]):
                keys.write_curve(bag, base + path, i, name, frames, vals[:, i], cyclic=cyclic)
            continue
        dense = vals.astype(np.float64)
        left, right = reduce_mod.handles(frames, dense, kept, reduce_mod.slopes(frames, dense, cyclic))
        for i in range(vals.shape[1]):
            keys.write_curve(bag, base + path, i, name, frames[kept], dense[kept, i], (left[:, i], right[:, i]), cyclic)
