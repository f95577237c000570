"""A bake onto the animator's controls (issue 44, in part): the rig stays live.

A rider animated through a control rig (a generated Rigify rig, a game rig whose `DEF-` bones
copy `CTRL-` bones) drives its deform bones by constraints. Baked onto its deform bones, those
constraints are muted and the controls drive nothing. Baked onto its controls, each simulated
deform bone's pose is given to the control whose transform it copies (through a chain of Copy
Transforms: `DEF-spine.006` <- `ORG-spine.006` <- `head`; a Rigify deform bone's own Stretch To
then points at the next control, placed where the simulation puts that joint), no constraint is
muted, and no `DEF-`, `ORG-` or `MCH-` bone (no bone a constraint drives) is keyed.

The controls' keys are found with Blender's own evaluation, so whatever the rig's mechanism
between them: a frame sweep sets every control to its current estimate, evaluates the rig, and
takes each control's local transform that puts it where its deform bone must be, from its
parent as evaluated; a few sweeps, until every simulated deform bone is within TOLERANCE of
where the simulation puts it (a control under another keyed control follows it from the next
sweep). A deform bone that reaches no control this way is refused by name.

A generated Rigify rig's limbs go onto the controls of the mode each is in (Limb, rigify_limbs):
in FK its FK controls, in IK its pole or IK chain rotation and, for a free hand or foot, its IK
control; the tweaks under them take what is left.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mathutils import Matrix

from . import rig_graph
from .request import BakeError

MECHANISM = ("DEF-", "ORG-", "MCH-")
TOLERANCE = 5e-6  # m (armature units): the sweeps stop when every deform joint is this close
MAX_SWEEPS = 12  # evaluations of the rig a frame, at most

LIMIT = 2e-3  # m: a bake whose deform joints stay farther than this from the simulation is refused
# A limb whose elbow or knee is off the line from its root to its end by less than this share of
# its length has no bend plane for its IK chain's rotation to turn (about 11 degrees of bend).
STRAIGHT = 0.05
NEAR = 5e-4  # m (armature units): a limb's own controls leave what is closer than this to its tweaks


@dataclass
class Plan:
    """controls: the bones keyed, parents before children; owner: control -> the simulated deform
    bone whose pose it takes; chain: deform bone -> the bones from it to its control."""

    controls: list
    owner: dict
    chain: dict
    # control -> M with the owner's pose = the control's pose @ M (the rest offsets of the chain's
    # parent steps; its copies are the identity)
    offset: dict
    # The Rigify limbs keyed on their own FK or IK controls (Limb), each in the mode it is in.
    limbs: list = field(default_factory=list)

    @property
    def keyed(self):
        """Every bone the bake keys: the controls, then the limbs' own."""
        out = list(self.controls)
        for limb in self.limbs:
            out += [k for k in limb.keyed if k not in out]
        return out


@dataclass
class Limb:
    """A Rigify arm or leg: its ORG chain (upper, lower, end) and the deform bones whose pose it
    must take (the first segment of each), the mode it is in ("IK" or "FK", its IK_FK switch),
    and the controls that put it there: in FK its three FK controls; in IK the IK chain's
    rotation control (the elbow's or knee's plane; the pole instead when pole_vector is on) and
    the IK control of the hand or foot when that is not held (a held one keeps its keys)."""

    name: str
    mode: str
    org: tuple
    deform: tuple
    fk: tuple = ()
    chain: str | None = None
    pole: str | None = None
    end: str | None = None
    rest: tuple = ()  # per ORG bone: inv(ORG rest) @ deform rest (the deform's pose = ORG's @ it)

    @property
    def keyed(self):
        return [k for k in (*self.fk, self.chain, self.pole, self.end) if k]


def _copied(pb, arm):
    """The bone a Copy Transforms of pb (the last active one, whole and in pose space) copies,
    or None."""
    target, c = rig_graph._full_copy_target(pb, arm)
    return target if c is not None and c.type == "COPY_TRANSFORMS" else None


def _active(pb):
    return [c for c in pb.constraints if not c.mute and c.influence > 0]


def _mechanism(bone) -> bool:
    """A bone the animator does not key: a deform bone, or one named as Rigify's mechanism."""
    return bone.use_deform or bone.name.startswith(MECHANISM)


def plan(arm, deform, held=()) -> Plan:
    """The controls a bake onto controls keys for the simulated deform bones `deform` (names):
    from each, through what it follows (the bone its Copy Transforms copies, else its parent
    when nothing else constrains it), up to the first bone that is no mechanism: its control;
    and a Rigify rig's limbs on their FK or IK controls (rigify_limbs). held: the contact kinds
    ("hand", "foot") the rider holds, whose IK controls keep the animator's keys."""
    pbones, bones = arm.pose.bones, arm.data.bones
    owner, chain, refused = {}, {}, []
    for d in deform:
        path, n, why = [d], d, ""
        while _mechanism(bones[n]):
            t = _copied(pbones[n], arm)
            if t is None:
                others = [c for c in _active(pbones[n]) if c.type != "STRETCH_TO" or n != d]
                if others:
                    why = f"{n} is driven by " + ", ".join(c.type.lower() for c in others)
                    break
                t = bones[n].parent.name if bones[n].parent is not None else None
            if t is None or t in path:
                why = f"{n} follows no control"
                break
            path.append(t)
            n = t
        k = path[-1]
        if not why and _active(pbones[k]):
            why = f"its control {k} is constrained (" + ", ".join(c.type.lower() for c in _active(pbones[k])) + ")"
        if not why and (not bones[k].use_inherit_rotation or bones[k].inherit_scale != "FULL"):
            why = f"its control {k} does not inherit its parent's rotation and scale"
        if why:
            refused.append(f"{d} ({why})")
        else:
            owner.setdefault(k, d)
            chain[d] = path
    if refused:
        raise BakeError(
            "cannot bake onto the controls: no control reaches " + "; ".join(refused[:6]) + " (bake --onto deform)"
        )
    order = {b.name: i for i, b in enumerate(bones)}
    offset = {}
    for k, d in owner.items():
        m = np.eye(4)
        path = chain[d]
        for child, up in zip(path[:-1], path[1:]):
            if _copied(pbones[child], arm) != up:  # a child of `up`, unposed
                m = np.linalg.inv(np.array(bones[up].matrix_local)) @ np.array(bones[child].matrix_local) @ m
        offset[k] = m
    controls = sorted(owner, key=lambda k: _depth(bones[k]) * 10000 + order[k])
    return Plan(controls, owner, chain, offset, rigify_limbs(arm, set(deform), held))


# A Rigify limb: (its parent bone with the IK_FK switch, ORG chain, FK controls, IK chain control,
# pole, IK end control, contact kind), per side.
_RIGIFY_LIMBS = {
    "arm": ("upper_arm_parent", ("upper_arm", "forearm", "hand"), "upper_arm_ik", "upper_arm_ik_target", "hand_ik"),
    "leg": ("thigh_parent", ("thigh", "shin", "foot"), "thigh_ik", "thigh_ik_target", "foot_ik"),
}


def rigify_limbs(arm, deform, held=()) -> list:
    """The limbs of a generated Rigify rig (arm.data["rig_id"]) whose deform bones are simulated,
    each a Limb in the mode its IK_FK switch says (0 IK, 1 FK: a limb switched half way is
    taken as the nearer)."""
    if arm.data.get("rig_id") is None:
        return []
    pbones, bones = arm.pose.bones, arm.data.bones
    out = []
    for kind, (switch, segs, chain, pole, end) in _RIGIFY_LIMBS.items():
        for side in (".L", ".R"):
            sw = pbones.get(switch + side)
            names = [f"ORG-{b}{side}" for b in segs]
            defs = [f"DEF-{b}{side}" for b in segs]
            fk = [f"{b}_fk{side}" for b in segs]
            if sw is None or "IK_FK" not in sw or not all(n in bones for n in names + defs + fk):
                continue
            if not all(d in deform for d in defs):
                continue
            rest = tuple(
                np.linalg.inv(np.array(bones[o].matrix_local)) @ np.array(bones[d].matrix_local)
                for o, d in zip(names, defs)
            )
            if float(sw["IK_FK"]) >= 0.5:
                out.append(Limb(kind + side, "FK", tuple(names), tuple(defs), fk=tuple(fk), rest=rest))
                continue
            if not all(n + side in bones for n in (chain, pole, end)):
                continue
            use_pole = bool(sw.get("pole_vector", False))
            # A free hand's or foot's IK control is not keyed yet: under the Child Of or the
            # parent switch an IK rig gives it, its evaluated matrix is not its parent's times
            # its basis, and the sweeps ran away; its tweak controls carry the swing instead.
            free = ("hand" if kind == "arm" else "foot") not in held
            out.append(
                Limb(
                    kind + side,
                    "IK",
                    tuple(names),
                    tuple(defs),
                    chain=None if use_pole else chain + side,
                    pole=pole + side if use_pole else None,
                    end=end + side if free else None,
                    rest=rest,
                )
            )
    return out


def _depth(bone):
    n = 0
    while bone.parent is not None:
        bone, n = bone.parent, n + 1
    return n


def uses_controls(arm, deform) -> str | None:
    """Why the bake goes onto the controls by default (None: onto the deform bones): the
    authored action keys bones that are not the simulated deform bones, or the rig is a
    generated Rigify rig."""
    from . import keys

    action, slot = keys.assigned(arm)
    keyed = {
        fc.data_path.split('"')[1] for fc in keys.fcurves_of(action, slot) if fc.data_path.startswith('pose.bones["')
    }
    if arm.data.get("rig_id") is not None:
        return "a generated Rigify rig (its deform bones follow its controls)"
    if keyed and not keyed & set(deform):
        shown = ", ".join(sorted(keyed)[:4])
        return f"its action keys {shown}, not the simulated deform bones"
    return None


class _Reader:
    """The evaluated pose matrices of some bones, read at once (foreach_get)."""

    def __init__(self, arm, names):
        index = {b.name: i for i, b in enumerate(arm.pose.bones)}
        self.names, self.rows = list(names), np.array([index[n] for n in names], dtype=np.int64)
        self.buf = np.empty((len(arm.pose.bones), 16), dtype=np.float32)

    def __call__(self, ev):
        ev.foreach_get("matrix", self.buf.ravel())
        m = self.buf[self.rows].astype(float).reshape(-1, 4, 4).transpose(0, 2, 1)  # Blender's are column-major
        return dict(zip(self.names, m))


def solve_steps(scene, view_layer, arm, plan_: Plan, desired, frames):
    """({control: (F, 4, 4) local bases} that put every simulated deform bone where `desired`
    ({deform bone: (F, 4, 4) pose matrices}, armature space) has it at the scene frames
    `frames`; {control: (F, 4, 4)} its authored local basis there; the largest distance of a
    deform joint from where it must be, armature units), as a generator yielding (share done,
    "controls") after each frame. Each frame is evaluated with the authored animation, then
    the controls are set and the rig evaluated again until every deform joint is within
    TOLERANCE (at most MAX_SWEEPS times; each frame from its authored pose: started from the
    last frame's answer the corrections can run away). The scene's
    frame and the controls' channels are put back."""
    pbones, bones = arm.pose.bones, arm.data.bones
    F, controls = len(frames), plan_.controls
    keyed = plan_.keyed
    to_local = {}
    for k in controls:
        prest = np.array(bones[k].parent.matrix_local) if bones[k].parent else np.eye(4)
        to_local[k] = np.linalg.inv(prest) @ np.array(bones[k].matrix_local)
    parents = {k: bones[k].parent.name if bones[k].parent else None for k in controls}
    inv_offset = {k: np.linalg.inv(plan_.offset[k]) for k in controls}
    deform = list(plan_.chain)
    length = {d: bones[d].length for d in deform}
    orgs = {o for limb in plan_.limbs for o in limb.org}
    read = _Reader(arm, sorted(set(deform) | set(keyed) | orgs | {p for p in parents.values() if p}))
    saved = {k: np.array(pbones[k].matrix_basis) for k in keyed}
    authored = {k: np.empty((F, 4, 4)) for k in keyed}
    out = {k: np.empty((F, 4, 4)) for k in keyed}
    frame0, sub0 = scene.frame_current, scene.frame_subframe
    worst = 0.0
    try:
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            for k in keyed:
                authored[k][i] = np.array(pbones[k].matrix_basis)
            err = np.inf
            for _sweep in range(MAX_SWEEPS):
                ev = read(arm.evaluated_get(view_layer.depsgraph).pose.bones)
                err = _error(ev, desired, deform, length, i)
                if err <= TOLERANCE:
                    break
                for limb in plan_.limbs:
                    _place_limb(pbones, limb, ev, {d: desired[d][i] for d in limb.deform})

                target = {}
                for k in controls:  # parents first
                    # The control where its deform bone must be, through the chain's copies and rest
                    # offsets; its local basis from its parent as evaluated (the mechanism between
                    # controls catches up over the sweeps), or from where its parent goes when that
                    # is a keyed control too (an FK chain at once).
                    d = plan_.owner[k]
                    want = target[k] = desired[d][i] @ inv_offset[k]
                    up = parents[k]
                    parent = target[up] if up in target else ev[up] if up else np.eye(4)
                    pbones[k].matrix_basis = Matrix((np.linalg.inv(parent @ to_local[k]) @ want).tolist())
                view_layer.update()
            for k in keyed:
                out[k][i] = np.array(pbones[k].matrix_basis)
            worst = max(worst, err)
            yield (i + 1) / F, "controls"
    finally:
        for k in keyed:
            pbones[k].matrix_basis = Matrix(saved[k].tolist())
        scene.frame_set(frame0, subframe=sub0)
    return out, authored, worst


def _moved_by(pb, ev_world, want_world):
    """Set a pose bone's local basis so that its evaluated matrix goes from ev_world to
    want_world: what its constraints do is taken as a change on the left of its unconstrained
    pose (a Child Of, an IK chain's turn), which Blender's own space conversion (its parent,
    its rest, whether its location is local) puts back into its basis."""
    arm = pb.id_data
    unconstrained = np.array(
        arm.convert_space(pose_bone=pb, matrix=pb.matrix_basis, from_space="LOCAL", to_space="POSE")
    )
    want = np.linalg.inv(ev_world @ np.linalg.inv(unconstrained)) @ want_world
    pb.matrix_basis = arm.convert_space(pose_bone=pb, matrix=Matrix(want.tolist()), from_space="POSE", to_space="LOCAL")


def _about(axis, angle, at):
    """(4, 4) the turn by `angle` about the line through `at` along `axis` (unit)."""
    from ..solver.pose import rotation_about

    m = np.eye(4)
    m[:3, :3] = rotation_about(np.asarray(axis, float)[None], np.array([angle]))[0]
    m[:3, 3] = at - m[:3, :3] @ at
    return m


def _place_limb(pbones, limb, ev, want):
    """One sweep's step of a Rigify limb's own controls towards the deform poses `want` ({deform
    bone: (4, 4)}): in FK each FK control where its ORG bone must be; in IK the free hand's or
    foot's IK control moved by what its ORG end is off, then the elbow's or knee's plane turned
    about the line from the shoulder or hip to the wrist or ankle (the IK chain's rotation
    control) or the pole moved beside the simulated elbow or knee."""
    org = [want[d] @ np.linalg.inv(r) for d, r in zip(limb.deform, limb.rest)]
    if limb.mode == "FK":
        for k, w in zip(limb.fk, org):
            _moved_by(pbones[k], ev[k], w)
        return
    # Each moves only while its part is off by more than NEAR: what is left the tweaks under
    # it take in one sweep, where both correcting the same millimetre would see-saw.
    if limb.end and np.linalg.norm(org[2][:3, 3] - ev[limb.org[2]][:3, 3]) > NEAR:
        fix = org[2] @ np.linalg.inv(ev[limb.org[2]])
        _moved_by(pbones[limb.end], ev[limb.end], fix @ ev[limb.end])
    root, mid, tip = (ev[o][:3, 3] for o in limb.org)
    if np.linalg.norm(org[1][:3, 3] - mid) <= NEAR:
        return
    axis = org[2][:3, 3] - root
    n = np.linalg.norm(axis)
    if n < 1e-9:
        return
    axis = axis / n

    def across(p):
        v = p - root
        v = v - (v @ axis) * axis
        return v, np.linalg.norm(v)

    have, hn = across(mid)
    goal, gn = across(org[1][:3, 3])
    # A limb (nearly) straight, or stretched by its IK, has no plane to turn: its tweaks take it.
    reach = np.linalg.norm(mid - root) + np.linalg.norm(tip - mid)
    if min(hn, gn) < STRAIGHT * reach:
        return
    if limb.pole:
        # The pole as far from the limb's line as it is, on the side of the simulated bend.
        pole = ev[limb.pole]
        _pv, pn = across(pole[:3, 3])
        moved = pole.copy()
        moved[:3, 3] = root + ((pole[:3, 3] - root) @ axis) * axis + goal / gn * max(pn, gn)
        _moved_by(pbones[limb.pole], pole, moved)
        return
    angle = np.arctan2(np.cross(have, goal) @ axis, have @ goal)
    _moved_by(pbones[limb.chain], ev[limb.chain], _about(axis, angle, root) @ ev[limb.chain])


def _error(ev, desired, deform, length, i):
    """The farthest a simulated deform bone's head or tail is from where `desired` has it."""
    err = 0.0
    for d in deform:
        got, want, L = ev[d], desired[d][i], length[d]
        e = max(
            float(np.linalg.norm(got[:3, 3] - want[:3, 3])),
            float(np.linalg.norm(got[:3, 3] + L * got[:3, 1] - want[:3, 3] - L * want[:3, 1])),
        )
        err = max(err, e)
    return err


def reduced_steps(scene, view_layer, job, result, channels, bases, frames, periodic=False):
    """{control: kept frame indices} for a bake onto the controls with Reduce Keys: each
    control's channels within the tolerance (channels.reduce_entries), then the contacts (the
    simulated hands, feet and pelvis, as the rig evaluates them from the reduced keys) within
    channels.CONTACT_TOLERANCE of where the dense keys put them, keys added on the controls of
    a contact's chain where it is not; a generator of progress. bases: {control: (F, 4, 4)} the
    dense keys' local bases; frames: the scene frames."""
    from ..solver import reduce as reduce_mod
    from . import channels as channels_mod

    arm, p, body = job.armature, job.controls, job.body
    unit = _metres_per_unit(arm)
    n = np.arange(len(frames), dtype=np.float64)
    entries = channels_mod.reduce_entries(arm, channels, job.reduce, body.size, unit)
    kept = {k: reduce_mod.keep_frames(n, e[2], e[3], periodic=periodic) for k, e in entries.items()}
    # The contacts' deform bones, and the controls of the simulated bones above each.
    control_of = {d: path[-1] for d, path in p.chain.items()}
    held = []
    for particles in body.contacts.values():
        b = int(np.flatnonzero(body.head_particle == particles[0])[0])
        if body.names[b] not in control_of:
            continue
        tip, chain = body.names[b], []
        while b >= 0:
            k = control_of.get(body.names[b])
            if k in entries and k not in chain:
                chain.append(k)
            b = int(body.parents[b])
        held.append((tip, chain))
    if not held:
        return kept
    tips = [t for t, _c in held]
    dense = yield from _heads(scene, view_layer, arm, bases, tips, frames, 0.0)
    for round_ in range(len(frames)):
        now = {k: channels_mod.rebuilt_basis(entries[k], kept[k], n, bases[k], periodic) for k in entries}
        got = yield from _heads(scene, view_layer, arm, now, tips, frames, min(0.9, 0.1 * (round_ + 1)))
        added = False
        for t, (_tip, chain) in enumerate(held):
            err = np.linalg.norm(got[:, t] - dense[:, t], axis=1) * unit / channels_mod.CONTACT_TOLERANCE
            added |= channels_mod.keys_where_off(kept, chain, err)
        if not added:
            break
    return kept


def _heads(scene, view_layer, arm, bases, names, frames, at):
    """(F, N, 3) the heads of bones `names` (armature space) as the rig evaluates them with the
    controls' local bases `bases` ({control: (F, 4, 4)}) at the scene frames; the frame and the
    controls put back after; a generator yielding (at, "reducing keys")."""
    pbones = arm.pose.bones
    read = _Reader(arm, names)
    saved = {k: np.array(pbones[k].matrix_basis) for k in bases}
    frame0, sub0 = scene.frame_current, scene.frame_subframe
    out = np.empty((len(frames), len(names), 3))
    try:
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            for k, b in bases.items():
                pbones[k].matrix_basis = Matrix(b[i].tolist())
            view_layer.update()
            ev = read(arm.evaluated_get(view_layer.depsgraph).pose.bones)
            out[i] = [ev[nm][:3, 3] for nm in names]
        yield at, "reducing keys"
    finally:
        for k in bases:
            pbones[k].matrix_basis = Matrix(saved[k].tolist())
        scene.frame_set(frame0, subframe=sub0)
    return out


def _metres_per_unit(arm) -> float:
    """The armature object's scale: metres per armature unit (its matrix's cube root)."""
    return float(np.cbrt(abs(np.linalg.det(np.array(arm.matrix_world)[:3, :3])))) or 1.0


def channel_steps(scene, view_layer, job, result, frames):
    """(channels as channels.bone_channels gives them, for the controls; {control: (F, 4, 4) its
    authored local basis}, for a layer; the largest distance of a simulated deform joint from
    the simulation, m; {control: (F, 4, 4) its baked local basis}) of a job baked onto its
    controls; a generator of progress."""
    from ..solver import pose as posemod

    arm, p = job.armature, job.controls
    desired = {d: result.pose[:, job.body.bone_index(d)] for d in p.chain}
    bases, authored, err = yield from solve_steps(scene, view_layer, arm, p, desired, frames)
    scale = _metres_per_unit(arm)
    if err * scale > LIMIT:
        worst = "" if not np.isfinite(err) else f" ({err * scale * 1000:.1f} mm off)"
        raise BakeError(
            f"{arm.name!r}: the controls {', '.join(p.controls[:6])} do not put the deform bones where the "
            f"simulation has them{worst}: their rig moves them some other way; bake --onto deform"
        )
    channels = []
    for k in bases:  # the controls, then the limbs' own
        loc, quat, sc = posemod.decompose_keyable(bases[k])
        channels.append((k, loc, posemod.make_continuous(quat, axis=0), sc))
    return channels, authored, err * scale, bases
