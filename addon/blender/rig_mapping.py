"""Armature -> body roles: a manual map, exact name tables of known rig families, the general
humanoid mapper (addon/rig/humanoid.py) for everything else.

The manual map lives on the armature data as the ID property ``ridealong_roles`` (role -> bone
name or list of bone names) and wins over everything else. A known family (Rigify metarig and
deform bones, Mixamo, Unreal, BVH/CMU) is a fast exact match used when it finds every role;
otherwise the general mapper reads the names as words with the tree and the rest pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..rig import humanoid
from ..rig.humanoid import MappingError
from ..solver.body import ROLES, SIDED_ROLES, SIDES

MANUAL_KEY = "ridealong_roles"

# Role -> candidate bone names, per family. '{S}' is the side in the family's own spelling.
_LIMBS_RIGIFY = {
    "clavicle": "shoulder{S}",
    "upper_arm": "upper_arm{S}",
    "forearm": "forearm{S}",
    "hand": "hand{S}",
    "thigh": "thigh{S}",
    "shin": "shin{S}",
    "foot": "foot{S}",
    "toe": "toe{S}",
}
# Mixamo and BVH/CMU skeletons share their limb names.
_LIMBS_LEFT_RIGHT = {
    "clavicle": "{S}Shoulder",
    "upper_arm": "{S}Arm",
    "forearm": "{S}ForeArm",
    "hand": "{S}Hand",
    "thigh": "{S}UpLeg",
    "shin": "{S}Leg",
    "foot": "{S}Foot",
    "toe": "{S}ToeBase",
}
FAMILIES = {
    "rigify_metarig": {
        "sides": (".L", ".R"),
        "pelvis": ["spine"],
        "spine": ["spine.001", "spine.002", "spine.003"],
        "neck": ["spine.004", "spine.005"],
        "head": ["spine.006"],
        "limbs": _LIMBS_RIGIFY,
    },
    "rigify_deform": {
        "sides": (".L", ".R"),
        "pelvis": ["DEF-spine"],
        "spine": ["DEF-spine.001", "DEF-spine.002", "DEF-spine.003"],
        "neck": ["DEF-spine.004", "DEF-spine.005"],
        "head": ["DEF-spine.006"],
        "limbs": {k: "DEF-" + v for k, v in _LIMBS_RIGIFY.items()},
        # Rigify splits limb deform bones in two; the second half continues the same role.
        "limb_segments": {
            "upper_arm": ["DEF-upper_arm{S}.001"],
            "forearm": ["DEF-forearm{S}.001"],
            "thigh": ["DEF-thigh{S}.001"],
            "shin": ["DEF-shin{S}.001"],
        },
    },
    "mixamo": {
        "sides": ("Left", "Right"),
        "prefix": True,
        "pelvis": ["Hips"],
        "spine": ["Spine", "Spine1", "Spine2", "Spine3"],
        "neck": ["Neck", "Neck1"],
        "head": ["Head"],
        "limbs": _LIMBS_LEFT_RIGHT,
    },
    "unreal": {
        "sides": ("_l", "_r"),
        "pelvis": ["pelvis"],
        "spine": ["spine_01", "spine_02", "spine_03", "spine_04", "spine_05"],
        "neck": ["neck_01", "neck_02"],
        "head": ["head"],
        "limbs": {
            "clavicle": "clavicle{S}",
            "upper_arm": "upperarm{S}",
            "forearm": "lowerarm{S}",
            "hand": "hand{S}",
            "thigh": "thigh{S}",
            "shin": "calf{S}",
            "foot": "foot{S}",
            "toe": "ball{S}",
        },
    },
    "bvh_cmu": {
        "sides": ("Left", "Right"),
        "pelvis": ["Hips"],
        "spine": ["LowerBack", "Spine", "Spine1", "Spine2", "Chest", "Chest2"],
        "neck": ["Neck", "Neck1"],
        "head": ["Head"],
        "limbs": _LIMBS_LEFT_RIGHT,
    },
}
# Roles a good mapping should have; a missing one is reported (the bake still runs).
EXPECTED = ("pelvis", "spine", "neck", "head") + tuple(r + s for r in SIDED_ROLES for s in SIDES)


@dataclass
class Mapping:
    """roles: one role string per bone ('' = not simulated). family: where it came from.
    found: role -> bone names. missing: expected roles with no bone. decided: which mapper
    decided and why (a family's exact names, or the general mapper, and the roles each found)."""

    roles: list
    family: str
    found: dict = field(default_factory=dict)
    missing: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    decided: str = ""

    def summary(self) -> str:
        parts = [f"mapping: {self.family}, {sum(1 for r in self.roles if r)} bones simulated"]
        if self.decided:
            parts.append("decided by " + self.decided)
        if self.missing:
            parts.append("missing roles: " + ", ".join(self.missing))
        return "; ".join(parts)


def _strip_prefix(name: str) -> str:
    """'mixamorig1:Hips' -> 'Hips'."""
    return name.split(":", 1)[1] if ":" in name else name


def _family_roles(names: list, fam: dict) -> dict:
    """bone index -> role for one family's names."""
    lookup = {}
    for i, n in enumerate(names):
        lookup.setdefault(n, i)
        if fam.get("prefix"):
            lookup.setdefault(_strip_prefix(n), i)
    out = {}

    def take(name, role):
        i = lookup.get(name)
        if i is not None and i not in out:
            out[i] = role

    for role in ("pelvis", "spine", "neck", "head"):
        for n in fam[role]:
            take(n, role)
    for side_name, side in zip(fam["sides"], SIDES):
        for role, pattern in fam["limbs"].items():
            take(pattern.replace("{S}", side_name), role + side)
    return out


def parse_manual(manual, names, where="the manual role map") -> list:
    """Roles per bone from a manual map: role -> bone name or list of bone names (a spine or a
    neck of several bones, the halves of a split limb bone), in the order given."""
    roles = [""] * len(names)
    index = {n: i for i, n in enumerate(names)}
    for role, bones in dict(manual).items():
        if role not in ROLES:
            raise MappingError(f"{where} has unknown role {role!r}; roles are: {', '.join(ROLES)}")
        if isinstance(bones, str):
            bones = [b for b in bones.split(",") if b.strip()]
        for bone in bones:
            bone = str(bone).strip()
            if bone not in index:
                raise MappingError(f"{where} maps {role!r} to a bone {bone!r} that the armature does not have")
            if roles[index[bone]] and roles[index[bone]] != role:
                raise MappingError(f"{where} gives the bone {bone!r} two roles, {roles[index[bone]]!r} and {role!r}")
            roles[index[bone]] = role
    return roles


def skeleton(arm_obj):
    """(names, parents, rest heads (B, 3), rest tails (B, 3), deform flags) of an armature,
    read in bulk."""
    bones = arm_obj.data.bones
    B = len(bones)
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    parents = [index[b.parent.name] if b.parent else -1 for b in bones]
    heads, tails = np.empty(3 * B), np.empty(3 * B)
    bones.foreach_get("head_local", heads)
    bones.foreach_get("tail_local", tails)
    deform = np.zeros(B, dtype=bool)
    bones.foreach_get("use_deform", deform)
    return names, parents, heads.reshape(B, 3), tails.reshape(B, 3), deform


def weighted_bones(arm_obj):
    """(B,) whether any mesh that an Armature modifier deforms by this armature gives the bone's
    vertex group a weight; None when no mesh is skinned to it."""
    import bpy

    index = {b.name: i for i, b in enumerate(arm_obj.data.bones)}
    meshes = [
        o
        for o in bpy.data.objects
        if o.type == "MESH" and any(m.type == "ARMATURE" and m.object == arm_obj for m in o.modifiers)
    ]
    if not meshes:
        return None
    out = np.zeros(len(index), dtype=bool)
    for o in meshes:
        bone_of = {g.index: index[g.name] for g in o.vertex_groups if g.name in index}
        for v in o.data.vertices:
            for g in v.groups:
                if g.weight > 0 and g.group in bone_of:
                    out[bone_of[g.group]] = True
    return out


def detect(arm_obj, manual=None) -> Mapping:
    """The role of every bone of an armature object, with what was found and what is missing.

    manual: role -> bone name(s); when omitted, the armature data's `ridealong_roles` ID
    property is used if present. Either way a manual map replaces the automatic one. Else a
    known family (exact names) is used when it finds every role, and otherwise the general
    mapper (humanoid.guess: names as words, the tree, the rest pose), which refuses an
    implausible guess with a MappingError.
    """
    names, parents, heads, tails, deform = skeleton(arm_obj)
    if not manual:
        manual = arm_obj.data.get(MANUAL_KEY)
        if manual is not None:
            manual = {k: (list(v) if not isinstance(v, str) else v) for k, v in dict(manual).items()}
    if manual:
        done = _finish(names, parse_manual(manual, names, f"the manual role map of {arm_obj.name!r}"), "manual")
        done.decided = "the manual role map"
        return done

    best, best_family = {}, ""
    for family, fam in FAMILIES.items():
        got = _family_roles(names, fam)
        if "pelvis" in got.values() and len(got) > len(best):
            best, best_family = got, family
    family_roles = None
    if best:
        family_roles = [""] * len(names)
        for i, r in best.items():
            family_roles[i] = r
        fam = FAMILIES[best_family]
        for role, extra in fam.get("limb_segments", {}).items():
            for side_name, side in zip(fam["sides"], SIDES):
                for pattern in extra:
                    n = pattern.replace("{S}", side_name)
                    if n in names and not family_roles[names.index(n)]:
                        family_roles[names.index(n)] = role + side
        done = _finish(names, family_roles, best_family)
        if not done.missing:
            done.decided = f"the {best_family} names: every role"
            return done  # the family explains everything
    # The mapper reads the rest pose with Z up and +X the character's left, as the character
    # stands in the world: an importer's armature may hold its bones Y-up under a turned object.
    turn = np.array(arm_obj.matrix_world)[:3, :3]
    turn = turn / np.linalg.norm(turn, axis=0)
    try:
        # The skin is read only if the shape must decide (it costs a pass over every vertex).
        g = humanoid.guess(names, parents, heads @ turn.T, tails @ turn.T, deform, lambda: weighted_bones(arm_obj))
    except MappingError as e:
        if family_roles is not None:
            done = _finish(names, family_roles, best_family)
            done.decided = (
                f"the {best_family} names: {_mapped(done)} of {len(EXPECTED)} roles; the general mapper "
                f"found none it could stand by ({e})"
            )
            return done
        raise
    found = _finish(names, g.roles, "names and tree" if g.how == "names" else "bone tree")
    found.notes = list(g.notes)
    general = f"the general mapper ({found.family}): {_mapped(found)} of {len(EXPECTED)} roles"
    if family_roles is not None:
        fam_done = _finish(names, family_roles, best_family)
        if _mapped(fam_done) >= _mapped(found):  # a family decides only when it maps at least as many
            fam_done.decided = f"the {best_family} names: {_mapped(fam_done)} of {len(EXPECTED)} roles, {general}"
            return fam_done
        found.decided = f"{general}, the {best_family} names only {_mapped(fam_done)}"
        return found
    found.decided = general
    return found


def _mapped(m) -> int:
    """How many of the expected roles a mapping found."""
    return len(EXPECTED) - len(m.missing)


def _finish(names, roles, family) -> Mapping:
    found: dict = {}
    for n, r in zip(names, roles):
        if r:
            found.setdefault(r, []).append(n)
    missing = [r for r in EXPECTED if r not in found]
    return Mapping(roles=roles, family=family, found=found, missing=missing)


_ARM = ("upper_arm", "forearm", "hand")
_LEG = ("thigh", "shin", "foot")


def required_roles(settings) -> list:
    """The roles a bake under these settings cannot do without: the trunk from the pelvis to
    the head, both arms when the hands hold contacts, both legs when the feet do."""
    need = ["pelvis", "spine", "head"]
    if settings.contact_hands:
        need += [r + s for s in SIDES for r in _ARM]
    if settings.contact_feet:
        need += [r + s for s in SIDES for r in _LEG]
    return need


def candidates(arm_obj, mapping, roles, most=3) -> dict:
    """role -> up to `most` unmapped bones whose names read as that role (humanoid's words), the
    nearest the root first: where a user may look to map a missing role by hand."""
    names, parents, *_rest = skeleton(arm_obj)
    depth = []
    for i in range(len(names)):
        d, p = 0, parents[i]
        while p >= 0:
            d, p = d + 1, parents[p]
        depth.append(d)
    out = {}
    for role in roles:
        base, side = (role[:-2], role[-1]) if role.endswith(SIDES) else (role, None)
        hits = []
        for i, n in enumerate(names):
            if mapping.roles[i]:
                continue
            r, s, helper = humanoid.name_role(humanoid.words(n))
            if helper or (r != base and not (base in ("thigh", "shin") and r == "leg")):
                continue
            if side is not None and s != side:
                continue
            hits.append(i)
        out[role] = [names[i] for i in sorted(hits, key=lambda i: (depth[i], i))[:most]]
    return out


def check_complete(arm_obj, mapping, settings):
    """A MappingError naming the roles these settings need that the mapping lacks, with the
    bones that may be them, and how to go on: map them, or bake the partial map on purpose."""
    lacking = [r for r in required_roles(settings) if r not in mapping.found]
    if not lacking:
        return
    cands = candidates(arm_obj, mapping, lacking)
    hints = [f"{r}: {', '.join(repr(b) for b in cands[r])}" for r in lacking if cands[r]]
    raise MappingError(
        f"the {mapping.family} mapping of {arm_obj.name!r} lacks roles the bake needs: {', '.join(lacking)}"
        + (f" (bones that may be them: {'; '.join(hints)})" if hints else " (no bone is named like them)")
        + "; map them by hand (--map ROLE=BONE, or the panel's role list), or bake the partial map on purpose "
        "(--allow-partial, the panel's Allow Partial Map)"
    )
