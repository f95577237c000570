"""Standing riders step (issue 47, in part): a foot goes forward when the feet in place cannot
hold the pull, and back when it ends.

A standing rider balances with its feet in place up to `balance_limit`; beyond it a person
steps (Krasna et al. 2021: volunteers kept their feet at 1.0 m/s^2 of braking and stepped at
2.5). The step goes where the capture point says (Pratt et al. 2006; Hof 2008): a body of
centre-of-mass height h held against an unbalanced pull e must have its support moved e h / g
along the pull to stand over it again. In the talk's terms, the foot's goal moves along a swing
path (lifted and carried forward, eased) and is held again where it lands: the contact holds
the goal, wherever it is, so a planted foot does not slide.

The plan is made per frame of the shot, in the vehicle's frame, from the seat's acceleration:
- the pull beyond the limit, along the rider's facing: e = k |a| - balance_limit (k the
  balance's strength), when more than `step_threshold` for `step_reaction_time`, starts a step:
  the foot farther behind (the left one when they are side by side) swings over `step_time`,
  `step_height` up at its middle, and lands the capture point's shift ahead (at least
  `step_length_min`, at most `step_length_max`, sized with the body) of where it stood;
- a second step follows, the other foot, when the shift asked for is more than a stride (the
  first did not catch the body);
- when the pull has been under the threshold for `step_return_time`, the feet step back to the
  authored stance one at a time (the one ahead first), each over 1.5 times `step_time`.
A rider whose hands hold on does not step (the hands carry the pull, as in bus_stop).
"""

from __future__ import annotations

import math

import numpy as np

from . import motion
from .body import base_role
from .collide import REFERENCE_SIZE

G = 9.81
# The step's length against the capture point's shift: a person steps past it, not to it.
STEP_GAIN = 1.5


def enabled(body, settings) -> bool:
    """Whether this rider steps: `step` on, standing, feet held, hands not holding on."""
    if not settings.step or settings.balance_mode != "STANDING" or not settings.contact_feet:
        return False
    if settings.contact_hands and settings.pin_hands > 0:
        return False
    feet = [g for g in body.contacts if base_role(g) == "foot"]
    return len(feet) == 2


def _eased(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def plan(body, settings, world, vehicle, accel, fps, starts, across):
    """{foot group: (F, 3) its offset from the authored stance, in the vehicle's frame, at every
    frame}, and the steps taken [(foot, first frame, last frame, length m)]; ({}, []) when the
    rider does not step. world: (F, B, 4, 4) the authored bone world matrices; accel: (F, 3)
    the seat's acceleration (world); across: the rider's left-right axis in the vehicle's frame."""
    if not enabled(body, settings) or across is None:
        return {}, []
    F = len(world)
    size = body.size / REFERENCE_SIZE
    rot = motion.rotation_part(vehicle)
    up = motion.upright_axis(vehicle)
    fwd = np.cross(across, up)
    fwd /= max(np.linalg.norm(fwd), 1e-12)
    local_a = np.einsum("fji,fj->fi", rot, np.asarray(accel, float))
    # The pull along the facing: braking (a backward) pulls forward.
    pull = -settings.lean_into_acceleration * (local_a @ fwd)
    excess = np.sign(pull) * np.maximum(np.abs(pull) - settings.balance_limit, 0.0)
    feet = sorted(g for g in body.contacts if base_role(g) == "foot")
    # Where each foot's ankle stands, along the facing, in the vehicle's frame (first frame).
    ankle = {g: body.contacts[g][0] for g in feet}
    pts = np.einsum("ij,pj->pi", np.linalg.inv(vehicle[0]), _points(body, world[0]))
    stand = {g: float(pts[ankle[g], :3] @ fwd) for g in feet}
    pelvis = pts[body.root_particle, :3]
    h = max(float((pelvis - 0.5 * (pts[ankle[feet[0]], :3] + pts[ankle[feet[1]], :3])) @ up), 0.3 * size)
    swing = max(int(round(settings.step_time * fps)), 2)
    react = int(round(settings.step_reaction_time * fps))
    back_after = int(round(settings.step_return_time * fps))
    lo, hi = settings.step_length_min * size, settings.step_length_max * size
    lift = settings.step_height * size
    offset = {g: np.zeros((F, 3)) for g in feet}
    steps = []
    bounds = list(starts) + [F]
    for a, b in zip(bounds[:-1], bounds[1:]):
        placed = {g: 0.0 for g in feet}  # each foot's landing along the facing, from its stance
        over, under = 0, 0
        busy_until = a
        for f in range(a, b):
            e = float(excess[f])
            over = over + 1 if abs(e) > settings.step_threshold else 0
            under = under + 1 if abs(e) <= settings.step_threshold else 0
            if f < busy_until:
                continue
            want = math.copysign(abs(e) * h / G * STEP_GAIN, e) if abs(e) > 0 else 0.0
            if over >= react and want != 0.0:
                # The support reaches the capture point's shift along the pull once a foot has
                # stepped there (within a stride): the foot farther behind steps; the other
                # follows when a stride was not enough.
                sign = math.copysign(1.0, want)
                need = min(max(abs(want), lo), hi)
                reach = max(sign * placed[g] for g in feet)
                short = [g for g in feet if sign * placed[g] < need - 0.5 * lo]
                if short and (reach < need - 0.5 * lo or abs(want) > hi + 0.5 * lo):
                    g = min(short, key=lambda n: (sign * (stand[n] + placed[n]), n))
                    busy_until = _swing(offset[g], f, b, swing, placed[g], sign * need, fwd, up, lift)
                    steps.append((g, f, busy_until - 1, abs(sign * need - placed[g])))
                    placed[g] = sign * need
                    continue
            if under >= back_after and any(placed[g] != 0.0 for g in feet):
                g = max(feet, key=lambda n: abs(placed[n]))
                # Back to the stance at leisure: half as long again as a step that catches the body.
                busy_until = _swing(offset[g], f, b, int(round(1.5 * swing)), placed[g], 0.0, fwd, up, lift)
                steps.append((g, f, busy_until - 1, abs(placed[g])))
                placed[g] = 0.0
                continue
            for g in feet:
                offset[g][f] = placed[g] * fwd
    return offset, steps


def _swing(out, f, b, n, start, end, fwd, up, lift):
    """Write a foot's swing from `start` to `end` (along fwd) over n frames from frame f into
    out (F, 3), holding `end` after it to the segment's end b; returns the frame it lands."""
    k = np.arange(min(n, b - f))
    u = (k + 1) / n
    # Up first, along, and down last (sin^2 and eased: the foot leaves the floor and lands
    # without a jolt of the knee, and does not drag on it).
    rise = lift * np.sin(math.pi * u) ** 2
    along = _eased((u - 0.15) / 0.7)
    out[f : f + len(k)] = (start + (end - start) * along)[:, None] * fwd + rise[:, None] * up
    out[f + len(k) : b] = end * fwd
    return f + len(k)


def _points(body, world):
    """(P, 4) the joints of one frame's bone world matrices, homogeneous."""
    from .pose import joint_points

    p = joint_points(body, world[None])[0]
    return np.concatenate([p, np.ones((len(p), 1))], 1)


def _subtree(body, top):
    children = {}
    for b in range(body.n_bones):
        children.setdefault(int(body.parents[b]), []).append(b)
    out, todo = [], [top]
    while todo:
        b = todo.pop()
        out.append(b)
        todo += children.get(b, [])
    return out


def _turn_to(m, old_head, old_tail, new_head, new_tail):
    """Bone matrices m (n, 4, 4) turned by the shortest arc from their old direction to the new
    one and moved to the new head."""
    from .pose import shortest_arc

    a = old_tail - old_head
    a /= np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = new_tail - new_head
    b /= np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    m = m.copy()
    m[:, :3, :3] = shortest_arc(a, b) @ m[:, :3, :3]
    m[:, :3, 3] = new_head
    return m


def moved(body, world, vehicle, offset, authored=None, forward=None) -> np.ndarray:
    """The goal pose (F, B, 4, 4) of a rider stepping by `offset` ({foot: (F, 3)}, vehicle
    frame): each foot (its bones and what hangs from them) carried by its offset, the body above
    the legs carried by their mean (it stays over its feet) and lowered where a leg could not
    reach its foot, and each leg turned to reach its foot (a two-bone reach of the thigh and the
    shin, in their authored bend plane). authored: the pose before the balance, whose throw of
    the pelvis along the step already carries the body part of the way (the step catches it).
    forward: the rider's facing in the vehicle's frame: a knee authored straight bends that way."""
    if not offset:
        return world
    rot = motion.rotation_part(vehicle)
    roles = {body.roles[b]: b for b in body.sim_bones}
    legs = {}
    for g in offset:
        side = g[len("foot") :]
        thigh, shin, foot = (roles.get(r + side) for r in ("thigh", "shin", "foot"))
        if thigh is None or shin is None or foot is None:
            return world
        legs[g] = (thigh, shin, foot)
    moving = np.flatnonzero(np.max([np.abs(o).max(axis=1) for o in offset.values()], axis=0) > 0)
    if not len(moving):
        return world
    f = moving
    out = world.copy()
    up = np.einsum("fij,j->fi", rot[f], motion.upright_axis(vehicle))
    body_shift = np.einsum("fij,fj->fi", rot[f], np.mean([o[f] for o in offset.values()], axis=0))
    if authored is not None:
        # The balance has thrown the pelvis with the pull already: the step carries the rest.
        n = np.linalg.norm(body_shift, axis=-1)
        along = body_shift / np.maximum(n, 1e-12)[:, None]
        root = body.sim_bones[0]
        thrown = np.sum((world[f, root, :3, 3] - authored[f, root, :3, 3]) * along, axis=-1)
        body_shift = along * np.maximum(n - np.maximum(thrown, 0.0), 0.0)[:, None]
    in_legs = set()
    for thigh, _shin, _foot in legs.values():
        in_legs.update(_subtree(body, thigh))
    upper = np.array([b for b in range(body.n_bones) if b not in in_legs], dtype=np.int64)
    # How far the body must come down for every leg to reach its foot (hip over the feet).
    length = {}
    drop = np.zeros(len(f))
    for g, (thigh, shin, foot) in legs.items():
        l1 = float(
            np.linalg.norm(body.rest_points[body.tail_particle[thigh]] - body.rest_points[body.head_particle[thigh]])
        )
        l2 = float(
            np.linalg.norm(body.rest_points[body.tail_particle[shin]] - body.rest_points[body.head_particle[shin]])
        )
        length[g] = (l1, l2)
        hip = world[f, thigh, :3, 3] + body_shift
        ankle = world[f, foot, :3, 3] + np.einsum("fij,fj->fi", rot[f], offset[g][f])
        d = ankle - hip
        vertical = -np.sum(d * up, axis=-1)  # the hip's height over the ankle
        across = np.linalg.norm(d + vertical[:, None] * up, axis=-1)
        # As far as it reaches as authored (a straight leg stays straight, with no jolt), or 98 %.
        authored_reach = np.linalg.norm(world[f, foot, :3, 3] - world[f, thigh, :3, 3], axis=-1)
        reach = np.minimum(np.maximum(0.98 * (l1 + l2), authored_reach), l1 + l2)
        can = np.sqrt(np.maximum(reach * reach - across * across, 0.0))
        drop = np.maximum(drop, vertical - can)
    carry = body_shift - drop[:, None] * up
    sub = out[f][:, upper]
    sub[..., :3, 3] += carry[:, None]
    out[f[:, None], upper[None]] = sub
    for g, (thigh, shin, foot) in legs.items():
        shift = np.einsum("fij,fj->fi", rot[f], offset[g][f])
        feet = np.array(_subtree(body, foot), dtype=np.int64)
        sub = out[f][:, feet]
        sub[..., :3, 3] += shift[:, None]
        out[f[:, None], feet[None]] = sub
        l1, l2 = length[g]
        hip0, knee0, ankle0 = (world[f, b, :3, 3] for b in (thigh, shin, foot))
        hip, ankle = hip0 + carry, ankle0 + shift
        d = ankle - hip
        n = np.maximum(np.linalg.norm(d, axis=-1), 1e-9)
        u = d / n[:, None]
        # The bend side: where the authored knee is off the authored hip-ankle line.
        u0 = ankle0 - hip0
        u0 /= np.maximum(np.linalg.norm(u0, axis=-1, keepdims=True), 1e-9)
        bend = (knee0 - hip0) - np.sum((knee0 - hip0) * u0, axis=-1, keepdims=True) * u0
        size = np.linalg.norm(bend, axis=-1, keepdims=True)
        if forward is not None:
            # A knee authored (nearly) straight has no bend side of its own: it bends forward.
            face = np.einsum("fij,j->fi", rot[f], forward)
            face = face - np.sum(face * u, axis=-1, keepdims=True) * u
            face /= np.maximum(np.linalg.norm(face, axis=-1, keepdims=True), 1e-9)
            w = np.clip(size / (0.05 * l1), 0.0, 1.0)  # the authored side from 5 % of the thigh off the line
            bend = w * bend / np.maximum(size, 1e-9) + (1.0 - w) * face
        bend = bend - np.sum(bend * u, axis=-1, keepdims=True) * u  # across the new line
        bend /= np.maximum(np.linalg.norm(bend, axis=-1, keepdims=True), 1e-9)
        r = np.minimum(n, l1 + l2 - 1e-6)
        along = (l1 * l1 - l2 * l2 + r * r) / (2.0 * r)
        knee = hip + along[:, None] * u + np.sqrt(np.maximum(l1 * l1 - along * along, 0.0))[:, None] * bend
        out[f, thigh] = _turn_to(world[f, thigh], hip0, knee0, hip, knee)
        out[f, shin] = _turn_to(world[f, shin], knee0, ankle0, knee, ankle)
    return out
