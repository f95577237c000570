"""Map a humanoid skeleton it has never seen: names read as words, the tree, the rest pose.

The way Unity's humanoid avatar and Unreal's IK Rig characterise skeletons: bone names are split
into words (case changes, separators, a ``namespace:`` prefix, digits), each word set suggests
a role and a side, and the tree and the rest pose settle what the names leave open:

- the legs are the paths from the pelvis to the feet, the spine the path from the pelvis to the
  head, cut where the arms leave it (the chest); what lies between the chest and the head is
  the neck, however many bones it has (one, or none);
- every bone on a limb's path gets a role: a named one its own, an unnamed or helper one (a
  Daz twist bone between shoulder and elbow) the role of the bone above it on the path, as the
  second half of a split limb bone; helpers off the path (twist leaves, IK targets, poles,
  props, corrective bones) and fingers and face are left out;
- the pelvis is where the legs and the spine part (Daz's ``hip``, not its ``pelvis``, which
  only carries the thighs);
- sides come from the words (``L``, ``R``, ``Left``, ``Right``, ``l``, ``r`` in any position),
  else from which side of the body the rest pose has the bone.

With no usable names the same shapes are found from the tree and the geometry alone (the
pelvis where two chains go down and one up; the feet the lowest ends; the hands the ends
farthest apart; the head the highest end), and such a guess is checked for plausibility: a
guess that may be wrong is refused (MappingError, naming the role and the bone) rather than
baked.

Pure Python and numpy; the Blender layer hands it arrays.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..solver.errors import RidealongError

SIDES = (".L", ".R")


class MappingError(RidealongError):
    """The role map cannot be used: an unknown role, a bone the armature lacks, an implausible
    guess. The message names the role and the bone and says how to map it by hand."""


HOW = "map the roles by hand (Manual Mapping in the panel, or --map ROLE=BONE on the command line)"

# --- words -------------------------------------------------------------------------------------

_CAMEL = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def words(name: str) -> list[str]:
    """'mixamorig:LeftUpLeg' -> ['left', 'up', 'leg']; 'DEF-upper_arm.L.001' -> ['def', 'upper',
    'arm', 'l', '001']; 'lShldrBend' -> ['l', 'shldr', 'bend']; 'CC_Base_L_Upperarm' ->
    ['cc', 'base', 'l', 'upperarm']."""
    name = name.rsplit(":", 1)[-1]
    out = []
    for part in re.split(r"[\s._\-|]+", name):
        out += [w.lower() for w in _CAMEL.findall(part)]
    return out


# Words that make a bone never a body role (fingers, face, mechanism, props, ends).
_FINGER = {"thumb", "index", "middle", "mid", "ring", "pinky", "pinkie", "little", "finger", "fingers", "digit"}
_CENTRAL = {"spine", "neck", "chest", "back", "torso", "abdomen", "waist"}
_NEVER = {
    "carpal",
    "metacarpal",
    "palm",
    "eye",
    "eyes",
    "jaw",
    "lip",
    "lips",
    "brow",
    "tongue",
    "teeth",
    "tooth",
    "nose",
    "cheek",
    "ear",
    "lid",
    "chin",
    "forehead",
    "mouth",
    "temple",
    "face",
    "hair",
    "breast",
    "boob",
    "butt",
    "belly",
    "ik",
    "pole",
    "target",
    "ctrl",
    "control",
    "mch",
    "org",
    "prop",
    "weapon",
    "gun",
    "null",
    "end",
    "nub",
    "top",
    "tip",
    "sec",
    "adj",
    "jiggle",
    "helper",
    "corrective",
    "pv",
    "vis",
    "wgt",
    "tweak",
    "socket",
    "attach",
    "camera",
    "skirt",
    "cape",
    "tail",
    "wing",
    "bag",
}
# Words of helpers that may sit on a limb's path (they then continue the role above them).
_HELPER = {"twist", "roll", "share", "rot", "part", "tw"}
_LEFT, _RIGHT = {"l", "left", "lft"}, {"r", "right", "rt", "rgt"}

# Role suggested by a word set: checked in order, the first that matches wins.
_ROLE_RULES = (
    ("toe", ({"toe"}, {"toes"}, {"toebase"}, {"ball"}, {"toe", "base"})),
    ("foot", ({"foot"}, {"ankle"}, {"feet"})),
    ("hand", ({"hand"}, {"wrist"})),
    (
        "forearm",
        ({"forearm"}, {"lowerarm"}, {"lower", "arm"}, {"fore", "arm"}, {"elbow"}, {"loarm"}, {"radius"}, {"ulna"}),
    ),
    ("upper_arm", ({"upperarm"}, {"upper", "arm"}, {"uparm"}, {"up", "arm"}, {"shldr"}, {"humerus"}, {"arm"})),
    ("shin", ({"shin"}, {"calf"}, {"lowerleg"}, {"lower", "leg"}, {"knee"}, {"loleg"}, {"tibia"}, {"crus"})),
    ("thigh", ({"thigh"}, {"upleg"}, {"up", "leg"}, {"upperleg"}, {"upper", "leg"}, {"femur"})),
    ("clavicle", ({"clavicle"}, {"collar"}, {"collarbone"}, {"clav"}, {"shoulder"})),
    ("head", ({"head"},)),
    ("neck", ({"neck"},)),
    (
        "spine",
        (
            {"spine"},
            {"abdomen"},
            {"waist"},
            {"chest"},
            {"upperchest"},
            {"torso"},
            {"back"},
            {"lowerback"},
            {"stomach"},
            {"thorax"},
            {"ribcage"},
            {"belly"},
        ),
    ),
    ("pelvis", ({"hips"}, {"hip"}, {"pelvis"}, {"cog"})),
)
_LEG_ALONE = "leg"  # 'LeftLeg' is a shin next to an 'UpLeg', else a thigh


@dataclass
class Guess:
    """roles: one role string per bone ('' = not simulated). how: 'names' when the names and
    the tree agree, 'tree' when the shape alone decided. notes: what was left out and why."""

    roles: list
    how: str
    notes: list = field(default_factory=list)


def _is_palm(ws) -> bool:
    """A bone named for the palm alone: no number, no finger ('Palm.L', not 'palm.01.L')."""
    s = set(ws)
    return "palm" in s and not s & _FINGER and not any(w.isdigit() for w in ws)


def name_role(ws):
    """(role or None, side or None, helper) from a bone's words."""
    s = set(ws)
    sides = ["L" if w in _LEFT else "R" for w in ws if w in _LEFT or w in _RIGHT]
    side = sides[-1] if sides else None  # 'l1r': the last side word wins
    # A one-letter side glued to a word: 'lShldrBend', 'rForearm' come out as ['l', ...].
    helper = bool(s & _HELPER)
    if s & _NEVER or (s & _FINGER and not s & _CENTRAL):
        return None, side, helper
    for role, sets in _ROLE_RULES:
        if any(req <= s for req in sets):
            return role, side, helper
    if _LEG_ALONE in s:
        return "leg", side, helper
    return None, side, helper


class _Tree:
    """The skeleton as index arrays: parents, children, rest heads and tails."""

    def __init__(self, names, parents, heads, tails):
        self.names = list(names)
        self.parents = list(parents)
        self.heads = np.asarray(heads, float)
        self.tails = np.asarray(tails, float)
        self.kids = [[] for _ in self.names]
        for i, p in enumerate(self.parents):
            if p >= 0:
                self.kids[p].append(i)
        self.depth = [0] * len(self.names)
        for i in self._order():
            p = self.parents[i]
            self.depth[i] = self.depth[p] + 1 if p >= 0 else 0
        # How long each bone is as the skeleton shows it: to the farthest of its children's
        # heads, or its own length (a leaf's, or a tail past them). An importer's guessed tail
        # (a glTF bone 1 mm long) says nothing; where its children start does.
        self.reach = np.linalg.norm(self.tails - self.heads, axis=1)
        for i, cs in enumerate(self.kids):
            for c in cs:
                self.reach[i] = max(self.reach[i], float(np.linalg.norm(self.heads[c] - self.heads[i])))

    def _order(self):
        out, stack = [], [i for i, p in enumerate(self.parents) if p < 0][::-1]
        while stack:
            b = stack.pop()
            out.append(b)
            stack.extend(self.kids[b][::-1])
        return out

    def ancestors(self, i):
        out = []
        p = self.parents[i]
        while p >= 0:
            out.append(p)
            p = self.parents[p]
        return out

    def path(self, top, bottom):
        """Bones from top down to bottom (both included), or None if top is not above bottom."""
        chain = [bottom]
        while chain[-1] != top:
            p = self.parents[chain[-1]]
            if p < 0:
                return None
            chain.append(p)
        return chain[::-1]

    def lca(self, bones):
        common = None
        for b in bones:
            line = [b] + self.ancestors(b)
            common = line if common is None else [x for x in common if x in set(line)]
        return common[0] if common else -1

    def descendants(self, i):
        out, stack = [], list(self.kids[i])
        while stack:
            b = stack.pop()
            out.append(b)
            stack.extend(self.kids[b])
        return out


def guess(names, parents, heads, tails, deform=None, weighted=None) -> Guess:
    """Roles for every bone of a humanoid skeleton (rest heads and tails in armature space).
    deform: (B,) use_deform flags; when the rig has both deform and other bones (a generated or
    game rig with controls), only deform bones get roles. weighted: (B,) whether the rig's skin
    has weights for each bone (None: no skin), or a function giving that, called only when the
    shape must decide; from the shape alone, a chain end with no weights
    below it (an IK target, a pole, a socket, even one marked deform) is not taken for a hand,
    a foot or the head. Raises MappingError when no pelvis, legs and spine can be found, or when
    a guess from the shape alone is implausible."""
    tree = _Tree(names, parents, heads, tails)
    B = len(names)
    notes = []
    ws = [words(n) for n in names]
    parsed = [name_role(w) for w in ws]
    # A side with no hand or wrist by name: its palm is the hand (game packs name the hand Palm;
    # Rigify's numbered palms, the metacarpals under a hand, stay out).
    palms = set()
    for side in "LR":
        if not any(r == "hand" and s == side for r, s, _h in parsed):
            for i, w in enumerate(ws):
                if _is_palm(w) and parsed[i][1] == side:
                    parsed[i] = ("hand", side, parsed[i][2])
                    palms.add(i)
    usable = np.ones(B, dtype=bool)
    if deform is not None:
        deform = np.asarray(deform, dtype=bool)
        if deform.sum() >= 10 and not deform.all():
            usable &= deform
    for i, w in enumerate(ws):
        s = set(w)
        if i not in palms and (s & _NEVER or (s & _FINGER and not s & _CENTRAL)):
            usable[i] = False
    named = {}
    for i, (role, side, helper) in enumerate(parsed):
        if usable[i] and role and not helper:
            named.setdefault((role, side), []).append(i)
    by_names = _from_names(tree, parsed, named, usable, notes)
    if by_names is not None:
        return Guess(by_names, "names", notes)
    roles = _from_shape(tree, usable, parsed, notes, weighted() if callable(weighted) else weighted)
    return Guess(roles, "tree", notes)


# --- from names ----------------------------------------------------------------------------


def _pick(tree, cands, highest=True):
    """Of candidate bones, the one nearest the root (or the deepest)."""
    if not cands:
        return None
    return min(cands, key=lambda i: (tree.depth[i] if highest else -tree.depth[i], i))


def _from_names(tree, parsed, named, usable, notes):
    """Roles from the names with the tree, or None if the names do not give legs, a spine and
    a head to go by (the shape then decides)."""
    thighs = {s: _pick(tree, named.get(("thigh", s), [])) for s in "LR"}
    if not all(thighs.values()):
        # 'LeftLeg' alone is a thigh when no 'UpLeg' exists on that side.
        for s in "LR":
            if thighs[s] is None:
                thighs[s] = _pick(tree, named.get(("leg", s), []))
    feet = {s: _pick(tree, named.get(("foot", s), [])) for s in "LR"}
    heads = named.get(("head", None), [])
    head = _pick(tree, heads)
    if not all(thighs.values()) or not all(feet.values()) or head is None:
        return None
    parting = tree.lca([thighs["L"], thighs["R"], head])
    if parting < 0:
        return None
    # The pelvis may hang under a root (or 'Armature') bone; that root is not simulated. The
    # bone the legs and the spine part at is the pelvis, unless it has no pelvis name and the
    # first bone on its way to the head has one (a game pack's 'Body', which carries the legs,
    # and the 'Hips' under it): that one is the pelvis, the legs join it by their role, and
    # the parting bone rides along unsimulated.
    pelvis = parting
    up = tree.path(parting, head)
    if parsed[parting][0] != "pelvis" and len(up) > 2 and parsed[up[1]][0] == "pelvis" and usable[up[1]]:
        pelvis = up[1]
        notes.append(f"{tree.names[pelvis]!r} is the pelvis by its name; {tree.names[parting]!r} above it rides along")
    roles = [""] * len(tree.names)
    roles[pelvis] = "pelvis"
    # Legs: the path below the parting bone to each foot, then on to the toe.
    for s in "LR":
        path = tree.path(parting, feet[s])
        if path is None:
            # An IK-style leg: the foot hangs from a root or a control, not from the shin.
            if parting not in tree.ancestors(thighs[s]):
                raise MappingError(
                    f"the foot {tree.names[feet[s]]!r} does not hang from the pelvis {tree.names[pelvis]!r}; {HOW}"
                )
            _detached_end(tree, roles, thighs[s], feet[s], parsed, usable, s, ("thigh", "shin"), "foot", notes)
        else:
            leg = path[1:]
            start = leg.index(thighs[s]) if thighs[s] in leg else 0
            _assign_chain(tree, roles, leg[start:], parsed, usable, s, ("thigh", "shin", "foot"), notes)
        toes = [t for t in named.get(("toe", s), []) if feet[s] in tree.ancestors(t)]
        toe = _pick(tree, toes)
        if toe is not None:
            for b in tree.path(feet[s], toe)[1:]:
                if usable[b]:
                    roles[b] = "toe" + "." + s
    # Spine, neck, head: the path from the pelvis to the head, cut at the chest (where the arms
    # leave it).
    spine_path = tree.path(pelvis, head)[1:]
    # A hand hangs from the pelvis, or (IK-style) from a root or a control.
    hands = {
        s: _pick(tree, [h for h in named.get(("hand", s), []) if pelvis in tree.ancestors(h)])
        or _pick(tree, named.get(("hand", s), []))
        for s in "LR"
    }
    arm_roots = {}
    for s in "LR":
        for role in ("clavicle", "upper_arm"):
            c = _pick(tree, [b for b in named.get((role, s), []) if pelvis in tree.ancestors(b)])
            if c is not None:
                arm_roots[s] = c
                break
        if s not in arm_roots and hands[s] is not None and pelvis in tree.ancestors(hands[s]):
            arm_roots[s] = hands[s]
    chest = None
    if len(arm_roots) == 2:
        chest = tree.lca([arm_roots["L"], arm_roots["R"], head])
    if chest is None or chest not in spine_path:
        chest = spine_path[-2] if len(spine_path) >= 2 else None
    upto = spine_path.index(chest) + 1 if chest is not None else len(spine_path) - 1
    for b in spine_path[:upto]:
        if usable[b]:
            roles[b] = "spine"
    for b in spine_path[upto:-1]:
        if usable[b]:
            roles[b] = "neck"
    roles[head] = "head"
    # Arms: the path from the chest to each hand.
    for s in "LR":
        if hands[s] is None or chest is None:
            continue
        path = tree.path(chest, hands[s])
        if path is None:
            top = arm_roots.get(s)
            if top is None or top == hands[s] or chest not in tree.ancestors(top):
                raise MappingError(
                    f"the hand {tree.names[hands[s]]!r} does not hang from the chest {tree.names[chest]!r}; {HOW}"
                )
            parts = ("clavicle", "upper_arm", "forearm") if parsed[top][0] == "clavicle" else ("upper_arm", "forearm")
            _detached_end(tree, roles, top, hands[s], parsed, usable, s, parts, "hand", notes)
            continue
        arm = path[1:]
        parts = ("clavicle", "upper_arm", "forearm", "hand")
        if not any(parsed[b][0] == "clavicle" for b in arm):
            parts = ("upper_arm", "forearm", "hand")
        _assign_chain(tree, roles, arm, parsed, usable, s, parts, notes)
    _check_sides(tree, roles, parsed)
    for i, (role, _side, helper) in enumerate(parsed):
        if role and not roles[i] and usable[i] and helper:
            notes.append(f"{tree.names[i]!r} left out: a helper off the limb's path")
    return roles


def _detached_end(tree, roles, top, end, parsed, usable, side, parts, end_role, notes):
    """An IK-style limb: its hand or foot (`end`) hangs from a root or a control, not from the
    limb. The limb is the chain below `top` (each bone's usable child that reaches farthest),
    given `parts`; `end` takes `end_role` when the rest pose puts its head where that chain ends
    (within a quarter of the chain's last bone), and the body joins it there by its role."""
    chain = [top]
    while True:
        kids = [c for c in tree.kids[chain[-1]] if usable[c] and not parsed[c][2]]
        if not kids:
            break
        chain.append(max(kids, key=lambda c: (_subtree_reach(tree, c), -c)))
    chain = [b for b in chain if usable[b]]
    last = chain[-1]
    tip = _tip(tree, last)
    near = np.linalg.norm(tree.heads[end] - tip) <= 0.25 * tree.reach[last]
    if not near and len(chain) >= len(parts) and len(chain) >= 2:
        near = _ends_at_detached(tree, chain[-2], last, end)
    if len(chain) < len(parts) or not near:
        raise MappingError(
            f"the {end_role} {tree.names[end]!r} does not hang from the {parts[-1]} {tree.names[last]!r} "
            f"and does not start where it ends; {HOW}"
        )
    _assign_chain(tree, roles, chain, parsed, usable, side, parts, notes)
    roles[end] = end_role + "." + side
    notes.append(f"{tree.names[end]!r} ({end_role}.{side}) hangs elsewhere: joined where {tree.names[last]!r} ends")


# A leaf limb bone whose tail is this share of the limb bone above it, or less, has a guessed
# tail (an importer's, 3 mm on a knight's shin at x100): where it ends is not where its tail is.
_GUESSED_LEAF = 0.25
# ... it ends where the detached hand or foot starts when that start is about a limb bone's
# length from its head (this share of the bone above it, either way) ...
_LIMB_LENGTH = (0.6, 1.6)
# ... within a bend an elbow or a knee can make (degrees from straight).
_LIMB_BEND = 150.0


def _ends_at_detached(tree, upper, last, end):
    """Whether the leaf limb bone `last` (a shin, a forearm), under `upper` (its thigh, its
    upper arm), has a guessed tail and ends where the detached hand or foot `end` starts: its
    tail far shorter than `upper`, and the start of `end` at about a limb bone's length from
    its head, bent from `upper`'s line by no more than a knee or an elbow bends."""
    if tree.kids[last] or tree.reach[last] > _GUESSED_LEAF * tree.reach[upper]:
        return False
    along = tree.heads[last] - tree.heads[upper]
    to_end = tree.heads[end] - tree.heads[last]
    d, u = float(np.linalg.norm(to_end)), float(np.linalg.norm(along))
    if u <= 0.0 or not (_LIMB_LENGTH[0] * u <= d <= _LIMB_LENGTH[1] * u):
        return False
    bend = math.degrees(math.acos(float(np.clip(np.dot(along, to_end) / (u * d), -1.0, 1.0))))
    return bend <= _LIMB_BEND


def _subtree_reach(tree, b):
    """The farthest a joint below bone b lies from its head."""
    return max(float(np.linalg.norm(tree.heads[d] - tree.heads[b])) for d in [b, *tree.descendants(b)])


def _assign_chain(tree, roles, chain, parsed, usable, side, parts, notes):
    """Give the bones of a limb path their roles, in the order `parts`: a bone named for a
    later part starts it; an unnamed or helper bone continues the part above it. Without names
    along the path, its bones take the parts in order (the last part on the last bone)."""
    suffix = "." + side
    named = [parsed[b][0] if not parsed[b][2] else None for b in chain]
    # 'Leg' alone on a leg path is the shin when a thigh is named above it.
    named = [
        "shin" if r == "leg" and "thigh" in named[:k] else "thigh" if r == "leg" else r for k, r in enumerate(named)
    ]
    current = None
    for k, b in enumerate(chain):
        r = named[k]
        if r in parts and (current is None or parts.index(r) >= parts.index(current)):
            current = r
        elif current is None:
            current = parts[0]
        elif r is None and k == len(chain) - 1:
            current = parts[-1]
        if not usable[b]:
            notes.append(f"{tree.names[b]!r} on the {parts[0]} path left out (not a deform bone)")
            continue
        if r is None and parsed[b][2] and k == len(chain) - 1:
            continue
        roles[b] = current + suffix
    # The last bone of the path is the last part (a hand, a foot).
    if chain and usable[chain[-1]]:
        roles[chain[-1]] = parts[-1] + suffix


def _check_sides(tree, roles, parsed):
    """A bone named for one side must not get the other side's role."""
    for i, r in enumerate(roles):
        side = parsed[i][1]
        if r.endswith(SIDES) and side and r[-1] != side:
            raise MappingError(
                f"bone {tree.names[i]!r} is named for the {'left' if side == 'L' else 'right'} "
                f"side but the tree makes it {r!r}; {HOW}"
            )


# --- from the shape alone -------------------------------------------------------------------


def _from_shape(tree, usable, parsed, notes, weighted=None):
    """Roles from the tree and the rest pose alone, checked for plausibility: the head is the
    highest chain end, the feet the lowest ends on either side of it, the hands the ends
    farthest out on either side; the pelvis is where the feet's and the head's chains meet,
    the chest where the hands' and the head's do."""
    B = len(tree.names)
    if weighted is not None and np.asarray(weighted).sum() < 5:
        weighted = None
    tree, joined = _rejoined(tree, usable, weighted)
    ends = [i for i in range(B) if usable[i] and not any(usable[c] for c in tree.descendants(i))]
    if weighted is not None:
        skinned = [e for e in ends if weighted[e] or any(weighted[d] for d in tree.descendants(e))]
        if len(skinned) >= 5:
            ends = skinned
    if len(ends) < 5:
        raise MappingError(f"the skeleton has fewer than five chain ends (two feet, two hands and a head); {HOW}")
    top = np.maximum(tree.heads[:, 2], tree.tails[:, 2])
    low = np.minimum(tree.heads[:, 2], tree.tails[:, 2])
    x = tree.tails[:, 0]
    # The head is the highest end near the body's middle (a rest pose may raise the hands higher).
    middle = float(np.median(tree.heads[usable, 0]))
    near = [e for e in ends if abs(x[e] - middle) < 0.25 * float(top.max() - low.min())] or ends
    head = max(near, key=lambda d: (top[d], -d))
    mid = tree.heads[head][0]
    side_of = {e: ("L" if x[e] > mid else "R") for e in ends if abs(x[e] - mid) > 1e-6}
    feet = {}
    for s in "LR":
        cands = [e for e in ends if side_of.get(e) == s]
        if not cands:
            raise MappingError(f"found no chain end on the {'left' if s == 'L' else 'right'} side for a foot; {HOW}")
        feet[s] = min(cands, key=lambda d: (round(float(low[d]), 4), -tree.depth[d], d))
    pelvis = tree.lca([feet["L"], feet["R"], head])
    legs_split = tree.lca([feet["L"], feet["R"]])
    if pelvis < 0 or not usable[pelvis]:
        raise MappingError(f"the feet and the head hang from no common bone; {HOW}")
    in_legs = set()
    for s in "LR":
        branch = tree.path(legs_split, feet[s])[1]  # the leg's first bone
        in_legs |= {branch, *tree.descendants(branch)}
    spine_path = tree.path(pelvis, head)[1:]
    hands = {}
    for s in "LR":
        cands = [
            e for e in ends if side_of.get(e) == s and e not in in_legs and e != head and pelvis in tree.ancestors(e)
        ]
        if not cands:
            raise MappingError(f"found no arm on the {'left' if s == 'L' else 'right'} side; {HOW}")
        # Of the ends well out to that side (not a face's), the farthest along the tree from the
        # pelvis: a twist leaf off the upper arm may stick out farther than the hand of an arm
        # that hangs.
        out = max(abs(x[d] - mid) for d in cands)
        cands = [d for d in cands if abs(x[d] - mid) >= 0.5 * out]
        hands[s] = max(cands, key=lambda d: (round(_along(tree, pelvis, d), 6), abs(x[d] - mid), -d))
    chest = tree.lca([hands["L"], hands["R"], head])
    if chest not in spine_path:
        raise MappingError("the arms do not leave the spine below the head; " + HOW)
    roles = [""] * B
    roles[pelvis] = "pelvis"
    upto = spine_path.index(chest) + 1
    for b in spine_path[:upto]:
        if usable[b]:
            roles[b] = "spine"
    # The head chain: its last bone is the head, the bones between the chest and it the neck.
    # A short leaf on top of the head is an end bone, not the head.
    head_chain = spine_path[upto:]
    # A bone that starts where its parent starts, not where it ends, is carried by it (the
    # metarig's face bone, at the head's pivot): the chain ends at that parent.
    for k, b in enumerate(head_chain[1:], start=1):
        p = head_chain[k - 1]
        if np.linalg.norm(tree.heads[b] - tree.heads[p]) < 0.1 * tree.reach[p]:
            head_chain = head_chain[:k]
            break
    # The head is where the chain above the chest branches (into a jaw, eyes, a face), not the
    # highest of those branches (an eyelid).
    branched = False
    for k, b in enumerate(head_chain):
        if sum(1 for c in tree.kids[b] if usable[c]) >= 2:
            head_chain, branched = head_chain[: k + 1], True
            break
    if not head_chain:
        raise MappingError("found no head above the chest; " + HOW)
    if (
        not branched
        and len(head_chain) >= 2
        and np.linalg.norm(tree.tails[head_chain[-1]] - tree.heads[head_chain[-1]])
        < 0.35 * np.linalg.norm(tree.tails[head_chain[-2]] - tree.heads[head_chain[-2]])
    ):
        head_chain = head_chain[:-1]
    for b in head_chain[:-1]:
        if usable[b]:
            roles[b] = "neck"
    roles[head_chain[-1]] = "head"

    def cut(chain):
        """A limb path ends where it splits (a hand into fingers, a foot into toes)."""
        for k, b in enumerate(chain[2:], start=2):
            if sum(1 for c in tree.kids[b] if usable[c]) >= 2:
                return chain[: k + 1]
        return chain

    arms_split = tree.lca([hands["L"], hands["R"]])
    for s in "LR":
        leg = [b for b in tree.path(legs_split, feet[s])[1:] if usable[b]]
        _geometric_limb(tree, roles, cut(leg), s, ("thigh", "shin", "foot", "toe"))
        arm = [b for b in tree.path(arms_split, hands[s])[1:] if usable[b]]
        _geometric_limb(tree, roles, cut(arm), s, ("clavicle", "upper_arm", "forearm", "hand"))
    _check_plausible(tree, roles)
    notes.append("mapped from the bone tree and the rest pose alone (no names to go by)")
    for d, t in joined.items():
        if roles[d]:
            notes.append(f"{tree.names[d]!r} ({roles[d]}) hangs elsewhere: joined where {tree.names[t]!r} ends")
    return roles


def _tip(tree, b, but=None):
    """Where bone b ends as the skeleton shows it: its tail or its farthest child's head (not
    counting the child `but`)."""
    return max(
        [tree.tails[b]] + [tree.heads[c] for c in tree.kids[b] if c != but],
        key=lambda p: float(np.linalg.norm(p - tree.heads[b])),
    )


def _rejoined(tree, usable, weighted):
    """The tree with IK-style hands and feet joined where their limbs end, and {bone: the bone
    it now hangs from}. A bone hangs elsewhere when it starts where a chain of the body ends
    (within a quarter of that end bone's reach) and far from the body bone above it (controls in
    between do not count). Body bones are the usable ones, and where the skin tells, those it
    weights; a chain end counts when it or a bone below it is weighted. Two such bones at one
    chain end that the skin does not tell apart (a foot and its IK target) are refused."""
    B = len(tree.names)
    below = [[b, *tree.descendants(b)] for b in range(B)]
    skinned = np.asarray(usable, dtype=bool) & (True if weighted is None else np.asarray(weighted, dtype=bool))
    ends = [
        t
        for t in range(B)
        if usable[t] and any(skinned[b] for b in below[t]) and not any(usable[c] for c in tree.kids[t])
    ]
    tips = {t: _tip(tree, t) for t in ends}
    wanted = {}
    for d in range(B):
        if not skinned[d]:
            continue
        anchor = next((a for a in tree.ancestors(d) if skinned[a]), None)
        own = np.inf
        if anchor is not None:
            ends_of_anchor = (tree.heads[anchor], _tip(tree, anchor, but=tree.path(anchor, d)[1]))
            own = min(float(np.linalg.norm(tree.heads[d] - p)) for p in ends_of_anchor)
        best = None
        for t in ends:
            if t == d or t in below[d] or d in below[t]:
                continue
            gap = float(np.linalg.norm(tree.heads[d] - tips[t]))
            near = gap <= 0.25 * tree.reach[t] and own > max(4 * gap, 0.25 * tree.reach[t])
            if near and (best is None or gap < best[0]):
                best = (gap, t)
        if best is not None:
            wanted.setdefault(best[1], []).append(d)
    joined = {}
    for t, ds in wanted.items():
        if len(ds) > 1:
            listed = ", ".join(repr(tree.names[d]) for d in ds)
            raise MappingError(
                f"bones {listed} all start where {tree.names[t]!r} ends and the skin does not tell "
                f"which of them the limb goes on to; {HOW}"
            )
        joined[ds[0]] = t
    if not joined:
        return tree, joined
    parents = list(tree.parents)
    for d, t in joined.items():
        parents[d] = t
    return _Tree(tree.names, parents, tree.heads, tree.tails), joined


def _along(tree, top, end):
    """How far bone `end` reaches from `top` along the tree: the joints' distances down the path
    between them, and the end's own reach."""
    path = tree.path(top, end)
    return sum(float(np.linalg.norm(tree.heads[b] - tree.heads[a])) for a, b in zip(path, path[1:])) + float(
        tree.reach[end]
    )


def _geometric_limb(tree, roles, chain, side, parts):
    """Roles along a limb found from the shape. An arm: a clavicle first when there are four
    bones or more, the hand last; a leg: the foot (and the toe after it, with four bones or
    more) last. The bones between are the upper and the lower limb, split where half of
    their length is reached (split halves and twist bones go with their part)."""
    suffix = "." + side
    n = len(chain)
    names = [None] * n
    if parts[0] == "clavicle":
        names[-1] = "hand"
        mid = list(range(1, n - 1)) if n >= 4 else list(range(0, n - 1))
        if n >= 4:
            names[0] = "clavicle"
        upper, lower = "upper_arm", "forearm"
    else:
        if n >= 4:
            names[-2], names[-1] = "foot", "toe"
            mid = list(range(0, n - 2))
        else:
            names[-1] = "foot"
            mid = list(range(0, n - 1))
        upper, lower = "thigh", "shin"
    lengths = [float(tree.reach[chain[k]]) for k in mid]
    total, run = sum(lengths), 0.0
    for k, L in zip(mid, lengths):
        names[k] = upper if run + L / 2 < total / 2 or len(mid) == 1 else lower
        run += L
    for b, r in zip(chain, names):
        roles[b] = r + suffix


def _check_plausible(tree, roles):
    """Refuse a guess from the shape that a person's body would not have."""
    found = {}
    for i, r in enumerate(roles):
        if r:
            found.setdefault(r, []).append(i)

    def span(role_list):
        bones = [b for r in role_list for b in found.get(r, [])]
        return sum(tree.reach[b] for b in bones)

    spine = span(["spine", "neck"])
    for s in SIDES:
        arm = span(["upper_arm" + s, "forearm" + s])
        if arm < 0.6 * spine:
            who = found.get("upper_arm" + s, found.get("forearm" + s, [-1]))[0]
            raise MappingError(
                f"the guessed upper_arm{s} ({tree.names[who]!r}) and forearm{s} are "
                f"{arm:.2f} long against a spine of {spine:.2f}: too short for an arm, "
                f"so the guess is not trusted; {HOW}"
            )
        leg = span(["thigh" + s, "shin" + s])
        if leg < 0.6 * spine:
            who = found.get("thigh" + s, [-1])[0]
            raise MappingError(
                f"the guessed thigh{s} ({tree.names[who]!r}) and shin{s} are {leg:.2f} long "
                f"against a spine of {spine:.2f}: too short for a leg, so the guess is not "
                f"trusted; {HOW}"
            )
    pelvis = found["pelvis"][0]
    head = found.get("head", [pelvis])[0]
    up = tree.heads[head] - tree.heads[pelvis]
    for s in SIDES:
        for b in found.get("upper_arm" + s, [])[:1]:
            if (tree.heads[b] - tree.heads[pelvis]) @ up < 0.3 * (up @ up):
                raise MappingError(f"the guessed upper_arm{s} {tree.names[b]!r} starts below the chest; {HOW}")
