"""Balance IK (talk section 2): goal poses that keep the centre of mass over the support.

The goal pose is the authored pose with joint rotation increments that (a) keep the contacts
(hands, feet) where the authored pose has them, (b) move the centre of mass (COM), projected on
the plane perpendicular to gravity, onto the reference point, and (c) stay as close to the
authored pose as (a) and (b) allow. Contacts have priority; the COM task is solved in their null
space, and a posture term pulls back toward the authored pose in what freedom is left.

Every joint is a ball joint with increments about the world axes; elbows and knees turn about
their hinge axis only. The solve depends on the authored pose and the vehicle's motion, not on
the simulated state, so all frames are solved at once as batched linear algebra.

Masses are de Leva's; each bone's mass sits at its midpoint (a simplification of de Leva's
segment COM positions, which lie between 40 and 50 % along most segments). Seated, the COM that
is balanced is that of the body above the seat (the legs rest on the floor and the pedals);
standing, it is the whole body's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import pose as posemod
from .body import base_role
from .limits import cone_limits, contact_groups
from .motion import GRAVITY, lagged, rotation_part, upright_axis

# How much each region turns in the balance solve, relative to the others.
_MOBILITY = {"neck": 0.3, "head": 0.3}
_MAX_STEP = 0.2  # rad per joint and iteration


def rotation_vectors_to_matrices(w: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations exp([w]) of rotation vectors (..., 3), radians: the matrix of the
    unit quaternion (cos(a/2), sin(a/2) w/a), written out."""
    ang = np.sqrt(np.sum(w * w, axis=-1))
    half = 0.5 * ang
    # sin(half)/ang, with its limit 1/2 at zero
    k = np.where(ang > 1e-12, np.sin(half) / np.where(ang > 1e-12, ang, 1.0), 0.5)
    qw = np.cos(half)
    x, y, z = w[..., 0] * k, w[..., 1] * k, w[..., 2] * k
    out = np.empty(w.shape[:-1] + (3, 3))
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, qw * x, qw * y, qw * z
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
    return out


@dataclass(frozen=True)
class BalanceResult:
    """world: (F, B, 4, 4) goal-pose bone world matrices. balanced: (F,) frames the solve
    changed. warnings: messages the caller can show. iterations: iterations run."""

    world: np.ndarray
    balanced: np.ndarray
    warnings: tuple
    iterations: int


class BalanceModel:
    """The static part of the balance solve for one body and one set of settings."""

    def __init__(self, body, settings):
        self.body = body
        self.settings = settings
        self.parent_of = np.asarray(body.motion_parent)
        self.unit_of_bone = np.asarray(body.unit_of_bone)
        self._plans = {}
        units = body.units
        U = len(units)
        self.n_units = U
        sub = np.zeros((U, U), dtype=bool)  # sub[j, b]: unit b is in the subtree of j
        for b in range(U):
            j = b
            while j >= 0:
                sub[j, b] = True
                j = units[j].parent
        self.sub = sub
        self.standing = settings.balance_mode == "STANDING"
        mass = body.bone_mass[body.sim_bones].copy()
        if not self.standing:
            # Seated, the legs rest on the floor and pedals: balance what sits on the seat.
            legs = np.array([base_role(body.roles[u.bone]) in ("thigh", "shin", "foot", "toe") for u in units])
            mass[legs] = 0.0
        self.mass = mass / mass.sum()
        self.msub = np.maximum(sub.astype(float) @ self.mass, 1e-12)
        owner = np.full(body.n_particles, -1)
        for i, u in enumerate(units):
            for c in u.points:
                owner[c] = i
        self.owner = owner

        hold = {p for parts, _pin in contact_groups(body, settings) for p in parts}
        self.contacts = np.array(sorted(hold), dtype=np.int64)
        self.movers = np.array(
            [sub[:, owner[p]] if owner[p] >= 0 else np.zeros(U, bool) for p in self.contacts]
        ).reshape(len(self.contacts), U)
        self.support = self._support_particles()

        mob = np.ones(U)
        cone = np.full(U, math.pi)
        limits = cone_limits(settings)
        for i, u in enumerate(units):
            mob[i] = _MOBILITY.get(base_role(body.roles[u.bone]), 1.0)
            if settings.joint_limits:
                cone[i] = math.radians(limits.get(u.limit_group, settings.cone_spine if u.kind == "root" else 180.0))
        self.mobility = mob
        self.cone = cone
        self.hinge = np.array([u.kind == "hinge" for u in units])
        # Seated, the pelvis keeps its place on the seat and the legs (massless here) keep
        # their pose, so they and the feet's contacts drop out of the solve.
        active = np.ones(U, dtype=bool)
        if not self.standing:
            active[0] = False
            active[[base_role(body.roles[u.bone]) in ("thigh", "shin", "foot", "toe") for u in units]] = False
        self.active = np.flatnonzero(active)
        moved = self.movers[:, self.active].any(axis=1) if len(self.contacts) else np.zeros(0, bool)
        self.solve_contacts = np.flatnonzero(moved)

    def _support_particles(self) -> np.ndarray:
        """Particles that span the support polygon: feet (and the seat when seated)."""
        body, s = self.body, self.settings
        pts = []
        for group, parts in body.contacts.items():
            if base_role(group) == "foot" and s.contact_feet:
                pts += list(parts)
        for b, role in enumerate(body.roles):
            if base_role(role) == "toe" and s.contact_feet:
                pts.append(int(body.tail_particle[b]))
        seat = []
        if not self.standing and s.contact_pelvis:
            seat.append(body.root_particle)
            for b, role in enumerate(body.roles):
                if base_role(role) == "thigh":
                    seat.append(int(body.head_particle[b]))
        # The surface the balanced mass rests on: the seat when seated, else the feet.
        self.base = np.array(sorted(set(seat or pts)), dtype=np.int64)
        return np.array(sorted(set(pts + seat)), dtype=np.int64)

    # -- quantities of a pose (all batched over frames) -----------------------------------------

    def bone_ends(self, world):
        """(F, U, 3) heads and tails of the simulated bones."""
        heads = world[:, self.body.sim_bones][..., :3, 3]
        return heads, posemod.bone_tails(self.body, world, heads)

    def com(self, world) -> np.ndarray:
        """(F, 3) centre of mass, world, metres."""
        return self._com(*self.bone_ends(world))

    def com_jacobian(self, world) -> np.ndarray:
        """(F, 3, 3U) d COM / d theta (every unit), Kajita's resolved-momentum form.

        Column (j, k) is (m_j / M) e_k x (c_j - r_j), with m_j and c_j the mass and COM of the
        whole subtree below joint j, r_j the joint (the bone's head), e_k the world axes.
        """
        return self._com_jacobian(*self.bone_ends(world))

    def contact_jacobian(self, world, points) -> np.ndarray:
        """(F, 3n, 3U) d contact points / d theta: e_k x (p - r_j) for every joint above p."""
        return self._contact_jacobian(self.bone_ends(world)[0], points)

    def _com(self, heads, tails):
        return (self.mass[None, None, :] @ (0.5 * (heads + tails)))[:, 0]

    def _com_jacobian(self, heads, tails, units=None):
        units = np.arange(self.n_units) if units is None else units
        c = 0.5 * (heads + tails)
        msub = self.msub[units]
        csub = ((self.sub[units] * self.mass) @ c) / msub[None, :, None]
        return _cross_columns(msub[None, :, None] * (csub - heads[:, units]))

    def _contact_jacobian(self, heads, points, contacts=None, units=None):
        contacts = np.arange(len(self.contacts)) if contacts is None else contacts
        units = np.arange(self.n_units) if units is None else units
        rel = points[:, contacts, None, :] - heads[:, None, units, :]  # (F, n, U, 3)
        rel = rel * self.movers[contacts][:, units][None, :, :, None]
        return _contact_blocks(rel)

    def rotate_subtrees(self, world, dtheta, dtrans=None, moving=None) -> np.ndarray:
        """Apply increments: each simulated bone's subtree turns by exp(dtheta_j) about its head.

        world: (F, B, 4, 4). dtheta: (F, U, 3) rotation vectors, world axes. dtrans: (F, 3)
        translation of the root simulated bone, or None. moving: the units whose increments
        may be non-zero (the others' are taken as zero and cost nothing), or None for all.
        Unsimulated bones keep their local transforms. To first order a point p moves by
        sum_j dtheta_j x (p - r_j) (+ dtrans).
        """
        # Each simulated bone b moves rigidly by T_b = T_parent M_b, where M_b turns about b's
        # head (and, for the root, translates); a bone's new matrix is T_b W_b. No inverses.
        # Bones with no moving unit at or above them keep their matrices (T = I).
        mv = np.arange(self.n_units) if moving is None else np.asarray(moving, dtype=np.int64)
        if dtrans is not None and 0 not in mv:
            mv = np.concatenate([[0], mv])
        levels, still = self._subtree_plan(tuple(mv.tolist()))
        F = len(world)
        sim = self.body.sim_bones[mv]
        rot = rotation_vectors_to_matrices(dtheta[:, mv])  # (F, M, 3, 3)
        heads = world[:, sim][..., :3, 3]
        m = np.broadcast_to(np.eye(4), (F, len(mv), 4, 4)).copy()
        m[..., :3, :3] = rot
        m[..., :3, 3] = heads - (rot @ heads[..., None])[..., 0]
        if dtrans is not None:
            m[:, int(np.flatnonzero(mv == 0)[0]), :3, 3] += dtrans
        t = np.empty((F, self.body.n_bones, 4, 4))
        t[:, still] = np.eye(4)
        for top, (below, below_parent, below_slot), (follow, follow_parent) in levels:  # parents first
            t[:, top[0]] = m[:, top[1]]
            t[:, below] = t[:, below_parent] @ m[:, below_slot]
            t[:, follow] = t[:, follow_parent]
        return t @ world

    def _subtree_plan(self, moving: tuple):
        """For rotate_subtrees, per depth level: moving bones under no moved bone (bones, their
        slots in `moving`), moving bones under a moved one (bones, parents, slots), and other
        bones under a moved one (bones, parents); and the bones that do not move."""
        plan = self._plans.get(moving)
        if plan is not None:
            return plan
        slot = np.full(self.n_units, -1)
        slot[list(moving)] = np.arange(len(moving))
        unit = self.unit_of_bone
        moves = np.zeros(self.body.n_bones, dtype=bool)
        moves[unit >= 0] = slot[unit[unit >= 0]] >= 0
        affected = np.zeros(self.body.n_bones, dtype=bool)
        levels = []
        for level in posemod.depth_levels(self.body, self.parent_of):
            p = self.parent_of[level]
            under = np.where(p >= 0, affected[np.maximum(p, 0)], False)
            top = level[moves[level] & ~under]
            below = level[moves[level] & under]
            follow = level[~moves[level] & under]
            levels.append(
                (
                    (top, slot[unit[top]]),
                    (below, self.parent_of[below], slot[unit[below]]),
                    (follow, self.parent_of[follow]),
                )
            )
            affected[level] = moves[level] | under
        plan = (levels, np.flatnonzero(~affected))
        self._plans[moving] = plan
        return plan

    # -- the solve ---------------------------------------------------------------------------------

    def solve(
        self, world, vehicle, accel, fps=None, starts=(0,), across=None, amount=None, curves=None
    ) -> BalanceResult:
        """Balance every frame. world: (F, B, 4, 4) authored bone world matrices. vehicle:
        (F, 4, 4) vehicle world matrices. accel: (F, 3) vehicle acceleration at the seat, m/s^2.
        fps, starts: the frame rate and the frames where continuous segments start, for the
        reaction time (see felt_force; without fps the rider reacts at once). across: the
        rider's left-right axis in the vehicle's frame, for the feet-in-place limit. amount:
        (F,) the settings' amount at every frame, when it is keyed (else the settings'). curves:
        the keyed settings, for the balance's own (felt_forces)."""
        s = self.settings
        F = len(world)
        none = np.zeros(F, dtype=bool)
        if not s.balance_enabled:
            return BalanceResult(world, none, (), 0)
        if len(self.support) == 0 or (self.standing and not s.contact_feet):
            return BalanceResult(
                world,
                none,
                ("balance skipped: no support contact is enabled (enable the feet, or the pelvis when seated)",),
                0,
            )
        warnings = []
        g, pull = felt_forces(vehicle, accel, s, fps, starts, across, curves)
        gnorm = np.linalg.norm(g, axis=-1)
        down = g / np.maximum(gnorm, 1e-12)[:, None]
        plane = _plane_axes(down)  # (F, 2, 3)
        points0 = posemod.joint_points(self.body, world)
        targets = points0[:, self.contacts]
        com0 = self.com(world)
        ref, bad_support = self._reference(points0, com0, vehicle, plane)
        here = _mv(plane, com0)
        a = s.amount if amount is None else np.asarray(amount, float)[:, None]
        ref = here + (s.com_weight * a) * (ref - here)
        if pull.any():
            ref = ref + a * self._carried(points0, com0, vehicle, plane, pull, gnorm, fps, starts)
        want = ref - here
        shift = np.linalg.norm(want, axis=-1)
        active = ~bad_support & (gnorm > 1e-6) & (shift > 1e-12)
        too_far = active & (shift > s.balance_max_shift)
        if bad_support.any():
            warnings.append(
                f"balance skipped on {int(bad_support.sum())} frames: the support polygon "
                "is degenerate (the feet and seat points are in a line)"
            )
        if too_far.any():
            warnings.append(
                f"balance skipped on {int(too_far.sum())} frames: the centre of mass would "
                f"have to move more than balance_max_shift ({s.balance_max_shift} m)"
            )
        active &= ~too_far
        if not active.any():
            return BalanceResult(world, none, tuple(warnings), 0)

        idx = np.flatnonzero(active)
        cur = world[idx]
        pl, rf = plane[idx], ref[idx]
        act, cons = self.active, self.solve_contacts
        tg = targets[idx][:, cons]
        A, nf = len(act), len(idx)
        n_free = 3 if self.standing else 0
        sw = np.sqrt(np.concatenate([np.repeat(self.mobility[act], 3), np.ones(n_free)]))
        hinge, cone = self.hinge[act], self.cone[act]
        theta = np.zeros((nf, A, 3))
        full = np.zeros((nf, self.n_units, 3))
        lam2 = s.balance_damping**2
        it = 0
        for it in range(1, s.balance_iterations + 1):  # noqa: B007 - the count is read after the loop
            heads, tails = self.bone_ends(cur)
            allpts = self._points(heads, tails)
            cpts = allpts[:, self.contacts]
            e1 = (tg - cpts[:, cons]).reshape(nf, -1)
            e2 = rf - _mv(pl, self._com(heads, tails))
            if max(np.abs(e1).max(initial=0.0), np.abs(e2).max()) < 1e-6:  # a micron
                break
            j1 = self._contact_jacobian(heads, cpts, cons, act)
            j2 = pl @ self._com_jacobian(heads, tails, act)
            if n_free:
                j1 = np.concatenate(
                    [j1, np.broadcast_to(np.tile(np.eye(3), (len(cons), 1)), (nf, 3 * len(cons), 3))], -1
                )
                j2 = np.concatenate([j2, pl], -1)
            axes = self._hinge_axes(cur, allpts)[:, act]
            j1, j2 = _restrict_hinges(j1, hinge, axes) * sw, _restrict_hinges(j2, hinge, axes) * sw
            z = np.concatenate([-s.posture_weight * theta.reshape(nf, -1), np.zeros((nf, n_free))], -1) / sw
            step = _prioritised_step(j1, e1, j2, e2, z, lam2) * sw
            dth = _project_hinges(step[:, : 3 * A].reshape(nf, A, 3), hinge, axes)
            big = np.linalg.norm(dth, axis=-1, keepdims=True)
            dth = dth * np.minimum(1.0, _MAX_STEP / np.maximum(big, 1e-300))
            new = theta + dth
            ang = np.linalg.norm(new, axis=-1)
            over = ang > cone[None, :]
            if over.any():
                new = np.where(over[..., None], new * (cone[None, :] / np.maximum(ang, 1e-300))[..., None], new)
                dth = new - theta
            theta = new
            full[:, act] = dth
            cur = self.rotate_subtrees(cur, full, step[:, 3 * A :] if n_free else None, act)
        tg = targets[idx]

        # Never hand on a broken pose: frames that lost a contact or went non-finite keep the
        # authored pose.
        err = np.linalg.norm(posemod.joint_points(self.body, cur)[:, self.contacts] - tg, axis=-1)
        err = err.max(axis=-1) if len(self.contacts) else np.zeros(len(idx))
        broken = ~np.isfinite(cur).all(axis=(1, 2, 3)) | ~(err < 1e-3)
        if broken.any():
            warnings.append(
                f"balance skipped on {int(broken.sum())} frames: the reference point is out "
                "of reach without letting go of a contact"
            )
        out = world.copy()
        keep = idx[~broken]
        out[keep] = cur[~broken]
        balanced = none.copy()
        balanced[keep] = True
        return BalanceResult(out, balanced, tuple(warnings), it)

    def _carried(self, points, com, vehicle, plane, pull, gnorm, fps, starts):
        """(F, 2) how far the unbalanced pull carries the centre of mass with it, in plane
        coordinates: `unbalanced_response` times the shift that would balance the pull (the COM's
        height h over its support times pull / g), in the pull's direction, moving with it as a
        pendulum of that height falls (rising over sqrt(h / g)) and coming back over
        `unbalanced_recovery_time`."""
        s = self.settings
        up = vehicle[:, :3, 2] / np.linalg.norm(vehicle[:, :3, 2], axis=-1, keepdims=True)
        height = np.maximum(np.sum((com - points[:, self.base].mean(axis=1)) * up, axis=-1), 0.0)
        g = float(np.linalg.norm(GRAVITY))
        rise = math.sqrt(float(np.median(height)) / g)
        pull = _carried_over_time(
            pull, rotation_part(vehicle), list(starts) + [len(pull)], fps, rise, s.unbalanced_recovery_time
        )
        scale = s.unbalanced_response * height / np.maximum(gnorm, 1e-12)
        return _mv(plane, pull) * scale[:, None]

    def _hinge_axes(self, world, pts) -> np.ndarray:
        """(F, U, 3) hinge axes of the current pose (zeros where a unit is no hinge)."""
        out = np.zeros(pts.shape[:1] + (self.n_units, 3))
        hinges = np.flatnonzero(self.hinge)
        if len(hinges):
            xa = world[:, [self.body.units[u].bone for u in hinges]][..., :3, 0]
            xa = xa / np.linalg.norm(xa, axis=-1, keepdims=True)
            out[:, hinges] = posemod.unit_geometry(self.body, pts, xa, hinges)[2]
        return out

    def _points(self, heads, tails):
        """(F, P, 3) particle positions from the simulated bones' heads and tails (as
        pose.joint_points gives them from the bone matrices)."""
        body = self.body
        out = np.empty((heads.shape[0], body.n_particles, 3))
        out[:, body.tail_particle[body.sim_bones]] = tails
        out[:, body.head_particle[body.sim_bones]] = heads
        return out

    def _reference(self, points, com, vehicle, plane):
        """(F, 2) reference point in plane coordinates, and (F,) frames with no usable support."""
        s = self.settings
        sup = points[:, self.support]
        F = len(points)
        bad = np.zeros(F, dtype=bool)
        if s.balance_reference == "AUTHORED":
            # Where the authored COM stands over what carries it (the seat, or the feet),
            # measured along the vehicle's up axis: on level ground under plain gravity this is
            # the COM itself, so the authored pose is kept.
            up = vehicle[:, :3, 2] / np.linalg.norm(vehicle[:, :3, 2], axis=-1, keepdims=True)
            base = points[:, self.base].mean(axis=1)
            foot = com - np.sum((com - base) * up, axis=-1, keepdims=True) * up
            return np.einsum("fij,fj->fi", plane, foot), bad
        q = np.einsum("fij,fpj->fpi", plane, sup)  # (F, n, 2)
        c2 = np.einsum("fij,fj->fi", plane, com)
        out = np.empty((F, 2))
        for f in range(F):
            hull = _convex_hull(q[f])
            area, centroid = _polygon_centroid(hull)
            if area < 1e-4:  # under 1 cm^2: no polygon to balance over
                bad[f] = True
                out[f] = c2[f]
            elif s.balance_reference == "CENTROID":
                out[f] = centroid
            else:
                out[f] = c2[f] if _inside(hull, c2[f]) else _closest_on_polygon(hull, c2[f])
        return out, bad


def felt_force(vehicle, accel, settings, fps=None, starts=(0,), across=None) -> np.ndarray:
    """(F, 3) world, m/s^2: the force per unit mass the rider balances against, frame by frame
    (the first of felt_forces)."""
    return felt_forces(vehicle, accel, settings, fps, starts, across)[0]


def _keyed(curves, settings, name, F):
    """A balance setting: its (F, 1) values when keyed (FrameInputs.curves), else its number."""
    v = (curves or {}).get(name)
    return getattr(settings, name) if v is None else np.asarray(v, float)[:F, None]


def felt_forces(vehicle, accel, settings, fps=None, starts=(0,), across=None, curves=None):
    """((F, 3), (F, 3)) world, m/s^2: the force per unit mass the rider balances against, and
    the part of what it feels that it cannot balance, frame by frame.

    What a body feels is the specific force, gravity minus the vehicle's acceleration (an
    accelerometer's reading, negated); a rider balances against a share k of it
    (`lean_into_acceleration`), and holds the rest of its posture against its upright, which is
    the vehicle's own for a seated rider (the seat carries it: a car that rolls in a turn or
    dives when it brakes does not lean it into the turn or back) and the world's for a standing
    one (its feet do not: it leans uphill on a slope):

        f = k (g - a) + (1 - k) u,  u = -|g| up_vehicle (seated) or g (standing),

    taken in the vehicle's frame and answered there a reaction time late
    (`balance_reaction_time`: delayed by half of it, then two first-order lags of half),
    causally, from its value at the start of each continuous segment (a shot starts settled),
    and tilted from the upright by at most `balance_max_lean`. Without fps (or with no
    reaction time) the rider reacts at once.

    A standing rider balances with its feet in place only up to `balance_limit` fore and aft
    (along its facing; `across` (3,) is its left-right axis in the vehicle's frame, and without
    it the limit holds every way): its feet are a foot long that way, and side by side they
    hold it sideways up to the lean's cap. The part of f across its upright that its balance
    does not answer (the second array) is beyond that limit
    and the lean's cap, or not answered yet (a pull's first tenths of a second, before the
    reaction, and its end, when the rider still leans against it). How the body moves with
    it is the balance model's (BalanceModel._carried). Seated riders give zeros there.

    curves: the keyed settings (FrameInputs.curves): the strength, the limit, the lean's cap and
    the reaction time may change from frame to frame (the reaction's delay and lags then follow
    the time at each frame, reading only frames before it)."""
    s = settings
    vehicle = np.asarray(vehicle, float)
    F = len(vehicle)
    rot = rotation_part(vehicle)  # (F, 3, 3)
    k = _keyed(curves, s, "lean_into_acceleration", F)
    g = np.broadcast_to(GRAVITY, (len(vehicle), 3))
    standing = s.balance_mode == "STANDING"
    if standing:
        rest = g
    else:
        rest = -float(np.linalg.norm(GRAVITY)) * (rot @ upright_axis(vehicle))
    leans = bool(np.any(k != 0))
    felt = rest if not leans else k * (g - np.asarray(accel, float)) + (1.0 - k) * rest
    raw = felt
    if standing and leans:
        side = None if across is None else _across(rot @ np.asarray(across, float), rest)
        felt = _fore_aft_at_most(felt, rest, side, _keyed(curves, s, "balance_limit", F))
    if leans:
        felt = _tilted_at_most(
            felt,
            rest,
            np.radians(_keyed(curves, s, "balance_max_lean", F)[:, 0])
            if "balance_max_lean" in (curves or {})
            else math.radians(s.balance_max_lean),
        )
    bounds = list(starts) + [len(vehicle)]
    tau = _keyed(curves, s, "balance_reaction_time", F)
    if fps is None or np.all(tau <= 0) or not leans and s.balance_mode != "STANDING":
        return np.array(felt), _unbalanced(raw, felt, rest, standing and leans)
    answered = _answered(felt, rot, bounds, fps, tau)
    unbalanced = _unbalanced(raw, answered, rest, standing and leans)
    if standing and leans:
        # Gravity turning in the vehicle's frame (a bed tilting onto a slope) is answered as late,
        # but it is no pull that throws the body: the feet tilt under it and the late answer is
        # the whole of the lag. Only what the vehicle's acceleration adds is unbalanced.
        unbalanced = unbalanced - _unbalanced(g, _answered(g, rot, bounds, fps, tau), rest, True)
    return answered, unbalanced


def _answered(felt, rot, bounds, fps, tau):
    """(F, 3) world: `felt` (F, 3, world) as the rider answers it, in the vehicle's frame (rot,
    (F, 3, 3)) a reaction time `tau` late: nothing for half of it (a body first lurches with
    the load: a postural answer starts a tenth of a second or so late), then two first-order
    lags of half of it each (an S-shaped rise to leaning against it, most of the way there
    within half a second more), from its value at the start of each segment of `bounds`."""
    local = np.einsum("fji,fj->fi", rot, felt)  # R^T f: in the vehicle's frame
    out = np.empty_like(local)
    if np.ndim(tau):  # keyed: the delay and the lags of each frame's reaction time
        t = np.maximum(np.asarray(tau, float)[:, 0], 0.0)
        delay = 0.5 * t * fps
        c = np.where(t > 0, 1.0 - np.exp(-2.0 / (fps * np.maximum(t, 1e-12))), 1.0)
        for a, b in zip(bounds[:-1], bounds[1:]):
            at = np.clip(np.arange(b - a) - delay[a:b], 0.0, None)
            late = np.stack([np.interp(at, np.arange(b - a), local[a:b, k]) for k in range(3)], -1)
            out[a:b] = _lagged_by(_lagged_by(late, c[a:b]), c[a:b])
        return np.einsum("fij,fj->fi", rot, out)
    delay = 0.5 * tau * fps  # frames
    c = 1.0 - math.exp(-2.0 / (fps * tau))
    for a, b in zip(bounds[:-1], bounds[1:]):
        at = np.clip(np.arange(b - a) - delay, 0.0, None)
        late = np.stack([np.interp(at, np.arange(b - a), local[a:b, k]) for k in range(3)], -1)
        out[a:b] = lagged(lagged(late, c), c)
    return np.einsum("fij,fj->fi", rot, out)


def _lagged_by(values, shares):
    """motion.lagged with a share per step."""
    out = np.empty_like(values)
    y = np.array(values[0], float)
    for k, (x, c) in enumerate(zip(values, shares.tolist())):
        y += c * (x - y)
        out[k] = y
    return out


def _across(v, upright):
    u = upright / np.maximum(np.linalg.norm(upright, axis=-1, keepdims=True), 1e-12)
    return v - np.sum(v * u, axis=-1, keepdims=True) * u


def _fore_aft_at_most(v, upright, side, limit):
    """v (F, 3) with its part across `upright` and across `side` (F, 3; None: every way across
    the upright) at most `limit` long."""
    part = _across(v, upright)
    if side is not None:
        side = side / np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-12)
        part = part - np.sum(part * side, axis=-1, keepdims=True) * side
    n = np.linalg.norm(part, axis=-1, keepdims=True)
    return v - part * np.clip(1.0 - limit / np.maximum(n, 1e-12), 0.0, None)


def _unbalanced(felt, answered, upright, standing):
    """(F, 3) the part of what a standing rider feels across its upright that its balance does
    not answer: beyond what it can hold, and all of it before it has reacted."""
    if not standing:
        return np.zeros(np.shape(felt))
    return _across(felt, upright) - _across(answered, upright)


def _carried_over_time(pull, rot, bounds, fps, rise, recover):
    """The unbalanced pull (F, 3) as the body moves with it, in the vehicle's frame: two
    first-order lags of half of `rise` each while it grows (the body's inertia: it falls with
    the pull as a pendulum does, not at once) and of half of `recover` while it shrinks (a person
    regains its posture over a fraction of a second, not in a snap)."""
    if fps is None:
        return pull
    local = np.einsum("fji,fj->fi", rot, pull)
    up = 1.0 - math.exp(-2.0 / (fps * rise)) if rise > 0 else 1.0
    down = 1.0 - math.exp(-2.0 / (fps * recover)) if recover > 0 else 1.0
    out = np.empty_like(local)
    for a, b in zip(bounds[:-1], bounds[1:]):
        y1, y2 = local[a].copy(), local[a].copy()
        for f in range(a, b):
            x = local[f]
            y1 = y1 + (up if x @ x >= y1 @ y1 else down) * (x - y1)
            y2 = y2 + (up if y1 @ y1 >= y2 @ y2 else down) * (y1 - y2)
            out[f] = y2
    return np.einsum("fij,fj->fi", rot, out)


def _tilted_at_most(v, upright, limit):
    """(F, 3) the vectors v (F, 3) turned toward `upright` (F, 3) where they lean farther than
    `limit` radians from it (their length kept)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    a = v / np.maximum(n, 1e-12)
    u = upright / np.maximum(np.linalg.norm(upright, axis=-1, keepdims=True), 1e-12)
    cos = np.clip(np.sum(a * u, axis=-1), -1.0, 1.0)
    cl, sl = (math.cos(limit), math.sin(limit)) if np.ndim(limit) == 0 else (np.cos(limit), np.sin(limit))
    over = cos < cl
    if not over.any():
        return v
    side = a - cos[:, None] * u
    side /= np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-12)
    if np.ndim(limit):
        cl, sl = cl[:, None], sl[:, None]
    capped = (cl * u + sl * side) * n
    return np.where(over[:, None], capped, v)


def _cross_columns(v: np.ndarray) -> np.ndarray:
    """(F, 3, 3U) the columns e_k x v_j for vectors v (F, U, 3): block j is -skew(v_j)."""
    F, U = v.shape[:2]
    out = np.zeros((F, 3, U, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[:, 0, :, 1], out[:, 0, :, 2] = z, -y
    out[:, 1, :, 0], out[:, 1, :, 2] = -z, x
    out[:, 2, :, 0], out[:, 2, :, 1] = y, -x
    return out.reshape(F, 3, 3 * U)


def _contact_blocks(rel: np.ndarray) -> np.ndarray:
    """(F, 3n, 3U) from (F, n, U, 3) lever arms: block (i, j) is -skew(rel_ij)."""
    F, n, U = rel.shape[:3]
    out = np.zeros((F, n, 3, U, 3))
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    out[:, :, 0, :, 1], out[:, :, 0, :, 2] = z, -y
    out[:, :, 1, :, 0], out[:, :, 1, :, 2] = -z, x
    out[:, :, 2, :, 0], out[:, :, 2, :, 1] = y, -x
    return out.reshape(F, 3 * n, 3 * U)


def _plane_axes(down: np.ndarray) -> np.ndarray:
    """(F, 2, 3) two unit axes spanning the plane perpendicular to each gravity direction."""
    helper = np.where(np.abs(down[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    a = np.cross(down, helper)
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b = np.cross(down, a)
    return np.stack([a, b], axis=1)


def _restrict_hinges(j, hinge, axes):
    """Make hinge joints' three columns act only about their axis: J_j <- J_j a a^T."""
    if not hinge.any():
        return j
    j = j.copy()
    for u in np.flatnonzero(hinge):
        a = axes[:, u]  # (F, 3)
        block = j[..., 3 * u : 3 * u + 3]
        j[..., 3 * u : 3 * u + 3] = (block @ a[:, :, None]) * a[:, None, :]
    return j


def _project_hinges(dth, hinge, axes):
    if not hinge.any():
        return dth
    dth = dth.copy()
    a = axes[:, hinge]
    dth[:, hinge] = np.sum(dth[:, hinge] * a, axis=-1, keepdims=True) * a
    return dth


def _pinv(j, lam2):
    """Damped pseudo-inverse j^T (j j^T + lam2 I)^-1, batched: (F, m, n) -> (F, n, m)."""
    jt = np.swapaxes(j, -1, -2)
    return jt @ np.linalg.inv(j @ jt + lam2 * np.eye(j.shape[1]))


def _dls(j, e, lam2):
    """Damped least-squares step j^T (j j^T + lam2 I)^-1 e, batched: (F, m, n), (F, m) -> (F, n),
    by a linear solve (cheaper than forming the pseudo-inverse for one right-hand side)."""
    jt = np.swapaxes(j, -1, -2)
    return _mv(jt, np.linalg.solve(j @ jt + lam2 * np.eye(j.shape[1]), e[..., None])[..., 0])


def _mv(a, v):
    """Batched matrix-vector product: (F, m, n) x (F, n) -> (F, m)."""
    return (a @ v[..., None])[..., 0]


def _prioritised_step(j1, e1, j2, e2, z, lam2):
    """Contacts first, the COM in their null space, posture z in what is left. Returns (F, n).

    j1, e1: contact rows; j2, e2: COM rows; z: the posture step. Each task's step is damped
    least squares (lam2); the null-space projectors use a nearly undamped pseudo-inverse, since
    a damped one leaks the lower-priority steps into the contacts. A projector
    I - J^T (J J^T + eps I)^-1 J is a contraction for any eps > 0, so this stays stable when J
    loses rank.
    """
    eps = 1e-12
    if j1.shape[1]:
        j1t = np.swapaxes(j1, -1, -2)
        mm = j1 @ j1t
        eye = np.eye(j1.shape[1])
        d1 = _mv(j1t, np.linalg.solve(mm + lam2 * eye, e1[..., None])[..., 0])
        q1 = j1t @ np.linalg.inv(mm + eps * eye)

        def null1(v):
            return v - _mv(q1, _mv(j1, v))

        j2n = j2 - (j2 @ q1) @ j1  # J2 N1
    else:
        d1 = np.zeros(z.shape)
        j2n = j2

        def null1(v):
            return v

    d2 = null1(_dls(j2n, e2 - _mv(j2, d1), lam2))
    zp = null1(z)
    zp = null1(zp - _mv(_pinv(j2n, eps), _mv(j2n, zp)))
    return d1 + d2 + zp


def _convex_hull(p: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (n, 2) (Andrew's monotone chain)."""
    pts = sorted(map(tuple, np.round(p, 12)))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for q in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    for q in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.array(lower[:-1] + upper[:-1])


def _polygon_centroid(poly: np.ndarray):
    """Area and area centroid of a simple polygon (n, 2); area 0 when degenerate."""
    if len(poly) < 3:
        return 0.0, poly.mean(axis=0) if len(poly) else np.zeros(2)
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    area = 0.5 * c.sum()
    if abs(area) < 1e-12:
        return 0.0, poly.mean(axis=0)
    return abs(area), np.array([((x + xn) * c).sum(), ((y + yn) * c).sum()]) / (6.0 * area)


def _inside(poly: np.ndarray, p: np.ndarray) -> bool:
    e = np.roll(poly, -1, axis=0) - poly
    rel = p - poly
    return bool(np.all(e[:, 0] * rel[:, 1] - e[:, 1] * rel[:, 0] >= 0))


def _closest_on_polygon(poly: np.ndarray, p: np.ndarray) -> np.ndarray:
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-300), 0, 1)
    c = a + t[:, None] * ab
    return c[np.argmin(np.sum((c - p) ** 2, axis=1))]
