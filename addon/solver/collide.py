"""Colliders: the body's capsules kept out of shapes fixed to the vehicle.

Every simulated bone is a capsule around its segment (a cluster: one capsule from its head to
each of its points) with a radius from the body's size in the proportions of an adult (the
powered-ragdoll reference's 1.75 m, 75 kg body: head 10 cm, chest 10 cm, upper arm 4.5 cm...),
scaled per region by the settings. The vehicle's shapes are boxes, spheres, capsules and planes
(a plane is a one-sided box PLANE_DEPTH deep behind its +Z face), each with its world matrix
at every frame, so a shape may move in the vehicle (a door).

The collisions are resolved inside the strain limiting: its forward pass (root to tips) places
each unit at its head and turns it about that head until its capsules are out of the shapes
(the pelvis is moved out first), so the bone lengths stay exact and every joint is clear when
its children are placed from it; a unit also keeps its points clear by the radius of the
thickest unit hanging from them (the neck keeps the head's base a head's radius from the
wheel). Contacts win: a unit with a held point (forearm and hand, shin and foot) or in the
two-bone reach to one (upper arm, thigh) is placed to hold its contact and is not turned (hands
on the wheel are on a collider by definition). A capsule the authored pose puts inside a shape
may stay that deep and no deeper (the authored pose is kept there; the bake warns once).
Friction: a segment turned out of a shape gives back a share of its slide along it over the tick.

No tunnelling: a body part is checked along its motion over the tick, in the shape's own frame
at the start and at the end of the tick, at steps shorter than its radius; a part that went
into a shape during the tick is held on the side it came from (the shape's tangent plane where
it first touched), so a head at 30 g does not skip a 2 cm rim.

Like strain.py this runs per tick on a few dozen points, so it is plain float arithmetic; the
measures over many frames (the report, the frames to strain-limit again) are numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .body import REGION_OF, base_role
from .errors import InputError
from .motion import catmull_rom
from .strain import arc, mat_mul, mat_vec, orthonormal

KINDS = ("box", "sphere", "capsule", "plane")
# How deep (m) the solid behind a plane collider is: a body part is pushed out of it through
# the plane's face when it is within this depth behind it (and over the plane's rectangle).
PLANE_DEPTH = 1.0
# Body.size (toe to fingertip through the skeleton) of the 1.75 m reference adult.
REFERENCE_SIZE = 2.5
# Capsule radius of each body role at the reference size, m (the reference occupant's).
RADIUS = {
    "pelvis": 0.08,
    "spine": 0.10,
    "clavicle": 0.05,
    "neck": 0.05,
    "head": 0.10,
    "upper_arm": 0.045,
    "forearm": 0.035,
    "hand": 0.03,
    "thigh": 0.07,
    "shin": 0.05,
    "foot": 0.035,
    "toe": 0.03,
}
# A penetration deeper than this (m) is resolved; the iterations stop below it.
TOLERANCE = 5e-4
# An authored penetration deeper than this (m) is reported.
AUTHORED_REPORT = 2e-3
# Most sub-steps of the sweep of one capsule over one tick.
MAX_SWEEP = 16
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
_BOX, _SPHERE, _CAPSULE = 0, 1, 2


@dataclass(frozen=True)
class Collider:
    """One collision shape. kind: box, sphere, capsule or plane. size (m): a box's half
    extents along its local X, Y, Z; a sphere's radius; a capsule's radius and half length along
    its local Z (the distance from its centre to the centre of each cap); a plane's half
    extents along X and Y (its solid side is local -Z). matrices: (F, 4, 4) its world matrix at
    every frame (the frames of FrameInputs), rotation and translation only: the size carries
    the scale. name: for messages."""

    name: str
    kind: str
    size: tuple
    matrices: np.ndarray


def checked(colliders, F) -> tuple:
    """The colliders validated, as (name, kind code, size, (F, 4, 4) rigid matrices of the
    shape's centre); InputError names the first bad one."""
    out = []
    for c in colliders:
        if not isinstance(c, Collider):
            raise InputError("colliders must be Collider objects")
        if c.kind not in KINDS:
            raise InputError(f"collider {c.name!r}: kind must be one of {', '.join(KINDS)}, got {c.kind!r}")
        want = {"box": 3, "sphere": 1, "capsule": 2, "plane": 2}[c.kind]
        size = tuple(float(s) for s in c.size)
        if len(size) != want or not all(math.isfinite(s) and s >= 0 for s in size) or max(size, default=0) <= 0:
            raise InputError(
                f"collider {c.name!r}: a {c.kind} needs {want} finite sizes >= 0 (not all 0), got {c.size}"
            )
        m = np.asarray(c.matrices, float)
        if m.shape != (F, 4, 4) or not np.isfinite(m).all():
            raise InputError(f"collider {c.name!r}: matrices must be finite with shape ({F}, 4, 4)")
        r = m[:, :3, :3]
        if np.abs(r.transpose(0, 2, 1) @ r - np.eye(3)).max() > 1e-4 or (np.linalg.det(r) < 0).any():
            raise InputError(f"collider {c.name!r}: its matrices must be rotations (its scale goes into its size)")
        m = m.copy()
        m[:, :3, :3] = orthonormalised(r)
        if c.kind == "plane":
            m[:, :3, 3] -= 0.5 * PLANE_DEPTH * m[:, :3, 2]
            out.append((c.name, _BOX, (size[0], size[1], 0.5 * PLANE_DEPTH), m))
        else:
            code = {"box": _BOX, "sphere": _SPHERE, "capsule": _CAPSULE}[c.kind]
            out.append((c.name, code, size, m))
    return tuple(out)


def orthonormalised(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the nearest rotations (polar decomposition)."""
    u, _s, vt = np.linalg.svd(r)
    return u @ vt


def interpolated(matrices, fps, times) -> list:
    """The shapes' rigid matrices at some times (s from the first frame): matrices (F, C, 4, 4)
    at the frames; per time a plain list of [r0..r8 row-major, tx, ty, tz] per shape.
    Catmull-Rom on the matrix entries, made rotations again."""
    F, C = matrices.shape[:2]
    T = len(times)
    flat = catmull_rom(matrices[:, :, :3, :].reshape(F, C * 12), fps, times).reshape(T, C, 3, 4)
    rot = orthonormalised(flat[..., :3])
    out = np.concatenate([rot.reshape(T, C, 9), flat[..., 3]], axis=-1)
    return out.reshape(T, C * 12).tolist()


def at_frames(shapes, frames) -> list:
    """The shapes' rigid matrices at some frame indices, as `interpolated` gives them."""
    if not shapes:
        return [[] for _ in frames]
    m = np.stack([s[3] for s in shapes], 1)[frames]
    out = np.concatenate([m[..., :3, :3].reshape(len(frames), -1, 9), m[..., :3, 3]], axis=-1)
    return out.reshape(len(frames), -1).tolist()


def radius(role, size, settings) -> float:
    """The capsule radius (m) of a body role ('head', 'upper_arm.L'...) on a body of this size
    (Body.size) under these settings; 0 for roles that do not collide."""
    role = base_role(role)
    region = REGION_OF.get(role)
    if region is None:
        return 0.0
    return RADIUS[role] * size / REFERENCE_SIZE * getattr(settings, "collision_" + region)


def capsules(body, settings):
    """The body's capsules: [(head particle, point particle, radius m, bone name)]."""
    out = []
    for u in body.units:
        r = radius(body.roles[u.bone], body.size, settings)
        if r > 0:
            out += [(u.head, c, r, body.names[u.bone]) for c in u.points]
    return out


class Collisions:
    """The static plan of one body against its shapes: the capsules, which units the forward
    pass turns out of the shapes, the shapes' kinds and sizes, the friction.

    Contacts win: a unit with a held point (forearm and hand, shin and foot) or in a two-bone
    reach to one (the upper arm, the thigh) is placed to hold its contact and not turned out of
    a shape; its capsule is still measured."""

    def __init__(self, body, settings, shapes, limiter):
        fixed = frozenset(p for p, _pin in limiter.pins)
        reached = set()
        for rch in limiter.reach:
            if rch is not None:
                reached.update(rch[0] + rch[1])
        self.capsules, self.capsule_names = [], []
        self.unit_caps = [None] * len(body.units)
        self.cap_points = [None] * len(body.units)
        self.caps_of = [[] for _ in body.units]
        radii = [radius(body.roles[unit.bone], body.size, settings) for unit in body.units]
        # The thickest unit hanging from each joint: a unit places its points clear of the shapes
        # by that much too, so that its children can turn about a joint that is clear for them
        # (the neck puts the base of the head a head's radius away from the wheel).
        below = {}
        for unit, r in zip(body.units, radii):
            below[unit.head] = max(below.get(unit.head, 0.0), r)
        for u, unit in enumerate(body.units):
            r = radii[u]
            if r <= 0:
                continue
            held = any(c in fixed for c in unit.points) or u in reached
            mine, joints = [], []
            for c in unit.points:
                if unit.head in fixed and c in fixed:
                    continue
                mine.append(len(self.capsules))
                self.capsules.append((unit.head, c, r))
                self.capsule_names.append(body.names[unit.bone])
                if below.get(c, 0.0) > r and c not in fixed:
                    joints.append((c, below[c]))
            for c, rc in joints:  # after the unit's own capsules, which keep their order
                mine.append(len(self.capsules))
                self.capsules.append((c, c, rc))
                self.capsule_names.append(body.names[unit.bone])
            self.caps_of[u] = mine
            if mine and not held:
                self.unit_caps[u] = mine
                # Which of the unit's points each capsule ends at (its offset in a cluster).
                self.cap_points[u] = [unit.points.index(self.capsules[ci][1]) for ci in mine]
        # A two-bone reach to a held contact (upper arm and forearm, thigh and shin, not split)
        # keeps its contact and turns its elbow or knee about the line from its root to the
        # contact, out of the shapes (see `elbow`).
        self.reach_caps = [None] * len(body.units)
        for u, rch in enumerate(limiter.reach):
            if rch is not None and len(rch[0]) == 1 and len(rch[1]) == 1:
                both = self.caps_of[rch[0][0]] + self.caps_of[rch[1][0]]
                if both:
                    self.reach_caps[u] = both
        self.root = body.root_particle
        self.root_radius = radius("pelvis", body.size, settings)
        # The capsules from the pelvis: the root's sphere may be as deep as they are allowed.
        self.root_caps = [ci for ci, (a, _b, _r) in enumerate(self.capsules) if a == self.root]
        self.shapes = [(code, size) for _n, code, size, _m in shapes]
        self.names = [n for n, _c, _s, _m in shapes]
        self.extents = np.array([_extents(code, size) for code, size in self.shapes], float)
        self.ends = np.array([(a, b) for a, b, _r in self.capsules], dtype=np.int64).reshape(-1, 2)
        self.radii = np.array([r for _a, _b, r in self.capsules], float)
        # How far the strain limiting may carry a joint from where the step put it, for the
        # choice of the pairs a tick checks (the sweep covers the step's own motion).
        self.margin = MARGIN * body.size / REFERENCE_SIZE
        self.thinnest = float(self.radii.min()) if len(self.radii) else 0.0
        self.grow = self.extents[:, None, :] + (self.radii + 2.0 * self.margin)[None, :, None]
        # The share of its slide along a shape a touching part loses per tick (the setting is
        # per 1/60 s).
        mu = settings.collision_friction
        self.stick = 1.0 - (1.0 - mu) ** (60.0 * settings.tick) if mu < 1 else 1.0

    def tick(self, now, before, start, x, allow, cache=None):
        """The Contact of one tick: the shapes' matrices `now` and at the start of the tick
        `before` (lists from `interpolated`; None: no sweep), the positions at the start of the
        tick `start` and after the step `x` ((P, 3) arrays; start None: no sweep), how deep
        each capsule may be in each shape (allow: N lists of C floats, from `allowances`), and
        the NearCache carried from tick to tick (part of the state; None: none)."""
        return Contact(self, now, before, start, x, allow, cache)

    def allowances(self, points, mats) -> np.ndarray:
        """(F, N, C) how deep (m) the authored pose puts each capsule in each shape at every
        frame (0 where it is clear): what the simulation may keep there. points: (F, P, 3)
        the authored joints; mats: (F, C * 12) the shapes' matrices (at_frames)."""
        F = len(points)
        out = np.zeros((F, len(self.capsules), len(self.shapes)))
        for c, f, n, phi in self._pairs(points, mats):
            out[f, n, c] = np.maximum(0.0, -phi)
        return out

    def _pairs(self, positions, mats):
        """(shape, frames, capsules, signed distances) of the capsule-shape pairs whose boxes
        overlap in the shape's frame, shape by shape, for positions (F, P, 3)."""
        positions = np.asarray(positions, float)
        F, C = len(positions), len(self.shapes)
        m = np.asarray(mats, float).reshape(F, C, 12)
        rot, t = m[..., :9].reshape(F, C, 3, 3), m[..., 9:]
        a, b = self.ends[:, 0], self.ends[:, 1]
        for c, (code, size) in enumerate(self.shapes):
            la = np.einsum("fnj,fjk->fnk", positions[:, a] - t[:, c, None], rot[:, c])
            lb = np.einsum("fnj,fjk->fnk", positions[:, b] - t[:, c, None], rot[:, c])
            grow = self.extents[c] + self.radii[:, None]
            near = ((np.minimum(la, lb) <= grow) & (np.maximum(la, lb) >= -grow)).all(axis=-1)
            f, n = np.nonzero(near)
            if len(f):
                yield c, f, n, _distances(code, size, la[f, n], lb[f, n], self.radii[n])

    def frame_depths(self, positions, allow, mats) -> np.ndarray:
        """(F,) the deepest penetration (m) of any capsule beyond its allowance at every frame:
        positions (F, P, 3); allow (F, N, C) from `allowances`; mats (F, C * 12) the shapes'
        matrices (at_frames). The measure of `depth`, for many frames at once."""
        worst = np.zeros(len(positions))
        for c, f, n, phi in self._pairs(positions, mats):
            np.maximum.at(worst, f, -phi - allow[f, n, c])
        return worst


# How far (m, at the reference size) the pairs a tick checks reach beyond the step's motion.
MARGIN = 0.08


class NearCache:
    """What the collisions carry from tick to tick (part of the state): which capsule-shape
    pairs a tick checks, chosen again when a particle has moved more than the margin in a
    shape's frame since, and how far each pair was last found clear, and where (a pair whose
    ends have moved less than that since is clear without measuring it again)."""

    __slots__ = ("ref", "near", "active", "clear")

    def __init__(self):
        self.ref, self.near, self.active = None, None, False
        # (capsule, shape) -> (how far it was clear, its ends in the shape's frame then)
        self.clear = {}


class _Empty(dict):
    def __missing__(self, n):
        self[n] = v = [[]] * n
        return v


_NONE = _Empty()  # n -> a list of n empty lists (shared, never changed)


class Contact:
    """The collisions of one tick, called by the strain limiting's forward pass: root() moves
    the pelvis out of the shapes, segment() turns a segment about its head out of them,
    cluster() turns a cluster. Only the pairs near enough this tick are checked (`near`)."""

    __slots__ = (
        "plan",
        "now",
        "frames",
        "before",
        "start",
        "origin",
        "allow",
        "planes",
        "touching",
        "near",
        "active",
        "seen",
        "clear",
    )

    def __init__(self, plan, now, before, start, x, allow, cache=None):
        self.plan = plan
        self.now, self.before, self.allow = now, before, allow
        # Each shape's 12 numbers at `now`, split once a tick (local() reads them many times).
        self.frames = [tuple(now[12 * c : 12 * c + 12]) for c in range(len(plan.shapes))]
        self.planes = {}  # (capsule, shape) -> (shape-local normal, offset) or None: the sweep's answer
        self.touching = False  # whether a part was turned out of a shape this tick
        C = len(plan.shapes)
        m = np.asarray(now, float).reshape(C, 12)
        # Every particle in every shape's frame; the pairs near enough are chosen again only
        # when a particle has moved more than the margin (in a shape's frame) since they were.
        loc = (np.asarray(x, float)[None] - m[:, None, 9:]) @ m[:, :9].reshape(C, 3, 3)
        ends = plan.ends
        sweep = start is not None and before is not None
        if cache is None or cache.ref is None or np.abs(loc - cache.ref).max() > plan.margin:
            ea, eb = loc[:, ends[:, 0]], loc[:, ends[:, 1]]
            if sweep:
                mb = np.asarray(before, float).reshape(C, 12)
                loc0 = (start[None] - mb[:, None, 9:]) @ mb[:, :9].reshape(C, 3, 3)
                ea = np.stack([ea, eb, loc0[:, ends[:, 0]], loc0[:, ends[:, 1]]])
                lo, hi = ea.min(axis=0), ea.max(axis=0)
            else:
                lo, hi = np.minimum(ea, eb), np.maximum(ea, eb)
            # Twice the margin: still enough after a move of one margin.
            near = ((lo <= plan.grow) & (hi >= -plan.grow)).all(axis=-1)  # (C, N)
            if near.any():
                lists = [[c for c, v in enumerate(row) if v] for row in near.T.tolist()]
            else:
                lists = _NONE[len(plan.capsules)]
            if cache is None:
                cache = NearCache()
            cache.ref, cache.near, cache.active = loc, lists, bool(near.any())
        self.near, self.active = cache.near, cache.active
        self.clear = cache.clear
        self.start = None
        self.seen = {}
        # Where the particles were at the start of the tick, for the friction.
        self.origin = start.tolist() if sweep and self.active and plan.stick > 0 else None
        if sweep and self.active:
            # Sweeps only when some particle moves, in some shape's frame, by more than half the
            # thinnest capsule's radius over the tick's step (see _swept).
            mb = np.asarray(before, float).reshape(C, 12)
            loc0 = (start[None] - mb[:, None, 9:]) @ mb[:, :9].reshape(C, 3, 3)
            if np.abs(loc - loc0).max() > 0.5 * plan.thinnest:
                self.start = start.tolist()

    def local(self, p, sh, mats=None):
        """Point p (world) in shape sh's frame (at `now`, or in `mats`); those at `now` are
        remembered for the tick (a joint is the tail of one unit and the head of the next)."""
        if mats is None:
            key = (p, sh)
            got = self.seen.get(key)
            if got is not None:
                return got
            r0, r1, r2, r3, r4, r5, r6, r7, r8, tx, ty, tz = self.frames[sh]
            dx, dy, dz = p[0] - tx, p[1] - ty, p[2] - tz
            out = (r0 * dx + r3 * dy + r6 * dz, r1 * dx + r4 * dy + r7 * dz, r2 * dx + r5 * dy + r8 * dz)
            self.seen[key] = out
            return out
        r0, r1, r2, r3, r4, r5, r6, r7, r8, tx, ty, tz = mats[12 * sh : 12 * sh + 12]
        dx, dy, dz = p[0] - tx, p[1] - ty, p[2] - tz
        return (r0 * dx + r3 * dy + r6 * dz, r1 * dx + r4 * dy + r7 * dz, r2 * dx + r5 * dy + r8 * dz)

    def world_normal(self, n, sh):
        r0, r1, r2, r3, r4, r5, r6, r7, r8, _tx, _ty, _tz = self.frames[sh]
        return (r0 * n[0] + r1 * n[1] + r2 * n[2], r3 * n[0] + r4 * n[1] + r5 * n[2], r6 * n[0] + r7 * n[1] + r8 * n[2])

    def _deepest(self, ci, ph, tail):
        """(depth beyond the allowance, parameter along the capsule, world normal) of capsule ci
        from ph to tail against its nearest shapes, or None when it is clear. A capsule that
        passed into a shape during the tick (the sweep) is held to the side it came from."""
        plan = self.plan
        r = plan.capsules[ci][2]
        worst = None
        clear = self.clear
        for sh in self.near[ci]:
            la, lb = self.local(ph, sh), self.local(tail, sh)
            key = (ci, sh)
            plane = self.planes.get(key, False)
            if plane is False:
                plane = self.planes[key] = self._swept(ci, sh, la, lb, r) if self.start is not None else None
            if plane is not None:
                nl, off = plane
                phi = nl[0] * lb[0] + nl[1] * lb[1] + nl[2] * lb[2] - off - r
                t = 1.0
            else:
                was = clear.get(key)
                if was is not None:
                    # Clear by `gap` where its ends were at a0, b0 (in the shape's frame): no
                    # point of its axis has moved farther than its ends, so it is clear still.
                    gap, a0, b0 = was
                    if 1.7320508 * _moved(a0, b0, la, lb) < gap:
                        continue
                phi, t, nl = _distance(plan.shapes[sh], la, lb, r)
                if phi > 0:
                    clear[key] = (phi, la, lb)
            if phi >= 0:
                continue
            depth = -phi - self.allow[ci][sh]
            if depth > 0.5 * TOLERANCE and (worst is None or depth > worst[0]):
                worst = (depth, t, self.world_normal(nl, sh), sh)
        return worst

    def root(self, base):
        """The pelvis (a sphere of the pelvis's radius) moved out of the shapes, as far as the
        authored pose has it out: it may be as deep as the deepest capsule from it is allowed
        (a capsule from the pelvis holds that sphere at its end)."""
        plan = self.plan
        r = plan.root_radius
        if r <= 0:
            return base
        allow = [max((self.allow[ci][sh] for ci in plan.root_caps), default=0.0) for sh in range(len(plan.shapes))]
        for _ in range(3):
            worst = None
            for sh in range(len(plan.shapes)):
                lp = self.local(base, sh)
                phi, _t, nl = _distance(plan.shapes[sh], lp, lp, r)
                deep = -phi - allow[sh]
                if deep > 0.5 * TOLERANCE and (worst is None or deep > worst[0]):
                    worst = (deep, self.world_normal(nl, sh), sh)
            if worst is None:
                return base
            d, n, sh = worst
            base = (base[0] + d * n[0], base[1] + d * n[1], base[2] + d * n[2])
            self.touching = True
        return base

    def segment(self, u, ph, tail, L):
        """The tail of unit u's segment from ph turned about ph out of the shapes (the same
        length L); `tail` itself when it is clear."""
        cis = self.plan.unit_caps[u]
        if not any(self.near[ci] for ci in cis):
            return tail
        ci = cis[0]
        for i in range(4):
            hit = None
            for cj in cis:  # the segment, then the sphere at its tail (if its child is thicker)
                h = self._deepest(cj, tail if cj != ci else ph, tail) if self.near[cj] else None
                if h is not None and (hit is None or h[0] > hit[0]):
                    hit = (h[0], h[1] if cj == ci else 1.0) + h[2:]
            if hit is None:
                return tail
            depth, t, n, sh = hit
            tail = _turned(ph, tail, L, n, depth / max(t, 0.25))
            if self.origin is not None and i < 2:
                tail = self._stick(ci, sh, ph, tail, L, n)  # the next turn lifts it out again
            self.touching = True
        return tail

    def _stick(self, ci, sh, ph, tail, L, n):
        """Friction: the tail of a segment turned out of shape sh slides along it (relative to
        the shape, since the start of the tick) less by the plan's share, on the sphere of its
        length (the caller turns it out again if that dips it in)."""
        x0 = self.origin[self.plan.capsules[ci][1]]
        r0, r1, r2, r3, r4, r5, r6, r7, r8, tx, ty, tz = self.frames[sh]
        q = self.local(x0, sh, self.before)
        was = (
            r0 * q[0] + r1 * q[1] + r2 * q[2] + tx,
            r3 * q[0] + r4 * q[1] + r5 * q[2] + ty,
            r6 * q[0] + r7 * q[1] + r8 * q[2] + tz,
        )
        d = (tail[0] - was[0], tail[1] - was[1], tail[2] - was[2])
        dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2]
        k = self.plan.stick
        v = (
            tail[0] - k * (d[0] - dn * n[0]) - ph[0],
            tail[1] - k * (d[1] - dn * n[1]) - ph[1],
            tail[2] - k * (d[2] - dn * n[2]) - ph[2],
        )
        m = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if m < 1e-12:
            return tail
        return (ph[0] + L * v[0] / m, ph[1] + L * v[1] / m, ph[2] + L * v[2] / m)

    def elbow(self, u, root, joint, end):
        """The joint (elbow, knee) of unit u's two-bone reach from root to its held end, turned
        about the line root-end (so both bones keep their lengths and the end its contact) to
        where its capsules are out of the shapes: the nearest of the turns tried (steps of
        15 degrees each way) that is clear, else the least deep; `joint` itself when clear."""
        cis = self.plan.reach_caps[u]
        if not any(self.near[ci] for ci in cis):
            return joint
        caps = self.plan.capsules
        first = caps[cis[0]][0]  # the reach's root particle: the upper bone's capsules start there

        def depth(j):
            worst = 0.0
            for ci in cis:
                if self.near[ci]:
                    a, b, _r = caps[ci]
                    ends = (j, j) if a == b else ((root, j) if a == first else (j, end))
                    hit = self._deepest(ci, *ends)
                    if hit is not None and hit[0] > worst:
                        worst = hit[0]
            return worst

        best = depth(joint)
        if best <= 0.5 * TOLERANCE:
            return joint
        ax = (end[0] - root[0], end[1] - root[1], end[2] - root[2])
        n = math.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
        if n < 1e-9:
            return joint
        ax = (ax[0] / n, ax[1] / n, ax[2] / n)
        v = (joint[0] - root[0], joint[1] - root[1], joint[2] - root[2])
        along = v[0] * ax[0] + v[1] * ax[1] + v[2] * ax[2]
        c = (root[0] + along * ax[0], root[1] + along * ax[1], root[2] + along * ax[2])
        v = (joint[0] - c[0], joint[1] - c[1], joint[2] - c[2])
        w = (ax[1] * v[2] - ax[2] * v[1], ax[2] * v[0] - ax[0] * v[2], ax[0] * v[1] - ax[1] * v[0])
        chosen = joint
        for k in range(1, 13):
            for sign in (1.0, -1.0):
                a = sign * k * math.pi / 12
                ca, sa = math.cos(a), math.sin(a)
                j = (c[0] + ca * v[0] + sa * w[0], c[1] + ca * v[1] + sa * w[1], c[2] + ca * v[2] + sa * w[2])
                d = depth(j)
                if d <= 0.5 * TOLERANCE:
                    return j
                if d < best:
                    best, chosen = d, j
        return chosen

    def cluster(self, u, ph, pts, offs, r):
        """Unit u's cluster rotation r (its points at ph + r offs) turned about ph so that its
        capsules are out of the shapes; r itself when they are clear. Each turn swings the bone
        and does not spin it about its own axis (head to tail, offs[0]): a push on a point off
        that axis (a chest's shoulder against the wheel) would otherwise twist the chest by tens
        of degrees a tick. A turned point slides along the shape less by the friction, as a
        segment's tail does."""
        cis = self.plan.unit_caps[u]
        if not any(self.near[ci] for ci in cis):
            return r
        ox, oy, oz = offs[0]
        no = math.sqrt(ox * ox + oy * oy + oz * oz)
        own = (ox / no, oy / no, oz / no) if no > 1e-12 else None
        for i in range(3):
            worst = None
            for ci, k in zip(cis, self.plan.cap_points[u]):
                if not self.near[ci]:
                    continue
                v = mat_vec(r, offs[k])
                p = (ph[0] + v[0], ph[1] + v[1], ph[2] + v[2])
                sphere = self.plan.capsules[ci][0] == self.plan.capsules[ci][1]
                hit = self._deepest(ci, p if sphere else ph, p)
                if hit is not None and sphere:
                    hit = (hit[0], 1.0) + hit[2:]
                if hit is not None and (worst is None or hit[0] > worst[0][0]):
                    worst = (hit, v, ci)
            if worst is None:
                return r
            (depth, t, n, sh), v, ci = worst
            nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            p = _turned((0.0, 0.0, 0.0), v, nv, n, depth / max(t, 0.25))
            w = (p[0], p[1], p[2])
            if self.origin is not None and i < 2:
                q = self._stick(ci, sh, ph, (ph[0] + w[0], ph[1] + w[1], ph[2] + w[2]), nv, n)
                w = (q[0] - ph[0], q[1] - ph[1], q[2] - ph[2])
            nw = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            turn = arc((v[0] / nv, v[1] / nv, v[2] / nv), (w[0] / nw, w[1] / nw, w[2] / nw))
            if own is not None:
                axis = mat_vec(r, own)
                turn = arc(axis, mat_vec(turn, axis))
            r = orthonormal(mat_mul(turn, r))
            self.touching = True
        return r

    def _swept(self, ci, sh, la, lb, r):
        """The sweep of capsule ci against shape sh over the tick (see _sweep), when its ends
        move in the shape's frame by more than half its radius; None otherwise (it moves too
        little to skip anything: the ordinary push holds it)."""
        a, b, _r = self.plan.capsules[ci]
        a0, b0 = self.local(self.start[a], sh, self.before), self.local(self.start[b], sh, self.before)
        return self._sweep(self.plan.shapes[sh], a0, b0, la, lb, r) if _moved(a0, b0, la, lb) > 0.5 * r else None

    def _sweep(self, shape, a0, b0, la, lb, r):
        """The contact plane (shape-local normal, offset) where the capsule, moving from the
        start of the tick (a0, b0, in the shape's frame then) to now (la, lb, in its frame now),
        went into the shape before the end; None when it did not, or only at the end (the
        ordinary push handles that)."""
        n = min(MAX_SWEEP, int(math.ceil(1.7320508 * _moved(a0, b0, la, lb) / r)))
        if n <= 1:
            return None
        # A part already touching at the start (held there by the last tick, or authored
        # inside) has entered when it goes deeper than that.
        enter = min(_distance(shape, a0, b0, r)[0], 0.0) - TOLERANCE
        for k in range(1, n):
            s = k / n
            pa = (a0[0] + s * (la[0] - a0[0]), a0[1] + s * (la[1] - a0[1]), a0[2] + s * (la[2] - a0[2]))
            pb = (b0[0] + s * (lb[0] - b0[0]), b0[1] + s * (lb[1] - b0[1]), b0[2] + s * (lb[2] - b0[2]))
            phi, t, nl = _distance(shape, pa, pb, r)
            if phi < enter:
                # The first step that touches is less than a radius past the last clear one, so
                # its axis is still on the side it came from: the shape's tangent plane there,
                # n . x = n . q - (phi + r), q its nearest point on the axis.
                q = (pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1]), pa[2] + t * (pb[2] - pa[2]))
                return nl, nl[0] * q[0] + nl[1] * q[1] + nl[2] * q[2] - phi - r
        return None


def _moved(a0, b0, a, b):
    """How far (the largest coordinate difference) either end of a capsule moved from a0, b0 to
    a, b."""
    return max(
        abs(a[0] - a0[0]), abs(a[1] - a0[1]), abs(a[2] - a0[2]), abs(b[0] - b0[0]), abs(b[1] - b0[1]), abs(b[2] - b0[2])
    )


def _turned(ph, tail, L, n, k):
    """The tail of a bone of length L from ph, turned about ph by the least angle that moves it
    k along the unit vector n (its nearest point on the sphere |x - ph| = L with
    n . x >= n . tail + k); as far along n as it goes when that is out of reach."""
    vx, vy, vz = tail[0] - ph[0], tail[1] - ph[1], tail[2] - ph[2]
    h = vx * n[0] + vy * n[1] + vz * n[2] + k  # the height along n the tail must reach
    if h >= L:
        return (ph[0] + L * n[0], ph[1] + L * n[1], ph[2] + L * n[2])
    wx, wy, wz = vx - (h - k) * n[0], vy - (h - k) * n[1], vz - (h - k) * n[2]  # across n
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    rho = math.sqrt(max(L * L - h * h, 0.0))
    if w < 1e-12:
        return (ph[0] + L * n[0], ph[1] + L * n[1], ph[2] + L * n[2]) if h > 0 else tail
    s = rho / w
    return (ph[0] + h * n[0] + s * wx, ph[1] + h * n[1] + s * wy, ph[2] + h * n[2] + s * wz)


def _extents(code, size):
    """The half extents of a shape's box in its own frame."""
    if code == _BOX:
        return tuple(size)
    if code == _SPHERE:
        return (size[0],) * 3
    return (size[0], size[0], size[0] + size[1])


def _distance(shape, a, b, r):
    """(signed distance of the capsule a-b of radius r to the shape, the parameter along a-b of
    its nearest point, the shape-local outward normal there); a, b in the shape's frame."""
    code, size = shape
    if code == _SPHERE:
        t = _closest_to_origin(a, b)
        p = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]))
        d = math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
        n = (p[0] / d, p[1] / d, p[2] / d) if d > 1e-12 else (0.0, 0.0, 1.0)
        return d - size[0] - r, t, n
    if code == _CAPSULE:
        H = size[1]
        t, s = _segments(a, b, (0.0, 0.0, -H), (0.0, 0.0, H))
        p = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]))
        dz = p[2] - (-H + 2.0 * H * s)
        d = math.sqrt(p[0] * p[0] + p[1] * p[1] + dz * dz)
        n = (p[0] / d, p[1] / d, dz / d) if d > 1e-12 else (1.0, 0.0, 0.0)
        return d - size[0] - r, t, n
    return _box(size, a, b, r)


def _closest_to_origin(a, b):
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    L2 = dx * dx + dy * dy + dz * dz
    if L2 < 1e-18:
        return 0.0
    return min(1.0, max(0.0, -(a[0] * dx + a[1] * dy + a[2] * dz) / L2))


def _segments(p1, q1, p2, q2):
    """Parameters (s on p1-q1, t on p2-q2) of the closest points of two segments."""
    d1 = (q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2])
    d2 = (q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2])
    r = (p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2])
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    f = d2[0] * r[0] + d2[1] * r[1] + d2[2] * r[2]
    if a < 1e-18 and e < 1e-18:
        return 0.0, 0.0
    if a < 1e-18:
        return 0.0, min(1.0, max(0.0, f / e))
    c = d1[0] * r[0] + d1[1] * r[1] + d1[2] * r[2]
    if e < 1e-18:
        return min(1.0, max(0.0, -c / a)), 0.0
    bb = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    den = a * e - bb * bb
    s = min(1.0, max(0.0, (bb * f - c * e) / den)) if den > 1e-18 else 0.0
    t = (bb * s + f) / e
    if t < 0.0:
        t, s = 0.0, min(1.0, max(0.0, -c / a))
    elif t > 1.0:
        t, s = 1.0, min(1.0, max(0.0, (bb - c) / a))
    return s, t


def _box_sdf(h, p):
    """Signed distance of point p to the box of half extents h, and the outward normal."""
    qx, qy, qz = abs(p[0]) - h[0], abs(p[1]) - h[1], abs(p[2]) - h[2]
    if qx > 0 or qy > 0 or qz > 0:
        ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
        d = math.sqrt(ox * ox + oy * oy + oz * oz)
        return d, (math.copysign(ox / d, p[0]), math.copysign(oy / d, p[1]), math.copysign(oz / d, p[2]))
    if qx >= qy and qx >= qz:
        return qx, (math.copysign(1.0, p[0]), 0.0, 0.0)
    if qy >= qz:
        return qy, (0.0, math.copysign(1.0, p[1]), 0.0)
    return qz, (0.0, 0.0, math.copysign(1.0, p[2]))


def _box_depth(h0, h1, h2, x, y, z):
    """_box_sdf's distance alone, of the point (x, y, z): the golden-section search needs no
    normal (the same arithmetic, so the same values)."""
    qx, qy, qz = abs(x) - h0, abs(y) - h1, abs(z) - h2
    if qx > 0 or qy > 0 or qz > 0:
        ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
        return math.sqrt(ox * ox + oy * oy + oz * oz)
    if qx >= qy and qx >= qz:
        return qx
    if qy >= qz:
        return qy
    return qz


def _box(h, a, b, r):
    """The capsule a-b against the box of half extents h: the least signed distance along the
    segment (a convex function of the parameter: golden-section search), less r."""
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    # Quick rejects return a lower bound of the gap (the separation along a separating axis, or
    # 0 when it is not one of the box's), so that a caller may rely on it being clear by that.
    # The segment entirely beyond a face grown by r:
    for p0, p1, e in ((a[0], b[0], h[0] + r), (a[1], b[1], h[1] + r), (a[2], b[2], h[2] + r)):
        if p0 > e and p1 > e:
            return min(p0, p1) - e, 0.0, (0.0, 0.0, 1.0)
        if p0 < -e and p1 < -e:
            return -max(p0, p1) - e, 0.0, (0.0, 0.0, 1.0)
    # The segment misses the grown box though within each of its slabs:
    lo, hi = 0.0, 1.0
    for p0, d, e in ((a[0], dx, h[0] + r), (a[1], dy, h[1] + r), (a[2], dz, h[2] + r)):
        if abs(d) < 1e-15:
            continue
        t0, t1 = (-e - p0) / d, (e - p0) / d
        if t0 > t1:
            t0, t1 = t1, t0
        lo, hi = max(lo, t0), min(hi, t1)
        if lo > hi:
            return 0.0, 0.0, (0.0, 0.0, 1.0)
    # The other separating axes of a segment and a box: the segment's direction across each
    # box axis (the segment projects to a point on them).
    h0, h1, h2 = h
    for ax, ay, az in ((0.0, dz, -dy), (-dz, 0.0, dx), (dy, -dx, 0.0)):
        n = math.sqrt(ax * ax + ay * ay + az * az)
        if n > 1e-12:
            gap = abs(a[0] * ax + a[1] * ay + a[2] * az) - (h0 * abs(ax) + h1 * abs(ay) + h2 * abs(az)) - r * n
            if gap > 0:
                return gap / n, 0.0, (0.0, 0.0, 1.0)

    a0, a1, a2 = a
    x1 = hi - _GOLDEN * (hi - lo)
    x2 = lo + _GOLDEN * (hi - lo)
    f1 = _box_depth(h0, h1, h2, a0 + x1 * dx, a1 + x1 * dy, a2 + x1 * dz)
    f2 = _box_depth(h0, h1, h2, a0 + x2 * dx, a1 + x2 * dy, a2 + x2 * dz)
    for _ in range(16):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - _GOLDEN * (hi - lo)
            f1 = _box_depth(h0, h1, h2, a0 + x1 * dx, a1 + x1 * dy, a2 + x1 * dz)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + _GOLDEN * (hi - lo)
            f2 = _box_depth(h0, h1, h2, a0 + x2 * dx, a1 + x2 * dy, a2 + x2 * dz)
    t = x1 if f1 <= f2 else x2
    d, n = _box_sdf(h, (a[0] + t * dx, a[1] + t * dy, a[2] + t * dz))
    return d - r, t, n


def _distances(code, size, a, b, r):
    """`_distance` for arrays: a, b (M, 3) capsule ends in the shape's frame, r (M,) radii;
    returns the signed distances (M,)."""
    d = b - a
    if code == _SPHERE:
        t = _clamped_t(-np.einsum("...j,...j->...", a, d), np.einsum("...j,...j->...", d, d))
        p = a + t[..., None] * d
        return np.linalg.norm(p, axis=-1) - size[0] - r
    if code == _CAPSULE:
        H = size[1]
        # Closest points of the segment and the shape's axis, by a few alternations (both
        # convex): ample for a report.
        s = np.full(a.shape[:-1], 0.5)
        for _ in range(30):
            p = a + s[..., None] * d
            z = np.clip(p[..., 2], -H, H)
            q = np.zeros_like(p)
            q[..., 2] = z
            s = _clamped_t(np.einsum("...j,...j->...", q - a, d), np.einsum("...j,...j->...", d, d))
        p = a + s[..., None] * d
        z = np.clip(p[..., 2], -H, H)
        return np.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2 + (p[..., 2] - z) ** 2) - size[0] - r
    h = np.asarray(size, float)

    def sdf(t):
        p = a + t[..., None] * d
        q = np.abs(p) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        return outside + np.minimum(q.max(axis=-1), 0.0)

    lo, hi = np.zeros(a.shape[:-1]), np.ones(a.shape[:-1])
    x1, x2 = hi - _GOLDEN, lo + _GOLDEN
    f1, f2 = sdf(x1), sdf(x2)
    for _ in range(30):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        nx1 = np.where(left, hi - _GOLDEN * (hi - lo), x2)
        nx2 = np.where(left, x1, lo + _GOLDEN * (hi - lo))
        x1, x2 = nx1, nx2
        moved = np.where(left, x1, x2)
        fm = sdf(moved)
        f1, f2 = np.where(left, fm, f2), np.where(left, f1, fm)
    best = np.minimum(np.minimum(f1, f2), np.minimum(sdf(np.zeros_like(lo)), sdf(np.ones_like(lo))))
    return best - r


def _clamped_t(num, den):
    return np.clip(np.divide(num, den, out=np.zeros_like(num), where=den > 1e-18), 0.0, 1.0)
