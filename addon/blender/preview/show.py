"""What the preview changes on a rider to show its action, and how it is given back.

Two ways (see the package's docstring): "strip" (the preview's action on an NLA track of its
own, the authored action active above it with its curves of the shown bones muted) and
"active" (the preview's action is the active action; the authored one is kept in
record.PREVIEW_AUTHORED). What is changed is
recorded on the rider (record.PREVIEW), so whatever takes the preview away puts it back.

Keys the animator sets while the preview's action is the active one (auto-keying during
playback) go into that action: `snapshot` records its keys when it is installed that way, and
`give_back` moves every key that is not the snapshot's into the authored action.

Nothing here knows about the preview's phases: the owner (owner.py) decides when to call it.
"""

from __future__ import annotations

import bpy
import numpy as np

from .. import keys, record

MARK = record.PREVIEW  # on a rider while it shows the preview: what to put back
TRACK = "Ridealong preview"  # the NLA track (and strip) that shows the preview
ACTION_TAG = record.PREVIEW_TAG  # on the temporary action: the rider's name


def shown(arm) -> bool:
    return MARK in arm


def way_of(arm):
    """'strip', 'active', or None when the rider shows no preview."""
    mark = arm.get(MARK)
    return None if mark is None else str(mark.get("way", "strip"))


def action_ok(action) -> bool:
    """The preview's temporary action still exists (an undo step may have taken it)."""
    try:
        return action is not None and action.get(ACTION_TAG) is not None
    except ReferenceError:
        return False


def install(arm, action, first_frame, keyed_names, way):
    """Show `action` on the rider the given way: record what is changed (MARK), mute the
    constraints a bake mutes, then either put it on a track of its own at the top of the NLA
    stack, under the active action whose curves of the shown bones are muted ("strip"), or make it the active action
    ("active"). Returns the snapshot of its keys when installed the active way (see
    `give_back`), else None. Nothing is changed when it is shown that way already."""
    if shown(arm) and way_of(arm) != way:
        give_back(arm)
    ad = arm.animation_data
    if shown(arm) and ad is not None:
        if way == "active" and ad.action == action:
            return None
        track = ad.nla_tracks.get(TRACK) if way == "strip" else None
        if track is not None and len(track.strips) and track.strips[0].action == action:
            return None
    if not shown(arm):
        names = [n for n in keyed_names if n in arm.pose.bones]
        muted = record.active_constraints(arm, names)
        authored, slot = keys.assigned(arm)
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
        if way == "active" and authored is not None:
            arm[record.PREVIEW_AUTHORED] = authored  # a user: an autosave keeps it
        record.set_mutes(arm, muted, True)
        ad = ad or arm.animation_data_create()
    slot = action.slots[0] if keys.SLOTTED and len(action.slots) else None
    if way == "active":
        keys.assign(arm, action, slot.identifier if slot is not None else None)
        ad.action_blend_type, ad.action_extrapolation, ad.action_influence = "REPLACE", "HOLD", 1.0
        return snapshot(action)
    remove_track(arm)
    track = ad.nla_tracks.new()
    track.name = TRACK
    strip = track.strips.new(TRACK, int(first_frame), action)
    strip.blend_type = "REPLACE"
    strip.extrapolation = "HOLD"
    if slot is not None:
        strip.action_slot = slot
    # The authored action stays on top at full influence (so the animator can key in it: Blender
    # refuses keys in an action at influence 0), with its curves of the bones the preview shows
    # muted, so the strip's show through; give_back unmutes them.
    authored, aslot = keys.assigned(arm)
    mark = arm[MARK]
    if authored is not None and not mark.get("quiet"):
        quiet = _bone_curves(authored, aslot, keyed_names)
        for fc in quiet:
            fc.mute = True
        mark["quiet"] = "\n".join(f"{fc.data_path}\t{fc.array_index}" for fc in quiet)
    ad.action_influence = 1.0
    return None


def _bone_curves(action, slot, names):
    """The unmuted F-curves of an action that key the pose channels of the named bones."""
    paths = {f'pose.bones["{n}"].{attr}' for n in names for attr, _n in record.CHANNEL_LAYOUT}
    return [fc for fc in keys.fcurves_of(action, slot) if fc.data_path in paths and not fc.mute]


def _unquiet(arm, mark):
    """Unmute the authored curves `install` muted."""
    quiet = [line.split("\t") for line in str(mark.get("quiet", "")).split("\n") if line]
    authored = arm.get(record.PREVIEW_AUTHORED) if mark.get("way") == "active" else None
    action, slot = (authored, None) if authored is not None else keys.assigned(arm)
    if action is None or not quiet:
        return
    want = {(p, int(i)) for p, i in quiet}
    for fc in keys.fcurves_of(action, slot):
        if (fc.data_path, fc.array_index) in want:
            fc.mute = False


def remove_track(arm):
    ad = arm.animation_data
    track = ad.nla_tracks.get(TRACK) if ad is not None else None
    if track is not None:
        ad.nla_tracks.remove(track)


def give_back(arm, written=None) -> int | None:
    """Put back what the preview changed on a rider (its NLA stack, its action's influence, its
    constraints and channels) and forget the record; None when it shows no preview, else the
    number of the animator's keys moved into the authored action (when it showed the active
    way and `written` is the snapshot `install` returned). The preview's action is left with
    no user (it is not saved)."""
    mark = arm.get(MARK)
    if mark is None:
        return None
    _unquiet(arm, mark)
    remove_track(arm)
    ad = arm.animation_data
    moved = 0
    if ad is not None and mark.get("way") == "active":
        shown_action = ad.action
        authored = arm.get(record.PREVIEW_AUTHORED)
        slot_id = str(mark.get("slot", ""))
        if written is not None and action_ok(shown_action):
            found = animator_keys(shown_action, written)
            if found:
                authored, slot_id = _keep(arm, authored, slot_id, found)
                moved = sum(len(k[3]["co"]) for k in found)
        keys.assign(arm, authored, slot_id)
        ad.action_blend_type = str(mark.get("blend", "REPLACE"))
        ad.action_extrapolation = str(mark.get("extrapolation", "HOLD"))
    if record.PREVIEW_AUTHORED in arm:
        del arm[record.PREVIEW_AUTHORED]
    if ad is not None:
        ad.action_influence = float(mark.get("influence", 1.0))
        if mark.get("made_animation_data") and ad.action is None and not len(ad.nla_tracks) and not len(ad.drivers):
            arm.animation_data_clear()
    record.set_mutes(arm, [e for e in str(mark.get("muted", "")).split("\n") if e], False)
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
    return moved


# -- the animator's keys -----------------------------------------------------------------------

# What is kept of an animator's key: its frame and value, its enums and its type (its handles
# are made again where it is inserted).
_KEY_PROPS = keys.KEY_POINTS[:1] + keys.KEY_ENUMS + (("type", np.int32, 1),)


def _slot_of(action):
    return action.slots[0] if keys.SLOTTED and len(action.slots) else None


def snapshot(action) -> dict:
    """{(data path, index): (n, 2) frames and values} of an action's keys."""
    return {(fc.data_path, fc.array_index): keys.curve_keys(fc) for fc in keys.fcurves_of(action, _slot_of(action))}


def animator_keys(action, written) -> list:
    """[(data path, index, group, {property: per-key values})] of the keys of `action` that
    its snapshot `written` does not hold (a new frame, or a new value at a frame), with the
    keys of the other components of the same channel at those frames (a key of a rotation
    whose w happens to equal the preview's is the animator's too)."""
    curves = []
    frames = {}  # data path -> frames with a new key
    for fc in keys.fcurves_of(action, _slot_of(action)):
        now = keys.curve_keys(fc)
        before = written.get((fc.data_path, fc.array_index))
        if before is None:
            new = np.ones(len(now), dtype=bool)
        else:
            had = dict(zip(before[:, 0].tolist(), before[:, 1].tolist()))
            new = np.array([had.get(f) != v for f, v in now.tolist()], dtype=bool)
        frames.setdefault(fc.data_path, set()).update(now[new, 0].tolist())
        curves.append((fc, now))
    out = []
    for fc, now in curves:
        new = np.isin(now[:, 0], sorted(frames[fc.data_path]))
        if not new.any():
            continue
        props = {}
        for prop, dtype, width in _KEY_PROPS:
            buf = np.empty(len(now) * width, dtype=dtype)
            fc.keyframe_points.foreach_get(prop, buf)
            props[prop] = buf.reshape(len(now), width)[new] if width > 1 else buf[new]
        out.append((fc.data_path, fc.array_index, fc.group.name if fc.group else "", props))
    return out


def _keep(arm, authored, slot_id, found):
    """Insert the animator's keys into the authored action (a new one when the rider had
    none): each replaces a key at its frame. Returns (action, slot identifier)."""
    enum = bpy.types.Keyframe.bl_rna.properties
    names = {p: {i.value: i.identifier for i in enum[p].enum_items} for p, _d, w in _KEY_PROPS if w == 1}
    if authored is None:
        authored, bag = keys.new_action(arm, f"{arm.name}Action")
        slot_id = _slot_of(authored).identifier if keys.SLOTTED else ""
    else:
        bag = keys.channelbag(authored, slot_id)
    curves = {(fc.data_path, fc.array_index): fc for fc in bag.fcurves}
    for path, index, group, props in found:
        fc = curves.get((path, index)) or keys.new_curve(bag, path, index, group)
        for n, (frame, value) in enumerate(props["co"].tolist()):
            k = fc.keyframe_points.insert(frame, value)
            for prop in names:
                setattr(k, prop, names[prop][int(props[prop][n])])
        fc.update()
    return authored, slot_id
