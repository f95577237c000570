"""A bake onto the animator's controls (issue 44): the rig stays live.

A rider animated through a control rig (a generated Rigify rig, a game rig whose `DEF-` bones
copy `CTRL-` bones) drives its deform bones by constraints. Baked onto its deform bones, those
constraints are muted and the controls drive nothing. Baked onto its controls, each simulated
deform bone's pose is given to the control whose transform it copies (through a chain of Copy
Transforms: `DEF-spine.006` <- `ORG-spine.006` <- `head`; a Rigify deform bone's own Stretch To
then points at the next control, placed where the simulation puts that joint), no constraint is
muted, and no `DEF-`, `ORG-` or `MCH-` bone (no bone a constraint drives) is keyed.

The controls' keys are found with Blender's own evaluation, so whatever the rig's mechanism
between them: a sweep sets every control to the local transform that puts it where its deform
bone must be, from its parent as evaluated (moved with what it hangs from), and the rig is
evaluated again; a few sweeps a frame, until every simulated deform bone is within TOLERANCE of
where the simulation puts it. The sweeps write the rig's evaluated copy and evaluate the scene
again at the same frame with the keyed bones' curves held (_Rig): a fifth of the time an edit
of the rig itself costs. A deform bone that reaches no control is refused by name.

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
# m: the sweeps stop when every deform joint is this close to the simulation (a fortieth of LIMIT,
# far under what a render can show; each sweep more costs an evaluation of the rig a frame)
TOLERANCE = 5e-5
MAX_SWEEPS = 12  # evaluations of the rig a frame, at most

LIMIT = 2e-3  # m: a bake whose deform joints stay farther than this from the simulation is refused
# A limb whose elbow or knee is off the line from its root to its end by less than this share of
# its length has no bend plane for its IK chain's rotation to turn (about 11 degrees of bend).
STRAIGHT = 0.05
NEAR = 5e-4  # m: a limb's own controls leave what is closer than this to its tweaks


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
    # Set by solve_steps where the rig must be evaluated whole (_Rig.whole): a written control
    # that the frame does not move.
    whole: bool = False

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
    def to_org(self):
        """Per ORG bone: its pose = its deform bone's pose @ this."""
        return tuple(np.linalg.inv(r) for r in self.rest)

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

    def array(self, ev):
        """(N, 4, 4) the matrices, in the order of `names`."""
        ev.foreach_get("matrix", self.buf.ravel())
        return self.buf[self.rows].astype(float).reshape(-1, 4, 4).transpose(0, 2, 1)  # Blender's are column-major

    def __call__(self, ev):
        return dict(zip(self.names, self.array(ev)))


class _Rig:
    """Evaluates a rig at a frame with some bones' local bases set, the original left alone.

    `frame(f)` evaluates the scene at frame f with the authored animation. `again(f)` evaluates
    it again with the bases written on `bones` since. While `fast`, those are the evaluated
    copy's pose bones: the F-curves of the written bones (on the evaluated copies of the
    armature's active action and its NLA strips' actions) are muted, and the scene is evaluated
    at the same frame, so Blender evaluates only what the frame moves (about a fifth of the
    time it takes after a change to the rig itself, when it copies the whole rig before it
    evaluates it). A rig whose written bones the frame does not move (nothing animated moves
    them) does not follow that way; `whole()` then writes on the rig's own pose bones, which
    Blender evaluates whole. `close()` puts back the frame and the evaluated copy."""

    def __init__(self, scene, view_layer, arm, names, fast=True):
        from . import keys

        self.scene, self.view_layer, self.arm, self.fast = scene, view_layer, arm, fast
        self.frame0 = (scene.frame_current, scene.frame_subframe)
        ad = arm.evaluated_get(view_layer.depsgraph).animation_data
        acts = []
        if ad is not None:
            acts.append((ad.action, ad.action_slot if keys.SLOTTED else None))
            for track in ad.nla_tracks:
                for strip in track.strips:
                    acts.append((strip.action, getattr(strip, "action_slot", None) if keys.SLOTTED else None))
        paths = tuple(f'pose.bones["{n}"]' for n in names)
        curves = [fc for act, slot in acts if act is not None for fc in keys.fcurves_of(act, slot)]
        self.curves = [fc for fc in curves if fc.data_path.startswith(paths)]
        self.mute = [fc.mute for fc in self.curves]
        self.held = False

    def _hold(self, on):
        if on != self.held:
            for fc, m in zip(self.curves, self.mute):
                fc.mute = True if on else m
            self.held = on

    @property
    def bones(self):
        """The pose bones to write the bases on."""
        if self.fast:
            return self.arm.evaluated_get(self.view_layer.depsgraph).pose.bones
        return self.arm.pose.bones

    def evaluated(self):
        return self.arm.evaluated_get(self.view_layer.depsgraph).pose.bones

    def frame(self, f):
        self._hold(False)
        self.scene.frame_set(int(f))

    def again(self, f):
        if self.fast:
            self._hold(True)
            self.scene.frame_set(int(f))
        else:
            self.view_layer.update()

    def whole(self):
        self._hold(False)
        self.fast = False
        self.arm.update_tag()  # the evaluated copy from the rig again

    def close(self):
        self._hold(False)
        self.arm.update_tag()
        self.scene.frame_set(self.frame0[0], subframe=self.frame0[1])


def solve_steps(scene, view_layer, arm, plan_: Plan, desired, frames, authored_bases=None):
    """({control: (F, 4, 4) local bases} that put every simulated deform bone where `desired`
    ({deform bone: (F, 4, 4) pose matrices}, armature space) has it at the scene frames
    `frames`; {control: (F, 4, 4)} its authored local basis there; the largest distance of a
    deform joint from where it must be, armature units), as a generator yielding (share done,
    "controls") after each frame.

    Each frame, the controls are set (a sweep: `step`) and the rig evaluated again (_Rig) until
    every deform joint is within TOLERANCE, at most MAX_SWEEPS times. A sweep puts each control
    where its deform bone must be, from its parent as evaluated, moved with what it hangs from
    (its anchor: a keyed control, a bone of a deform bone's chain, a limb's ORG bone) to where
    the sweep takes that, so a chain of controls hung through the rig's mechanism (spine,
    shoulder, arm) is placed in one sweep rather than one link a sweep.

    authored_bases: {keyed bone: (F, 4, 4)} their authored local bases at `frames`, when the
    frame sweep read them. The keyed bones are then held through the whole solve, each frame
    starting where the last one ended, and the last frame's final evaluation stands for this
    frame's first: the first sweep is made from it, one evaluation a frame fewer. Without them
    each frame is first evaluated with the authored animation. Where the fast evaluation does
    not converge, that frame and the rest are solved again on the rig itself (plan_.whole is
    set, for the reduce). The scene's frame, the controls' channels and the evaluated copy are
    put back."""
    pbones, bones = arm.pose.bones, arm.data.bones
    F, controls = len(frames), plan_.controls
    keyed = plan_.keyed
    to_local = {}
    for k in controls:
        prest = np.array(bones[k].parent.matrix_local) if bones[k].parent else np.eye(4)
        to_local[k] = np.linalg.inv(prest) @ np.array(bones[k].matrix_local)
    parents = {k: bones[k].parent.name if bones[k].parent else None for k in controls}
    owner_of = set(controls)
    inv_offset = {k: np.linalg.inv(plan_.offset[k]) for k in controls}
    deform = list(plan_.chain)
    length = {d: bones[d].length for d in deform}
    # the limbs' ORG bones: where their limb's controls put them, in a sweep that moves them
    limb_org = {o for limb in plan_.limbs for o in limb.org}
    # What moves a control's parent in a sweep, where that is no keyed control (its anchor):
    # the nearest bone above it that is a keyed control (moved to its target), a bone of a
    # deform bone's chain (moved with it to where the simulation has it) or a limb's ORG bone.
    follow = {b: d for d, path in plan_.chain.items() for b in path[:-1]}

    def anchor_of(n):
        while n is not None and n not in follow and n not in owner_of and n not in limb_org:
            # on through the bone a Copy Transforms takes it to, else its parent; a bone other
            # constraints move (an IK chain's) is no rigid link
            t = _copied(pbones[n], arm)
            if t is not None:
                n = t
            elif _active(pbones[n]):
                n = None
            else:
                n = bones[n].parent.name if bones[n].parent else None
        return n

    anchor = {k: anchor_of(parents[k]) for k in controls}
    for limb in plan_.limbs:
        up = bones[limb.org[0]].parent
        anchor[limb.name] = anchor_of(up.name) if up is not None else None
    read = _Reader(
        arm,
        sorted(
            set(deform) | set(keyed) | limb_org | {p for p in parents.values() if p} | {a for a in anchor.values() if a}
        ),
    )
    row = {n: j for j, n in enumerate(read.names)}
    unit = _metres_per_unit(arm)
    tolerance, near = TOLERANCE / unit, NEAR / unit
    saved = {k: np.array(pbones[k].matrix_basis) for k in keyed}
    given = authored_bases is not None and all(k in authored_bases for k in keyed)
    authored = {k: authored_bases[k] for k in keyed} if given else {k: np.empty((F, 4, 4)) for k in keyed}
    out = {k: np.empty((F, 4, 4)) for k in keyed}
    rig = _Rig(scene, view_layer, arm, keyed, fast=not plan_.whole)
    worst = 0.0

    # The controls' sweep as arrays (C controls, D deform bones; rows of `read`).
    eye = np.eye(4)
    didx = {d: j for j, d in enumerate(deform)}
    cidx = {k: j for j, k in enumerate(controls)}
    want_all = np.stack([desired[d] for d in deform], axis=1)  # (F, D, 4, 4)
    lengths = np.array([length[d] for d in deform])
    deform_rows = np.array([row[d] for d in deform], dtype=np.int64)
    owner_cols = np.array([didx[plan_.owner[k]] for k in controls], dtype=np.int64)
    inv_offset_s = np.array([inv_offset[k] for k in controls]).reshape(-1, 4, 4)
    to_local_s = np.array([to_local[k] for k in controls]).reshape(-1, 4, 4)
    # each control's parent: another control (its target), none, or a bone as evaluated moved
    # with its anchor
    by_control = np.array([parents[k] in cidx for k in controls], dtype=bool)
    by_none = np.array([parents[k] is None for k in controls], dtype=bool)
    by_bone = ~by_control & ~by_none
    up_ctrl = np.array([cidx.get(parents[k], 0) for k in controls], dtype=np.int64)
    up_rows = np.array([row[parents[k]] if by_bone[j] else 0 for j, k in enumerate(controls)], dtype=np.int64)
    # the anchors (the controls' parents' and the limbs' roots'), a column each after column 0,
    # which stands for none
    anchors = sorted({a for a in anchor.values() if a})
    column = {a: n + 1 for n, a in enumerate(anchors)}
    anchor_cols = np.array([column.get(anchor[k], 0) if by_bone[j] else 0 for j, k in enumerate(controls)])

    def error(m, i):
        """The farthest a simulated deform bone's head or tail is from where `desired` has it."""
        got, want = m[deform_rows], want_all[i]
        head = got[:, :3, 3] - want[:, :3, 3]
        tail = head + lengths[:, None] * (got[:, :3, 1] - want[:, :3, 1])
        return float(max(np.sqrt((head * head).sum(1)).max(), np.sqrt((tail * tail).sum(1)).max()))

    # the anchors by kind: (anchor column, control column | deform column, row of the bone
    # they move with)
    a_owner = [(column[a], cidx[a], row[a]) for a in anchors if a in owner_of]
    a_follow = [(column[a], didx[follow[a]], row[follow[a]]) for a in anchors if a not in owner_of and a in follow]
    a_limb = [(column[a], a, row[a]) for a in anchors if a not in owner_of and a not in follow]

    def cols(pairs, j):
        return np.array([p[j] for p in pairs], dtype=np.int64)

    a_owner = tuple(cols(a_owner, j) for j in range(3))
    a_follow = tuple(cols(a_follow, j) for j in range(3))
    to_org = {limb.name: limb.to_org for limb in plan_.limbs}

    def step(m, i, write):
        """One sweep's writes from the evaluation `m`: the limbs' own controls, then each control
        where its deform bone must be (through its chain's copies and rest offsets), from its
        parent: a keyed control where it goes, else as evaluated, moved with what it hangs from
        (its anchor: a keyed control to its target, a deform chain's bone with its deform bone,
        a limb's ORG bone to where the limb's controls put it)."""
        target = want_all[i, owner_cols] @ inv_offset_s
        to = np.broadcast_to(eye, (len(anchors) + 1, 4, 4)).copy()
        now = to.copy()
        for (n, j, r), source in ((a_owner, target), (a_follow, want_all[i])):
            to[n], now[n] = source[j], m[r]
        delta = to @ np.linalg.inv(now)
        ev = dict(zip(read.names, m))
        placed = {}
        for limb in plan_.limbs:
            org = [desired[d][i] @ t for d, t in zip(limb.deform, to_org[limb.name])]
            if _place_limb(write, limb, ev, org, near, delta[column.get(anchor[limb.name], 0)]):
                placed.update(zip(limb.org, org))
        for n, a, r in a_limb:
            if a in placed:
                delta[n] = placed[a] @ np.linalg.inv(m[r])
        parent = np.broadcast_to(eye, target.shape).copy()
        parent[by_control] = target[up_ctrl[by_control]]
        parent[by_bone] = (delta[anchor_cols] @ m[up_rows])[by_bone]
        for k, basis in zip(controls, np.linalg.inv(parent @ to_local_s) @ target):
            write[k].matrix_basis = Matrix(basis.tolist())

    last = []  # the evaluation the last frame ended with, where it needed sweeps

    def sweeps(i, f):
        """The frame's sweeps: the error, or None where the fast ones do not converge."""
        write = rig.bones
        if given and rig.fast:
            if i == 0:  # the keyed bones from their authored bases, held from here on
                for k in keyed:
                    write[k].matrix_basis = Matrix(authored[k][0].tolist())
            elif last:
                # The keyed bones are held where the last frame left them. Where it needed
                # sweeps, its final evaluation stands for this frame's first (the rig's authored
                # motion between two frames is small): one evaluation a frame fewer. Where it did
                # not (a still rider, a rigid one), this frame's own is read first: the pose
                # the last frame left may be right as it is.
                step(last[0], i, write)
            rig.again(f)
        else:
            rig.frame(f)
            if not given:
                for k in keyed:
                    authored[k][i] = np.array(pbones[k].matrix_basis)
        last.clear()
        err = np.inf
        for sweep in range(MAX_SWEEPS):
            m = read.array(rig.evaluated())
            err = error(m, i)
            if err <= tolerance:
                if sweep:  # a frame that needed sweeps: the next one likely will too
                    last.append(m)
                break
            if rig.fast and sweep == MAX_SWEEPS - 1:
                return None
            step(m, i, write)
            rig.again(f)
        for k in keyed:
            out[k][i] = np.array(write[k].matrix_basis)
        return err

    try:
        for i, f in enumerate(frames):
            err = sweeps(i, f)
            if err is None:
                rig.whole()
                plan_.whole = True
                err = sweeps(i, f)
            worst = max(worst, err)
            yield (i + 1) / F, "controls"
    finally:
        for k in keyed:
            pbones[k].matrix_basis = Matrix(saved[k].tolist())
        rig.close()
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


def _cross(a, b):
    """The cross product of two 3-vectors (np.cross costs more than the product for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _about(axis, angle, at):
    """(4, 4) the turn by `angle` about the line through `at` along `axis` (unit)."""
    from ..solver.pose import rotation_about

    m = np.eye(4)
    m[:3, :3] = rotation_about(np.asarray(axis, float)[None], np.array([angle]))[0]
    m[:3, 3] = at - m[:3, :3] @ at
    return m


def _place_limb(pbones, limb, ev, org, near, shift):
    """One sweep's step of a Rigify limb's own controls towards `org`, where its ORG bones must
    be ((4, 4) each): in FK each FK control where its ORG bone must be; in IK the free hand's or
    foot's IK control moved by what its ORG end is off, then the elbow's or knee's plane turned
    about the line from the shoulder or hip to the wrist or ankle (the IK chain's rotation
    control) or the pole moved beside the simulated elbow or knee. True where it moved a
    control (the limb's ORG bones then go where `org` has them)."""
    if limb.mode == "FK":
        for k, w in zip(limb.fk, org):
            _moved_by(pbones[k], ev[k], w)
        return True
    # Each moves only while its part is off by more than near (NEAR in armature units): what is
    # left the tweaks under it take in one sweep, where both correcting the same millimetre would see-saw.
    moved = False
    if limb.end and np.linalg.norm(org[2][:3, 3] - ev[limb.org[2]][:3, 3]) > near:
        moved = True
        fix = org[2] @ np.linalg.inv(ev[limb.org[2]])
        _moved_by(pbones[limb.end], ev[limb.end], fix @ ev[limb.end])
    root0, mid, tip = (ev[o][:3, 3] for o in limb.org)
    # The plane is turned about the line from where this sweep takes the limb's root (`shift`:
    # how what it hangs from moves; the limb goes with it) to where its end must be.
    root = (shift @ np.append(root0, 1.0))[:3]
    mid = mid + root - root0
    axis = org[2][:3, 3] - root
    n = np.linalg.norm(axis)
    if n < 1e-9:
        return moved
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
        return moved
    angle = np.arctan2(_cross(have, goal) @ axis, have @ goal)
    if abs(angle) * gn <= near:  # the elbow or knee off its plane by no more than near
        return moved
    if limb.pole:
        # The pole as far from the limb's line as it is, on the side of the simulated bend.
        pole = ev[limb.pole]
        _pv, pn = across(pole[:3, 3])
        placed = pole.copy()
        placed[:3, 3] = root + ((pole[:3, 3] - root) @ axis) * axis + goal / gn * max(pn, gn)
        _moved_by(pbones[limb.pole], pole, placed)
        return True
    # about the root where it is now: the chain's control moves with what it hangs from after
    _moved_by(pbones[limb.chain], ev[limb.chain], _about(axis, angle, root0) @ ev[limb.chain])
    return True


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
    dense = yield from _heads(scene, view_layer, job, bases, tips, frames, 0.0)
    for round_ in range(len(frames)):
        now = {k: channels_mod.rebuilt_basis(entries[k], kept[k], n, bases[k], periodic) for k in entries}
        got = yield from _heads(scene, view_layer, job, now, tips, frames, min(0.9, 0.1 * (round_ + 1)))
        added = False
        for t, (_tip, chain) in enumerate(held):
            err = np.linalg.norm(got[:, t] - dense[:, t], axis=1) * unit / channels_mod.CONTACT_TOLERANCE
            added |= channels_mod.keys_where_off(kept, chain, err)
        if not added:
            break
    return kept


def _heads(scene, view_layer, job, bases, names, frames, at):
    """(F, N, 3) the heads of bones `names` (armature space) as the rig evaluates them with the
    controls' local bases `bases` ({control: (F, 4, 4)}) at the scene frames (_Rig, fast unless
    the solve found the rig must be evaluated whole: then the rig at each frame, then again with
    the bases set); the frame and the evaluated copy put back
    after; a generator yielding (at, "reducing keys")."""
    arm = job.armature
    read = _Reader(arm, names)
    rig = _Rig(scene, view_layer, arm, list(bases), fast=not job.controls.whole)
    out = np.empty((len(frames), len(names), 3))
    saved = {k: np.array(arm.pose.bones[k].matrix_basis) for k in bases}
    try:
        for i, f in enumerate(frames):
            if not rig.fast:  # (fast, the written bones are held: one evaluation a frame)
                rig.frame(f)
            write = rig.bones
            for k, b in bases.items():
                write[k].matrix_basis = Matrix(b[i].tolist())
            rig.again(f)
            ev = read(rig.evaluated())
            out[i] = [ev[nm][:3, 3] for nm in names]
        yield at, "reducing keys"
    finally:
        for k, m in saved.items():
            arm.pose.bones[k].matrix_basis = Matrix(m.tolist())
        rig.close()
    return out


def _metres_per_unit(arm) -> float:
    """The armature object's scale: metres per armature unit (its matrix's cube root)."""
    return float(np.cbrt(abs(np.linalg.det(np.array(arm.matrix_world)[:3, :3])))) or 1.0


def channel_steps(scene, view_layer, job, result, frames, basis=None, cyclic=False):
    """(channels as channels.bone_channels gives them, for the controls; {control: (F, 4, 4) its
    authored local basis}, for a layer; the largest distance of a simulated deform joint from
    the simulation, m; {control: (F, 4, 4) its baked local basis}) of a job baked onto its
    controls; a generator of progress. basis: (F, n, 4, 4) the authored local bases the sweep
    read at `frames` (job.read's bones), when it read the controls (job.control_cols).
    cyclic: the last frame closes a loop's cycle; its keys are the first frame's again (the
    controls' redundant turns, such as a tweak's twist, then close the cycle too)."""
    from ..solver import pose as posemod

    arm, p = job.armature, job.controls
    n = len(frames) - 1 if cyclic else len(frames)
    desired = {d: result.pose[:n, job.body.bone_index(d)] for d in p.chain}
    given = None
    cols = job.control_cols
    if basis is not None and cols and basis.shape[1] == len(job.read) and basis.shape[0] >= n:
        given = {k: np.asarray(basis[:n, c], dtype=float) for k, c in cols.items()}
    bases, authored, err = yield from solve_steps(scene, view_layer, arm, p, desired, frames[:n], given)
    if cyclic:
        bases = {k: np.concatenate([v, v[:1]]) for k, v in bases.items()}
        authored = {k: np.concatenate([v, v[:1]]) for k, v in authored.items()}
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
