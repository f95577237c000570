"""What an armature remembers of its bake, as ID properties on the object (so it survives save
and reload), and the pose channels a bake takes over.

``ridealong_authored``       the authored action (absent if it had none)
``ridealong_authored_slot``  its slot identifier
``ridealong_fake_user``      whether it had a fake user before the first bake
``ridealong_baked``          the baked action
``ridealong_muted``          the constraints the bake muted, "bone\\tconstraint" per line
``ridealong_layer``          present when the bake is a layer (a correction on the NLA track
                             LAYER_TRACK, combined with the authored action, which stays the
                             active action): the blend mode the active action had before it
``ridealong_whole``          a layer's whole result as one action (the plain bake's), with a fake
                             user and never assigned: what an exporter that writes each action as
                             a clip (glTF's default) takes for the baked motion
``ridealong_channels``       the baked bones' own pose channels (location, rotations, scale)
                             as they were before the bake: showing a bake writes the animated
                             values into them, and a bone no authored curve drives (a deform
                             bone with only a Stretch To) would keep the baked values after a
                             revert
"""

from __future__ import annotations

AUTHORED = "ridealong_authored"
AUTHORED_SLOT = "ridealong_authored_slot"
FAKE_USER = "ridealong_fake_user"
BAKED = "ridealong_baked"
MUTED = "ridealong_muted"
CHANNELS = "ridealong_channels"
LAYER = "ridealong_layer"
WHOLE = "ridealong_whole"
WHOLE_TAG = "ridealong_whole"  # on that action
KEYS = (AUTHORED, AUTHORED_SLOT, BAKED, MUTED, FAKE_USER, CHANNELS, LAYER, WHOLE)
LAYER_TRACK = "Ridealong layer"  # the NLA track of a layer bake
BAKED_TAG = "ridealong_bake"  # on the baked action itself: made by Ridealong

# The live preview's (preview.py): on a rider while it shows the preview, what to put back; while
# it shows the preview's action as the active action (during playback), the action it replaced;
# and on the preview's temporary action, the rider's name.
PREVIEW = "ridealong_preview"
PREVIEW_AUTHORED = "ridealong_preview_authored"
PREVIEW_TAG = "ridealong_preview_action"

CHANNEL_LAYOUT = (
    ("location", 3),
    ("rotation_quaternion", 4),
    ("rotation_euler", 3),
    ("rotation_axis_angle", 4),
    ("scale", 3),
)


def channels_of(armature, names) -> dict:
    """bone name -> its pose channels now, as one list of floats, for the named bones."""
    pbones = armature.pose.bones
    out = {}
    for name in names:
        pb = pbones.get(name)
        if pb is not None:
            out[name] = [float(v) for attr, _n in CHANNEL_LAYOUT for v in getattr(pb, attr)]
    return out


def restore_channels(armature):
    """Give the remembered bones their pose channels back."""
    record = armature.get(CHANNELS)
    if not record:
        return
    pbones = armature.pose.bones
    for name, values in record.items():
        pb = pbones.get(name)
        if pb is None:
            continue
        values = list(values)
        i = 0
        for attr, n in CHANNEL_LAYOUT:
            setattr(pb, attr, values[i : i + n])
            i += n


def active_constraints(armature, names) -> list:
    """The constraints on these bones that act now (not muted, some influence), as
    "bone<tab>constraint" entries: what a bake or the preview mutes."""
    out = []
    for name in names:
        pb = armature.pose.bones[name]
        for c in pb.constraints:
            if not c.mute and c.influence > 0:
                out.append(f"{pb.name}\t{c.name}")
    return out


def muted(armature) -> list:
    """The constraints the rider's bake muted, as "bone<tab>constraint" entries."""
    text = armature.get(MUTED, "")
    return [e for e in str(text).split("\n") if e]


def set_mutes(armature, entries, mute):
    """Mute (or unmute) the "bone<tab>constraint" entries that are still there."""
    for entry in entries:
        bone, _, name = entry.partition("\t")
        pb = armature.pose.bones.get(bone)
        c = pb.constraints.get(name) if pb is not None else None
        if c is not None:
            c.mute = mute
