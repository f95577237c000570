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
  toward the desired positions; joint limits are projected here.
Iterate until every contact is within tolerance or the iteration cap. Contacts win over joint
limits: if the limits keep a contact out of reach for a third of the iterations, the rest run without
them (a crash can fold an arm past its limit rather than let go of the wheel).

This runs once per solver tick for a couple of dozen joints, which is too short for numpy's
per-call cost, so it is written as plain float arithmetic on lists.
"""

from __future__ import annotations

import math

from .body import base_role

_IDENT = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
# Cone limit (degrees) of the second half of a limb bone split in two: it stays almost in line.
SEGMENT_CONE = 10.0


def mat_vec(r, v):
    return (r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
            r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
            r[6] * v[0] + r[7] * v[1] + r[8] * v[2])


def mat_mul(a, b):
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
            a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


def axis_angle(ax, ay, az, angle):
    """Rotation matrix (row-major 9-tuple) about a unit axis."""
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (t * ax * ax + c, t * ax * ay - s * az, t * ax * az + s * ay,
            t * ax * ay + s * az, t * ay * ay + c, t * ay * az - s * ax,
            t * ax * az - s * ay, t * ay * az + s * ax, t * az * az + c)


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
    return (c + k * vx * vx, k * vx * vy - vz, k * vx * vz + vy,
            k * vx * vy + vz, c + k * vy * vy, k * vy * vz - vx,
            k * vx * vz - vy, k * vy * vz + vx, c + k * vz * vz)


def fit_rotation(a, r, iterations=20, eps=1e-10):
    """Rotation R maximising trace(R^T A): the Kabsch optimum, by damped Newton steps.

    A: row-major 3x3 cross-covariance sum w (target)(shape)^T. R: warm start (the previous
    tick's answer). With M = A R^T, the gradient of the objective under R <- exp(w) R is
    g = sum_k (R e_k) x (A e_k), and its Hessian is tr(M) I - sym(M); the Newton step solves
    that system, shifted (Levenberg) just enough to be positive definite: a nearly collinear
    cluster leaves one axis weak, and far from the optimum the Hessian can be indefinite; a large
    shift tends to the step of Mueller et al. 2016, g / |tr(M)|. The result is always a proper
    rotation; the tests check it against the SVD solution.
    """
    for _ in range(iterations):
        r0, r1, r2 = (r[0], r[3], r[6]), (r[1], r[4], r[7]), (r[2], r[5], r[8])
        a0, a1, a2 = (a[0], a[3], a[6]), (a[1], a[4], a[7]), (a[2], a[5], a[8])
        gx = (r0[1] * a0[2] - r0[2] * a0[1]) + (r1[1] * a1[2] - r1[2] * a1[1]) + (r2[1] * a2[2] - r2[2] * a2[1])
        gy = (r0[2] * a0[0] - r0[0] * a0[2]) + (r1[2] * a1[0] - r1[0] * a1[2]) + (r2[2] * a2[0] - r2[0] * a2[2])
        gz = (r0[0] * a0[1] - r0[1] * a0[0]) + (r1[0] * a1[1] - r1[1] * a1[0]) + (r2[0] * a2[1] - r2[1] * a2[0])
        # M = A R^T, symmetric part
        m00 = a[0] * r[0] + a[1] * r[1] + a[2] * r[2]
        m11 = a[3] * r[3] + a[4] * r[4] + a[5] * r[5]
        m22 = a[6] * r[6] + a[7] * r[7] + a[8] * r[8]
        m01 = 0.5 * (a[0] * r[3] + a[1] * r[4] + a[2] * r[5] + a[3] * r[0] + a[4] * r[1] + a[5] * r[2])
        m02 = 0.5 * (a[0] * r[6] + a[1] * r[7] + a[2] * r[8] + a[6] * r[0] + a[7] * r[1] + a[8] * r[2])
        m12 = 0.5 * (a[3] * r[6] + a[4] * r[7] + a[5] * r[8] + a[6] * r[3] + a[7] * r[4] + a[8] * r[5])
        tr = m00 + m11 + m22
        if abs(tr) < 1e-300:
            return r
        # H = [[h00, b01, b02], [b01, h11, b12], [b02, b12, h22]], inverted by its adjugate.
        # Levenberg damping: the smallest of a few shifts that makes H positive definite.
        b01, b02, b12 = -m01, -m02, -m12
        for mu in (1e-9, 1e-3, 0.05, 0.5, 2.0):
            d = (1.0 + mu) * abs(tr)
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
        if ang > 1.0:        # keep far-off steps modest; the next step corrects
            wx, wy, wz, ang = wx / ang, wy / ang, wz / ang, 1.0
        r = mat_mul(axis_angle(wx / ang, wy / ang, wz / ang, ang), r)
    return orthonormal(r)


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


class StrainLimiter:
    """Multi-chain FABRIK for one body, with per-unit warm starts kept across ticks."""

    def __init__(self, body, settings):
        units = body.units
        self.n_units = len(units)
        self.heads = [u.head for u in units]
        self.points = [u.points for u in units]
        self.parents = [u.parent for u in units]
        self.kinds = [u.kind for u in units]
        self.root = body.root_particle
        self.n_particles = body.n_particles
        self.has_children = [False] * len(units)
        for u in units:
            if u.parent >= 0:
                self.has_children[u.parent] = True
        cone = {"spine": settings.cone_spine, "neck": settings.cone_neck,
                "limb": settings.cone_limb, "extremity": settings.cone_extremity,
                "segment": SEGMENT_CONE}
        self.limits = settings.joint_limits
        self.cone_cos = [math.cos(math.radians(cone.get(u.limit_group, 180.0))) for u in units]
        self.cone_sin = [math.sin(math.radians(cone.get(u.limit_group, 180.0))) for u in units]
        self.hinge_max = math.radians(settings.hinge_max)
        self.hinge_twist = math.radians(settings.hinge_twist)
        self.hinge_slack = math.radians(5.0)
        # Contacts: (particle, pin strength) for enabled groups with a non-zero pin.
        pins = []
        for group, parts in body.contacts.items():
            role = base_role(group)
            if role == "hand" and settings.contact_hands and settings.pin_hands > 0:
                pins += [(p, settings.pin_hands) for p in parts]
            elif role == "foot" and settings.contact_feet and settings.pin_feet > 0:
                pins += [(p, settings.pin_feet) for p in parts]
        self.pins = sorted(set(pins))
        self.tether = settings.tether_radius if settings.contact_pelvis else None
        self.pin_pelvis = settings.pin_pelvis if settings.contact_pelvis else 0.0
        self.iterations = settings.fabrik_iterations
        self.tolerance = settings.fabrik_tolerance
        self.reset()

    def reset(self):
        """Forget the warm starts (at the start and after a cut)."""
        self.warm = [_IDENT] * self.n_units

    def solve(self, x, goal, goal_dir, seg_len, hinge_axis, hold=False):
        """Strain-limit positions `x` for one tick; returns (positions, iterations, contact error).

        x, goal: P lists of 3 floats (world, m): integrated and goal positions.
        goal_dir, seg_len: per unit, the goal direction head -> tail (unit) and its length (m).
        hinge_axis: per unit, the goal-pose hinge axis (unit, perpendicular to goal_dir); used by
        hinge units only. hold: keep the contacts and the pelvis where x has them (no pull
        toward the goals), to restore lengths of an already solved pose.
        """
        heads, points, parents, kinds = self.heads, self.points, self.parents, self.kinds
        U, P = self.n_units, self.n_particles
        targets = {}
        for j, pin in self.pins:
            xj, gj = x[j], goal[j]
            pin = 0.0 if hold else pin
            targets[j] = (xj[0] + pin * (gj[0] - xj[0]), xj[1] + pin * (gj[1] - xj[1]),
                          xj[2] + pin * (gj[2] - xj[2]))
        xr, gr, pp = x[self.root], goal[self.root], 0.0 if hold else self.pin_pelvis
        base = [xr[0] + pp * (gr[0] - xr[0]), xr[1] + pp * (gr[1] - xr[1]), xr[2] + pp * (gr[2] - xr[2])]
        if self.tether is not None:
            dx, dy, dz = base[0] - gr[0], base[1] - gr[1], base[2] - gr[2]
            n = math.sqrt(dx * dx + dy * dy + dz * dz)
            if n > self.tether:
                s = self.tether / n
                base = [gr[0] + dx * s, gr[1] + dy * s, gr[2] + dz * s]

        pos = [tuple(p) for p in x]
        rots = [_IDENT] * U
        warm = self.warm
        err = 0.0
        iteration = 0
        limits = self.limits
        for iteration in range(1, self.iterations + 1):
            # Contacts come first: when the limits still leave a contact out of reach after a
            # third of the iterations, the rest run without them.
            if limits and iteration > max(1, self.iterations // 3) and err > self.tolerance:
                limits = False
            # Backward: tips to root.
            desired = [None] * P
            csum = [None] * P
            ccount = [0] * P
            for u in range(U - 1, -1, -1):
                pts = points[u]
                for c in pts:
                    t = targets.get(c)
                    if t is None:
                        n = ccount[c]
                        if n:
                            s = csum[c]
                            t = (s[0] / n, s[1] / n, s[2] / n)
                        else:
                            t = pos[c]
                    desired[c] = t
                if parents[u] < 0:
                    continue
                h = heads[u]
                ph = pos[h]
                if len(pts) == 1:
                    d = desired[pts[0]]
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
                    cand = self._fit_cluster_head(u, ph, pts, desired, goal, warm)
                s = csum[h]
                if s is None:
                    csum[h] = cand
                else:
                    csum[h] = (s[0] + cand[0], s[1] + cand[1], s[2] + cand[2])
                ccount[h] += 1

            # Forward: root to tips.
            pos[self.root] = tuple(base)
            for u in range(U):
                h = heads[u]
                ph = pos[h]
                pts = points[u]
                pu = parents[u]
                if len(pts) == 1:
                    c = pts[0]
                    d = desired[c]
                    g = goal_dir[u]
                    dx, dy, dz = d[0] - ph[0], d[1] - ph[1], d[2] - ph[2]
                    n = math.sqrt(dx * dx + dy * dy + dz * dz)
                    if n < 1e-12:
                        dvec = mat_vec(rots[pu], g) if pu >= 0 else g
                    else:
                        dvec = (dx / n, dy / n, dz / n)
                    if limits and pu >= 0:
                        dvec = self._limit(u, dvec, g, rots[pu], goal_dir, hinge_axis)
                    L = seg_len[u]
                    pos[c] = (ph[0] + L * dvec[0], ph[1] + L * dvec[1], ph[2] + L * dvec[2])
                    if self.has_children[u]:
                        rots[u] = arc(g, dvec)
                else:
                    gh = goal[h]
                    offs = [(goal[c][0] - gh[0], goal[c][1] - gh[1], goal[c][2] - gh[2]) for c in pts]
                    a = [0.0] * 9
                    for c, o in zip(pts, offs):
                        d = desired[c]
                        tx, ty, tz = d[0] - ph[0], d[1] - ph[1], d[2] - ph[2]
                        a[0] += tx * o[0]; a[1] += tx * o[1]; a[2] += tx * o[2]
                        a[3] += ty * o[0]; a[4] += ty * o[1]; a[5] += ty * o[2]
                        a[6] += tz * o[0]; a[7] += tz * o[1]; a[8] += tz * o[2]
                    r = fit_rotation(a, warm[u])
                    if limits and pu >= 0:
                        g = goal_dir[u]
                        cur = mat_vec(r, g)
                        lim = self._limit(u, cur, g, rots[pu], goal_dir, hinge_axis)
                        if lim is not cur:
                            r = mat_mul(arc(cur, lim), r)
                    warm[u] = r
                    rots[u] = r
                    for c, o in zip(pts, offs):
                        ro = mat_vec(r, o)
                        pos[c] = (ph[0] + ro[0], ph[1] + ro[1], ph[2] + ro[2])

            err = 0.0
            for j, t in targets.items():
                p = pos[j]
                e = (p[0] - t[0]) ** 2 + (p[1] - t[1]) ** 2 + (p[2] - t[2]) ** 2
                if e > err:
                    err = e
            err = math.sqrt(err)
            if err < self.tolerance:
                break
        return pos, iteration, err

    def _fit_cluster_head(self, u, ph, pts, desired, goal, warm):
        """Backward pass of a cluster: fit its goal shape to its current head and desired points."""
        h = self.heads[u]
        tg = [ph] + [desired[c] for c in pts]
        gs = [goal[h]] + [goal[c] for c in pts]
        n = len(tg)
        cdx = sum(p[0] for p in tg) / n; cdy = sum(p[1] for p in tg) / n; cdz = sum(p[2] for p in tg) / n
        cgx = sum(p[0] for p in gs) / n; cgy = sum(p[1] for p in gs) / n; cgz = sum(p[2] for p in gs) / n
        a = [0.0] * 9
        for t, g in zip(tg, gs):
            tx, ty, tz = t[0] - cdx, t[1] - cdy, t[2] - cdz
            ox, oy, oz = g[0] - cgx, g[1] - cgy, g[2] - cgz
            a[0] += tx * ox; a[1] += tx * oy; a[2] += tx * oz
            a[3] += ty * ox; a[4] += ty * oy; a[5] += ty * oz
            a[6] += tz * ox; a[7] += tz * oy; a[8] += tz * oz
        r = fit_rotation(a, warm[u])
        gh = goal[h]
        ro = mat_vec(r, (gh[0] - cgx, gh[1] - cgy, gh[2] - cgz))
        return (cdx + ro[0], cdy + ro[1], cdz + ro[2])

    def _limit(self, u, d, gdir, rp, goal_dir, hinge_axis):
        """Project direction d of unit u into its joint limit relative to the parent's rotation rp.

        Returns d itself (the same object) when it is already inside the limit.
        """
        ref = mat_vec(rp, gdir)
        if self.kinds[u] == "cone":
            c = d[0] * ref[0] + d[1] * ref[1] + d[2] * ref[2]
            cc = self.cone_cos[u]
            if c >= cc:
                return d
            px, py, pz = d[0] - c * ref[0], d[1] - c * ref[1], d[2] - c * ref[2]
            n = math.sqrt(px * px + py * py + pz * pz)
            if n < 1e-12:
                px, py, pz = (0.0, -ref[2], ref[1]) if abs(ref[0]) < 0.9 else (-ref[2], 0.0, ref[0])
                n = math.sqrt(px * px + py * py + pz * pz)
            s = self.cone_sin[u] / n
            return (cc * ref[0] + s * px, cc * ref[1] + s * py, cc * ref[2] + s * pz)
        # Hinge (elbow, knee): the bend angle is at most hinge_max, and the bend plane may turn
        # about the parent bone (the upper arm's or thigh's twist) by at most hinge_twist from
        # the authored plane, so the joint never bends backwards. A limb authored straight has
        # no bend side, so either side is allowed.
        pd = mat_vec(rp, goal_dir[self.parents[u]])
        ax = mat_vec(rp, hinge_axis[u])
        c = d[0] * pd[0] + d[1] * pd[1] + d[2] * pd[2]
        px, py, pz = d[0] - c * pd[0], d[1] - c * pd[1], d[2] - c * pd[2]
        sn = math.sqrt(px * px + py * py + pz * pz)
        theta = math.atan2(sn, c)
        if sn < 1e-9:
            return d
        nx, ny, nz = px / sn, py / sn, pz / sn
        # authored bend side: perpendicular to the parent, in the authored plane
        bx, by, bz = ax[1] * pd[2] - ax[2] * pd[1], ax[2] * pd[0] - ax[0] * pd[2], ax[0] * pd[1] - ax[1] * pd[0]
        bn = math.sqrt(bx * bx + by * by + bz * bz)
        if bn < 1e-9:
            return d
        bx, by, bz = bx / bn, by / bn, bz / bn
        cx, cy, cz = pd[1] * bz - pd[2] * by, pd[2] * bx - pd[0] * bz, pd[0] * by - pd[1] * bx
        cos_phi = nx * bx + ny * by + nz * bz
        sin_phi = nx * cx + ny * cy + nz * cz
        rc = ref[0] * pd[0] + ref[1] * pd[1] + ref[2] * pd[2]
        straight = math.acos(max(-1.0, min(1.0, rc))) < self.hinge_slack
        if straight and cos_phi < 0:
            bx, by, bz, cx, cy, cz = -bx, -by, -bz, -cx, -cy, -cz
            cos_phi, sin_phi = -cos_phi, -sin_phi
        phi = math.atan2(sin_phi, cos_phi)
        tw = self.hinge_twist
        if abs(phi) <= tw and theta <= self.hinge_max:
            return d
        phi = min(max(phi, -tw), tw)
        theta = min(theta, self.hinge_max)
        cp, sp = math.cos(phi), math.sin(phi)
        nx, ny, nz = cp * bx + sp * cx, cp * by + sp * cy, cp * bz + sp * cz
        ct, st = math.cos(theta), math.sin(theta)
        return (ct * pd[0] + st * nx, ct * pd[1] + st * ny, ct * pd[2] + st * nz)
