"""Particles -> bone rotations and local bases, batched over frames; quaternion helpers.

Quaternions are (w, x, y, z) like Blender's. Matrices act on column vectors (M @ p).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .steps import drain


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations taking unit vectors a to unit vectors b with no twist about them.

    Antiparallel pairs turn half a revolution about an axis perpendicular to a.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    k = _skew(v)
    denom = np.where(c > -1 + 1e-9, 1.0 + c, 1.0)[..., None, None]
    out = np.eye(3) + k + k @ k / denom
    flip = c <= -1 + 1e-9
    if np.any(flip):
        af = a[flip]
        # an axis perpendicular to a: cross with the world axis least aligned with it
        helper = np.eye(3)[np.argmin(np.abs(af), axis=-1)]
        axis = np.cross(af, helper)
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        out[flip] = 2.0 * axis[..., :, None] * axis[..., None, :] - np.eye(3)
    return out


def _skew(v: np.ndarray) -> np.ndarray:
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    return k


def kabsch(src: np.ndarray, dst: np.ndarray, weights=None) -> np.ndarray:
    """(..., 3, 3) best-fit proper rotations R minimising sum w |R (src - c_s) - (dst - c_d)|^2.

    src, dst: (..., N, 3) point sets. SVD with the determinant fix (no reflections).
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    w = np.ones(src.shape[:-1]) if weights is None else np.broadcast_to(weights, src.shape[:-1])
    wn = (w / w.sum(axis=-1, keepdims=True))[..., None]
    cs = (src * wn).sum(axis=-2, keepdims=True)
    cd = (dst * wn).sum(axis=-2, keepdims=True)
    h = np.swapaxes((src - cs) * wn, -1, -2) @ (dst - cd)  # sum w s d^T
    u, _s, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    fix = np.zeros(d.shape + (3, 3))
    fix[..., 0, 0] = 1.0
    fix[..., 1, 1] = 1.0
    fix[..., 2, 2] = d
    return np.swapaxes(vt, -1, -2) @ fix @ np.swapaxes(u, -1, -2)


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) of (..., 3, 3) rotation matrices."""
    m = np.asarray(m, float)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = np.stack(
        [
            np.stack(
                [1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
                ],
                -1,
            ),
        ],
        -2,
    )  # (..., 4 candidates, 4)
    diag = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices of (..., 4) quaternions (w, x, y, z), normalised first."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 4) Hamilton products a b of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def make_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along `axis` (time) so neighbours have a non-negative dot product."""
    q = np.moveaxis(np.array(q, float), axis, 0)
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def decompose(m: np.ndarray):
    """(..., 4, 4) affine matrices -> location (..., 3), quaternion (..., 4), scale (..., 3).

    Assumes no shear, as Blender's pose bases have none.
    """
    loc = m[..., :3, 3].copy()
    rs = m[..., :3, :3]
    scale = np.linalg.norm(rs, axis=-2)
    rot = rs / scale[..., None, :]
    neg = np.einsum("...i,...i->...", np.cross(rot[..., :, 0], rot[..., :, 1]), rot[..., :, 2]) < 0
    if np.any(neg):  # a mirrored basis: put the reflection in the X scale
        scale[neg, 0] *= -1
        rot[neg, :, 0] *= -1
    return loc, quat_from_matrix(rot), scale


def affine_inverse(m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) inverses of affine matrices (last row 0 0 0 1), by the 3x3 adjugate: one
    batch of elementwise operations instead of a LAPACK call per matrix. A singular matrix
    gives non-finite entries, quietly (callers check: _bone_inverse, timeline._validate)."""
    a = m[..., :3, :3]
    c00 = a[..., 1, 1] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 1]
    c01 = a[..., 0, 2] * a[..., 2, 1] - a[..., 0, 1] * a[..., 2, 2]
    c02 = a[..., 0, 1] * a[..., 1, 2] - a[..., 0, 2] * a[..., 1, 1]
    c10 = a[..., 1, 2] * a[..., 2, 0] - a[..., 1, 0] * a[..., 2, 2]
    c11 = a[..., 0, 0] * a[..., 2, 2] - a[..., 0, 2] * a[..., 2, 0]
    c12 = a[..., 0, 2] * a[..., 1, 0] - a[..., 0, 0] * a[..., 1, 2]
    c20 = a[..., 1, 0] * a[..., 2, 1] - a[..., 1, 1] * a[..., 2, 0]
    c21 = a[..., 0, 1] * a[..., 2, 0] - a[..., 0, 0] * a[..., 2, 1]
    c22 = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    det = a[..., 0, 0] * c00 + a[..., 0, 1] * c10 + a[..., 0, 2] * c20
    out = np.zeros(m.shape)
    r = out[..., :3, :3]
    with np.errstate(divide="ignore", invalid="ignore"):  # singular: inf and nan, see above
        inv_det = 1.0 / det
        for (i, j), c in zip(
            ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 0), (2, 1), (2, 2)),
            (c00, c01, c02, c10, c11, c12, c20, c21, c22),
        ):
            r[..., i, j] = c * inv_det
        out[..., :3, 3] = -np.einsum("...ij,...j->...i", r, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _bone_inverse(body, m: np.ndarray, what: str) -> np.ndarray:
    """affine_inverse of (F, B, 4, 4) bone matrices, or an InputError naming the first bone
    whose matrix cannot be inverted (a bone scaled to zero)."""
    out = affine_inverse(m)
    bad = np.argwhere(~np.isfinite(out).all(axis=(-2, -1)))
    if len(bad):
        f, b = bad[0]
        raise InputError(
            f"the {what} matrix of bone {body.names[b]!r} cannot be inverted at frame {f} (a bone scaled to zero?)"
        )
    return out


def depth_levels(body, parents=None):
    """Bones grouped by depth (roots first), for forward kinematics a level at a time.
    parents: (B,) the tree to follow (the Blender parents by default)."""
    parents = body.parents if parents is None else parents
    depth = np.full(body.n_bones, -1, dtype=np.int64)

    def level(b):
        chain = []
        while b >= 0 and depth[b] < 0:
            chain.append(b)
            b = parents[b]
        d = depth[b] if b >= 0 else -1
        for c in reversed(chain):
            d += 1
            depth[c] = d

    for b in range(body.n_bones):
        level(b)
    return [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1)]


def pose_from_particles(body, goal_world: np.ndarray, sim_points: np.ndarray, goal_points: np.ndarray, extra=None):
    """New bone world matrices (F, B, 4, 4) from simulated particles.

    goal_world: (F, B, 4, 4) goal-pose bone world matrices (authored, after balance), metres.
    sim_points, goal_points: (F, P, 3) simulated and goal particle positions, world, metres.
    A segment bone turns by the shortest arc from its goal direction to its simulated direction,
    on top of its goal rotation, so the authored twist is kept. A cluster bone turns by the
    Kabsch rotation of its points. The root simulated bone also moves to its head particle.
    Unsimulated bones keep their authored transform relative to their parent. extra: {bone:
    (F, 3, 3) world rotations} turned on top of those bones' own (the head kept level), which
    what they carry follows.
    """
    F, B = goal_world.shape[:2]
    delta = np.broadcast_to(np.eye(3), (F, B, 3, 3)).copy()
    seg = [u for u in body.units if len(u.points) == 1]
    if seg:
        heads = [u.head for u in seg]
        tails = [u.points[0] for u in seg]
        g = goal_points[:, tails] - goal_points[:, heads]
        s = sim_points[:, tails] - sim_points[:, heads]
        delta[:, [u.bone for u in seg]] = shortest_arc(
            g / np.linalg.norm(g, axis=-1, keepdims=True), s / np.linalg.norm(s, axis=-1, keepdims=True)
        )
    lines = body.line_clusters
    for i, unit in enumerate(body.units):
        if len(unit.points) > 1:
            idx = (unit.head,) + unit.points
            if i in body.clusters_at_head:
                continue  # the bone keeps its goal rotation
            if i in lines:
                go = goal_points[:, unit.points] - goal_points[:, unit.head, None]
                so = sim_points[:, unit.points] - sim_points[:, unit.head, None]
                delta[:, unit.bone] = _line_turn(go, so, np.asarray(lines[i][1]))
            else:
                delta[:, unit.bone] = kabsch(goal_points[:, idx], sim_points[:, idx])
    for b, rot in (extra or {}).items():
        delta[:, b] = rot @ delta[:, b]
    parents = np.asarray(body.parents)
    has_parent = parents >= 0
    # Every bone's authored transform relative to its parent.
    local = goal_world.copy()
    child = np.flatnonzero(has_parent)
    local[:, child] = _bone_inverse(body, goal_world, "goal")[:, parents[child]] @ goal_world[:, child]
    out = np.empty_like(goal_world)
    sim = np.asarray(body.unit_of_bone) >= 0
    # The root, and bones joined to the body by their roles (their Blender parent does not move
    # with them), are placed at their head particles; the others ride on their parents.
    joined = np.asarray(body.role_parented, dtype=bool)
    rides = has_parent & ~joined
    root_bone = body.sim_bones[0]
    for level in depth_levels(body, body.motion_parent):  # parents before children
        lp = level[rides[level]]
        own = level[~rides[level]]
        out[:, own] = goal_world[:, own]
        out[:, lp] = out[:, parents[lp]] @ local[:, lp]
        ls = level[sim[level]]
        out[:, ls, :3, :3] = delta[:, ls] @ goal_world[:, ls, :3, :3]
        for b in level[joined[level] | (level == root_bone)]:
            out[:, b, :3, 3] = sim_points[:, body.head_particle[b]]
    return out


def _line_turn(goal, sim, weights):
    """(F, 3, 3) the turn of a cluster near a line (Body.line_clusters) from its goal offsets to
    its simulated ones, goal and sim (F, N, 3) from its head: the shortest arc of the line, then
    the turn about the line that best lays the goal offsets' parts across it onto the simulated
    ones (none where they have no such part). A fit over all three axes would do as well on
    points placed exactly by one rotation, but the slightest noise turns a thin cluster about
    its line at random; this puts the points where they are to within that noise."""
    g = np.einsum("c,fci->fi", weights, goal)
    s = np.einsum("c,fci->fi", weights, sim)
    g /= np.linalg.norm(g, axis=-1, keepdims=True)
    s /= np.linalg.norm(s, axis=-1, keepdims=True)
    swing = shortest_arc(g, s)
    q = np.einsum("fij,fcj->fci", swing, goal)
    q_across = q - np.sum(q * s[:, None], axis=-1, keepdims=True) * s[:, None]
    p_across = sim - np.sum(sim * s[:, None], axis=-1, keepdims=True) * s[:, None]
    sin = np.einsum("fci,fi->f", np.cross(q_across, p_across), s)
    cos = np.sum(q_across * p_across, axis=(-2, -1))
    angle = np.where(np.hypot(sin, cos) > 1e-18, np.arctan2(sin, cos), 0.0)
    return rotation_about(s, angle) @ swing


def rotation_about(axis, angle):
    """(F, 3, 3) rotations by angle (F,) about unit axes (F, 3) (Rodrigues)."""
    k = _skew(axis)
    return np.eye(3) + np.sin(angle)[:, None, None] * k + (1.0 - np.cos(angle))[:, None, None] * (k @ k)


def local_bases(body, pose: np.ndarray) -> np.ndarray:
    """(F, B, 4, 4) local bases (PoseBone.matrix_basis) from armature-space pose matrices.

    basis = (rest_parent^-1 rest)^-1 pose_parent^-1 pose; for a bone with no parent,
    basis = rest^-1 pose. Assumes every bone inherits its parent's rotation and scale.
    """
    rest = body.rest
    parents = np.asarray(body.parents)
    child = np.flatnonzero(parents >= 0)
    # rest^-1 rest_parent, constant per bone (rest^-1 for a bone with no parent)
    rest_inv = affine_inverse(rest)
    fixed = rest_inv.copy()
    fixed[child] = rest_inv[child] @ rest[parents[child]]
    rel = pose.copy()
    rel[:, child] = _bone_inverse(body, pose, "pose")[:, parents[child]] @ pose[:, child]
    return fixed[None] @ rel


def _sheared(m: np.ndarray) -> np.ndarray:
    """(...,) whether affine matrices (..., 4, 4) have columns that are not orthogonal."""
    r = m[..., :3, :3]
    c = r / np.linalg.norm(r, axis=-2, keepdims=True)
    return np.abs(np.einsum("...ji,...jk->...ik", c, c) - np.eye(3)).max(axis=(-2, -1)) > 1e-7


def _y_exact(basis: np.ndarray):
    """Rotation (F, 3, 3) and scale (F, 3) for sheared bases (F, 4, 4): the rotation's Y axis
    along the basis' Y column, X as near its X column as an orthogonal frame allows; a mirrored
    basis puts its reflection in the X scale, as decompose does."""
    m = basis[:, :3, :3]
    n = np.linalg.norm(m, axis=-2)
    y = m[:, :, 1] / n[:, 1:2]
    x = m[:, :, 0] - np.sum(m[:, :, 0] * y, axis=-1, keepdims=True) * y
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    mirrored = np.sum(np.cross(x, y) * m[:, :, 2], axis=-1) < 0
    x = np.where(mirrored[:, None], -x, x)
    rot = np.stack([x, y, np.cross(x, y)], axis=-1)
    scale = n * np.where(mirrored[:, None], [-1.0, 1.0, 1.0], 1.0)
    return rot, scale


def decompose_keyable(basis: np.ndarray):
    """decompose() of local bases (F, 4, 4), with the Y axis kept exact where a basis has shear
    (see keyable_channels)."""
    loc, quat, scale = decompose(basis)
    sheared = _sheared(basis)
    if sheared.any():
        rot, sc = _y_exact(basis)
        quat = np.where(sheared[:, None], quat_from_matrix(rot), quat)
        scale = np.where(sheared[:, None], sc, scale)
    return loc, quat, scale


def keyable_channels(body, pose: np.ndarray, keyed=None):
    """keyable_channel_steps run to its end: see there."""
    return drain(keyable_channel_steps(body, pose, keyed))


def keyable_channel_steps(body, pose: np.ndarray, keyed=None):
    """A generator (it yields after each bone it bases again) whose value is the
    location (F, B, 3), quaternion (F, B, 4), scale (F, B, 3) of the local bases that make
    Blender's evaluation put every keyed bone's head and Y axis (so its tail) exactly where
    `pose` (F, B, 4, 4, armature space) has them.

    A bone inherits its parent's full scale, so under a parent scaled unevenly (limbs stretched
    with volume preservation, as Rigify's IK stretch makes them) a turned child's local basis
    needs shear, which rotation and scale keys cannot hold. There the rotation is taken with its
    Y axis exactly along the basis' Y column, so the bone's length and direction, and every joint
    below it, stay exact; only its twist is off, by about the shear angle. Its children are then
    based on the pose the parent's keys really give. Without shear this is
    `decompose(local_bases(body, pose))`, bit for bit. keyed: (B,) the bones whose keys are
    written (all by default); the others keep `pose`, which Blender evaluates by itself.
    """
    bases = local_bases(body, pose)
    loc, quat, scale = decompose(bases)
    if not _sheared(bases).any():
        return loc, quat, scale
    keyed = np.ones(body.n_bones, dtype=bool) if keyed is None else np.asarray(keyed, dtype=bool)
    rest, parents = body.rest, np.asarray(body.parents)
    rest_inv = affine_inverse(rest)
    evaluated = pose.copy()
    changed = np.zeros(body.n_bones, dtype=bool)  # evaluated differs from pose
    for level in depth_levels(body):
        for b in level:
            p = parents[b]
            if not keyed[b]:
                if p >= 0 and changed[p]:  # it rides on a parent that moved
                    evaluated[:, b] = evaluated[:, p] @ (rest_inv[p] @ rest[b])[None] @ bases[:, b]
                    changed[b] = True
                continue
            if p >= 0 and changed[p]:
                basis = (rest_inv[b] @ rest[p])[None] @ affine_inverse(evaluated[:, p]) @ pose[:, b]
                loc[:, b], quat[:, b], scale[:, b] = decompose(basis)
            else:
                basis = bases[:, b]
            sheared = _sheared(basis)
            if not sheared.any() and not (p >= 0 and changed[p]):
                continue
            rot, sc = _y_exact(basis)
            quat[:, b] = np.where(sheared[:, None], quat_from_matrix(rot), quat[:, b])
            scale[:, b] = np.where(sheared[:, None], sc, scale[:, b])
            kept = basis.copy()
            kept[:, :3, :3] = np.where(sheared[:, None, None], rot * scale[:, b][:, None, :], basis[:, :3, :3])
            above = evaluated[:, p] @ (rest_inv[p] @ rest[b])[None] if p >= 0 else rest[b][None]
            evaluated[:, b] = above @ kept
            changed[b] = True
            yield
    return loc, quat, scale


def forward_kinematics(body, basis: np.ndarray) -> np.ndarray:
    """(F, B, 4, 4) armature-space pose matrices from local bases: the inverse of local_bases."""
    out = np.empty_like(basis)
    rest = body.rest
    for b in body.order:
        p = body.parents[b]
        if p >= 0:
            out[:, b] = out[:, p] @ np.linalg.solve(rest[p], rest[b]) @ basis[:, b]
        else:
            out[:, b] = rest[b] @ basis[:, b]
    return out


def bone_tails(body, world: np.ndarray, heads: np.ndarray) -> np.ndarray:
    """(F, S, 3) the tail particles of the simulated bones (body.sim_bones) of a pose given as
    bone world matrices (F, B, 4, 4), with their heads (F, S, 3): the head plus the bone's Y axis
    times its rest length (the axis carries the scale), or for a bone that carries its children
    (Body.carries) the point they start at, fixed in the bone's frame."""
    sim = body.sim_bones
    tails = heads + world[..., :3, 1][:, sim] * body.lengths[sim][None, :, None]
    moved = np.flatnonzero(body.carries[sim])
    if len(moved):
        m = world[:, sim[moved], :3, :3]
        tails[:, moved] = heads[:, moved] + np.einsum("fbij,bj->fbi", m, body.tail_offset[sim[moved]])
    return tails


def joint_points(body, world: np.ndarray) -> np.ndarray:
    """(F, P, 3) particle positions of a pose given as bone world matrices (F, B, 4, 4).

    A tail is the head plus the bone's Y axis times its rest length (the axis carries the scale).
    """
    sim = body.sim_bones
    out = np.empty((world.shape[0], body.n_particles, 3))
    heads = world[..., :3, 3][:, sim]  # views first, so only the columns are copied
    tails = bone_tails(body, world, heads)
    out[:, body.tail_particle[sim]] = tails
    out[:, body.head_particle[sim]] = heads
    return out


def unit_geometry(body, goal_ticks: np.ndarray, x_axes: np.ndarray, hinges=None):
    """Per tick and unit: goal direction (K, U, 3), length (K, U), hinge axis (K, U, 3).

    The hinge axis is the normal of the goal bend plane, or where the limb is almost straight,
    the bone's own X axis made perpendicular to the bone. x_axes: (K, U, 3) the units' bone X
    axes; with `hinges` (unit indices), only those units' axes are made, from (K, len(hinges), 3)
    x_axes, and the axis array has that shape.
    """
    heads = np.array([u.head for u in body.units])
    tails = np.array([u.points[0] for u in body.units])
    parents = np.array([max(u.parent, 0) for u in body.units])
    vec = goal_ticks[:, tails] - goal_ticks[:, heads]
    length = np.linalg.norm(vec, axis=-1)
    gdir = vec / length[..., None]
    sel = np.arange(len(body.units)) if hinges is None else np.asarray(hinges, dtype=np.int64)
    own = gdir[:, sel]
    axis = np.cross(gdir[:, parents[sel]], own)
    n = np.linalg.norm(axis, axis=-1)
    fallback = x_axes - np.sum(x_axes * own, axis=-1, keepdims=True) * own
    straight = n < math.sin(math.radians(5.0))
    axis = np.where(straight[..., None], fallback, axis)
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-300)
    return gdir, length, axis


def _axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(angle), np.ones_like(angle)
    rows = {
        "X": [[o, z, z], [z, c, -s], [z, s, c]],
        "Y": [[c, z, s], [z, o, z], [-s, z, c]],
        "Z": [[c, -s, z], [s, c, z], [z, z, o]],
    }[axis]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def matrix_from_euler(e: np.ndarray, order: str) -> np.ndarray:
    """(..., 3, 3) from Euler angles (..., 3) (x, y, z) in Blender's order: 'XYZ' turns about
    X first, so R = Rz Ry Rx."""
    rot = {a: _axis_rotation(a, e[..., "XYZ".index(a)]) for a in "XYZ"}
    return rot[order[2]] @ rot[order[1]] @ rot[order[0]]


def euler_from_matrix(m: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) Euler angles (x, y, z) of rotation matrices for a Blender rotation order."""
    i, j, k = ("XYZ".index(a) for a in order)
    # R = R_k R_j R_i: an even permutation of XYZ has sign +1.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sj = np.clip(-sign * m[..., k, i], -1.0, 1.0)
    a_j = np.arcsin(sj)
    cj = np.sqrt(np.maximum(1.0 - sj * sj, 0.0))
    regular = cj > 1e-9
    a_i = np.where(
        regular, np.arctan2(sign * m[..., k, j], m[..., k, k]), np.arctan2(-sign * m[..., j, k], m[..., j, j])
    )
    a_k = np.where(regular, np.arctan2(sign * m[..., j, i], m[..., i, i]), 0.0)
    out = np.empty(m.shape[:-2] + (3,))
    out[..., i], out[..., j], out[..., k] = a_i, a_j, a_k
    return out


def compatible_eulers(e: np.ndarray, order: str) -> np.ndarray:
    """Make a time series of Euler angles (F, ..., 3) continuous: each frame takes, of its two
    equivalent solutions and their 2 pi shifts, the one nearest the previous frame (the sum of
    the absolute differences of its angles; the first of the two on a tie).

    Each frame depends on the one before, so this is a loop over frames: on three angles plain
    floats cost a tenth of numpy's per-call price (the numbers are those numpy's arithmetic
    gives: Python's % is numpy's, floored)."""
    e = np.array(e, float)
    if len(e) < 2 or e.size == 0:
        return e
    i, j, k = ("XYZ".index(a) for a in order)
    pi, two_pi = math.pi, 2.0 * math.pi
    series = e.reshape(len(e), -1, 3)
    out = np.empty_like(series)
    for m in range(series.shape[1]):
        frames = series[:, m].tolist()
        prev = frames[0]
        done = [prev]
        for cur in frames[1:]:
            alt = list(cur)
            alt[i] += pi
            alt[j] = pi - alt[j]
            alt[k] += pi
            p0, p1, p2 = prev
            a0 = p0 + (cur[0] - p0 + pi) % two_pi - pi
            a1 = p1 + (cur[1] - p1 + pi) % two_pi - pi
            a2 = p2 + (cur[2] - p2 + pi) % two_pi - pi
            b0 = p0 + (alt[0] - p0 + pi) % two_pi - pi
            b1 = p1 + (alt[1] - p1 + pi) % two_pi - pi
            b2 = p2 + (alt[2] - p2 + pi) % two_pi - pi
            if abs(b0 - p0) + abs(b1 - p1) + abs(b2 - p2) < abs(a0 - p0) + abs(a1 - p1) + abs(a2 - p2):
                prev = (b0, b1, b2)
            else:
                prev = (a0, a1, a2)
            done.append(prev)
        out[:, m] = done
    return out.reshape(e.shape)
