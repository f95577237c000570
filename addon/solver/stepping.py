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
from dataclasses import dataclass, field

import numpy as np

from . import motion
from .body import base_role
from .collide import REFERENCE_SIZE
from .settings import HOLDS

G = 9.81
# The step's length against the capture point's shift: a person steps past it, not to it.
STEP_GAIN = 1.5
# How long after a foot's move the body may still come over it, against step_time (moved).
CARRY_LAG = 1.0
# The least a stepping rider's knees bend (radians from straight).
BRACE = math.radians(20.0)


@dataclass
class Plan:
    """A standing rider's steps: each foot's offset from its authored stance ({foot group: (F, 3)},
    vehicle frame), the steps [(foot, first frame, last frame, length m)], the segments'
    starts and the frames the body's motion is spread over, before and after (see smoothed),
    and the pull the stepped feet hold (see plan)."""

    offset: dict = field(default_factory=dict)
    steps: list = field(default_factory=list)
    starts: tuple = (0,)
    ahead: int = 0
    lag: int = 0
    caught: np.ndarray | None = None  # (F,) m/s^2: the pull the steps' support holds (plan)


def with_caught(plan, settings, curves, F):
    """The keyed settings (FrameInputs.curves) the balance solves with: the feet-in-place limit
    raised by what the steps catch (plan.caught), where the rider steps."""
    if plan.caught is None or not plan.caught.any():
        return curves
    out = dict(curves or {})
    limit = np.asarray(out["balance_limit"], float)[:F] if "balance_limit" in out else settings.balance_limit
    out["balance_limit"] = limit + plan.caught[:F]
    return out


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


def plan(body, settings, world, vehicle, accel, fps, starts, across, curves=None):
    """The Plan of the rider's steps (an empty one when it does not step). world: (F, B, 4, 4)
    the authored bone world matrices; accel: (F, 3) the seat's acceleration (world); across:
    the rider's left-right axis in the vehicle's frame; curves: the keyed settings
    (FrameInputs.curves), of which the balance's strength and limit plan the steps."""
    if not enabled(body, settings) or across is None:
        return Plan()
    F = len(world)
    size = body.size / REFERENCE_SIZE
    rot = motion.rotation_part(vehicle)
    up = motion.upright_axis(vehicle)
    fwd = np.cross(across, up)
    fwd /= max(np.linalg.norm(fwd), 1e-12)
    local_a = np.einsum("fji,fj->fi", rot, np.asarray(accel, float))
    # The pull along the facing: braking (a backward) pulls forward.
    keyed = curves or {}
    k, limit = (
        np.asarray(keyed[n], float)[:F] if n in keyed else getattr(settings, n)
        for n in ("lean_into_acceleration", "balance_limit")
    )
    pull = -k * (local_a @ fwd)
    excess = np.sign(pull) * np.maximum(np.abs(pull) - limit, 0.0)
    feet = sorted(g for g in body.contacts if base_role(g) == "foot")
    if _legs(body, feet) is None:
        return Plan()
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
    # A foot let go (its hold below 1, keyed or not) is the animator's: no step starts while
    # either foot is not held.
    on_feet = np.ones(F, dtype=bool)
    for g in feet:
        name = HOLDS.get(g)
        if name is not None:
            hold = np.asarray(keyed[name], float)[:F] if name in keyed else np.full(F, getattr(settings, name))
            on_feet &= hold >= 1.0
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
            if over >= react and want != 0.0 and on_feet[f]:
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
    ahead = max(react - 1, 0)  # a step starts react - 1 frames after the pull does, at the soonest
    lag = int(round(CARRY_LAG * settings.step_time * fps))
    starts = tuple(int(a) for a in starts)
    # What the feet catch: a support moved by S along the pull holds e = S g / (h STEP_GAIN) of
    # it (the capture point's shift, read back), from as the feet land (smoothed as the body's
    # carry is): the balance holds that much more of the pull once the rider has stepped, so
    # the step catches the body instead of carrying a body still thrown as before it.
    mean = np.mean(list(offset.values()), axis=0) @ fwd
    caught = np.abs(smoothed(mean, starts, ahead, lag)) * G / (h * STEP_GAIN)
    return Plan(offset, steps, starts, ahead, lag, caught)


def smoothed(x, starts, ahead, lag, peak=False):
    """x ((F,) or (F, k)) smoothed over time within each segment (starting at `starts`, its
    ends held): each frame's value spread over the frames from `ahead` frames before it to
    `lag` after it, in a raised-cosine bump (the result moves no earlier than `ahead` frames
    before x does: a step is planned after the pull has lasted step_reaction_time, so with
    `ahead` at most that the body never moves before the pull). With `peak`, the largest value
    of x over that spread is smoothed instead (half the spread each: never below x then)."""
    x = np.asarray(x, float)
    flat = x.reshape(len(x), -1)
    if peak:
        flat = _spread(flat, starts, ahead // 2, lag // 2, np.max)
        ahead, lag = ahead - ahead // 2, lag - lag // 2
    return _spread(flat, starts, ahead, lag, None).reshape(x.shape)


def _spread(flat, starts, ahead, lag, reduce):
    """out[t] from flat[t - lag .. t + ahead] (the value at t spreads over t - ahead .. t + lag):
    their largest (reduce np.max) or their raised-cosine weighted mean; per segment."""
    ahead, lag = max(int(ahead), 0), max(int(lag), 0)
    width = ahead + lag
    if width == 0:
        return flat.copy()
    s = np.arange(-ahead, lag + 1)  # the value at t goes to t + s
    k = 0.5 - 0.5 * np.cos(2.0 * np.pi * (s + ahead + 1) / (width + 2))
    k /= k.sum()
    out = np.zeros_like(flat)
    bounds = [int(a) for a in starts] + [len(flat)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b <= a:
            continue
        seg = flat[a:b]
        padded = np.concatenate([np.repeat(seg[:1], lag, 0), seg, np.repeat(seg[-1:], ahead, 0)])
        # out[t] gathers x[t - s] for every s: padded index t + lag - s.
        taken = np.stack([padded[lag - j : lag - j + (b - a)] for j in s])
        out[a:b] = taken.max(axis=0) if reduce is np.max else np.einsum("j,j...->...", k, taken)
    return out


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


def _legs(body, feet):
    """{foot group: (thigh, shin, foot) bones} of the feet groups, or None where a leg lacks one
    of them."""
    roles = {body.roles[b]: b for b in body.sim_bones}
    legs = {}
    for g in feet:
        side = g[len("foot") :]
        bones = tuple(roles.get(r + side) for r in ("thigh", "shin", "foot"))
        if None in bones:
            return None
        legs[g] = bones
    return legs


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


def moved(body, world, vehicle, plan, authored=None, forward=None) -> np.ndarray:
    """The goal pose (F, B, 4, 4) of a rider stepping by `plan` (a Plan): each foot (its bones
    and what hangs from them) carried by its offset, the body above the legs carried with them
    (it stays over its feet, see below) and lowered where a leg could not reach its foot
    (smoothed as the carry is, never less), and each leg turned to reach its foot (a two-bone
    reach of the thigh and the shin, from its authored bend). authored: the pose before the
    balance, whose throw of the pelvis along the step already carries the body part of the way
    (the step catches it).
    forward: the rider's facing in the vehicle's frame: a knee authored straight bends that way."""
    from .pose import shortest_arc

    offset = plan.offset
    legs = _legs(body, offset)
    if not offset or legs is None:
        return world
    rot = motion.rotation_part(vehicle)
    F = len(world)
    f = np.arange(F)
    up = np.einsum("fij,j->fi", rot, motion.upright_axis(vehicle))
    # The body goes with the feet's mean offset, less what the balance has thrown the pelvis
    # along it already (the step catches it), smoothed over time (vehicle frame): a person's
    # body does not wait for a foot to land and then jump over it, it goes towards where the
    # foot goes as it lifts and settles over it after it lands. Eased like the foot itself, the
    # body would be carried with more than the pull's own acceleration (12 m/s^2 for a 40 cm
    # step in 0.45 s), and where the throw hands over to the step its speed would jump.
    carry = np.mean(list(offset.values()), axis=0)
    if authored is not None:
        n = np.linalg.norm(carry, axis=-1)
        along = carry / np.maximum(n, 1e-12)[:, None]
        root = body.sim_bones[0]
        thrown = np.einsum("fji,fj->fi", rot, world[:, root, :3, 3] - authored[:, root, :3, 3])
        thrown = np.sum(thrown * along, axis=-1)
        carry = along * np.maximum(n - np.maximum(thrown, 0.0), 0.0)[:, None]
    carry = smoothed(carry, plan.starts, plan.ahead, plan.lag)
    body_shift = np.einsum("fij,fj->fi", rot, carry)
    # While it steps (eased in and out as the carry is) the rider braces: its knees bend by
    # BRACE at least, the body lowered for it. A knee near straight turns fastest for a
    # millimetre of lift (a leg of 0.9 m lifting a foot 5 cm from 5 degrees bent turns its knee
    # 40 degrees, and at 30 fps up to 10 a frame at lift-off), and a person steps on bent knees.
    stepping = np.max([np.abs(o).max(axis=1) for o in offset.values()], axis=0) > 0
    brace = np.clip(smoothed(stepping.astype(float), plan.starts, plan.ahead, plan.lag, peak=True), 0.0, 1.0)
    # How far the body must come down for every leg to reach its foot (hip over the feet).
    length = {}
    drop = np.zeros(F)
    for g, (thigh, shin, foot) in legs.items():
        # The thigh's and the shin's lengths as the pose has them (world units: an armature
        # object scaled 0.01 or 100, as importers leave them, has its rest in its own).
        l1 = np.linalg.norm(world[:, shin, :3, 3] - world[:, thigh, :3, 3], axis=-1)
        l2 = np.linalg.norm(world[:, foot, :3, 3] - world[:, shin, :3, 3], axis=-1)
        length[g] = (l1, l2)
        hip = world[:, thigh, :3, 3] + body_shift
        ankle = world[:, foot, :3, 3] + np.einsum("fij,fj->fi", rot, offset[g])
        d = ankle - hip
        vertical = -np.sum(d * up, axis=-1)  # the hip's height over the ankle
        across = np.linalg.norm(d + vertical[:, None] * up, axis=-1)
        # As far as it reaches as authored (a straight leg stays straight, with no jolt), or 98 %;
        # braced, as far as it reaches with the knee bent by BRACE (or as authored, if more).
        authored_reach = np.linalg.norm(world[:, foot, :3, 3] - world[:, thigh, :3, 3], axis=-1)
        reach = np.minimum(np.maximum(0.98 * (l1 + l2), authored_reach), l1 + l2)
        braced = np.minimum(np.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * math.cos(BRACE)), reach)
        reach = (1.0 - brace) * reach + brace * braced
        can = np.sqrt(np.maximum(reach * reach - across * across, 0.0))
        drop = np.maximum(drop, vertical - can)
    drop[drop < 1e-9] = 0.0
    # A leg that takes over the body's height from the other (a foot lifting) would drop or
    # raise it in a frame: the drop is smoothed like the carry (never less than it was), and
    # eased in with the brace (no sooner than the carry and the brace it comes from).
    drop = smoothed(drop, plan.starts, plan.ahead, plan.lag, peak=True) * brace
    moving = np.flatnonzero(
        stepping | (np.abs(carry).max(axis=1) > 0) | (np.abs(body_shift).max(axis=1) > 0) | (drop > 0)
    )
    if not len(moving):
        return world
    f = moving
    up, body_shift, drop = up[f], body_shift[f], drop[f]
    out = world.copy()
    in_legs = set()
    for bones in legs.values():  # a foot need not hang from its shin (an IK rig's, from the root)
        for b in bones:
            in_legs.update(_subtree(body, b))
    # What the body carries is the simulated body and what hangs from it, not the bones it
    # hangs from (a root bone the rig's importer made, a knight's body bone the legs hang
    # from beside the hips), which keep their authored place: the keys are relative to them.
    carried = set()
    for b in body.sim_bones:
        carried.update(_subtree(body, int(b)))
    upper = np.array(sorted(carried - in_legs), dtype=np.int64)
    shift_up = body_shift - drop[:, None] * up
    sub = out[f][:, upper]
    sub[..., :3, 3] += shift_up[:, None]
    out[f[:, None], upper[None]] = sub
    for g, (thigh, shin, foot) in legs.items():
        shift = np.einsum("fij,fj->fi", rot[f], offset[g][f])
        feet = np.array(_subtree(body, foot), dtype=np.int64)
        sub = out[f][:, feet]
        sub[..., :3, 3] += shift[:, None]
        out[f[:, None], feet[None]] = sub
        l1, l2 = (x[f] for x in length[g])
        hip0, knee0, ankle0 = (world[f, b, :3, 3] for b in (thigh, shin, foot))
        hip, ankle = hip0 + shift_up, ankle0 + shift
        d = ankle - hip
        n = np.maximum(np.linalg.norm(d, axis=-1), 1e-9)
        u = d / n[:, None]
        # The knee off the new hip-ankle line by what the lengths ask for (dist): from where the
        # authored knee is off the line, moved towards the facing until it is that far off (a
        # knee authored straight bends forward), or drawn in towards the line. With the foot
        # and the hip where they were authored this is the authored knee, so the leg turns
        # from its authored pose without a jump at a step's first frame.
        r = np.minimum(n, l1 + l2 - 1e-6)
        along = (l1 * l1 - l2 * l2 + r * r) / (2.0 * r)
        dist = np.sqrt(np.maximum(l1 * l1 - along * along, 0.0))
        # The authored knee's offset from the authored hip-ankle line, turned with the line.
        u0 = ankle0 - hip0
        u0 /= np.maximum(np.linalg.norm(u0, axis=-1, keepdims=True), 1e-9)
        bend = (knee0 - hip0) - np.sum((knee0 - hip0) * u0, axis=-1, keepdims=True) * u0
        bend = np.einsum("fij,fj->fi", shortest_arc(u0, u), bend)
        bend = bend - np.sum(bend * u, axis=-1, keepdims=True) * u  # across the new line
        d0 = np.linalg.norm(bend, axis=-1)
        if forward is not None:
            face = np.einsum("fij,j->fi", rot[f], forward)
        else:
            face = bend / np.maximum(d0, 1e-9)[:, None]
        face = face - np.sum(face * u, axis=-1, keepdims=True) * u
        face /= np.maximum(np.linalg.norm(face, axis=-1, keepdims=True), 1e-9)
        bf = np.sum(bend * face, axis=-1)
        t = -bf + np.sqrt(np.maximum(bf * bf + dist * dist - d0 * d0, 0.0))
        out_to = bend + t[:, None] * face
        drawn = bend * (dist / np.maximum(d0, 1e-12))[:, None]
        knee_off = np.where((dist >= d0)[:, None], out_to, drawn)
        knee = hip + along[:, None] * u + knee_off
        out[f, thigh] = _turn_to(world[f, thigh], hip0, knee0, hip, knee)
        out[f, shin] = _turn_to(world[f, shin], knee0, ankle0, knee, ankle)
    return out
