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

    def needed(self, parent) -> set:
        """Bones whose evaluated pose the bake of the KEYED bones reads: each one, the bone it
        follows, its parent, and the chain of drivers of a parent that moves with the bake
        (parent: bone name -> its parent's name, or None)."""
        out = set()
        for y in self.keyed:
            out.update((y, self.follows[y]))
            p = parent[y]
            while p is not None and p not in out:
                out.add(p)
                if self.status.get(p) != NATURAL:
                    break
                d = self.driver.get(p)
                p = d or None
        return out


def analyse(names, parent, deform, copies, simulated, role_joined=()) -> RigGraph:
    """The statuses of every bone, given for each bone (in the armature's order, parents
    first) its parent's name (or None), whether it deforms, and the bone its last active
    constraint copies the whole transform of (or None); and the names of the simulated bones
    and of those the solver joins to the body by their roles (their parents are sources too)."""
    simulated = set(simulated)
    driver = {}
    copies = {b: (copies.get(b) if copies.get(b) in parent else None) for b in names}
    for b in names:
        driver[b] = copies[b] if copies[b] is not None else parent[b]
    # Sources: what each simulated bone copies, transitively, and the mechanism bone a
    # role-joined simulated bone without its own copy hangs from.
    source = {}
    for x in simulated:
        seen = {x}
        t = copies.get(x)
        if t is None and x in role_joined and parent[x] is not None:
            t = parent[x]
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
                status[b] = KEYED if deform[b] else ATTACHED
                follows[b] = follows[d]
            else:
                status[b] = STILL

    for b in names:
        resolve(b)
    # A deform bone that is a parent of simulated bones is not baked: it would move their
    # parent under the solver's keys.
    ancestors = set()
    for x in simulated:
        p = parent[x]
        while p is not None:
            ancestors.add(p)
            p = parent[p]
    keyed = [b for b in names if status[b] == KEYED and b not in ancestors]
    for b in names:
        if status[b] == KEYED and b in ancestors:
            status[b] = ATTACHED
    return RigGraph(status=status, follows=follows, driver=driver, keyed=keyed)
