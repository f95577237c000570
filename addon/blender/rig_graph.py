"""What moves what in an armature, read from Blender: each bone's parent, whether it deforms,
and the bone its constraints copy the whole transform of; the statuses are worked out from those
names by rig.graph (see there for what they mean).
"""

from __future__ import annotations

from ..rig.graph import ATTACHED, KEYED, NATURAL, SIMULATED, STILL, RigGraph  # noqa: F401
from ..rig.graph import analyse as analyse_names

FULL = 0.999  # influence from which a constraint sets the whole transform


def _full_copy_target(pb, arm_obj):
    """The bone a constraint of pb copies the whole transform of, with the constraint (last
    active one wins, as Blender applies them in order), or (None, None)."""
    for c in reversed(pb.constraints):
        if c.mute or c.influence < FULL or getattr(c, "target", None) != arm_obj or not getattr(c, "subtarget", ""):
            continue
        if (
            c.type == "COPY_TRANSFORMS"
            and getattr(c, "mix_mode", "REPLACE") == "REPLACE"
            and c.owner_space in ("WORLD", "POSE")
            and c.target_space in ("WORLD", "POSE")
        ):
            return c.subtarget, c
        if c.type == "CHILD_OF":
            return c.subtarget, c
    for c in reversed(pb.constraints):
        if c.type == "ARMATURE" and not c.mute and c.influence >= FULL:
            bones = [t.subtarget for t in c.targets if t.target == arm_obj and t.subtarget]
            if len(bones) == 1:
                return bones[0], c
    return None, None


def parents(arm_obj) -> dict:
    """bone name -> its parent's name (None for a root)."""
    return {b.name: (b.parent.name if b.parent else None) for b in arm_obj.data.bones}


def analyse(arm_obj, simulated, role_joined=()) -> RigGraph:
    """The statuses of every bone of arm_obj, given the names of the simulated bones and of
    those the solver joins to the body by their roles (their parents are sources too)."""
    bones, pbones = arm_obj.data.bones, arm_obj.pose.bones
    names = [b.name for b in bones]
    copies = {b.name: _full_copy_target(pbones[b.name], arm_obj)[0] for b in bones}
    deform = {b.name: b.use_deform for b in bones}
    return analyse_names(names, parents(arm_obj), deform, copies, simulated, role_joined)
