"""Particles -> bone rotations and local bases, batched over frames; quaternion helpers.

Quaternions are (w, x, y, z) like Blender's. Matrices act on column vectors (M @ p).
"""

from __future__ import annotations

import math

import numpy as np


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
    h = np.swapaxes((src - cs) * wn, -1, -2) @ (dst - cd)     # sum w s d^T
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
    cand = np.stack([
        np.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
    ], -2)                                                     # (..., 4 candidates, 4)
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
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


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
    neg = np.linalg.det(rot) < 0
    if np.any(neg):        # a mirrored basis: put the reflection in the X scale
        scale[neg, 0] *= -1
        rot[neg, :, 0] *= -1
    return loc, quat_from_matrix(rot), scale


def pose_from_particles(body, goal_world: np.ndarray, sim_points: np.ndarray, goal_points: np.ndarray):
    """New bone world matrices (F, B, 4, 4) from simulated particles.

    goal_world: (F, B, 4, 4) goal-pose bone world matrices (authored, after balance), metres.
    sim_points, goal_points: (F, P, 3) simulated and goal particle positions, world, metres.
    A segment bone turns by the shortest arc from its goal direction to its simulated direction,
    on top of its goal rotation, so the authored twist is kept. A cluster bone turns by the
    Kabsch rotation of its points. The root simulated bone also moves to its head particle.
    Unsimulated bones keep their authored transform relative to their parent.
    """
    F, B = goal_world.shape[:2]
    delta = np.broadcast_to(np.eye(3), (F, B, 3, 3)).copy()
    for unit in body.units:
        idx = (unit.head,) + unit.points
        if len(unit.points) == 1:
            g = goal_points[:, unit.points[0]] - goal_points[:, unit.head]
            s = sim_points[:, unit.points[0]] - sim_points[:, unit.head]
            delta[:, unit.bone] = shortest_arc(g / np.linalg.norm(g, axis=-1, keepdims=True),
                                               s / np.linalg.norm(s, axis=-1, keepdims=True))
        else:
            delta[:, unit.bone] = kabsch(goal_points[:, idx], sim_points[:, idx])
    out = np.empty_like(goal_world)
    root_bone = body.sim_bones[0]
    for b in body.order:
        p = body.parents[b]
        if p >= 0:
            local = np.linalg.solve(goal_world[:, p], goal_world[:, b])
            out[:, b] = out[:, p] @ local
        else:
            out[:, b] = goal_world[:, b]
        if body.unit_of_bone[b] >= 0:
            out[:, b, :3, :3] = delta[:, b] @ goal_world[:, b, :3, :3]
            if b == root_bone:
                out[:, b, :3, 3] = sim_points[:, body.head_particle[b]]
    return out


def local_bases(body, pose: np.ndarray) -> np.ndarray:
    """(F, B, 4, 4) local bases (PoseBone.matrix_basis) from armature-space pose matrices.

    basis = (rest_parent^-1 rest)^-1 pose_parent^-1 pose; for a bone with no parent,
    basis = rest^-1 pose. Assumes every bone inherits its parent's rotation and scale.
    """
    out = np.empty_like(pose)
    rest = body.rest
    for b in range(body.n_bones):
        p = body.parents[b]
        if p >= 0:
            rel_rest = np.linalg.solve(rest[p], rest[b])
            out[:, b] = np.linalg.solve(rel_rest, np.linalg.solve(pose[:, p], pose[:, b]))
        else:
            out[:, b] = np.linalg.solve(rest[b], pose[:, b])
    return out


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


def joint_points(body, world: np.ndarray) -> np.ndarray:
    """(F, P, 3) particle positions of a pose given as bone world matrices (F, B, 4, 4).

    A tail is the head plus the bone's Y axis times its rest length (the axis carries the scale).
    """
    sim = body.sim_bones
    out = np.empty((world.shape[0], body.n_particles, 3))
    heads = world[..., :3, 3][:, sim]          # views first, so only the columns are copied
    tails = heads + world[..., :3, 1][:, sim] * body.lengths[sim][None, :, None]
    out[:, body.tail_particle[sim]] = tails
    out[:, body.head_particle[sim]] = heads
    return out


def unit_geometry(body, goal_ticks: np.ndarray, x_axes: np.ndarray):
    """Per tick and unit: goal direction (K, U, 3), length (K, U), hinge axis (K, U, 3).

    The hinge axis is the normal of the goal bend plane, or where the limb is almost straight,
    the bone's own X axis made perpendicular to the bone.
    """
    heads = np.array([u.head for u in body.units])
    tails = np.array([u.points[0] for u in body.units])
    parents = np.array([max(u.parent, 0) for u in body.units])
    vec = goal_ticks[:, tails] - goal_ticks[:, heads]
    length = np.linalg.norm(vec, axis=-1)
    gdir = vec / length[..., None]
    axis = np.cross(gdir[:, parents], gdir)
    n = np.linalg.norm(axis, axis=-1)
    fallback = x_axes - np.sum(x_axes * gdir, axis=-1, keepdims=True) * gdir
    straight = n < math.sin(math.radians(5.0))
    axis = np.where(straight[..., None], fallback, axis)
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-300)
    return gdir, length, axis


def _axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(angle), np.ones_like(angle)
    rows = {"X": [[o, z, z], [z, c, -s], [z, s, c]],
            "Y": [[c, z, s], [z, o, z], [-s, z, c]],
            "Z": [[c, -s, z], [s, c, z], [z, z, o]]}[axis]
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
    a_i = np.where(regular, np.arctan2(sign * m[..., k, j], m[..., k, k]), np.arctan2(-sign * m[..., j, k], m[..., j, j]))
    a_k = np.where(regular, np.arctan2(sign * m[..., j, i], m[..., i, i]), 0.0)
    out = np.empty(m.shape[:-2] + (3,))
    out[..., i], out[..., j], out[..., k] = a_i, a_j, a_k
    return out


def compatible_eulers(e: np.ndarray, order: str) -> np.ndarray:
    """Make a time series of Euler angles (F, ..., 3) continuous: each frame takes, of its two
    equivalent solutions and their 2 pi shifts, the one nearest the previous frame."""
    e = np.array(e, float)
    i, j, k = ("XYZ".index(a) for a in order)
    for f in range(1, len(e)):
        prev = e[f - 1]
        alt = e[f].copy()
        alt[..., i] += np.pi
        alt[..., j] = np.pi - alt[..., j]
        alt[..., k] += np.pi
        best = None
        for cand in (e[f], alt):
            cand = prev + (cand - prev + np.pi) % (2 * np.pi) - np.pi
            dist = np.abs(cand - prev).sum(axis=-1)
            if best is None:
                best, bd = cand, dist
            else:
                better = dist < bd
                best = np.where(better[..., None], cand, best)
                bd = np.minimum(dist, bd)
        e[f] = best
    return e
