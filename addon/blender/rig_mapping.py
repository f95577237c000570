"""Armature -> body roles: name tables per rig family, a fallback from the bone tree, a manual map.

The manual map lives on the armature data as the ID property ``ridealong_roles`` (role -> bone
name) and wins over everything else. Otherwise each known family is tried and the one that
explains the most roles is kept; if none finds a pelvis, the bone tree itself is read.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..solver.body import ROLES, SIDED_ROLES, SIDES
from ..solver.errors import RidealongError

MANUAL_KEY = "ridealong_roles"


class MappingError(RidealongError):
    """The role map cannot be used: an unknown role, a bone the armature lacks, an implausible
    guess. The message names the role and the bone and says how to map it by hand."""

# Role -> candidate bone names, per family. '{S}' is the side in the family's own spelling.
_LIMBS_RIGIFY = {"clavicle": "shoulder{S}", "upper_arm": "upper_arm{S}", "forearm": "forearm{S}",
                 "hand": "hand{S}", "thigh": "thigh{S}", "shin": "shin{S}", "foot": "foot{S}", "toe": "toe{S}"}
# Mixamo and BVH/CMU skeletons share their limb names.
_LIMBS_LEFT_RIGHT = {"clavicle": "{S}Shoulder", "upper_arm": "{S}Arm", "forearm": "{S}ForeArm",
                     "hand": "{S}Hand", "thigh": "{S}UpLeg", "shin": "{S}Leg", "foot": "{S}Foot",
                     "toe": "{S}ToeBase"}
FAMILIES = {
    "rigify_metarig": {
        "sides": (".L", ".R"),
        "pelvis": ["spine"], "spine": ["spine.001", "spine.002", "spine.003"],
        "neck": ["spine.004", "spine.005"], "head": ["spine.006"],
        "limbs": _LIMBS_RIGIFY,
    },
    "rigify_deform": {
        "sides": (".L", ".R"),
        "pelvis": ["DEF-spine"], "spine": ["DEF-spine.001", "DEF-spine.002", "DEF-spine.003"],
        "neck": ["DEF-spine.004", "DEF-spine.005"], "head": ["DEF-spine.006"],
        "limbs": {k: "DEF-" + v for k, v in _LIMBS_RIGIFY.items()},
        # Rigify splits limb deform bones in two; the second half continues the same role.
        "limb_segments": {"upper_arm": ["DEF-upper_arm{S}.001"], "forearm": ["DEF-forearm{S}.001"],
                          "thigh": ["DEF-thigh{S}.001"], "shin": ["DEF-shin{S}.001"]},
    },
    "mixamo": {
        "sides": ("Left", "Right"), "prefix": True,
        "pelvis": ["Hips"], "spine": ["Spine", "Spine1", "Spine2", "Spine3"],
        "neck": ["Neck", "Neck1"], "head": ["Head"],
        "limbs": _LIMBS_LEFT_RIGHT,
    },
    "unreal": {
        "sides": ("_l", "_r"),
        "pelvis": ["pelvis"], "spine": ["spine_01", "spine_02", "spine_03", "spine_04", "spine_05"],
        "neck": ["neck_01", "neck_02"], "head": ["head"],
        "limbs": {"clavicle": "clavicle{S}", "upper_arm": "upperarm{S}", "forearm": "lowerarm{S}",
                  "hand": "hand{S}", "thigh": "thigh{S}", "shin": "calf{S}", "foot": "foot{S}",
                  "toe": "ball{S}"},
    },
    "bvh_cmu": {
        "sides": ("Left", "Right"),
        "pelvis": ["Hips"], "spine": ["LowerBack", "Spine", "Spine1", "Spine2", "Chest", "Chest2"],
        "neck": ["Neck", "Neck1"], "head": ["Head"],
        "limbs": _LIMBS_LEFT_RIGHT,
    },
}
# Roles a good mapping should have; a missing one is reported (the bake still runs).
EXPECTED = ("pelvis", "spine", "neck", "head") + tuple(r + s for r in SIDED_ROLES for s in SIDES)


@dataclass
class Mapping:
    """roles: one role string per bone ('' = not simulated). family: where it came from.
    found: role -> bone names. missing: expected roles with no bone."""

    roles: list
    family: str
    found: dict = field(default_factory=dict)
    missing: list = field(default_factory=list)

    def summary(self) -> str:
        parts = [f"mapping: {self.family}, {sum(1 for r in self.roles if r)} bones simulated"]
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


def detect(arm_obj, manual=None) -> Mapping:
    """The role of every bone of an armature object, with what was found and what is missing.

    manual: role -> bone name; when omitted, the armature data's `ridealong_roles` ID property
    is used if present. Either way a manual map replaces the automatic one.
    """
    bones = arm_obj.data.bones
    names = [b.name for b in bones]
    if not manual:
        manual = arm_obj.data.get(MANUAL_KEY)
    if manual:
        roles = [""] * len(names)
        for role, bone in dict(manual).items():
            if role not in ROLES:
                raise MappingError(f"the manual role map of {arm_obj.name!r} has unknown role {role!r}")
            if bone not in names:
                raise MappingError(f"the manual role map of {arm_obj.name!r} maps {role!r} to a bone "
                                 f"{bone!r} that the armature does not have")
            roles[names.index(bone)] = role
        return _finish(names, roles, "manual")

    best, best_family = {}, ""
    for family, fam in FAMILIES.items():
        got = _family_roles(names, fam)
        if "pelvis" in got.values() and len(got) > len(best):
            best, best_family = got, family
    if best:
        roles = [""] * len(names)
        for i, r in best.items():
            roles[i] = r
        fam = FAMILIES[best_family]
        for role, extra in fam.get("limb_segments", {}).items():
            for side_name, side in zip(fam["sides"], SIDES):
                for pattern in extra:
                    n = pattern.replace("{S}", side_name)
                    if n in names and not roles[names.index(n)]:
                        roles[names.index(n)] = role + side
        return _finish(names, roles, best_family)
    return _finish(names, _from_tree(bones), "bone tree")


def _finish(names, roles, family) -> Mapping:
    found: dict = {}
    for n, r in zip(names, roles):
        if r:
            found.setdefault(r, []).append(n)
    missing = [r for r in EXPECTED if r not in found]
    return Mapping(roles=roles, family=family, found=found, missing=missing)


_SIDE_PATTERNS = (
    (re.compile(r"(^|[._\-\s:])(l|left)($|[._\-\s\d])|left|\.l$|_l$", re.I), ".L"),
    (re.compile(r"(^|[._\-\s:])(r|right)($|[._\-\s\d])|right|\.r$|_r$", re.I), ".R"),
)


def _side(name: str, x: float) -> str:
    for pat, side in _SIDE_PATTERNS:
        if pat.search(name):
            return side
    return ".L" if x > 0 else ".R"


def _from_tree(bones) -> list:
    """Roles read from the bone tree alone: the pelvis is the first bone from which three
    chains leave (two legs going down, the spine going up); the chest is where the spine splits
    into the neck and two arms. Sides come from the names, else from +X being the left."""
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    roles = [""] * len(names)
    kids = {i: [index[c.name] for c in b.children] for i, b in enumerate(bones)}
    head = np.array([tuple(b.head_local) for b in bones])
    tail = np.array([tuple(b.tail_local) for b in bones])

    def size(i):
        return 1 + sum(size(c) for c in kids[i])

    scale = max(float(np.linalg.norm(tail - head, axis=1).max()), 1e-9)

    def continuing(i):
        """Children that start where bone i ends (a chain goes on through them)."""
        return [c for c in kids[i] if bones[c].use_connect or np.linalg.norm(head[c] - tail[i]) < 1e-3 * scale]

    def chain(i):
        """Follow the biggest continuing child on from bone i."""
        out = [i]
        while continuing(out[-1]):
            out.append(max(continuing(out[-1]), key=size))
        return out

    def branches(i):
        return [c for c in kids[i] if size(c) >= 3]

    pelvis = None
    for i in sorted(range(len(bones)), key=lambda i: (len(_ancestors(bones[i])), i)):
        br = branches(i)
        if len(br) >= 3:
            ups = [c for c in br if tail[chain(c)[-1]][2] > head[i][2]]
            downs = [c for c in br if tail[chain(c)[-1]][2] < head[i][2]]
            if ups and len(downs) >= 2:
                pelvis = i
                break
    if pelvis is None:
        return roles
    roles[pelvis] = "pelvis"
    br = branches(pelvis)
    downs = sorted([c for c in br if tail[chain(c)[-1]][2] < head[pelvis][2]],
                   key=lambda c: -size(c))[:2]
    ups = [c for c in br if c not in downs]
    for leg in downs:
        side = _side(names[leg], head[leg][0])
        for role, b in zip(("thigh", "shin", "foot", "toe"), _limb(leg, continuing, size)):
            roles[b] = role + side
    if not ups:
        return roles
    # Spine: up from the pelvis until a bone with three sizeable branches (the chest).
    b = max(ups, key=size)
    while True:
        br = branches(b)
        if len(br) >= 3 or not kids[b]:
            break
        roles[b] = "spine"
        b = max(kids[b], key=size)
    roles[b] = "spine"
    br = branches(b)
    if len(br) >= 3:
        neck_root = max(br, key=lambda c: tail[chain(c)[-1]][2])
        arms = [c for c in br if c != neck_root][:2]
        neck = chain(neck_root)
        for n in neck[:-1]:
            roles[n] = "neck"
        roles[neck[-1]] = "head"
        if len(neck) == 1:
            roles[neck[0]] = "head"
        for arm in arms:
            side = _side(names[arm], head[arm][0])
            limb = _limb(arm, kids.get, size, continuing)
            parts = ("clavicle", "upper_arm", "forearm", "hand") if len(limb) >= 4 else ("upper_arm", "forearm", "hand")
            for role, bb in zip(parts, limb):
                roles[bb] = role + side
    return roles


def _limb(start, children_of, size, continuing=None) -> list:
    """Bones along a limb, at most four: follow the biggest child, stopping before a split into
    fingers. An arm may start with a clavicle that does not end where the upper arm starts, so
    only the first step may take a child that does not continue the chain."""
    out = [start]
    while len(out) < 4:
        children = children_of(out[-1])
        if not children or len(children) > 2:      # a hand splitting into fingers ends the limb
            break
        if continuing is not None and len(out) > 1:
            children = continuing(out[-1])
            if not children:
                break
        out.append(max(children, key=size))
    return out


def _ancestors(bone) -> list:
    out = []
    p = bone.parent
    while p is not None:
        out.append(p)
        p = p.parent
    return out
