"""The static body model: particles, segments, rigid clusters, roles, masses and contacts.

A `Body` is built once from the rest skeleton (arrays in the armature's rest space, metres)
and never changes during a bake. Bones without a body role (fingers, face, twist bones) are not
simulated: they keep their authored local transforms and ride on their parent.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from .errors import BodyError

SIDES = (".L", ".R")
# Body roles. Roles without a side may be given to several bones (a spine of any length).
CENTRAL_ROLES = ("pelvis", "spine", "neck", "head")
SIDED_ROLES = ("clavicle", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe")
ROLES = CENTRAL_ROLES + tuple(r + s for r in SIDED_ROLES for s in SIDES)

REGIONS = ("pelvis", "spine", "neck_head", "arms", "legs")
# The settings region of every base role (its stiffness, its collision radius).
REGION_OF = {
    "pelvis": "pelvis",
    "spine": "spine",
    "clavicle": "spine",
    "neck": "neck_head",
    "head": "neck_head",
    "upper_arm": "arms",
    "forearm": "arms",
    "hand": "arms",
    "thigh": "legs",
    "shin": "legs",
    "foot": "legs",
    "toe": "legs",
}

# de Leva (1996) segment mass fractions of the whole body; the trunk includes the clavicles,
# the foot includes the toes. Each side for limbs. Sums to 1.
DE_LEVA = {
    "head_neck": 0.069,
    "trunk": 0.435,
    "upper_arm": 0.027,
    "forearm": 0.016,
    "hand": 0.006,
    "thigh": 0.142,
    "shin": 0.043,
    "foot": 0.014,
}
_MASS_GROUP = {
    "pelvis": "trunk",
    "spine": "trunk",
    "clavicle": "trunk",
    "neck": "head_neck",
    "head": "head_neck",
    "upper_arm": "upper_arm",
    "forearm": "forearm",
    "hand": "hand",
    "thigh": "thigh",
    "shin": "shin",
    "foot": "foot",
    "toe": "foot",
}
# A leaf tail (a particle no bone starts at) carries this share of its bone's mass.
LEAF_SHARE = 0.1

HINGE_ROLES = ("forearm", "shin")


def base_role(role: str) -> str:
    """'upper_arm.L' -> 'upper_arm'."""
    for s in SIDES:
        if role.endswith(s):
            return role[: -len(s)]
    return role


def side_of(role: str) -> str:
    for s in SIDES:
        if role.endswith(s):
            return s
    return ""


@dataclass(frozen=True, eq=False)
class Unit:
    """One simulated bone as a rigid unit of particles.

    head: particle at the bone's head (its joint to the parent unit).
    points: child points, tail first, then heads of disconnected simulated children.
    A unit with one point is a segment; with more, a rigid cluster (the talk's closed loops).
    """

    bone: int
    head: int
    points: tuple[int, ...]
    parent: int  # parent unit index, -1 for the root unit
    kind: str  # "root", "hinge" or "cone"
    limit_group: str  # which cone setting applies: spine, neck, limb, extremity


@dataclass(frozen=True, eq=False)
class Body:
    """Static model of the rider.

    names: (B,) bone names. parents: (B,) int, -1 for roots.
    rest: (B, 4, 4) rest matrices in armature space (Blender's Bone.matrix_local), metres.
    lengths: (B,) rest lengths, metres. roles: (B,) role strings, '' for unsimulated bones.
    order: (B,) bone indices with parents first.
    sim_bones: (S,) simulated bones in the solver's tree order (the pelvis first, parents before
    children). sim_parent: (B,) the parent in the solver's tree: the nearest simulated Blender
    ancestor, or, for a simulated bone with none (role_parented), the body part its role hangs
    from. motion_parent: (B,) the bone each bone moves with: sim_parent where role_parented,
    else the Blender parent.
    head_particle, tail_particle: (B,) particle indices, -1 for unsimulated bones.
    rest_points: (P, 3) particle rest positions in armature space, metres.
    units: one Unit per simulated bone, parents first. unit_of_bone: (B,) unit index or -1.
    root_particle: the particle at the head of the root simulated bone (the pelvis).
    particle_region: (P,) index into REGIONS. particle_mass: (P,) fraction of the body mass.
    bone_mass: (B,) fraction of the body mass per simulated bone (0 for others).
    contacts: role group ('hand.L', 'foot.R', 'pelvis') -> particle indices.
    tail_offset: (B, 3) where each simulated bone's tail particle is in the bone's rest frame,
    metres: (0, length, 0), except where `carries` (B,) says the tail says nothing of the bone
    (importers guess glTF and BVH tails): a bone whose simulated children all start at one point
    that its tail stops well short of or goes well past ends at that point instead, and a leaf
    far shorter than its parent ends farther along its own axis (see _carried_tails).
    """

    names: tuple
    parents: np.ndarray
    rest: np.ndarray
    lengths: np.ndarray
    roles: tuple
    order: np.ndarray
    sim_bones: np.ndarray
    sim_parent: np.ndarray
    role_parented: np.ndarray
    motion_parent: np.ndarray
    head_particle: np.ndarray
    tail_particle: np.ndarray
    rest_points: np.ndarray
    units: tuple
    unit_of_bone: np.ndarray
    root_particle: int
    particle_region: np.ndarray
    particle_mass: np.ndarray
    bone_mass: np.ndarray
    contacts: dict
    tail_offset: np.ndarray
    carries: np.ndarray

    @property
    def n_bones(self) -> int:
        return len(self.names)

    @property
    def n_particles(self) -> int:
        return len(self.rest_points)

    @cached_property
    def size(self) -> float:
        """The body stretched out, metres: the longest path between two joints through the
        skeleton (toe to head, or fingertip to fingertip), whatever the pose. It bounds how far
        a joint may get from its goal."""
        nbr: dict[int, list] = {}
        for u in self.units:
            for c in u.points:
                d = float(np.linalg.norm(self.rest_points[c] - self.rest_points[u.head]))
                nbr.setdefault(u.head, []).append((c, d))
                nbr.setdefault(c, []).append((u.head, d))

        def farthest(start):
            dist, stack = {start: 0.0}, [start]
            while stack:
                a = stack.pop()
                for b, d in nbr.get(a, ()):
                    if b not in dist:
                        dist[b] = dist[a] + d
                        stack.append(b)
            far = max(dist, key=dist.get)
            return far, dist[far]

        return farthest(farthest(self.root_particle)[0])[1]

    @cached_property
    def clusters_at_head(self) -> frozenset:
        """The cluster units whose points are all at their head (children starting at the bone's
        head, a tail of no length): nothing turns the bone, which keeps its goal rotation."""
        out = set()
        for i, u in enumerate(self.units):
            if len(u.points) > 1:
                offsets = self.rest_points[list(u.points)] - self.rest_points[u.head]
                if np.linalg.norm(offsets, axis=1).max() <= _AT_HEAD * self.size:
                    out.add(i)
        return frozenset(out)

    @cached_property
    def line_clusters(self) -> dict:
        """{unit index: (share, weights)} for the cluster units whose points lie near one line
        through their head (a shoulder whose upper arm starts a few centimetres off its tail, a
        spine bone whose children start along it): where they are placed says nothing of the
        bone's turn about that line, and a fit of them would spin it there. share (0 to 1): how
        much of a fitted turn about the line the bone takes (0: its goal twist, carried by the
        shortest arc of the line). weights: one per point of the unit, such that the sum of
        weight times the point's offset from the head lies along the line in any rigid
        placement of the cluster (the rest offsets' principal axis). Clusters that fix a turn,
        and those whose points are all at the head, are not in it."""
        out = {}
        for i, u in enumerate(self.units):
            if len(u.points) < 2 or i in self.clusters_at_head:
                continue
            offsets = self.rest_points[list(u.points)] - self.rest_points[u.head]
            _u, sv, vt = np.linalg.svd(offsets, full_matrices=False)
            share = float(np.clip((sv[1] / sv[0] - _LINE_LO) / (_LINE_HI - _LINE_LO), 0.0, 1.0))
            if share < 1.0:
                out[i] = (share, tuple(float(w) for w in offsets @ vt[0]))
        return out

    def scaled(self, s: float) -> Body:
        """The same body with every length multiplied by s (rest positions, lengths, the rest
        matrices' translations): an armature's rest in its own units made metres of the world
        when its object is scaled by s."""
        rest = self.rest.copy()
        rest[:, :3, 3] *= s
        return replace(
            self,
            rest=rest,
            lengths=self.lengths * s,
            rest_points=self.rest_points * s,
            tail_offset=self.tail_offset * s,
        )

    def bone_index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise BodyError(f"no bone named {name!r} in the body") from None

    @staticmethod
    def build(names, parents, heads, tails, roles, connected=None, rest_matrices=None, bone_masses=None) -> Body:
        """Build a body from rest data.

        names: B bone names. parents: B ints (-1 for a root). heads, tails: (B, 3) rest positions
        in armature space, metres. roles: B role strings ('' = not simulated). connected: B bools
        (Blender's use_connect); a head lying on the parent's tail counts as connected anyway.
        rest_matrices: (B, 4, 4) rest matrices; computed with zero roll when omitted.
        bone_masses: optional (B,) kilograms overriding de Leva for simulated bones; the body is
        then scaled to the settings' body mass.
        """
        names, parents, heads, tails, roles, lengths = _checked(names, parents, heads, tails, roles)
        B = len(names)
        order = _topological_order(names, parents)
        roles = _without_pivots(names, parents, heads, tails, roles, lengths, order)
        rest = _rest_matrices(heads, tails, rest_matrices)
        sim, sim_parent, role_parented, sim_bones, motion_parent = _solver_tree(
            names, parents, heads, tails, roles, order
        )
        root = sim_bones[0]
        ends, carries = _carried_tails(sim_bones, sim_parent, heads, tails, lengths)
        head_p, tail_p, joined, rest_points = _particles(
            sim_bones, sim_parent, parents, heads, ends, np.linalg.norm(ends - heads, axis=1), connected
        )
        units, unit_of_bone = _units(sim_bones, sim_parent, roles, head_p, tail_p, joined, B)
        bone_mass = _bone_masses(names, roles, _mass_lengths(units, rest_points, lengths, carries), sim, bone_masses)
        particle_region, particle_mass = _regions_and_masses(
            sim_bones, roles, head_p, tail_p, bone_mass, len(rest_points)
        )
        contacts = _contacts(sim_bones, roles, head_p, tail_p, root)

        return Body(
            names=names,
            parents=parents,
            rest=rest,
            lengths=lengths,
            roles=roles,
            order=np.array(order),
            sim_bones=np.array(sim_bones),
            sim_parent=sim_parent,
            role_parented=role_parented,
            motion_parent=motion_parent,
            head_particle=head_p,
            tail_particle=tail_p,
            rest_points=rest_points,
            units=tuple(units),
            unit_of_bone=unit_of_bone,
            root_particle=int(head_p[root]),
            particle_region=particle_region,
            particle_mass=particle_mass,
            bone_mass=bone_mass,
            contacts=contacts,
            tail_offset=np.einsum("bji,bj->bi", rest[:, :3, :3], ends - heads),
            carries=carries,
        )


def _checked(names, parents, heads, tails, roles):
    """The rest data as arrays, refused by name where it cannot make a body."""
    names = tuple(str(n) for n in names)
    B = len(names)
    if B == 0:
        raise BodyError("the body is empty: it has no bones")
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    heads = np.asarray(heads, dtype=np.float64)
    tails = np.asarray(tails, dtype=np.float64)
    roles = tuple("" if r is None else str(r) for r in roles)
    for label, arr in (("parents", parents), ("roles", roles)):
        if len(arr) != B:
            raise BodyError(f"{label} has {len(arr)} entries for {B} bones")
    for label, arr in (("heads", heads), ("tails", tails)):
        if arr.shape != (B, 3):
            raise BodyError(f"{label} must have shape ({B}, 3), got {arr.shape}")
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        if len(bad):
            raise BodyError(f"bone {names[bad[0]]!r} has a non-finite {label[:-1]} position")
    for i, p in enumerate(parents):
        if p < -1 or p >= B or p == i:
            raise BodyError(f"bone {names[i]!r} has parent index {int(p)}, out of range for {B} bones")
    lengths = np.linalg.norm(tails - heads, axis=1)
    for i in np.flatnonzero(lengths < 1e-6):
        raise BodyError(f"bone {names[i]!r} has zero length; every bone needs a head and a tail apart")
    for i, r in enumerate(roles):
        if r and r not in ROLES:
            raise BodyError(f"bone {names[i]!r} has unknown role {r!r}; roles are: {', '.join(ROLES)}")

    return names, parents, heads, tails, roles, lengths


# A cluster's points nearer one line through its head than this (the second singular value of
# their offsets from it against the first) leave its turn about that line to its goal pose; from
# _LINE_HI on they fix it, and in between a share of it (Body.line_clusters). A metarig's or a
# generated Rigify rig's shoulder is at 0.06, their chest at 0.14 to 0.15, a Mixamo chest at 0.31.
_LINE_LO, _LINE_HI = 0.08, 0.12
# Points within this share of the body's size from a unit's head are at its head.
_AT_HEAD = 1e-3

# A bone shorter than this share of the skeleton's extent has no length of its own.
_NO_LENGTH = 1e-3


def _without_pivots(names, parents, heads, tails, roles, lengths, order):
    """The roles with those of pivots taken off: a simulated bone of (almost) no length that
    other simulated bones hang from (a BVH joint whose children all start at its head) turns
    with nothing of its own, so it rides on its parent with its authored pose and its children
    join the bone above it. The pelvis keeps its role (the body's root)."""
    extent = float(np.linalg.norm(np.vstack([heads, tails]).max(axis=0) - np.vstack([heads, tails]).min(axis=0)))
    near = _NO_LENGTH * extent
    short = [b for b in range(len(names)) if roles[b] and lengths[b] < near and base_role(roles[b]) != "pelvis"]
    if not short:
        return roles
    kids: dict[int, list] = {}  # simulated bones by their nearest simulated ancestor
    for c in order:
        p = parents[c]
        while p >= 0 and not roles[p]:
            p = parents[p]
        if roles[c] and p >= 0:
            kids.setdefault(int(p), []).append(int(c))
    out = list(roles)
    for b in short:
        cs = kids.get(b, [])
        if cs and all(np.linalg.norm(heads[c] - heads[b]) < near for c in cs):
            out[b] = ""
    return tuple(out)


def _rest_matrices(heads, tails, rest_matrices):
    """(B, 4, 4) rest matrices: as given, or with zero roll from the heads and tails."""
    B = len(heads)
    if rest_matrices is None:
        rest = np.stack([matrix_from_head_tail(heads[i], tails[i]) for i in range(B)])
    else:
        rest = np.asarray(rest_matrices, dtype=np.float64)
        if rest.shape != (B, 4, 4) or not np.isfinite(rest).all():
            raise BodyError(f"rest_matrices must be finite with shape ({B}, 4, 4)")

    return rest


def _solver_tree(names, parents, heads, tails, roles, order):
    """The simulated bones as one tree under the pelvis: whether each bone is simulated, its
    solver parent (nearest simulated ancestor, or the body part its role hangs from), whether
    that came from the role, the simulated bones in the solver's order (parents first, the
    pelvis first) and the parent each bone moves with."""
    B = len(names)
    sim = np.array([bool(r) for r in roles])
    if not sim.any():
        raise BodyError("no bone has a body role: nothing to simulate (map the roles first)")
    # Nearest simulated ancestor of every bone.
    sim_parent = np.full(B, -1, dtype=np.int64)
    for b in order:
        p = parents[b]
        while p >= 0 and not sim[p]:
            p = parents[p]
        sim_parent[b] = p
    # A simulated bone whose Blender parents reach no simulated bone (a deform bone hanging
    # off a control or mechanism bone, as in a generated Rigify rig) is joined to the body
    # part its role hangs from: the solver's tree comes from the roles there.
    role_parented = np.zeros(B, dtype=bool)
    orphans = [b for b in order if sim[b] and sim_parent[b] < 0]
    pelvises = [b for b in orphans if base_role(roles[b]) == "pelvis"]
    if len(orphans) > 1:
        if len(pelvises) != 1:
            raise BodyError(
                "the simulated bones must form one tree, but "
                + " and ".join(repr(names[b]) for b in orphans[:3])
                + " have no simulated parent and "
                + ("no pelvis" if not pelvises else "several pelvis bones")
                + " joins them; map the pelvis role to one bone"
            )
        for b in orphans:
            if b != pelvises[0]:
                sim_parent[b] = _anatomical_parent(b, names, roles, sim, heads, tails)
                role_parented[b] = True
    sim_roots = [b for b in order if sim[b] and sim_parent[b] < 0]
    for b in order:
        r = roles[b]
        if r and side_of(r) and roles.count(r) > 1:
            # A sided role may continue down a chain (Rigify splits limb bones in two), but
            # not sit on two separate bones.
            firsts = [i for i in range(B) if roles[i] == r and (sim_parent[i] < 0 or roles[sim_parent[i]] != r)]
            if len(firsts) > 1 or base_role(r) in ("hand", "foot"):
                others = [names[i] for i in range(B) if roles[i] == r and i != b]
                raise BodyError(
                    f"role {r!r} is given to more than one bone ({names[b]!r} and "
                    f"{others[0]!r}); a role may only continue down one chain"
                )
    root = sim_roots[0]
    if base_role(roles[root]) != "pelvis":
        raise BodyError(
            f"the root of the simulated bones, {names[root]!r}, has role {roles[root]!r}; it must be the pelvis"
        )
    # The solver's order: its own tree, parents first (the Blender order need not be).
    kids: dict[int, list] = {}
    for b in order:
        if sim[b] and sim_parent[b] >= 0:
            kids.setdefault(int(sim_parent[b]), []).append(b)
    sim_bones, stack = [], [root]
    while stack:
        b = stack.pop()
        sim_bones.append(b)
        stack.extend(reversed(kids.get(b, [])))
    if len(sim_bones) != int(sim.sum()):
        lost = [names[b] for b in order if sim[b] and b not in set(sim_bones)]
        raise BodyError(
            f"the simulated bones {', '.join(map(repr, lost[:3]))} do not hang from the pelvis "
            "through their parents or roles; check the role map"
        )
    # How each bone moves with the others: role-joined bones with their solver parent,
    # every other bone with its Blender parent.
    motion_parent = np.where(role_parented, sim_parent, parents)
    _topological_order(names, motion_parent)  # no cycle through the role joins

    return sim, sim_parent, role_parented, sim_bones, motion_parent


# A tail shorter than this share of the distance to where its bone's children start, or longer
# than its inverse, says nothing of the bone (an importer's guess): the children's start is used.
_GUESSED_TAIL = 0.5
# ... or one pointing farther than this (the cosine) from it: a bone laid along another axis.
_GUESSED_ANGLE = np.cos(np.radians(30.0))
# A leaf bone shorter than this share of its parent's reach is given _LEAF_LENGTH of it.
_SHORT_LEAF = 0.1
_LEAF_LENGTH = 0.5


def _carried_tails(sim_bones, sim_parent, heads, tails, lengths):
    """(B, 3) the end of every bone's segment, and (B,) which bones carry their children there
    instead of at their tails: those whose simulated children all start at one point away from
    the head, with a tail well short of it, well past it or more than 30 degrees off it (a bone
    1 mm long, a BVH tail guessed from nothing, a bone laid along another axis). Such a bone
    turns with what it carries, and its guessed tail leaves no trace in the motion. Every other
    bone ends at its tail, but a leaf far shorter than its parent (below)."""
    ends = tails.copy()
    carries = np.zeros(len(heads), dtype=bool)
    kids: dict[int, list] = {}
    for c in sim_bones:
        if sim_parent[c] >= 0:
            kids.setdefault(int(sim_parent[c]), []).append(int(c))
    for b, cs in kids.items():
        start = heads[cs[0]]
        reach = float(np.linalg.norm(start - heads[b]))
        near = 1e-5 + 1e-4 * reach
        if reach <= near or any(np.linalg.norm(heads[c] - start) > near for c in cs[1:]):
            continue  # children at the head, or at several places: a cluster, as it is
        if np.linalg.norm(tails[b] - start) <= near:
            continue  # the tail is where the children start
        along = float(np.dot(tails[b] - heads[b], start - heads[b])) / (lengths[b] * reach)
        if _GUESSED_TAIL * reach <= lengths[b] <= reach / _GUESSED_TAIL and along >= _GUESSED_ANGLE:
            continue  # a real bone whose child starts off its tail (Rigify's shoulders)
        ends[b], carries[b] = start, True
    # A leaf far shorter than the bone it hangs from (a glTF head or toe 1 mm long): a particle
    # that close to its head would swing by whole radians for a millimetre of lag. It ends
    # along its own axis at half its parent's reach instead (a point fixed in the bone, so its
    # turn about that axis stays the authored one).
    for b in sim_bones:
        p = int(sim_parent[b])
        if b in kids or p < 0:
            continue
        parent_reach = float(np.linalg.norm(ends[p] - heads[p]))
        if lengths[b] < _SHORT_LEAF * parent_reach:
            axis = (tails[b] - heads[b]) / lengths[b]
            ends[b], carries[b] = heads[b] + axis * (_LEAF_LENGTH * parent_reach), True
    return ends, carries


def _mass_lengths(units, rest_points, lengths, carries):
    """(B,) the length each simulated bone's mass goes by: its rest length, or for a bone that
    carries its children (see _carried_tails) or whose tail stops well short of the points it
    carries, the farthest of those points from its head."""
    out = np.asarray(lengths, float).copy()
    for u in units:
        reach = max(float(np.linalg.norm(rest_points[c] - rest_points[u.head])) for c in u.points)
        if carries[u.bone] or out[u.bone] < _GUESSED_TAIL * reach:
            out[u.bone] = reach
    return out


def _particles(sim_bones, sim_parent, parents, heads, tails, lengths, connected):
    """Head and tail particle of every simulated bone (a head on its solver parent's tail shares
    that particle), which heads are so joined, and the particles' rest positions."""
    B = len(parents)
    if connected is None:
        connected = np.zeros(B, dtype=bool)
    connected = np.asarray(connected, dtype=bool).reshape(-1)
    if len(connected) != B:
        raise BodyError(f"connected has {len(connected)} entries for {B} bones")

    head_p = np.full(B, -1, dtype=np.int64)
    tail_p = np.full(B, -1, dtype=np.int64)
    joined = np.zeros(B, dtype=bool)  # head shares the simulated parent's tail particle
    points: list[np.ndarray] = []
    for b in sim_bones:
        p = sim_parent[b]
        if p >= 0:
            gap = np.linalg.norm(heads[b] - tails[p])
            joined[b] = (connected[b] and parents[b] == p) or gap <= 1e-5 + 1e-4 * lengths[p]
        if joined[b]:
            head_p[b] = tail_p[p]
        else:
            head_p[b] = len(points)
            points.append(heads[b])
        tail_p[b] = len(points)
        points.append(tails[b])
    rest_points = np.array(points)
    return head_p, tail_p, joined, rest_points


def _units(sim_bones, sim_parent, roles, head_p, tail_p, joined, B):
    """One unit per simulated bone (its tail, plus the heads of children not joined to it, form
    a cluster), of kind root, hinge or cone with its limit group; and each bone's unit."""
    unit_of_bone = np.full(B, -1, dtype=np.int64)
    units = []
    for b in sim_bones:
        unit_of_bone[b] = len(units)
        extra = tuple(int(head_p[c]) for c in sim_bones if sim_parent[c] == b and not joined[c])
        role = base_role(roles[b])
        if sim_parent[b] < 0:
            kind, group = "root", ""
        elif roles[sim_parent[b]] == roles[b] and side_of(roles[b]):
            kind, group = "cone", "segment"  # the second half of a split limb bone
        elif role in HINGE_ROLES:
            kind, group = "hinge", ""
        else:
            kind = "cone"
            group = {
                "spine": "spine",
                "clavicle": "spine",
                "pelvis": "spine",
                "neck": "neck",
                "head": "neck",
                "upper_arm": "limb",
                "thigh": "limb",
            }.get(role, "extremity")
        units.append(
            Unit(
                bone=int(b),
                head=int(head_p[b]),
                points=(int(tail_p[b]),) + extra,
                parent=int(unit_of_bone[sim_parent[b]]) if sim_parent[b] >= 0 else -1,
                kind=kind,
                limit_group=group,
            )
        )

    return units, unit_of_bone


def _regions_and_masses(sim_bones, roles, head_p, tail_p, bone_mass, P):
    """The stiffness region of every particle and its share of the body's mass."""
    particle_mass = np.zeros(P)
    particle_region = np.zeros(P, dtype=np.int64)
    starts = np.zeros(P, dtype=bool)
    for b in sim_bones:
        starts[head_p[b]] = True
    for b in reversed(sim_bones):  # parents last, so a shared particle takes the parent's region
        region = REGIONS.index(REGION_OF[base_role(roles[b])])
        particle_region[head_p[b]] = region
        if not starts[tail_p[b]]:
            particle_region[tail_p[b]] = region
    for b in sim_bones:
        if starts[tail_p[b]]:
            particle_mass[head_p[b]] += bone_mass[b]
        else:
            particle_mass[head_p[b]] += (1 - LEAF_SHARE) * bone_mass[b]
            particle_mass[tail_p[b]] += LEAF_SHARE * bone_mass[b]
    # Particles that only end segments inside a cluster still need a mass for f/m.
    particle_mass = np.maximum(particle_mass, 1e-4)
    particle_mass /= particle_mass.sum()

    return particle_region, particle_mass


def _contacts(sim_bones, roles, head_p, tail_p, root):
    """The contact groups: each hand's and foot's two particles (a foot's with the tips of its
    toes: held at the ankle and the ball alone, a foot could roll about the line between them
    and slide its toe tips on the floor), and the pelvis."""
    contacts = {}
    for b in sim_bones:
        r = roles[b]
        if base_role(r) in ("hand", "foot"):
            contacts[r] = (int(head_p[b]), int(tail_p[b]))
    for b in sim_bones:
        r = roles[b]
        if base_role(r) == "toe" and "foot" + r[3:] in contacts and int(tail_p[b]) not in contacts["foot" + r[3:]]:
            contacts["foot" + r[3:]] += (int(tail_p[b]),)
    contacts["pelvis"] = (int(head_p[root]),)

    return contacts


# Where each role hangs from, in order of preference: the first of these roles that some
# simulated bone has is the parent, and of its bones the one whose tail is nearest the head.
_HANGS_FROM = {
    "spine": ("spine", "pelvis"),
    "neck": ("neck", "spine", "pelvis"),
    "head": ("neck", "spine", "pelvis"),
    "clavicle": ("spine", "neck", "pelvis"),
    "upper_arm": ("clavicle{S}", "spine", "neck", "pelvis"),
    "forearm": ("upper_arm{S}",),
    "hand": ("forearm{S}", "upper_arm{S}"),
    "thigh": ("pelvis",),
    "shin": ("thigh{S}",),
    "foot": ("shin{S}", "thigh{S}"),
    "toe": ("foot{S}",),
}


def _anatomical_parent(b, names, roles, sim, heads, tails) -> int:
    """The simulated bone that bone b's role hangs from (see _HANGS_FROM): a thigh from the
    pelvis, an upper arm from its clavicle (else the chest), a spine bone from the spine bone
    below it. Of several bones with that role, the one whose tail is nearest b's head, so a
    split limb's second half and the top of the spine are found."""
    role = roles[b]
    side = side_of(role)
    for want in _HANGS_FROM.get(base_role(role), ()):
        want = want.replace("{S}", side)
        cands = [i for i in range(len(roles)) if sim[i] and i != b and roles[i] == want]
        if want == base_role(role):
            # The same chain (a spine bone below another): only a bone ending where b starts.
            near = 0.5 * float(np.linalg.norm(tails[b] - heads[b]))
            cands = [i for i in cands if np.linalg.norm(tails[i] - heads[b]) <= near]
        if cands:
            return min(cands, key=lambda i: (float(np.linalg.norm(tails[i] - heads[b])), i))
    raise BodyError(
        f"bone {names[b]!r} ({role}) has no simulated parent and nothing its role hangs "
        "from is mapped; map the pelvis and the bones between them"
    )


def _topological_order(names, parents) -> list[int]:
    B = len(parents)
    children = [[] for _ in range(B)]
    roots = []
    for i, p in enumerate(parents):
        (roots if p < 0 else children[p]).append(i)
    order, stack = [], list(reversed(roots))
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(reversed(children[b]))
    if len(order) != B:
        missing = sorted(set(range(B)) - set(order))
        raise BodyError(f"bone {names[missing[0]]!r} is part of a parent cycle")
    return order


def _bone_masses(names, roles, lengths, sim, bone_masses) -> np.ndarray:
    """Fraction of the body mass per bone (simulated bones only), summing to 1."""
    B = len(names)
    out = np.zeros(B)
    if bone_masses is not None:
        m = np.asarray(bone_masses, dtype=np.float64).reshape(-1)
        if len(m) != B:
            raise BodyError(f"bone_masses has {len(m)} entries for {B} bones")
        for i in range(B):
            if not np.isfinite(m[i]) or m[i] < 0:
                raise BodyError(f"bone {names[i]!r} has an invalid mass {m[i]!r}: masses must be >= 0 kg")
        out = np.where(sim, m, 0.0)
    else:
        groups: dict[tuple, list[int]] = {}
        for i in range(B):
            if sim[i]:
                g = _MASS_GROUP[base_role(roles[i])]
                key = (g, side_of(roles[i]) if g not in ("trunk", "head_neck") else "")
                groups.setdefault(key, []).append(i)
        for (g, _side), bones in groups.items():
            L = lengths[bones]
            out[bones] = DE_LEVA[g] * L / L.sum()
    total = out.sum()
    if total <= 0:
        raise BodyError("the simulated bones have no mass")
    return out / total


def matrix_from_head_tail(head, tail, roll: float = 0.0) -> np.ndarray:
    """A 4x4 rest matrix with Y along the bone: the least-twist rotation from +Y, then roll.

    Used only when the caller has no rest matrices (Blender passes Bone.matrix_local).
    """
    y = np.asarray(tail, float) - np.asarray(head, float)
    y = y / np.linalg.norm(y)
    c = y[1]
    if c > -1.0 + 1e-9:
        v = np.array([y[2], 0.0, -y[0]])  # (0, 1, 0) x y
        k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        rot = np.eye(3) + k + k @ k / (1.0 + c)
    else:
        rot = np.diag([-1.0, -1.0, 1.0])
    cr, sr = np.cos(roll), np.sin(roll)
    rot = rot @ np.array([[cr, 0, sr], [0, 1, 0], [-sr, 0, cr]])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = head
    return out
