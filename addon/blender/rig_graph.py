"""What moves what in an armature: which deform bones must be baked so the mesh follows.

A rig animated through controls drives its deform bones by constraints. A generated Rigify rig:
`DEF-spine.006` copies `ORG-spine.006` (Copy Transforms), which copies the `head` control; the
face hangs off `ORG-face`, a child of `ORG-spine.006`. Baking the simulated `DEF-spine.006`
(keys, its constraints muted) moves the head's mesh, but the face would stay with the authored
`ORG-spine.006`. A game-export rig whose deform hierarchy copies a control hierarchy has the same
problem with its fingers: `DEF-finger` copies `CTRL-finger`, under the authored `CTRL-hand`.

So every bone gets a status from what its pose follows (its `driver`: the target of its last
active constraint that sets the whole transform, else its parent), walked up until something
decides it:

- SIMULATED: a body bone the solver moves.
- NATURAL: follows a moved bone (a finger parented under a simulated hand): it moves along by
  itself and needs no keys.
- KEYED: a deform bone that follows a *source* of a simulated bone (a bone the simulated bone
  copies, or the mechanism bone a role-joined one hangs from) and would stay behind: it is
  baked too, holding its authored pose relative to that simulated bone at every frame.
- ATTACHED: a bone that is not deformed but follows such a source (``ORG-face``): it stays as
  authored; deform bones below it are KEYED.
- STILL: follows nothing that moves (controls, props, the root).
"""

from __future__ import annotations

from dataclasses import dataclass, field

SIMULATED, NATURAL, KEYED, ATTACHED, STILL = "simulated", "natural", "keyed", "attached", "still"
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


@dataclass
class RigGraph:
    """Statuses of the bones of one armature for a set of simulated bones.

    status: bone name -> one of the statuses above. follows: KEYED or ATTACHED bone -> the
    simulated bone it holds its pose to. driver: bone name -> the bone its pose follows (None
    for a root). keyed: the KEYED deform bones, parents before children.
    """

    status: dict
    follows: dict
    driver: dict
    keyed: list = field(default_factory=list)

    def needed(self, bones) -> set:
        """Bones whose evaluated pose the bake of the KEYED bones reads: each one, the bone it
        follows, its parent, and the chain of drivers of a parent that moves with the bake."""
        out = set()
        for y in self.keyed:
            out.update((y, self.follows[y]))
            p = bones[y].parent
            while p is not None and p.name not in out:
                out.add(p.name)
                if self.status.get(p.name) != NATURAL:
                    break
                d = self.driver.get(p.name)
                p = bones[d] if d else None
        return out


def analyse(arm_obj, simulated, role_joined=()) -> RigGraph:
    """The statuses of every bone of arm_obj, given the names of the simulated bones and of
    those the solver joins to the body by their roles (their parents are sources too)."""
    bones, pbones = arm_obj.data.bones, arm_obj.pose.bones
    simulated = set(simulated)
    driver, copies = {}, {}
    for b in bones:
        target, _c = _full_copy_target(pbones[b.name], arm_obj)
        if target is not None and target not in bones:
            target = None
        copies[b.name] = target
        driver[b.name] = target if target is not None else (b.parent.name if b.parent else None)
    # Sources: what each simulated bone copies, transitively, and the mechanism bone a
    # role-joined simulated bone without its own copy hangs from.
    source = {}
    for x in simulated:
        seen = {x}
        t = copies.get(x)
        if t is None and x in role_joined and bones[x].parent is not None:
            t = bones[x].parent.name
        while t is not None and t not in seen and t not in simulated:
            source.setdefault(t, x)
            seen.add(t)
            t = copies.get(t)
    status, follows = {}, {}

    def resolve(name):
        chain = []
        cur = name
        while cur is not None and cur not in status:
            if cur in simulated:
                status[cur] = SIMULATED
                break
            if cur in chain:  # a dependency cycle: nothing moves it
                status[cur] = STILL
                break
            chain.append(cur)
            cur = driver[cur]
        for b in reversed(chain):
            if b in status:
                continue
            d = driver[b]
            ds = status.get(d, STILL) if d is not None else STILL
            if b in source:
                # A source itself is not moved by the bake (the simulated bone's keys replace
                # its effect); bones below it are attached to that simulated bone.
                status[b], follows[b] = ATTACHED, source[b]
            elif ds in (SIMULATED, NATURAL, KEYED):
                status[b] = NATURAL
            elif ds == ATTACHED:
                status[b] = KEYED if bones[b].use_deform else ATTACHED
                follows[b] = follows[d]
            else:
                status[b] = STILL

    for b in bones:
        resolve(b.name)
    # A deform bone that is a parent of simulated bones is not baked: it would move their
    # parent under the solver's keys.
    ancestors = set()
    for x in simulated:
        p = bones[x].parent
        while p is not None:
            ancestors.add(p.name)
            p = p.parent
    keyed = [b.name for b in bones if status[b.name] == KEYED and b.name not in ancestors]
    for b in bones:
        if status[b.name] == KEYED and b.name in ancestors:
            status[b.name] = ATTACHED
    return RigGraph(status=status, follows=follows, driver=driver, keyed=keyed)
