"""bake(scene, riders) -> [BakeReport]: the one bake path.

The command line, the operators and the tests all call `bake` (or its generator `bake_steps`). It samples the authored
animation (with any previous bake taken off first), runs the solver, and writes the result into
a new action with its own slot, assigned to the armature:

- simulated bones get rotation keys on every frame in their own rotation mode (quaternions
  sign-continuous, Euler angles compatible frame to frame), and location keys where their head
  is free to move (not connected);
- every other curve of the authored action (unsimulated bones such as fingers and face,
  custom properties, the object's own transform) is copied over unchanged, so those bones keep
  their authored motion and stay editable. NLA tracks are left as they are: the baked action
  plays on top of them, as the authored one did;
- constraints on simulated bones are muted (their effect is already in the sampled pose) and
  named in a warning; revert unmutes them.

The authored action is never modified. It gets a fake user while a bake is assigned, so it is
not lost on save. A re-bake replaces the previous baked action. revert() restores the authored
action and keeps the bake for comparison (show_bake() shows it again); clear() deletes it. On any
error, or a cancelled modal bake, the scene is left as it was.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import bpy
import numpy as np

from ..solver import RidealongError, Settings, simulate
from ..solver import pose as posemod
from ..solver.steps import drain
from ..solver.timeline import FrameInputs, armature_scale
from . import colliders as colliders_mod
from . import keys, record, rig_graph, rig_mapping, sampling
from .request import Rider, default_vehicle, vehicle_label

BAKED_TAG = record.BAKED_TAG


class BakeError(RidealongError):
    """A bad bake request: the message names the object, bone, frame or setting at fault."""


@dataclass
class BakeReport:
    armature: str
    vehicle: str
    vehicle_bone: str
    action: str
    frame_start: int
    frame_end: int
    frames: int
    bones_keyed: int
    family: str
    roles: dict
    missing_roles: list
    warnings: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    solver: dict = field(default_factory=dict)
    followers: list = field(default_factory=list)
    muted: list = field(default_factory=list)
    colliders: list = field(default_factory=list)  # "name: kind" of every collider

    def to_dict(self) -> dict:
        """The report as JSON-ready data, with the version of Ridealong that baked it."""
        from .. import version

        return {"ridealong_version": version(), **asdict(self)}


def frame_range(scene, frame_start=None, frame_end=None, preroll=0):
    """The [start, end] frames to bake (the scene's by default), checked against what Blender
    can evaluate; preroll frames before the start must fit too."""
    start = scene.frame_start if frame_start is None else int(frame_start)
    end = scene.frame_end if frame_end is None else int(frame_end)
    if end < start:
        raise BakeError(f"the frame range {start}:{end} is empty or reversed; the end must not come before the start")
    prop = bpy.types.Scene.bl_rna.properties["frame_current"]
    lo, hi = int(prop.hard_min), int(prop.hard_max)
    if start - preroll < lo or end > hi:
        extra = f" (with {preroll} preroll frames, from {start - preroll})" if preroll and start - preroll < lo else ""
        raise BakeError(
            f"the frame range {start}:{end}{extra} is outside the frames Blender can hold "
            f"({lo} to {hi}); bake a range inside it"
        )
    return start, end


def check_objects(armature, vehicle, scene=None, view_layer=None):
    """Refuse, naming the object and what to do, a rider or vehicle that cannot be baked: the
    wrong type, the same object twice, in Edit Mode, not in the scene being baked, not evaluated
    by its view layer (a baked rider would stand frozen), or a linked rider with no override."""
    if armature is None:
        raise BakeError("no rider chosen: pick the armature to bake")
    if vehicle is None:
        raise BakeError(
            f"no vehicle chosen for {armature.name!r}, and it is parented to nothing: pick the object "
            "(or the armature and bone) the rider rides"
        )
    if armature.type != "ARMATURE":
        raise BakeError(f"the rider {armature.name!r} is a {armature.type.lower()} object, not an armature")
    if vehicle == armature:
        raise BakeError(
            f"the vehicle and the rider are the same object ({armature.name!r}); pick the vehicle the armature rides"
        )
    if armature.mode == "EDIT" or (bpy.context.object == armature and bpy.context.mode == "EDIT_ARMATURE"):
        raise BakeError(f"the armature {armature.name!r} is in Edit Mode; leave Edit Mode to bake")
    if len(armature.data.bones) == 0:
        raise BakeError(f"the armature {armature.name!r} has no bones")
    if armature.library is not None:
        raise BakeError(
            f"the rider {armature.name!r} is linked from {armature.library.filepath!r} and "
            "cannot take new keys; make a library override of it (Object > Library Override "
            "> Make) and bake the override"
        )
    override = armature.override_library
    if override is not None and getattr(override, "is_system_override", False):
        raise BakeError(
            f"the rider {armature.name!r} is a system library override, which cannot be "
            "edited; make it editable (Outliner > Library Override > Make Editable)"
        )
    if scene is None:
        return
    for obj, what in ((armature, "rider"), (vehicle, "vehicle")):
        if scene.objects.get(obj.name) != obj:
            raise BakeError(
                f"the {what} {obj.name!r} is not in the scene {scene.name!r} being baked; "
                "bake the scene that holds both (--scene on the command line)"
            )
    if view_layer is not None:
        depsgraph = view_layer.depsgraph
        for obj, what in ((armature, "rider"), (vehicle, "vehicle")):
            if not obj.evaluated_get(depsgraph).is_evaluated:
                raise BakeError(
                    f"the {what} {obj.name!r} is not evaluated by the view layer "
                    f"{view_layer.name!r}: {_why_not_evaluated(obj, view_layer)}, so a bake "
                    "would stand still"
                )


def _why_not_evaluated(obj, view_layer) -> str:
    """What keeps an object out of a view layer's evaluation, with what to do."""
    if obj.hide_viewport:
        return "it is disabled in viewports (enable it: the monitor icon in the Outliner)"

    def find(layer, path):
        coll = layer.collection
        if obj.name in coll.objects:
            return path + [layer]
        for child in layer.children:
            got = find(child, path + [layer])
            if got:
                return got
        return None

    chain = find(view_layer.layer_collection, []) or []
    for layer in chain[1:]:
        if layer.exclude:
            return f"its collection {layer.name!r} is excluded from the view layer (tick its checkbox in the Outliner)"
        if layer.collection.hide_viewport:
            return (
                f"its collection {layer.name!r} is disabled in viewports (enable it: the monitor icon in the Outliner)"
            )
    return "it is hidden from the view layer's evaluation (enable it and its collections in the Outliner)"


def is_baked(armature) -> bool:
    act = armature.get(record.BAKED)
    return act is not None and keys.assigned(armature)[0] == act


def run_steps(steps, progress=None):
    """Run a bake generator to its end, calling progress(fraction, stage) on the way; returns
    its value."""
    value = []

    def relay():
        value.append((yield from steps))

    for fraction, stage in relay():
        if progress is not None:
            progress(fraction, stage)
    return value[0]


def _scaled(steps, offset, share):
    """A sub-generator's (fraction, stage) steps mapped into [offset, offset + share]; returns
    its value."""
    while True:
        try:
            fraction, stage = next(steps)
        except StopIteration as done:
            return done.value
        yield offset + share * fraction, stage


def bake(scene, riders, frame_start=None, frame_end=None, progress=None) -> list[BakeReport]:
    """Bake riders (a Rider, or a list of them: a bus of passengers) over [frame_start,
    frame_end] (the scene range by default) with one frame sweep; each gets the keys a bake of
    it alone would. progress(fraction, stage) is called along the way. Returns one BakeReport
    per rider. Raises BakeError (or another RidealongError) with the scene unchanged."""
    return run_steps(bake_steps(scene, riders, frame_start, frame_end), progress)


def bake_steps(scene, riders, frame_start=None, frame_end=None):
    """`bake` as a generator of (fraction, stage) whose return value is the reports. Closing it
    before it ends (a cancelled modal bake) leaves the scene as it was.

    A rider shown by the live preview (preview.py) is taken out of it for the bake and put back
    after; when the preview holds a complete, valid simulation of exactly this request (same
    settings, mapping, vehicle, colliders, frames, authored animation), its solution is written
    without sampling or simulating again: the same keys, bit for bit."""
    from . import preview

    riders = [riders] if isinstance(riders, Rider) else list(riders)
    if not riders or not all(isinstance(r, Rider) for r in riders):
        raise BakeError("bake() takes a Rider or a list of Riders")
    with preview.suspended([r.armature for r in riders]):
        return (yield from _bake_steps(scene, riders, frame_start, frame_end, preview.solution))


def prepare(scene, riders, frame_start=None, frame_end=None):
    """Check a request and build its jobs: (jobs, start, end, frames to sample (preroll
    included), view layer). Raises BakeError naming what is wrong; touches nothing."""
    frame_range(scene, frame_start, frame_end)  # a bad range fails before anything else
    if scene != bpy.context.scene:
        raise BakeError(
            f"the scene {scene.name!r} is not the window's scene ({bpy.context.scene.name!r}); "
            "make it the active scene to bake it"
        )
    view_layer = bpy.context.view_layer
    names = [r.armature.name if r.armature is not None else None for r in riders]
    if len(set(names)) != len(names):
        raise BakeError("the same rider is listed twice")
    jobs = [_Rider(r, scene, view_layer) for r in riders]
    pre = max(j.settings.preroll_frames for j in jobs)
    start, end = frame_range(scene, frame_start, frame_end, pre)
    return jobs, start, end, np.arange(start - pre, end + 1), view_layer


def sample_jobs(scene, jobs, frames, start, view_layer, every=10):
    """The one frame sweep of several started jobs (see sampling.sample_steps): a generator of
    (fraction, "sampling") whose value is each job's (solver inputs, authored pose at the
    output frames), see inputs_of."""
    sampled = yield from sampling.sample_steps(
        scene,
        [(j.armature, j.vehicle, j.vehicle_bone, j.sampled, j.collider_objects) for j in jobs],
        frames,
        every=every,
        view_layer=view_layer,
    )
    return [inputs_of(j, raw, frames, start) for j, raw in zip(jobs, sampled)]


def inputs_of(job, raw, frames, start):
    """A started job's FrameInputs (its own preroll cut) and authored pose at the output
    frames, from its part of a sweep (vehicle, armature, pose, force, colliders arrays over
    `frames`)."""
    veh_m, arm_m, pose_m, force, coll_m = raw
    pre = int(start) - int(frames[0])
    cut = slice(pre - job.settings.preroll_frames, None)  # each rider's own preroll
    job.check_vehicle(veh_m[pre:], arm_m[pre:])
    inputs = FrameInputs(
        veh_m[cut],
        arm_m[cut],
        pose_m[cut][:, job.solver_cols],
        None if force is None else force[cut],
        colliders_mod.tracks(job.fitted, coll_m[cut]) if job.fitted else (),
    )
    return inputs, pose_m[pre:]


def sweep_part(scene, job, frames, view_layer):
    """One rider's raw sweep arrays over some frames (the current frame restored after)."""
    steps = sampling.sample_steps(
        scene,
        [(job.armature, job.vehicle, job.vehicle_bone, job.sampled, job.collider_objects)],
        frames,
        every=len(frames) + 1,
        view_layer=view_layer,
    )
    return run_steps(steps)[0]


def joined(parts):
    """Raw sweep arrays of consecutive frames joined into one."""
    return tuple(None if parts[0][k] is None else np.concatenate([p[k] for p in parts]) for k in range(len(parts[0])))


def _bake_steps(scene, riders, frame_start, frame_end, solution):
    t0 = time.perf_counter()
    jobs, start, end, frames, view_layer = prepare(scene, riders, frame_start, frame_end)
    fps = scene.render.fps / scene.render.fps_base
    started = []
    try:
        for j in jobs:
            j.begin()
            started.append(j)
        for j in jobs:
            hit = solution(j, start, end, fps)
            if hit is not None:
                j.take(hit)
        todo = [j for j in jobs if j.result is None]
        yield 0.0, "sampling"
        t1 = time.perf_counter()
        if todo:
            sampled = yield from _scaled(sample_jobs(scene, todo, frames, start, view_layer), 0.0, 0.7)
        t2 = time.perf_counter()
        for n, j in enumerate(todo):
            yield 0.7 + 0.2 * n / len(todo), "simulating"
            inputs, j.authored_pose = sampled[n]  # the baked frames, every sampled bone
            j.solve(inputs, fps, start)
        t3 = time.perf_counter()
        yield 0.9, "writing keys"
        for j in jobs:
            j.write(np.arange(start, end + 1))
        t4 = time.perf_counter()
    except BaseException:
        for j in started:
            j.rollback()
        raise
    for j in jobs:  # commit: nothing below can fail on good data
        j.commit()
    yield 1.0, "done"
    share = 1.0 / len(jobs)
    seconds = {"sampling": (t2 - t1) * share, "keys": (t4 - t3) * share, "total": (time.perf_counter() - t0) * share}
    return [j.report(start, end, dict(seconds, solver=j.solver_seconds)) for j in jobs]


@dataclass
class Solution:
    """A rider's simulation, kept by the live preview and written by a bake without running it
    again: the solver's Result, the authored pose at the output frames, the wrong-vehicle
    warning, and what it was made from (compared with a bake's job before it is used)."""

    result: object
    authored_pose: np.ndarray
    vehicle_warning: str | None
    solver_seconds: float
    structure: tuple


# The wrong-vehicle check: a rider that travels this far (m) over the shot while its vehicle
# frame travels less than this share of it (or the other way round) does not ride that frame.
_TRAVEL = 1.0
_SHARE = 0.1


class _Rider:
    """One rider's part of a bake: its mapping and body, the state to restore, its result."""

    def __init__(self, rider: Rider, scene, view_layer):
        armature, vehicle, settings, manual_map = rider.armature, rider.vehicle, rider.settings, rider.manual_map
        bone = rider.vehicle_bone or None
        if vehicle is None and armature is not None and bone is None:
            vehicle, bone = default_vehicle(armature)  # what it is parented to or follows
        check_objects(armature, vehicle, scene, view_layer)
        if not isinstance(settings, Settings):
            raise BakeError("settings must be a ridealong Settings object")
        if bone is not None:
            if vehicle.type != "ARMATURE":
                raise BakeError(
                    f"the vehicle {vehicle.name!r} is a {vehicle.type.lower()} object: only an "
                    f"armature has bones (drop the vehicle bone {bone!r})"
                )
            if bone not in vehicle.data.bones:
                raise BakeError(
                    f"the vehicle {vehicle.name!r} has no bone named {bone!r}; its bones are: "
                    + ", ".join(b.name for b in list(vehicle.data.bones)[:12])
                )
        self.armature, self.vehicle, self.settings = armature, vehicle, settings
        depsgraph = view_layer.depsgraph
        # Refused here by name; the solver takes an even scale as metres of the world.
        armature_scale(
            np.array(armature.evaluated_get(depsgraph).matrix_world)[None], f"the armature {armature.name!r}"
        )
        self.collider_objects = list(dict.fromkeys(rider.colliders or ()))
        for obj in self.collider_objects:
            if not isinstance(obj, bpy.types.Object):
                raise BakeError(f"colliders must be Blender objects, got {obj!r}")
            if view_layer.objects.get(obj.name) != obj:
                raise BakeError(
                    f"the collider {obj.name!r} is not in the view layer {view_layer.name!r} of the scene "
                    f"{scene.name!r}: Blender does not evaluate its motion there"
                )
            if not obj.evaluated_get(depsgraph).is_evaluated:
                raise BakeError(
                    f"the collider {obj.name!r} is not evaluated by the view layer {view_layer.name!r}: "
                    f"{_why_not_evaluated(obj, view_layer)}, so it would stay where it was (to hide a "
                    "collider, use the eye icon instead)"
                )
        self.fitted = [(o,) + colliders_mod.fit(o, armature, depsgraph) for o in self.collider_objects]
        self.vehicle_bone = bone
        self.manual_map = manual_map
        self.vehicle_warning = None
        self.mapping = rig_mapping.detect(armature, manual_map)
        if not rider.allow_partial:
            rig_mapping.check_complete(armature, self.mapping, settings)
        if "pelvis" not in self.mapping.found:
            raise BakeError(
                f"no pelvis found on {armature.name!r} ({self.mapping.family} mapping); "
                "map the roles by hand (the pelvis at least)"
            )
        self.subset = sampling.needed_bones(armature, self.mapping.roles)
        self.body = body = sampling.rest_body(armature, self.mapping.roles, self.subset)
        bones = armature.data.bones
        odd = [
            body.names[b]
            for b in body.sim_bones
            if not bones[body.names[b]].use_inherit_rotation or bones[body.names[b]].inherit_scale != "FULL"
        ]
        if odd:
            raise BakeError(
                "simulated bones must inherit their parent's rotation and scale, but "
                + ", ".join(repr(n) for n in odd[:5])
                + " do not; change Inherit Rotation / "
                "Inherit Scale on them or leave them out of the mapping"
            )
        self.new_action = None
        self.result = None
        self.from_cache = False

    def begin(self):
        """Put the authored animation on for sampling (the authored action, constraints on)."""
        arm = self.armature
        prev_action, prev_slot = keys.assigned(arm)
        self.prev_action = prev_action
        self.prev_slot_id = prev_slot.identifier if prev_slot is not None else ""
        self.baked_before = arm.get(record.BAKED)
        stored = arm.get(record.AUTHORED)
        self.authored, self.authored_slot = authored_of(arm)
        # The first bake's fake-user state goes back to the action it belonged to (at commit:
        # until then nothing here is changed that rollback does not put back).
        self.forget_fake_user = record.FAKE_USER in arm and stored is not self.authored
        self.muted_before = record.muted(arm) if is_baked(arm) else []
        keys.assign(arm, self.authored, self.authored_slot)
        record.set_mutes(arm, self.muted_before, False)
        record.restore_channels(arm)  # a shown bake left its values in the channels
        # With the authored constraints on: which other deform bones must be baked so the
        # mesh follows (see rig_graph), and every bone the bake reads.
        body, bones = self.body, arm.data.bones
        joined = [body.names[b] for b in np.flatnonzero(body.role_parented)]
        self.graph = rig_graph.analyse(arm, [body.names[b] for b in body.sim_bones], joined)
        self.followers = [
            y for y in self.graph.keyed if bones[y].use_inherit_rotation and bones[y].inherit_scale == "FULL"
        ]
        self.unfollowed = [y for y in self.graph.keyed if y not in self.followers]
        index = {b.name: i for i, b in enumerate(bones)}
        extra = {index[n] for n in self.graph.needed(bones)}
        self.sampled = np.array(sorted(set(self.subset.tolist()) | extra), dtype=np.int64)
        where = {int(b): i for i, b in enumerate(self.sampled)}
        self.solver_cols = np.array([where[int(b)] for b in self.subset], dtype=np.int64)
        self.sampled_index = {bones[int(b)].name: i for i, b in enumerate(self.sampled)}
        keyed = [body.names[int(b)] for b in body.sim_bones] + self.followers
        self.channels = record.channels_of(arm, set(keyed) | set(arm.get(record.CHANNELS, {}).keys()))

    def check_vehicle(self, vehicle, armature):
        """Warn when the rider travels far while the chosen vehicle frame barely moves (or the
        other way round), naming the vehicle it more likely rides."""
        rider = float(np.linalg.norm(np.diff(armature[:, :3, 3], axis=0), axis=-1).sum())
        ride = float(np.linalg.norm(np.diff(vehicle[:, :3, 3], axis=0), axis=-1).sum())
        chosen = vehicle_label(self.vehicle, self.vehicle_bone)
        obj, bone = default_vehicle(self.armature)
        likely = (
            f"; it is parented to (or follows) {vehicle_label(obj, bone)}: bake with that as the vehicle"
            if obj is not None and (obj, bone) != (self.vehicle, self.vehicle_bone)
            else ""
        )
        if rider > _TRAVEL and ride < _SHARE * rider:
            self.vehicle_warning = (
                f"the rider travels {rider:.1f} m but the vehicle {chosen} only {ride:.2f} m: "
                f"it does not ride that vehicle{likely}"
            )
        elif ride > _TRAVEL and rider < _SHARE * ride:
            self.vehicle_warning = (
                f"the vehicle {chosen} travels {ride:.1f} m but the rider only {rider:.2f} m: "
                f"it does not ride that vehicle{likely}"
            )

    def solve(self, inputs, fps, first_frame):
        t = time.perf_counter()
        self.result = simulate(self.body, self.settings, inputs, fps, first_frame)
        self.solver_seconds = time.perf_counter() - t

    def structure(self) -> tuple:
        """What a kept Solution must share with this job to be written for it: the bones
        simulated, followed and sampled (after begin())."""
        return (tuple(self.body.names), tuple(self.followers), tuple(int(b) for b in self.sampled))

    def solution(self) -> Solution:
        return Solution(self.result, self.authored_pose, self.vehicle_warning, self.solver_seconds, self.structure())

    def take(self, solution: Solution):
        """Use a kept simulation instead of sampling and solving (see bake_steps)."""
        self.result, self.authored_pose = solution.result, solution.authored_pose
        self.vehicle_warning = solution.vehicle_warning
        self.solver_seconds = 0.0
        self.from_cache = True

    def keyed_channels(self):
        """(bone, location (F, 3), quaternions (F, 4), scale (F, 3)) of every bone a bake keys:
        the simulated bones, then the followers."""
        return drain(self.keyed_channel_steps())

    def keyed_channel_steps(self):
        """keyed_channels as a generator that yields after each follower."""
        bases = yield from self._follower_base_steps()
        channels = bone_channels(self.body, self.result)
        for name, basis in bases:
            channels.extend(bone_channels(self.body, self.result, [(name, basis)])[len(self.body.sim_bones) :])
            yield
        return channels

    def write(self, frames):
        self.constrained = record.active_constraints(self.armature, self.keyed_names())
        self.new_action, self.bones_keyed = _write_action(
            self.armature, frames, self.authored, self.authored_slot, self.keyed_channels()
        )

    def keyed_names(self):
        return [self.body.names[int(b)] for b in self.body.sim_bones] + self.followers

    def _follower_base_steps(self):
        """(name, (F, 4, 4) local bases) of the KEYED followers: each holds its authored pose
        relative to the simulated bone it follows, at every frame, against its parent's pose
        as the bake leaves it. A generator that yields after each follower."""
        if not self.followers:
            return []
        body, graph, bones = self.body, self.graph, self.armature.data.bones
        auth = self.authored_pose.astype(np.float64)
        col = self.sampled_index
        new = {}

        def authored(name):
            return auth[:, col[name]]

        def moved(name):
            if name in new:
                return new[name]
            st = graph.status.get(name)
            if st == rig_graph.SIMULATED:
                out = self.result.pose[:, body.bone_index(name)]
            elif st == rig_graph.KEYED:
                x = graph.follows[name]
                out = moved(x) @ posemod.affine_inverse(authored(x)) @ authored(name)
            elif st == rig_graph.NATURAL and graph.driver.get(name):
                d = graph.driver[name]
                out = moved(d) @ posemod.affine_inverse(authored(d)) @ authored(name)
            else:
                out = authored(name)
            new[name] = out
            return out

        out = []
        for y in self.followers:
            b = bones[y]
            rest = np.array(b.matrix_local)
            if b.parent is not None:
                rel = np.linalg.solve(np.array(b.parent.matrix_local), rest)
                basis = np.linalg.inv(rel) @ posemod.affine_inverse(moved(b.parent.name)) @ moved(y)
            else:
                basis = np.linalg.inv(rest) @ moved(y)
            out.append((y, basis))
            yield
        return out

    def rollback(self):
        if self.new_action is not None:
            bpy.data.actions.remove(self.new_action)
            self.new_action = None
        keys.assign(self.armature, self.prev_action, self.prev_slot_id)
        record.set_mutes(self.armature, self.muted_before, True)

    def commit(self):
        arm, authored = self.armature, self.authored
        if self.forget_fake_user:
            stored = arm.get(record.AUTHORED)
            if stored is not None:
                stored.use_fake_user = bool(arm[record.FAKE_USER])
            del arm[record.FAKE_USER]
        keys.assign(arm, self.new_action)
        record.set_mutes(arm, self.constrained, True)
        if record.FAKE_USER not in arm:
            arm[record.FAKE_USER] = bool(authored.use_fake_user) if authored is not None else False
        if authored is not None:
            authored.use_fake_user = True  # unassigned, it must still be saved
            arm[record.AUTHORED] = authored
        elif record.AUTHORED in arm:
            del arm[record.AUTHORED]
        arm[record.AUTHORED_SLOT] = self.authored_slot or ""
        arm[record.BAKED] = self.new_action
        arm[record.MUTED] = "\n".join(self.constrained)
        arm[record.CHANNELS] = self.channels
        old = self.baked_before
        if old is not None and old != self.new_action and old.name in bpy.data.actions:
            bpy.data.actions.remove(old)

    def report(self, start, end, seconds):
        mapping, result = self.mapping, self.result
        warnings = list(result.warnings)
        if self.vehicle_warning:
            warnings.insert(0, self.vehicle_warning)
        if self.from_cache:
            warnings.append("written from the live preview's simulation (the same keys a fresh bake gives)")
        if mapping.missing:
            warnings.insert(
                0, "roles not found: " + ", ".join(mapping.missing) + " (map them by hand if the rig has them)"
            )
        if self.constrained:
            bones = {c.split("\t")[0] for c in self.constrained}
            shown = ", ".join(c.replace("\t", ": ") for c in self.constrained[:6])
            more = f" and {len(self.constrained) - 6} more (the report lists them)" if len(self.constrained) > 6 else ""
            warnings.append(
                f"{len(self.constrained)} constraints on {len(bones)} baked bones were muted (their "
                f"effect is baked in; Revert unmutes them): {shown}{more}"
            )
        if self.unfollowed:
            warnings.append(
                "these deform bones follow the authored pose, not the simulated one, because they do "
                "not inherit their parent's rotation or scale: " + ", ".join(self.unfollowed[:8])
            )
        drivers = _transform_drivers(
            self.armature, [self.body.names[int(b)] for b in self.body.sim_bones] + self.followers
        )
        if drivers:
            warnings.append("drivers override the baked keys of: " + ", ".join(drivers))
        return BakeReport(
            armature=self.armature.name,
            vehicle=self.vehicle.name,
            vehicle_bone=self.vehicle_bone or "",
            action=self.new_action.name,
            frame_start=start,
            frame_end=end,
            frames=end - start + 1,
            bones_keyed=self.bones_keyed,
            family=mapping.family,
            roles={r: list(b) for r, b in mapping.found.items()},
            missing_roles=list(mapping.missing),
            warnings=warnings,
            seconds=seconds,
            solver={
                k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in result.stats.as_dict().items()
            },
            followers=list(self.followers),
            muted=[c.replace("\t", ": ") for c in self.constrained],
            colliders=[f"{o.name}: {shape}" for o, shape, _lo, _hi in self.fitted],
        )


def authored_of(armature):
    """(action, slot identifier) of the rider's authored animation: the one its bake was made
    from while the bake (or the authored one) is assigned, else the action assigned (the first
    bake, or the animator assigned another action since: that one is authored now)."""
    action, slot = keys.assigned(armature)
    slot_id = slot.identifier if slot is not None else ""
    baked, stored = armature.get(record.BAKED), armature.get(record.AUTHORED)
    if baked is not None and action in (baked, stored):
        return stored, armature.get(record.AUTHORED_SLOT, "")
    return action, slot_id


def has_bake(armature) -> bool:
    return armature.get(record.BAKED) is not None


def revert(armature) -> bool:
    """Give the armature its authored action back; the bake is kept (show_bake() shows it again,
    clear() deletes it). False if there is nothing to revert."""
    if not is_baked(armature):
        return False
    authored = armature.get(record.AUTHORED)
    keys.assign(armature, authored, armature.get(record.AUTHORED_SLOT, ""))
    record.set_mutes(armature, record.muted(armature), False)
    record.restore_channels(armature)
    armature[record.BAKED].use_fake_user = True
    return True


def show_bake(armature) -> bool:
    """Show the kept bake again after a revert. False if there is none or it is shown."""
    if not has_bake(armature) or is_baked(armature):
        return False
    baked = armature[record.BAKED]
    baked.use_fake_user = False
    keys.assign(armature, baked)
    record.set_mutes(armature, record.muted(armature), True)
    return True


def clear(armature) -> bool:
    """Remove the bake: the authored action comes back with its fake-user state, the muted
    constraints are unmuted, the baked action is deleted. False if there is no bake."""
    if not has_bake(armature):
        return False
    revert(armature)
    authored = armature.get(record.AUTHORED)
    if authored is not None:
        authored.use_fake_user = bool(armature.get(record.FAKE_USER, False))
    baked = armature.get(record.BAKED)
    for key in record.KEYS:
        if key in armature:
            del armature[key]
    if baked is not None and baked.name in bpy.data.actions:
        bpy.data.actions.remove(baked)
    return True


def bone_channels(body, result, followers=()):
    """(bone, location, quaternions, scale) per frame of the simulated bones (from the result)
    and of the followers (from their (name, (F, 4, 4)) bases)."""
    channels = [
        (body.names[int(b)], result.location[:, int(b)], result.rotation[:, int(b)], result.scale[:, int(b)])
        for b in body.sim_bones
    ]
    for name, basis in followers:
        loc, quat, scale = posemod.decompose_keyable(basis)
        channels.append((name, loc, posemod.make_continuous(quat, axis=0), scale))
    return channels


def keyed_channels(armature, name, scale) -> list:
    """The channels a bake keys on one bone: the rotation in the bone's own mode, the location
    where its head is free, the scale where it scales (scale: (F, 3) per frame)."""
    out = [keys.rotation_path(armature.pose.bones[name].rotation_mode)]
    if not armature.data.bones[name].use_connect:
        out.append("location")
    if np.abs(scale - 1.0).max() > 1e-6:
        out.append("scale")
    return out


def keyed_values(armature, name, loc, quat, scale):
    """What a bake keys on one bone (keyed_channels), as float32 per frame: [(channel, (F, n)
    values)]."""
    out = []
    for path in keyed_channels(armature, name, scale):
        if path == "location":
            vals = loc
        elif path == "scale":
            vals = scale
        else:
            vals = keys.rotation_channels(armature.pose.bones[name].rotation_mode, quat)[1]
        out.append((path, np.asarray(vals, dtype=np.float32)))
    return out


def _write_action(armature, frames, authored, authored_slot, channels):
    """The baked action: the keyed bones' channels ((name, loc, quat, scale), bone_channels),
    the rest copied from `authored`; returns (action, bones keyed)."""
    action = drain(write_action_steps(armature, frames, authored, authored_slot, channels))
    return action, len(channels)


def write_action_steps(armature, frames, authored, authored_slot, channels, name=None, tag=BAKED_TAG):
    """_write_action as a generator that yields after each bone and every 20 copied curves;
    its value is the action (named `name`, tagged `tag`)."""
    action, bag = keys.new_action(armature, name or f"{armature.name}_ridealong")
    action[tag] = True
    done_paths = set()
    ff = frames.astype(np.float32)
    for bone, loc, quat, scale in channels:
        done_paths |= _write_bone(armature, bag, bone, ff, loc, quat, scale)
        yield
    slot = None
    if authored is not None and keys.SLOTTED:
        slot = next((s for s in authored.slots if s.identifier == authored_slot), None)
    for n, fc in enumerate(keys.fcurves_of(authored, slot)):
        if fc.data_path not in done_paths:
            keys.copy_curve(fc, bag)
        if n % 20 == 19:
            yield
    return action


def _write_bone(armature, bag, name, frames, loc, quat, scale) -> set:
    """The keys of keyed_values; returns the data paths written (and the other rotation
    modes', which the baked action must not copy from the authored one)."""
    base = keys.bone_path(name)
    done = {base + p for p in ("rotation_quaternion", "rotation_euler", "rotation_axis_angle")}
    for path, vals in keyed_values(armature, name, loc, quat, scale):
        for i in range(vals.shape[1]):
            keys.write_curve(bag, base + path, i, name, frames, vals[:, i])
        done.add(base + path)
    return done


def _transform_drivers(armature, names):
    ad = armature.animation_data
    if ad is None:
        return []
    sim = set(names)
    out = []
    for d in ad.drivers:
        path = d.data_path
        if path.startswith('pose.bones["') and path.split('"]', 1)[1].lstrip(".") in (
            "location",
            "rotation_quaternion",
            "rotation_euler",
            "rotation_axis_angle",
            "scale",
        ):
            bone = path[len('pose.bones["') :].split('"]', 1)[0]
            if bone in sim:
                out.append(f"{bone} {path.split('.')[-1]}[{d.array_index}]")
    return out
