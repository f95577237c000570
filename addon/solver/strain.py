"""Strain limiting by multi-chain FABRIK over a tree of rigid units (talk section 1.2).

Every simulated bone is a rigid unit: its head particle plus its child points (its tail and the
heads of disconnected simulated children). A unit with one child point is a segment; with more,
a rigid cluster (the closed loops: pelvis-thighs, chest-clavicles). Units share particles at
joints. Shapes and lengths are those of the goal pose at the same tick, so a body already on its
goals is left exactly where it is.

One iteration:
- backward (tips to root): each child point gets a desired position: its contact target, else
  the centroid of the candidates its child units propose, else where it is. A segment puts its
  tail there and proposes its head at bone length along the current direction (FABRIK); a
  cluster fits its goal shape to its points (best-fit rotation) and proposes the fitted head.
- forward (root to tips): the pelvis sits at its tethered base; each unit keeps its head where
  the parent put it and turns (shortest arc for a segment, best-fit rotation for a cluster)
  toward the desired positions; joint limits are projected here. A two-bone limb whose end is
  a contact (upper arm and forearm to a held wrist, thigh and shin to a planted ankle) is
  placed so that it reaches the contact exactly: the elbow or knee goes on its circle of
  solutions at the point nearest where FABRIK would put it (the simulation's bend side; the
  goal pose's side when the limb is almost straight); the halves of a limb bone split in two
  (deform rigs) are laid in line. Plain FABRIK converges on such a limb
  only linearly; with the reach, one iteration holds hands and feet in ordinary driving.
Iterate until every contact is within tolerance or the iteration cap. Contacts win over joint
limits: if the limits keep a contact out of reach for a third of the iterations, the rest run
without them, from the integrated positions again (a crash can fold an arm past its limit rather
than let go of the wheel; restarting keeps the elbow on the side the simulation had it, where
continuing from the limited passes could flip it).

The cluster fit of the backward pass only proposes a head position for the next pass, so it
takes one Newton step from the warm start; the forward pass fits to convergence.

This runs once per solver tick for a couple of dozen joints, which is too short for numpy's
per-call cost, so it is written as plain float arithmetic on lists.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .holds import constant_groups, pin_of
from .integrate import ROOT_REACH
from .limits import chest_particle, cone_limits

_IDENT = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
# Below this sine of the angle between a limb's first segment and the line to its contact, the
# two-bone reach takes the bend side from the goal pose (see _two_bone).
_STRAIGHT = 0.1
# Ticks between re-orthonormalisations of the cluster warm starts (each tick composes them with
# exact rotations, so they drift by rounding only, about 1e-16 a tick).
_REORTHONORMALISE = 64
# Levenberg shifts tried in turn by fit_rotation (fractions of |tr M|).
_SHIFTS = (1e-9, 1e-3, 0.05, 0.5, 2.0)


def mat_vec(r, v):
    return (
        r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
        r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
        r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
    )


def mat_mul(a, b):
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


def axis_angle(ax, ay, az, angle):
    """Rotation matrix (row-major 9-tuple) about a unit axis."""
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (
        t * ax * ax + c,
        t * ax * ay - s * az,
        t * ax * az + s * ay,
        t * ax * ay + s * az,
        t * ay * ay + c,
        t * ay * az - s * ax,
        t * ax * az - s * ay,
        t * ay * az + s * ax,
        t * az * az + c,
    )


def arc(a, b):
    """Shortest-arc rotation taking unit vector a to unit vector b (row-major 9-tuple)."""
    vx, vy, vz = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
    c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if c < -1.0 + 1e-9:
        # half turn about any axis perpendicular to a
        px, py, pz = (0.0, -a[2], a[1]) if abs(a[0]) < 0.9 else (-a[2], 0.0, a[0])
        n = math.sqrt(px * px + py * py + pz * pz)
        return axis_angle(px / n, py / n, pz / n, math.pi)
    k = 1.0 / (1.0 + c)
    return (
        c + k * vx * vx,
        k * vx * vy - vz,
        k * vx * vz + vy,
        k * vx * vy + vz,
        c + k * vy * vy,
        k * vy * vz - vx,
        k * vx * vz - vy,
        k * vy * vz + vx,
        c + k * vz * vz,
    )


def fit_rotation(a, r, iterations=20, eps=1e-10, settle=1e-3, exact=True):
    """Rotation R maximising trace(R^T A): the Kabsch optimum, by damped Newton steps.

    A: row-major 3x3 cross-covariance sum w (target)(shape)^T. R: warm start (the previous
    tick's answer). With M = A R^T, the gradient of the objective under R <- exp(w) R is
    g = sum_k (R e_k) x (A e_k), and its Hessian is tr(M) I - sym(M); the Newton step solves
    that system, shifted (Levenberg) just enough to be positive definite: a nearly collinear
    cluster leaves one axis weak, and far from the optimum the Hessian can be indefinite; a large
    shift tends to the step of Mueller et al. 2016, g / |tr(M)|. An undamped step shorter than
    `settle` (rad) is the last one: Newton converges quadratically, so the step after it would
    be of order settle^2. The result is a proper rotation (exact=True: re-orthonormalised, for
    a warm start kept tick after tick; exact=False: as composed from r, which is good to rounding
    when r is); the tests check it against the SVD solution.
    """
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    for _ in range(iterations):
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = r
        # g = sum over columns k of (R e_k) x (A e_k)
        gx = (r3 * a6 - r6 * a3) + (r4 * a7 - r7 * a4) + (r5 * a8 - r8 * a5)
        gy = (r6 * a0 - r0 * a6) + (r7 * a1 - r1 * a7) + (r8 * a2 - r2 * a8)
        gz = (r0 * a3 - r3 * a0) + (r1 * a4 - r4 * a1) + (r2 * a5 - r5 * a2)
        # M = A R^T, symmetric part
        m00 = a0 * r0 + a1 * r1 + a2 * r2
        m11 = a3 * r3 + a4 * r4 + a5 * r5
        m22 = a6 * r6 + a7 * r7 + a8 * r8
        b01 = -0.5 * (a0 * r3 + a1 * r4 + a2 * r5 + a3 * r0 + a4 * r1 + a5 * r2)
        b02 = -0.5 * (a0 * r6 + a1 * r7 + a2 * r8 + a6 * r0 + a7 * r1 + a8 * r2)
        b12 = -0.5 * (a3 * r6 + a4 * r7 + a5 * r8 + a6 * r3 + a7 * r4 + a8 * r5)
        tr = abs(m00 + m11 + m22)
        if tr < 1e-300:
            return r
        # H = [[h00, b01, b02], [b01, h11, b12], [b02, b12, h22]], inverted by its adjugate.
        # Levenberg damping: the smallest of a few shifts that makes H positive definite.
        for mu in _SHIFTS:
            d = (1.0 + mu) * tr
            h00, h11, h22 = d - m00, d - m11, d - m22
            c00 = h11 * h22 - b12 * b12
            c01 = b02 * b12 - b01 * h22
            c02 = b01 * b12 - h11 * b02
            det = h00 * c00 + b01 * c01 + b02 * c02
            if h00 > 0 and h00 * h11 - b01 * b01 > 0 and det > 0:
                break
        else:
            return r
        c11 = h00 * h22 - b02 * b02
        c12 = b01 * b02 - h00 * b12
        c22 = h00 * h11 - b01 * b01
        inv = 1.0 / det
        wx = (c00 * gx + c01 * gy + c02 * gz) * inv
        wy = (c01 * gx + c11 * gy + c12 * gz) * inv
        wz = (c02 * gx + c12 * gy + c22 * gz) * inv
        ang = math.sqrt(wx * wx + wy * wy + wz * wz)
        if ang < eps:
            break
        if ang > 1.0:  # keep far-off steps modest; the next step corrects
            wx, wy, wz, ang = wx / ang, wy / ang, wz / ang, 1.0
        # r <- exp(w) r, with exp(w) by Rodrigues' formula
        inv = 1.0 / ang
        kx, ky, kz = wx * inv, wy * inv, wz * inv
        c, s = math.cos(ang), math.sin(ang)
        t = 1.0 - c
        e0, e1, e2 = t * kx * kx + c, t * kx * ky - s * kz, t * kx * kz + s * ky
        e3, e4, e5 = t * kx * ky + s * kz, t * ky * ky + c, t * ky * kz - s * kx
        e6, e7, e8 = t * kx * kz - s * ky, t * ky * kz + s * kx, t * kz * kz + c
        r = (
            e0 * r0 + e1 * r3 + e2 * r6,
            e0 * r1 + e1 * r4 + e2 * r7,
            e0 * r2 + e1 * r5 + e2 * r8,
            e3 * r0 + e4 * r3 + e5 * r6,
            e3 * r1 + e4 * r4 + e5 * r7,
            e3 * r2 + e4 * r5 + e5 * r8,
            e6 * r0 + e7 * r3 + e8 * r6,
            e6 * r1 + e7 * r4 + e8 * r7,
            e6 * r2 + e7 * r5 + e8 * r8,
        )
        if ang < settle and mu == _SHIFTS[0]:
            break
    return orthonormal(r) if exact else r


def orthonormal(r):
    """The nearest rotation to a slightly drifted one (Gram-Schmidt on the columns). The warm
    start is composed with small rotations tick after tick, and rounding would otherwise let it
    drift away from a rotation over a long shot."""
    x0, x1, x2 = r[0], r[3], r[6]
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    y0, y1, y2 = r[1], r[4], r[7]
    k = x0 * y0 + x1 * y1 + x2 * y2
    y0, y1, y2 = y0 - k * x0, y1 - k * x1, y2 - k * x2
    n = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 / n, y1 / n, y2 / n
    z0, z1, z2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
    return (x0, y0, z0, x1, y1, z1, x2, y2, z2)


def _untwisted(r, offs, share, weights):
    """A cluster's rotation r with only `share` of its turn about the cluster's line: the
    shortest arc that takes the line where r does, then that share of r's turn about it. The
    line: the sum of weights times the goal offsets `offs` (Body.line_clusters)."""
    ax = ay = az = 0.0
    for (ox, oy, oz), w in zip(offs, weights):
        ax, ay, az = ax + w * ox, ay + w * oy, az + w * oz
    n = math.sqrt(ax * ax + ay * ay + az * az)
    if n < 1e-12:
        return r
    a = (ax / n, ay / n, az / n)
    swing = arc(a, mat_vec(r, a))
    if share <= 0.0:
        return swing
    s0, s1, s2, s3, s4, s5, s6, s7, s8 = swing
    t = mat_mul((s0, s3, s6, s1, s4, s7, s2, s5, s8), r)  # what r turns about the line
    sin = 0.5 * ((t[7] - t[5]) * a[0] + (t[2] - t[6]) * a[1] + (t[3] - t[1]) * a[2])
    cos = 0.5 * (t[0] + t[4] + t[8] - 1.0)
    return mat_mul(swing, axis_angle(a[0], a[1], a[2], share * math.atan2(sin, cos)))


def _covariance(ph, pts, desired, offs):
    """The cross-covariance (row-major 3x3) of the desired points' offsets from the head ph
    against their goal offsets `offs`, and the sum of the desired offsets."""
    sx = sy = sz = 0.0
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = 0.0
    for c, o in zip(pts, offs):
        d = desired[c]
        tx, ty, tz = d[0] - ph[0], d[1] - ph[1], d[2] - ph[2]
        sx += tx
        sy += ty
        sz += tz
        ox, oy, oz = o
        a0 += tx * ox
        a1 += tx * oy
        a2 += tx * oz
        a3 += ty * ox
        a4 += ty * oy
        a5 += ty * oz
        a6 += tz * ox
        a7 += tz * oy
        a8 += tz * oz
    return (a0, a1, a2, a3, a4, a5, a6, a7, a8), (sx, sy, sz)


def _within(p, goal, slack):
    """p moved onto the sphere of radius slack about goal when it is outside it."""
    ex, ey, ez = p[0] - goal[0], p[1] - goal[1], p[2] - goal[2]
    n = math.sqrt(ex * ex + ey * ey + ez * ez)
    if n <= slack:
        return p
    k = slack / n
    return (goal[0] + k * ex, goal[1] + k * ey, goal[2] + k * ez)


def _belted(ph, dvec, L, goal, slack):
    """The direction from ph (length L) that keeps its end within `slack` of `goal`, nearest
    dvec: unchanged when it already does; else toward the point of the slack sphere nearest the
    unbelted end (exact when the spheres meet there, nearest otherwise)."""
    end = (ph[0] + L * dvec[0], ph[1] + L * dvec[1], ph[2] + L * dvec[2])
    held = _within(end, goal, slack)
    if held is end:
        return dvec
    tx, ty, tz = held[0] - ph[0], held[1] - ph[1], held[2] - ph[2]
    m = math.sqrt(tx * tx + ty * ty + tz * tz)
    return dvec if m < 1e-12 else (tx / m, ty / m, tz / m)


def _inside_cone(d, parent_dir, bend, cc):
    """A sufficient test that direction d is inside its cone (cosine cc) about ref = R g, where
    R is the shortest arc taking the parent's goal direction to parent_dir and g the unit's goal
    direction, without making R: R keeps angles, so angle(d, ref) <= angle(d, parent_dir) +
    angle(goal parent, g) (the triangle inequality on the sphere). bend: cos and sin of the
    second angle. False means: test exactly."""
    c1 = d[0] * parent_dir[0] + d[1] * parent_dir[1] + d[2] * parent_dir[2]
    s1 = 1.0 - c1 * c1
    s1 = math.sqrt(s1) if s1 > 0.0 else 0.0
    c2, s2 = bend
    return c1 * c2 - s1 * s2 >= cc and s1 * c2 + c1 * s2 >= 0.0


def _cone(d, ref, cc, sn):
    """Unit direction d moved onto the cone of half-angle acos(cc) (sn its sine) about ref."""
    c = d[0] * ref[0] + d[1] * ref[1] + d[2] * ref[2]
    px, py, pz = d[0] - c * ref[0], d[1] - c * ref[1], d[2] - c * ref[2]
    n = math.sqrt(px * px + py * py + pz * pz)
    if n < 1e-12:
        px, py, pz = (0.0, -ref[2], ref[1]) if abs(ref[0]) < 0.9 else (-ref[2], 0.0, ref[0])
        n = math.sqrt(px * px + py * py + pz * pz)
    s = sn / n
    return (cc * ref[0] + s * px, cc * ref[1] + s * py, cc * ref[2] + s * pz)


def _two_bone(ph, dvec, target, l1, l2, joint_goal):
    """Direction of the first of two segments from ph so that the second reaches the target.

    The joint between them goes on its circle of solutions at the point nearest the FABRIK
    direction dvec, which keeps the bend side the simulation gave. A limb almost straight has
    lost its bend side, so there the side of the goal pose (joint_goal: the goal joint's offset
    from the goal head) takes over,
    smoothly, below about 6 degrees. An unreachable target leaves dvec as it is (FABRIK
    iterates as usual).
    """
    ex, ey, ez = target[0] - ph[0], target[1] - ph[1], target[2] - ph[2]
    dd = math.sqrt(ex * ex + ey * ey + ez * ez)
    if not (abs(l1 - l2) < dd < l1 + l2):
        return dvec
    ex, ey, ez = ex / dd, ey / dd, ez / dd
    k = dvec[0] * ex + dvec[1] * ey + dvec[2] * ez
    wx, wy, wz = dvec[0] - k * ex, dvec[1] - k * ey, dvec[2] - k * ez
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    if wn < _STRAIGHT:
        gx, gy, gz = joint_goal
        k = gx * ex + gy * ey + gz * ez
        gx, gy, gz = gx - k * ex, gy - k * ey, gz - k * ez
        gn = math.sqrt(gx * gx + gy * gy + gz * gz)
        if gn > 1e-9:
            f = (1.0 - wn / _STRAIGHT) * _STRAIGHT / gn
            wx, wy, wz = wx + f * gx, wy + f * gy, wz + f * gz
            wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        if wn < 1e-9:
            return dvec
    a = (dd * dd + l1 * l1 - l2 * l2) / (2.0 * dd)
    r = math.sqrt(max(l1 * l1 - a * a, 0.0)) / wn
    return ((a * ex + r * wx) / l1, (a * ey + r * wy) / l1, (a * ez + r * wz) / l1)


class WarmStarts:
    """What the strain limiting carries from one tick to the next: every unit's last fitted
    rotation (the warm start of its cluster fit) and the ticks since they were last
    re-orthonormalised. Part of the simulation's state; a new one at the start and at a cut."""

    __slots__ = ("age", "rotations")

    def __init__(self, n_units):
        self.rotations = [_IDENT] * n_units
        self.age = 0


class _Tick(NamedTuple):
    """One tick's inputs to the passes, read out of its row: per unit the goal direction and
    length; per point the contact target (None where there is none) and the pinned points; the
    root's place and its goal; per cluster its goal offsets from its head and centred; per unit
    where it is a hinge the authored bend side, where it starts a two-bone reach the goal joint
    (and the lower chord of a split limb), and where it is a bent cone unit the goal angle's
    cosine and sine to its parent."""

    goal_dir: list
    seg_len: list
    targets: list
    pinned: list
    base: tuple
    root_goal: list
    offsets: list
    centred: list
    side: list
    joint_goal: list
    lower_goal: list
    bend: list
    belt_goal: list | None


class RowLayout(NamedTuple):
    """Where each part of a tick's flat row starts (StrainLimiter.prepare writes them in this
    order, _read_row reads them): goal directions (3 per unit) and lengths (1 per unit) at 0,
    then the pins' goals, the root's goal, the clusters' shapes, the hinges' bend sides, the
    reaches' goal joints, the split limbs' lower chords, the bent units' goal angles."""

    pins: int
    root: int
    clusters: int
    hinges: int
    reach: int
    split: int
    bent: int
    belt: int
    size: int

    @classmethod
    def of(cls, limiter) -> RowLayout:
        u = limiter.n_units
        pins = 4 * u
        root = pins + 3 * len(limiter.pins)
        clusters = root + 3
        hinges = clusters + sum(6 * len(limiter.points[c]) + 3 for c in limiter.clusters)
        reach = hinges + 3 * len(limiter.hinges)
        split = reach + 3 * len(limiter.reach_units)
        bent = split + 3 * len(limiter.split_units)
        belt = bent + 2 * len(limiter.bent)
        return cls(pins, root, clusters, hinges, reach, split, bent, belt, belt + (3 if limiter.belt >= 0 else 0))


class StrainLimiter:
    """Multi-chain FABRIK for one body: the static plan of the passes (units, pins, limits,
    reaches), built once; what changes from tick to tick is in the WarmStarts handed to it."""

    def __init__(self, body, settings, reach=True, groups=None):
        """reach=False: plain FABRIK without the two-bone reach (for comparison). groups: the
        contact groups held (holds.constant_groups by default: the settings'); solve_row's
        `strength` then gives their pin strengths tick by tick."""
        units = body.units
        self.n_units = len(units)
        self.heads = [u.head for u in units]
        self.points = [u.points for u in units]
        self.parents = [u.parent for u in units]
        self.kinds = [u.kind for u in units]
        self.clusters = [i for i, u in enumerate(units) if len(u.points) > 1]
        # Clusters near a line: a fit leaves their turn about it free (Body.line_clusters).
        self.line = [body.line_clusters.get(i) for i in range(len(units))]
        self.root = body.root_particle
        self.n_particles = body.n_particles
        cone = cone_limits(settings)
        self.limits = settings.joint_limits
        self.cone_cos = [math.cos(math.radians(cone.get(u.limit_group, 180.0))) for u in units]
        self.cone_sin = [math.sin(math.radians(cone.get(u.limit_group, 180.0))) for u in units]
        self.hinge_max = math.radians(settings.hinge_max)
        self.hinge_twist = math.radians(settings.hinge_twist)
        self.cos_slack = math.cos(math.radians(5.0))  # "authored straight" within 5 degrees
        self.cos_twist = math.cos(self.hinge_twist)
        self.cos_hinge_max = math.cos(self.hinge_max)
        self.hinges = [i for i, u in enumerate(units) if u.kind == "hinge" and u.parent >= 0]
        # Contacts: (particle, pin strength) of the held groups, and each entry's group.
        if groups is None:
            groups = constant_groups(body, settings)
        held = sorted((p, pin_of(settings, g), g) for g in groups for p in body.contacts[g])
        self.pins = [(p, pin) for p, pin, _g in held]
        self.pin_groups = [g for _p, _pin, g in held]
        self.groups = tuple(groups)
        # The contacts held exactly (pin strength 1): what the bake reports as held or let go.
        self.held = sorted({p for p, pin in self.pins if pin >= 1.0})
        # Two-bone reaches: an upper limb bone (upper arm, thigh) whose tail, not a contact itself,
        # heads exactly one unit, its hinge (forearm, shin), whose tail is a contact: upper arm
        # and forearm to a held wrist, thigh and shin to a planted ankle. Either bone may be split
        # in halves (deform rigs: the second half continues the role, a "segment" unit); the
        # halves are then laid in line. reach[u] = (upper units, lower units, joint, contact),
        # kept at the first upper unit u.
        pinned = {j for j, _pin in self.pins}
        heading = {}
        for k, w in enumerate(units):
            heading.setdefault(w.head, []).append(k)

        def only_child(k):
            """The one unit hanging from unit k's tail, or None."""
            below = heading.get(units[k].points[0], []) if len(units[k].points) == 1 else []
            return below[0] if len(below) == 1 and units[k].points[0] not in pinned else None

        self.reach = [None] * len(units)
        for v, w in enumerate(units):
            if w.kind != "hinge" or w.parent < 0 or len(units[w.parent].points) != 1 or only_child(w.parent) != v:
                continue
            upper = [w.parent]
            while units[upper[0]].limit_group == "segment" and only_child(units[upper[0]].parent) == upper[0]:
                upper.insert(0, units[upper[0]].parent)
            lower = [v]
            while len(units[lower[-1]].points) == 1 and units[lower[-1]].points[0] not in pinned:
                nxt = only_child(lower[-1])
                if nxt is None or units[nxt].limit_group != "segment" or len(units[nxt].points) != 1:
                    break
                lower.append(nxt)
            contact = units[lower[-1]].points[0]
            if reach and contact in pinned and len(units[lower[-1]].points) == 1:
                self.reach[upper[0]] = (tuple(upper), tuple(lower), w.head, contact)
        self.split_reach = any(len(r[0]) > 1 or len(r[1]) > 1 for r in self.reach if r is not None)
        # Where a unit of a split limb aims in the root-to-tip pass instead of its desired tail
        # (the joint for the upper halves, the contact for the lower), set per pass; never set
        # without split limbs.
        self.no_aims = [None] * len(units)
        self.reach_units = [i for i, r in enumerate(self.reach) if r is not None]
        # Reaches over split limbs: they also read the goal's lower chord (joint to contact).
        self.split_units = [i for i in self.reach_units if len(self.reach[i][0]) > 1 or len(self.reach[i][1]) > 1]
        # The passes' view of each unit: (unit, head, points, the tail of a segment or -1 for a
        # cluster, ...). Backward, mode: 0 proposes nothing (the root; a unit whose head is a
        # contact, whose desired position is its target whatever its children propose), 1 the
        # only unit at its head (the proposal is the head's desired position), 2 one of several
        # (their centroid is).
        self.backward = [
            (
                i,
                u.head,
                u.points,
                u.points[0] if len(u.points) == 1 else -1,
                0 if u.parent < 0 or u.head in pinned else 1 if len(heading[u.head]) == 1 else 2,
            )
            for i, u in reversed(list(enumerate(units)))
        ]
        seg_parent = [u.parent >= 0 and len(units[u.parent].points) == 1 for u in units]
        self.forward = [
            (
                i,
                u.head,
                u.points,
                u.points[0] if len(u.points) == 1 else -1,
                u.parent,
                self.reach[i],
                seg_parent[i],
                u.kind == "cone",
            )
            for i, u in enumerate(units)
        ]
        # Cone units below a segment: the cheap test of _inside_cone needs the angle between the
        # two goal directions.
        self.bent = [i for i, u in enumerate(units) if seg_parent[i] and u.kind == "cone"]
        self.tether = settings.tether_radius if settings.contact_pelvis else None
        # The points of the root unit that lead to a held contact: when the contacts stay out of
        # reach, the root is moved toward where those chains want it (see solve_row).
        below = {}
        for k in range(len(units) - 1, -1, -1):  # children before parents
            w = units[k]
            reach_pin = any(c in pinned or below.get(c, False) for c in w.points)
            below[w.head] = below.get(w.head, False) or reach_pin
        root_unit = units[0]
        self.root_pulls = [c for c in root_unit.points if c in pinned or below.get(c, False)]
        # How far the root may go from its goal: the tether, else the body's reach.
        self.root_reach = (
            min(self.tether, ROOT_REACH * body.size) if self.tether is not None else ROOT_REACH * body.size
        )
        self.pin_pelvis = settings.pin_pelvis if settings.contact_pelvis else 0.0
        self.iterations = settings.fabrik_iterations
        self.tolerance = settings.fabrik_tolerance
        # A shoulder belt: the chest point kept within belt_slack of its goal (-1: no belt).
        chest = chest_particle(body)
        self.belt = chest if settings.shoulder_belt > 0 and chest is not None else -1
        self.belt_slack = settings.shoulder_belt
        self.layout = RowLayout.of(self)

    def warm_starts(self) -> WarmStarts:
        """Fresh warm starts for this body (identity rotations)."""
        return WarmStarts(self.n_units)

    def solve(self, x, goal, goal_dir, seg_len, hinge_axis, hold=False, warm=None):
        """Strain-limit positions `x` for one tick; returns (positions, iterations, contact error).

        x, goal: P lists of 3 floats (world, m): integrated and goal positions.
        goal_dir, seg_len: per unit, the goal direction head -> tail (unit) and its length (m).
        hinge_axis: the goal-pose hinge axes (unit, perpendicular to goal_dir), indexed by unit;
        only the hinge units' entries are read. hold: keep the contacts and the pelvis where x
        has them (no pull toward the goals), to restore lengths of an already solved pose.
        warm: the WarmStarts to start from and update (fresh ones by default).
        """
        hinge = np.array([[hinge_axis[u] for u in self.hinges]], float).reshape(1, len(self.hinges), 3)
        row = self.prepare(np.array([goal], float), np.array([goal_dir], float), np.array([seg_len], float), hinge)
        return self.solve_row(x, row.tolist()[0], warm or self.warm_starts(), hold)

    def prepare(self, goals, goal_dir, seg_len, hinge_axes):
        """What solve_row reads of the goal pose, for K ticks at once: a (K, N) array (its rows,
        as lists, are the ticks' inputs; one flat list a tick is much cheaper to make than
        nested ones).

        goals: (K, P, 3); goal_dir: (K, U, 3); seg_len: (K, U); hinge_axes: (K, H, 3) for the
        hinge units (self.hinges) in order.
        """
        K = len(goals)
        parts = [
            goal_dir.reshape(K, -1),
            seg_len.reshape(K, -1),
            goals[:, [j for j, _pin in self.pins]].reshape(K, -1),
            goals[:, self.root],
        ]
        # The goal shape of every cluster: its points' offsets from its head (the forward fit),
        # the same offsets less their mean over the head and the points, and the head's (the
        # backward fit, which moves the head too).
        for u in self.clusters:
            offs = goals[:, list(self.points[u])] - goals[:, self.heads[u]][:, None]
            mean = offs.sum(axis=1) / (len(self.points[u]) + 1.0)
            parts += [offs.reshape(K, -1), (offs - mean[:, None]).reshape(K, -1), -mean]
        # The authored bend side of every hinge (see _limit): hinge axis x parent direction,
        # unit, or zero where the two are parallel.
        if self.hinges:
            h = hinge_axes
            g = goal_dir[:, [self.parents[u] for u in self.hinges]]
            b = np.stack(
                [
                    h[..., 1] * g[..., 2] - h[..., 2] * g[..., 1],
                    h[..., 2] * g[..., 0] - h[..., 0] * g[..., 2],
                    h[..., 0] * g[..., 1] - h[..., 1] * g[..., 0],
                ],
                -1,
            )
            n = np.sqrt(b[..., 0] * b[..., 0] + b[..., 1] * b[..., 1] + b[..., 2] * b[..., 2])
            ok = n >= 1e-9
            b = np.where(ok[..., None], b / np.where(ok, n, 1.0)[..., None], 0.0)
            parts.append(b.reshape(K, -1))
        # The goal pose's joint of every two-bone reach, from the reach's first head.
        for u in self.reach_units:
            parts.append(goals[:, self.reach[u][2]] - goals[:, self.heads[u]])
        for u in self.split_units:
            parts.append(goals[:, self.reach[u][3]] - goals[:, self.reach[u][2]])
        # Cosine and sine of the goal angle between each unit of self.bent and its parent.
        if self.bent:
            a, b = goal_dir[:, [self.parents[u] for u in self.bent]], goal_dir[:, self.bent]
            c = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
            parts.append(np.stack([c, np.sqrt(1.0 - c * c)], -1).reshape(K, -1))
        if self.belt >= 0:
            parts.append(goals[:, self.belt])
        rows = np.concatenate(parts, axis=1)
        assert rows.shape[1] == self.layout.size, "prepare and RowLayout disagree"
        return rows

    def solve_row(self, x, row, warm_starts: WarmStarts, hold=False, collide=None, strength=None):
        """`solve` for one tick of `prepare`'s output (a flat list of floats), starting from and
        updating `warm_starts`: read the row, then iterate backward and forward passes until
        the held contacts are reached (limits dropped after a third of the iterations, the root
        freed after two thirds, when they are not).

        collide: the tick's collide.Contact, or None: the forward pass then turns every unit it
        places out of the colliders about its head (the pelvis is moved out first), so the
        lengths stay exact and each joint is clear when its children are placed from it.
        strength: (per pin entry its strength this tick, the pelvis pin or None), from
        holds.Schedule.at, in place of the settings' pins; None: the settings'."""
        tick = self._read_row(x, row, hold, strength)
        base = tick.base
        if collide is not None and collide.active:
            base = collide.root(base)
        else:
            collide = None
        U = self.n_units
        dirs = [None] * U
        pos = list(x)  # its entries are replaced, never changed in place
        rots = [_IDENT] * U
        warm = warm_starts.rotations
        warm_starts.age += 1
        if warm_starts.age >= _REORTHONORMALISE:
            # The warm starts are composed with small rotations tick after tick; rounding would
            # let them drift away from rotations over a long shot.
            warm_starts.age = 0
            for u in self.clusters:
                warm[u] = orthonormal(warm[u])
        warm_start = warm[:]
        err = 0.0
        iteration = 0
        limits = self.limits
        for iteration in range(1, self.iterations + 1):
            # Contacts come first: when the limits still leave a contact out of reach after a
            # third of the iterations, the rest run without them, from the start again (the
            # limited passes may have bent a limb where the simulation did not, and would
            # hand that bend side on).
            if limits and iteration > max(1, self.iterations // 3) and err > self.tolerance:
                limits = False
                pos = list(x)
                warm[:] = warm_start
            # Then the root: when the contacts are still out of reach after two thirds of the
            # iterations, the root moves toward where the chains to the held contacts want it
            # (a standing rider's legs hold the pelvis; a seated one's within the tether).
            free_root = iteration > max(2, (2 * self.iterations) // 3) and err > self.tolerance and self.root_pulls
            desired = self._backward(pos, tick, warm)
            if free_root:
                base = self._shifted_root(base, tick.root_goal, pos, desired)
            pos[self.root] = base
            self._forward(pos, desired, tick, warm, dirs, rots, limits, collide)
            err = self._contact_error(pos, tick)
            if err < self.tolerance:
                break
        return pos, iteration, err

    def _read_row(self, x, row, hold, strength=None):
        """The tick's inputs out of its flat row (see RowLayout), with the contact targets and
        the root's place made from the integrated positions x (and the pins' strengths of this
        tick, when given)."""
        points = self.points
        U, P = self.n_units, self.n_particles
        goal_dir = [row[i : i + 3] for i in range(0, 3 * U, 3)]
        seg_len = row[3 * U : 4 * U]
        lay = self.layout
        o = lay.pins
        targets = [None] * P
        pinned = []
        pins = self.pins if strength is None else zip((j for j, _pin in self.pins), strength[0])
        for j, pin in pins:
            xj = x[j]
            gx, gy, gz = row[o : o + 3]
            o += 3
            pin = 0.0 if hold else pin
            targets[j] = (xj[0] + pin * (gx - xj[0]), xj[1] + pin * (gy - xj[1]), xj[2] + pin * (gz - xj[2]))
            pinned.append(j)
        o = lay.root
        pp = self.pin_pelvis
        if strength is not None and strength[1] is not None and self.tether is not None:
            pp = strength[1]
        xr, gr, pp = x[self.root], row[o : o + 3], 0.0 if hold else pp
        base = (xr[0] + pp * (gr[0] - xr[0]), xr[1] + pp * (gr[1] - xr[1]), xr[2] + pp * (gr[2] - xr[2]))
        if self.tether is not None:
            dx, dy, dz = base[0] - gr[0], base[1] - gr[1], base[2] - gr[2]
            n = math.sqrt(dx * dx + dy * dy + dz * dz)
            if n > self.tether:
                s = self.tether / n
                base = (gr[0] + dx * s, gr[1] + dy * s, gr[2] + dz * s)
        offsets, centred = [None] * U, [None] * U
        o = lay.clusters
        for u in self.clusters:
            n = 3 * len(points[u])
            offsets[u] = [row[k : k + 3] for k in range(o, o + n, 3)]
            centred[u] = ([row[k : k + 3] for k in range(o + n, o + 2 * n, 3)], row[o + 2 * n : o + 2 * n + 3])
            o += 2 * n + 3
        side = [None] * U
        o = lay.hinges
        for u in self.hinges:
            b = row[o : o + 3]
            o += 3
            if b[0] != 0.0 or b[1] != 0.0 or b[2] != 0.0:
                side[u] = b
        joint_goal = [None] * U
        o = lay.reach
        for u in self.reach_units:
            joint_goal[u] = row[o : o + 3]
            o += 3
        lower_goal = [None] * U
        o = lay.split
        for u in self.split_units:
            lower_goal[u] = row[o : o + 3]
            o += 3
        bend = [None] * U
        o = lay.bent
        for u in self.bent:
            bend[u] = (row[o], row[o + 1])
            o += 2
        belt_goal = row[lay.belt : lay.belt + 3] if self.belt >= 0 else None
        return _Tick(
            goal_dir,
            seg_len,
            targets,
            pinned,
            base,
            gr,
            offsets,
            centred,
            side,
            joint_goal,
            lower_goal,
            bend,
            belt_goal,
        )

    def _backward(self, pos, tick, warm):
        """The backward pass, tips to root; returns the desired position of every point."""
        goal_dir, seg_len, centred = tick.goal_dir, tick.seg_len, tick.centred
        # Backward: tips to root. desired[c] starts as the contact target, if any; a point
        # heading one unit gets that unit's proposal, one heading several their centroid,
        # a free end stays where it is.
        desired = tick.targets[:]
        csum = {}
        for u, h, pts, tail, mode in self.backward:
            if tail >= 0:
                d = desired[tail]
                if d is None:
                    s = csum.get(tail)
                    d = desired[tail] = pos[tail] if s is None else (s[0] / s[3], s[1] / s[3], s[2] / s[3])
            else:
                for c in pts:
                    if desired[c] is None:
                        s = csum.get(c)
                        desired[c] = pos[c] if s is None else (s[0] / s[3], s[1] / s[3], s[2] / s[3])
            if self.belt >= 0 and (tail == self.belt or self.belt in pts):
                # The belt holds the chest: what the chains above want of it is kept within
                # the belt's slack, and the spine below is drawn to that.
                desired[self.belt] = _within(desired[self.belt], tick.belt_goal, self.belt_slack)
                d = desired[tail] if tail >= 0 else d
            if not mode:
                continue
            ph = pos[h]
            if tail >= 0:
                dx, dy, dz = ph[0] - d[0], ph[1] - d[1], ph[2] - d[2]
                n = math.sqrt(dx * dx + dy * dy + dz * dz)
                L = seg_len[u]
                if n < 1e-12:
                    g = goal_dir[u]
                    cand = (d[0] - L * g[0], d[1] - L * g[1], d[2] - L * g[2])
                else:
                    k = L / n
                    cand = (d[0] + k * dx, d[1] + k * dy, d[2] + k * dz)
            else:
                cand = self._fit_cluster_head(u, ph, pts, desired, centred[u], warm[u], tick.offsets[u], self.line[u])
            if mode == 1:
                desired[h] = cand
            else:
                s = csum.get(h)
                csum[h] = (
                    (cand[0], cand[1], cand[2], 1)
                    if s is None
                    else (s[0] + cand[0], s[1] + cand[1], s[2] + cand[2], s[3] + 1)
                )

        return desired

    def _forward(self, pos, desired, tick, warm, dirs, rots, limits, collide=None):
        """The forward pass, root to tips, in place on pos (and the warm starts, directions and
        rotations of the units). A segment's rotation (the shortest arc from its goal
        direction) is made only when a child needs it: a cone child first tries the cheap
        sufficient test of _inside_cone."""
        goal_dir, seg_len, targets, offsets = tick.goal_dir, tick.seg_len, tick.targets, tick.offsets
        side, joint_goal, lower_goal, bend = tick.side, tick.joint_goal, tick.lower_goal, tick.bend
        cone_cos, cone_sin = self.cone_cos, self.cone_sin
        U = self.n_units
        belt = self.belt
        aim = [None] * U if self.split_reach else self.no_aims
        for u, h, pts, tail, pu, rch, seg_parent, cone in self.forward:
            ph = pos[h]
            if tail >= 0:
                d = desired[tail] if aim[u] is None else aim[u]
                g = goal_dir[u]
                dx, dy, dz = d[0] - ph[0], d[1] - ph[1], d[2] - ph[2]
                n = math.sqrt(dx * dx + dy * dy + dz * dz)
                if n < 1e-12:
                    if pu >= 0:
                        rp = rots[pu]
                        if rp is None:
                            rp = rots[pu] = arc(goal_dir[pu], dirs[pu])
                        dvec = mat_vec(rp, g)
                    else:
                        dvec = g
                else:
                    dvec = (dx / n, dy / n, dz / n)
                if rch is not None:
                    upper, lower, joint, contact = rch
                    t = targets[contact]
                    if len(upper) == 1 and len(lower) == 1:
                        dvec = _two_bone(ph, dvec, t, seg_len[u], seg_len[lower[0]], joint_goal[u])
                    else:
                        dvec = self._split_reach(
                            u, ph, desired[joint], t, joint_goal[u], lower_goal[u], goal_dir, seg_len, aim, dvec
                        )
                if (
                    limits
                    and pu >= 0
                    and not (seg_parent and cone and _inside_cone(dvec, dirs[pu], bend[u], cone_cos[u]))
                ):
                    rp = rots[pu]
                    if rp is None:
                        rp = rots[pu] = arc(goal_dir[pu], dirs[pu])
                    if cone:
                        r0, r1, r2, r3, r4, r5, r6, r7, r8 = rp
                        ref = (
                            r0 * g[0] + r1 * g[1] + r2 * g[2],
                            r3 * g[0] + r4 * g[1] + r5 * g[2],
                            r6 * g[0] + r7 * g[1] + r8 * g[2],
                        )
                        if dvec[0] * ref[0] + dvec[1] * ref[1] + dvec[2] * ref[2] < cone_cos[u]:
                            dvec = _cone(dvec, ref, cone_cos[u], cone_sin[u])
                    else:
                        dvec = self._limit(u, dvec, g, rp, goal_dir, side)
                L = seg_len[u]
                if tail == belt:
                    dvec = _belted(ph, dvec, L, tick.belt_goal, self.belt_slack)
                pt = (ph[0] + L * dvec[0], ph[1] + L * dvec[1], ph[2] + L * dvec[2])
                if collide is not None:
                    if collide.plan.unit_caps[u] is not None:
                        out = collide.segment(u, ph, pt, L)
                    elif rch is not None and collide.plan.reach_caps[u] is not None:
                        out = collide.elbow(u, ph, pt, targets[rch[3]])
                    else:
                        out = pt
                    if out is not pt:
                        pt = out
                        dvec = ((pt[0] - ph[0]) / L, (pt[1] - ph[1]) / L, (pt[2] - ph[2]) / L)
                pos[tail] = pt
                dirs[u] = dvec
                rots[u] = None
            else:
                offs = offsets[u]
                r = fit_rotation(_covariance(ph, pts, desired, offs)[0], warm[u], exact=False)
                if self.line[u] is not None:
                    r = _untwisted(r, offs, *self.line[u])
                if limits and pu >= 0:
                    g = goal_dir[u]
                    cur = mat_vec(r, g)
                    if not (seg_parent and cone and _inside_cone(cur, dirs[pu], bend[u], cone_cos[u])):
                        rp = rots[pu]
                        if rp is None:
                            rp = rots[pu] = arc(goal_dir[pu], dirs[pu])
                        lim = self._limit(u, cur, g, rp, goal_dir, side)
                        if lim is not cur:
                            # arc() of a direction nearly opposite its limit loses
                            # orthogonality at 1e-7; kept warm over many iterations it
                            # would compound, so the product is made a rotation again.
                            r = orthonormal(mat_mul(arc(cur, lim), r))
                if belt >= 0 and belt in pts:
                    r = self._belt_cluster(r, ph, pts, offs, tick.belt_goal)
                if collide is not None and collide.plan.unit_caps[u] is not None:
                    r = collide.cluster(u, ph, pts, offs, r)
                warm[u] = r
                rots[u] = r
                r0, r1, r2, r3, r4, r5, r6, r7, r8 = r
                for c, (ox, oy, oz) in zip(pts, offs):
                    pos[c] = (
                        ph[0] + r0 * ox + r1 * oy + r2 * oz,
                        ph[1] + r3 * ox + r4 * oy + r5 * oz,
                        ph[2] + r6 * ox + r7 * oy + r8 * oz,
                    )

    def _belt_cluster(self, r, ph, pts, offs, goal):
        """A cluster's rotation turned so that its belted point stays within the slack of its
        goal."""
        ox, oy, oz = offs[pts.index(self.belt)]
        L = math.sqrt(ox * ox + oy * oy + oz * oz)
        if L < 1e-12:
            return r
        cur = mat_vec(r, (ox / L, oy / L, oz / L))
        new = _belted(ph, cur, L, goal, self.belt_slack)
        return r if new is cur else orthonormal(mat_mul(arc(cur, new), r))

    @staticmethod
    def _contact_error(pos, tick):
        """The farthest a pinned point is from its target, m."""
        err = 0.0
        targets = tick.targets
        for j in tick.pinned:
            p, t = pos[j], targets[j]
            e = (p[0] - t[0]) ** 2 + (p[1] - t[1]) ** 2 + (p[2] - t[2]) ** 2
            if e > err:
                err = e
        return math.sqrt(err)

    def _split_reach(self, u, ph, joint_now, target, upper_chord, lower_chord, goal_dir, seg_len, aim, dvec):
        """The two-bone reach of a limb whose bones are split in halves (deform rigs): each half
        chain keeps its goal shape (the bend between its halves too) and turns as one piece, by
        the shortest arc from its goal chord to the chord the two-bone reach gives. Sets where
        the later units of the limb aim in this pass; returns the first unit's direction (dvec
        when the contact is out of reach)."""
        upper, lower, _joint, _contact = self.reach[u]
        dx, dy, dz = joint_now[0] - ph[0], joint_now[1] - ph[1], joint_now[2] - ph[2]
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        l1 = math.sqrt(upper_chord[0] ** 2 + upper_chord[1] ** 2 + upper_chord[2] ** 2)
        l2 = math.sqrt(lower_chord[0] ** 2 + lower_chord[1] ** 2 + lower_chord[2] ** 2)
        if n < 1e-12 or l1 < 1e-12 or l2 < 1e-12:
            return dvec
        pole = (dx / n, dy / n, dz / n)
        chord = _two_bone(ph, pole, target, l1, l2, upper_chord)
        if chord is pole:
            return dvec
        turn = arc((upper_chord[0] / l1, upper_chord[1] / l1, upper_chord[2] / l1), chord)
        cx = cy = cz = 0.0
        for k in upper:
            g, L = goal_dir[k], seg_len[k]
            cx, cy, cz = cx + L * g[0], cy + L * g[1], cz + L * g[2]
            if k != upper[0]:
                o = mat_vec(turn, (cx, cy, cz))
                aim[k] = (ph[0] + o[0], ph[1] + o[1], ph[2] + o[2])
        e = (ph[0] + l1 * chord[0], ph[1] + l1 * chord[1], ph[2] + l1 * chord[2])
        if len(upper) > 1:
            aim[upper[-1]] = e  # the joint itself, not its rounding
        ex, ey, ez = target[0] - e[0], target[1] - e[1], target[2] - e[2]
        m = math.sqrt(ex * ex + ey * ey + ez * ez)
        if len(lower) > 1 and m > 1e-12:
            turn2 = arc((lower_chord[0] / l2, lower_chord[1] / l2, lower_chord[2] / l2), (ex / m, ey / m, ez / m))
            cx = cy = cz = 0.0
            for k in lower[:-1]:
                g, L = goal_dir[k], seg_len[k]
                cx, cy, cz = cx + L * g[0], cy + L * g[1], cz + L * g[2]
                o = mat_vec(turn2, (cx, cy, cz))
                aim[k] = (e[0] + o[0], e[1] + o[1], e[2] + o[2])
            aim[lower[-1]] = target
        return mat_vec(turn, goal_dir[upper[0]])

    def _shifted_root(self, base, goal_root, pos, desired):
        """The root moved by the mean pull of the chains to the held contacts (their desired
        positions at the root's points, less where the points are), kept within root_reach of
        its goal position."""
        sx = sy = sz = 0.0
        for c in self.root_pulls:
            d, p = desired[c], pos[c]
            sx += d[0] - p[0]
            sy += d[1] - p[1]
            sz += d[2] - p[2]
        n = len(self.root_pulls)
        bx, by, bz = base[0] + sx / n - goal_root[0], base[1] + sy / n - goal_root[1], base[2] + sz / n - goal_root[2]
        r = math.sqrt(bx * bx + by * by + bz * bz)
        if r > self.root_reach:
            k = self.root_reach / r
            bx, by, bz = bx * k, by * k, bz * k
        return (goal_root[0] + bx, goal_root[1] + by, goal_root[2] + bz)

    @staticmethod
    def _fit_cluster_head(u, ph, pts, desired, centred, warm, offsets, line):
        """Backward pass of a cluster: fit its goal shape to its current head and desired points
        and return where the fit puts the head. centred: the goal offsets of the points and of
        the head from the goal centroid (they sum to zero, so the targets need no centring);
        offsets: those from the head; line: Body.line_clusters' entry, or None."""
        offs, head_off = centred
        a, (sx, sy, sz) = _covariance(ph, pts, desired, offs)
        r = fit_rotation(a, warm, iterations=1, exact=False)
        if line is not None:
            r = _untwisted(r, offsets, *line)
        n = len(pts) + 1.0
        ro = mat_vec(r, head_off)
        return (ph[0] + sx / n + ro[0], ph[1] + sy / n + ro[1], ph[2] + sz / n + ro[2])

    def _limit(self, u, d, gdir, rp, goal_dir, side):
        """Project direction d of unit u into its joint limit relative to the parent's rotation rp.

        Returns d itself (the same object) when it is already inside the limit.
        """
        ref = mat_vec(rp, gdir)
        if self.kinds[u] == "cone":
            cc = self.cone_cos[u]
            if d[0] * ref[0] + d[1] * ref[1] + d[2] * ref[2] >= cc:
                return d
            return _cone(d, ref, cc, self.cone_sin[u])
        # Hinge (elbow, knee): the bend angle is at most hinge_max, and the bend plane may turn
        # about the parent bone (the upper arm's or thigh's twist) by at most hinge_twist from
        # the authored plane, so the joint never bends backwards. A limb authored straight has
        # no bend side, so either side is allowed. side[u]: the authored bend side in the goal
        # pose (perpendicular to the parent, in the authored plane). Inside the limit no angle
        # is computed: the tests on the cosines are the same tests.
        bs = side[u]
        if bs is None:
            return d
        pd = mat_vec(rp, goal_dir[self.parents[u]])
        c = d[0] * pd[0] + d[1] * pd[1] + d[2] * pd[2]
        px, py, pz = d[0] - c * pd[0], d[1] - c * pd[1], d[2] - c * pd[2]
        sn = math.sqrt(px * px + py * py + pz * pz)
        if sn < 1e-9:
            return d
        bx, by, bz = mat_vec(rp, bs)
        cx, cy, cz = pd[1] * bz - pd[2] * by, pd[2] * bx - pd[0] * bz, pd[0] * by - pd[1] * bx
        cos_phi = (px * bx + py * by + pz * bz) / sn
        sin_phi = (px * cx + py * cy + pz * cz) / sn
        if cos_phi < 0 and ref[0] * pd[0] + ref[1] * pd[1] + ref[2] * pd[2] > self.cos_slack:
            # authored straight: bending to the other side is just as allowed
            bx, by, bz, cx, cy, cz = -bx, -by, -bz, -cx, -cy, -cz
            cos_phi, sin_phi = -cos_phi, -sin_phi
        if cos_phi >= self.cos_twist and c >= self.cos_hinge_max:
            return d
        tw = self.hinge_twist
        phi = min(max(math.atan2(sin_phi, cos_phi), -tw), tw)
        theta = min(math.atan2(sn, c), self.hinge_max)
        cp, sp = math.cos(phi), math.sin(phi)
        nx, ny, nz = cp * bx + sp * cx, cp * by + sp * cy, cp * bz + sp * cz
        ct, st = math.cos(theta), math.sin(theta)
        return (ct * pd[0] + st * nx, ct * pd[1] + st * ny, ct * pd[2] + st * nz)
