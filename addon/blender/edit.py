"""The bake's edit of one rider, as a transaction, and what the rider remembers of it.

`RiderEdit.begin()` puts the authored animation on for sampling (the authored action assigned,
the constraints a shown bake muted unmuted, the pose channels a shown bake left restored);
`rollback()` puts back exactly what begin() found and removes an action written meanwhile;
`commit()` makes the written action the rider's bake (the record in record.py: the authored
action with a fake user, the mutes, the channels). Revert, Show and Clear are edits too.
"""

from __future__ import annotations

import bpy

from . import keys, record


def is_layer(armature) -> bool:
    """Its bake is a layer: a correction on the LAYER_TRACK, combined with the authored action."""
    return record.LAYER in armature


def layer_track(armature):
    ad = armature.animation_data
    return ad.nla_tracks.get(record.LAYER_TRACK) if ad is not None else None


def is_baked(armature) -> bool:
    """Its bake is shown: the baked action assigned, or a layer's track on."""
    act = armature.get(record.BAKED)
    if act is None:
        return False
    if is_layer(armature):
        track = layer_track(armature)
        return track is not None and not track.mute and any(s.action == act for s in track.strips)
    return keys.assigned(armature)[0] == act


def _show_layer(armature, on):
    """A layer on (its track unmuted, the active action combined with it) or off (muted, the
    active action's blend mode as it was before the layer)."""
    track = layer_track(armature)
    if track is not None:
        track.mute = not on
    ad = armature.animation_data
    if ad is not None:
        ad.action_blend_type = "COMBINE" if on else str(armature.get(record.LAYER, "REPLACE"))


def _remove_whole(armature):
    """A layer's whole-result action gone (a new bake, Clear)."""
    whole = armature.get(record.WHOLE)
    if whole is not None and whole.name in bpy.data.actions:
        bpy.data.actions.remove(whole)
    if record.WHOLE in armature:
        del armature[record.WHOLE]


def _remove_layer(armature):
    """The layer's track gone and the active action's blend mode as it was before it."""
    ad = armature.animation_data
    track = layer_track(armature)
    if track is not None:
        ad.nla_tracks.remove(track)
    if ad is not None and record.LAYER in armature:
        ad.action_blend_type = str(armature[record.LAYER])
    if record.LAYER in armature:
        del armature[record.LAYER]


def _add_layer(armature, action, first_frame):
    """The LAYER_TRACK at the top of the NLA stack with `action` as one Combine strip, and the
    active action combined with it."""
    ad = armature.animation_data or armature.animation_data_create()
    if record.LAYER not in armature:
        armature[record.LAYER] = ad.action_blend_type
    track = layer_track(armature)
    if track is not None:
        ad.nla_tracks.remove(track)
    track = ad.nla_tracks.new()
    track.name = record.LAYER_TRACK
    strip = track.strips.new(record.LAYER_TRACK, int(first_frame), action)
    strip.blend_type = "COMBINE"
    strip.extrapolation = "HOLD"
    if keys.SLOTTED and len(action.slots):
        strip.action_slot = action.slots[0]
    ad.action_blend_type = "COMBINE"


def has_bake(armature) -> bool:
    return armature.get(record.BAKED) is not None


def authored_of(armature):
    """(action, slot identifier) of the rider's authored animation: the one its bake was made
    from while the bake (or the authored one) is assigned, else the action assigned (the first
    bake, or the animator assigned another action since: that one is authored now)."""
    action, slot = keys.assigned(armature)
    slot_id = slot.identifier if slot is not None else ""
    baked, stored = armature.get(record.BAKED), armature.get(record.AUTHORED)
    if baked is not None and action in (baked, stored):
        return stored, armature.get(record.AUTHORED_SLOT, "")
    return action, slot_id


class RiderEdit:
    """One rider's change by a bake: begin, then rollback or commit."""

    def __init__(self, armature):
        self.armature = armature
        self.new_action = None  # the action written for it (removed by rollback)
        self.whole_action = None  # a layer's whole result as one action (removed by rollback)

    def begin(self):
        """Put the authored animation on for sampling (the authored action, constraints on)."""
        arm = self.armature
        prev_action, prev_slot = keys.assigned(arm)
        self.prev_action = prev_action
        self.prev_slot_id = prev_slot.identifier if prev_slot is not None else ""
        self.baked_before = arm.get(record.BAKED)
        stored = arm.get(record.AUTHORED)
        self.authored, self.authored_slot = authored_of(arm)
        # The first bake's fake-user state goes back to the action it belonged to (at commit:
        # until then nothing here is changed that rollback does not put back).
        self.forget_fake_user = record.FAKE_USER in arm and stored is not self.authored
        self.muted_before = record.muted(arm) if is_baked(arm) else []
        self.layer_shown = is_layer(arm) and is_baked(arm)
        keys.assign(arm, self.authored, self.authored_slot)
        if self.layer_shown:
            _show_layer(arm, False)
        record.set_mutes(arm, self.muted_before, False)
        record.restore_channels(arm)  # a shown bake left its values in the channels

    def rollback(self):
        for attr in ("new_action", "whole_action"):
            if getattr(self, attr) is not None:
                bpy.data.actions.remove(getattr(self, attr))
                setattr(self, attr, None)
        keys.assign(self.armature, self.prev_action, self.prev_slot_id)
        if self.layer_shown:
            _show_layer(self.armature, True)
        record.set_mutes(self.armature, self.muted_before, True)

    def commit(self, constrained, channels, layer_at=None):
        """The written action becomes the rider's bake; `constrained`: the constraints it mutes
        ("bone<tab>constraint"), `channels`: the keyed bones' pose channels as they were;
        layer_at: the first frame of a layer (the action a correction, on the LAYER_TRACK, the
        authored action staying active), None for a bake that replaces the active action."""
        arm, authored = self.armature, self.authored
        if self.forget_fake_user:
            stored = arm.get(record.AUTHORED)
            if stored is not None:
                stored.use_fake_user = bool(arm[record.FAKE_USER])
            del arm[record.FAKE_USER]
        if layer_at is None:
            _remove_layer(arm)
            keys.assign(arm, self.new_action)
        else:
            keys.assign(arm, authored, self.authored_slot)
            _add_layer(arm, self.new_action, layer_at)
        record.set_mutes(arm, constrained, True)
        if record.FAKE_USER not in arm:
            arm[record.FAKE_USER] = bool(authored.use_fake_user) if authored is not None else False
        if authored is not None:
            authored.use_fake_user = True  # unassigned, it must still be saved
            arm[record.AUTHORED] = authored
        elif record.AUTHORED in arm:
            del arm[record.AUTHORED]
        arm[record.AUTHORED_SLOT] = self.authored_slot or ""
        arm[record.BAKED] = self.new_action
        arm[record.MUTED] = "\n".join(constrained)
        arm[record.CHANNELS] = channels
        old = self.baked_before
        if old is not None and old != self.new_action and old.name in bpy.data.actions:
            bpy.data.actions.remove(old)
        _remove_whole(arm)
        if self.whole_action is not None:
            self.whole_action.use_fake_user = True
            arm[record.WHOLE] = self.whole_action
            self.whole_action.name = f"{arm.name}_ridealong"  # free now that the old bake is gone


def revert(armature) -> bool:
    """Give the armature its authored action back; the bake is kept (show_bake() shows it again,
    clear() deletes it). False if there is nothing to revert."""
    if not is_baked(armature):
        return False
    authored = armature.get(record.AUTHORED)
    keys.assign(armature, authored, armature.get(record.AUTHORED_SLOT, ""))
    if is_layer(armature):
        _show_layer(armature, False)
    record.set_mutes(armature, record.muted(armature), False)
    record.restore_channels(armature)
    armature[record.BAKED].use_fake_user = True
    return True


def show_bake(armature) -> bool:
    """Show the kept bake again after a revert. False if there is none or it is shown."""
    if not has_bake(armature) or is_baked(armature):
        return False
    baked = armature[record.BAKED]
    if is_layer(armature):
        baked.use_fake_user = True  # a strip is a user too, but the track may be removed by hand
        _show_layer(armature, True)
    else:
        baked.use_fake_user = False
        keys.assign(armature, baked)
    record.set_mutes(armature, record.muted(armature), True)
    return True


def clear(armature) -> bool:
    """Remove the bake: the authored action comes back with its fake-user state, the muted
    constraints are unmuted, the baked action is deleted. False if there is no bake."""
    if not has_bake(armature):
        return False
    revert(armature)
    authored = armature.get(record.AUTHORED)
    if authored is not None:
        authored.use_fake_user = bool(armature.get(record.FAKE_USER, False))
    baked = armature.get(record.BAKED)
    _remove_layer(armature)
    _remove_whole(armature)
    for key in record.KEYS:
        if key in armature:
            del armature[key]
    if baked is not None and baked.name in bpy.data.actions:
        bpy.data.actions.remove(baked)
    return True
