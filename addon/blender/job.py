"""A bake's job for one rider: it reads the scene, and knows what the solver needs and what a
bake keys. Nothing here changes the scene (edit.py does).

- `Job(rider, scene, view_layer)` checks the request and builds the mapping and the Body;
- `analyse()` (with the authored animation on: edit.RiderEdit.begin) finds the bones the bake
  keys besides the simulated ones (rig.graph) and every bone the sweep must read;
- `prepare`, `sample_jobs`, `sweep_part` and `inputs_of` sample the frames into the solver's
  inputs; `solve` runs the solver; `channel_steps` gives what a bake keys from a solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import bpy
import numpy as np

from ..rig import followers as followers_mod
from ..solver import Settings, simulate
from ..solver import loop as loop_mod
from ..solver.timeline import FrameInputs, armature_scale
from . import channels as channels_mod
from . import colliders as colliders_mod
from . import controls as controls_mod
from . import record, rig_graph, rig_mapping, sampling
from .request import BakeError, Rider, default_vehicle, vehicle_label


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


def scaled(steps, offset, share):
    """A sub-generator's (fraction, stage) steps mapped into [offset, offset + share]; returns
    its value."""
    while True:
        try:
            fraction, stage = next(steps)
        except StopIteration as done:
            return done.value
        yield offset + share * fraction, stage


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
    jobs = [Job(r, scene, view_layer) for r in riders]
    pre = max(j.settings.preroll_frames for j in jobs)
    start, end = frame_range(scene, frame_start, frame_end, pre)
    return jobs, start, end, np.arange(start - pre, end + 1), view_layer


def sample_jobs(scene, jobs, frames, start, view_layer, every=10):
    """The one frame sweep of several analysed jobs (see sampling.sample_steps): a generator of
    (fraction, "sampling") whose value is each job's Sampled (see inputs_of)."""
    sampled = yield from sampling.sample_steps(
        scene,
        [(j.armature, j.vehicle, j.vehicle_bone, j.read, j.collider_objects) for j in jobs],
        frames,
        every=every,
        view_layer=view_layer,
    )
    return [inputs_of(j, raw, frames, start) for j, raw in zip(jobs, sampled)]


@dataclass
class Sampled:
    """What a sweep gives one rider: the solver's inputs, the authored pose of every sampled
    bone at the output frames, the wrong-vehicle warning (or None), and the authored local bases
    (PoseBone.matrix_basis: the channels' values, before constraints) of the sampled bones at the
    output frames, what a layer's correction is made against."""

    inputs: FrameInputs
    authored_pose: np.ndarray
    vehicle_warning: str | None
    authored_basis: np.ndarray | None = None


def inputs_of(job, raw, frames, start) -> Sampled:
    """An analysed job's inputs (its own preroll cut) from its part of a sweep (vehicle,
    armature, pose, force, colliders arrays over `frames`)."""
    veh_m, arm_m, pose_m, force, coll_m, basis_m, curve_m, keyed = raw
    pre = int(start) - int(frames[0])
    cut = slice(pre - job.settings.preroll_frames, None)  # each rider's own preroll
    warning = job.check_vehicle(veh_m[pre:], arm_m[pre:])
    inputs = FrameInputs(
        veh_m[cut],
        arm_m[cut],
        pose_m[cut][:, job.solver_cols],
        None if force is None else force[cut],
        colliders_mod.tracks(job.fitted, coll_m[cut]) if job.fitted else (),
        None if curve_m is None else {n: curve_m[cut, k] for k, n in enumerate(keyed)},
    )
    return Sampled(inputs, pose_m[pre:], warning, basis_m[pre:])


LOOP_PAST = 3  # frames a loop samples past the range's end (solver.loop.check_repeats)


def trimmed(sampled, frames):
    """A job's Sampled without its last `frames` frames (those a loop's check sampled)."""
    if not frames:
        return sampled
    i = sampled.inputs
    cut = slice(0, -frames)
    inputs = FrameInputs(
        i.vehicle[cut],
        i.armature[cut],
        i.pose[cut],
        None if i.user_force is None else i.user_force[cut],
        tuple(replace(c, matrices=c.matrices[cut]) for c in i.colliders),
        None if not i.curves else {n: v[cut] for n, v in i.curves.items()},
    )
    basis = None if sampled.authored_basis is None else sampled.authored_basis[cut]
    return replace(sampled, inputs=inputs, authored_pose=sampled.authored_pose[cut], authored_basis=basis)


def sweep_part(scene, job, frames, view_layer):
    """One rider's raw sweep arrays over some frames (the current frame restored after)."""
    steps = sampling.sample_steps(
        scene,
        [(job.armature, job.vehicle, job.vehicle_bone, job.read, job.collider_objects)],
        frames,
        every=len(frames) + 1,
        view_layer=view_layer,
    )
    return run_steps(steps)[0]


def joined(parts):
    """Raw sweep arrays of consecutive frames joined into one (the keyed settings' names, a
    tuple, are the same in every part)."""
    return tuple(
        None
        if parts[0][k] is None
        else parts[0][k]
        if isinstance(parts[0][k], tuple)
        else np.concatenate([p[k] for p in parts])
        for k in range(len(parts[0]))
    )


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
    authored_basis: np.ndarray | None = None
    loop: object = None  # solver.loop.Loop of a loop bake: the cycles it took


# The wrong-vehicle check: a rider that travels this far (m) over the shot while its vehicle
# frame travels less than this share of it (or the other way round) does not ride that frame.
_TRAVEL = 1.0
_SHARE = 0.1


class Job:
    """One rider's part of a bake: its request checked, its mapping and body, and (after
    analyse()) what it samples and keys."""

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
        if rider.reduce is not None and not (0.0 < rider.reduce <= 45.0):
            raise BakeError(f"the keys' tolerance must be more than 0 and at most 45 degrees, not {rider.reduce:g}")
        self.reduce = rider.reduce
        self.layer = rider.layer
        self.loop = rider.loop
        self.mapping = rig_mapping.detect(armature, manual_map)
        if not rider.allow_partial:
            rig_mapping.check_complete(armature, self.mapping, settings)
        if "pelvis" not in self.mapping.found:
            raise BakeError(
                f"no pelvis found on {armature.name!r} ({self.mapping.family} mapping); "
                "map the roles by hand (the pelvis at least)"
            )
        if rider.onto not in (None, "controls", "deform"):
            raise BakeError(f"the keys go onto 'controls' or 'deform', not {rider.onto!r}")
        self.subset = sampling.needed_bones(armature, self.mapping.roles)
        self.body = body = sampling.rest_body(armature, self.mapping.roles, self.subset)
        sim = [body.names[b] for b in body.sim_bones]
        why = controls_mod.uses_controls(armature, sim)
        self.onto = rider.onto or ("controls" if why else "deform")
        self.onto_why = "asked for" if rider.onto else why or "the action keys the simulated bones (a plain skeleton)"
        held = {k for k, on in (("hand", self.settings.contact_hands), ("foot", self.settings.contact_feet)) if on}
        self.controls = controls_mod.plan(armature, sim, held) if self.onto == "controls" else None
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

    def analyse(self):
        """With the authored constraints on: which other deform bones must be baked so the
        mesh follows (see rig.graph), and every bone the bake reads."""
        arm, body = self.armature, self.body
        bones = arm.data.bones
        joined = [body.names[b] for b in np.flatnonzero(body.role_parented)]
        self.graph = rig_graph.analyse(arm, [body.names[b] for b in body.sim_bones], joined)
        self.followers = [
            y for y in self.graph.keyed if bones[y].use_inherit_rotation and bones[y].inherit_scale == "FULL"
        ]
        self.unfollowed = [y for y in self.graph.keyed if y not in self.followers]
        self.parent = rig_graph.parents(arm)
        index = {b.name: i for i, b in enumerate(bones)}
        extra = {index[n] for n in self.graph.needed(self.parent)}
        self.sampled = np.array(sorted(set(self.subset.tolist()) | extra), dtype=np.int64)
        where = {int(b): i for i, b in enumerate(self.sampled)}
        self.solver_cols = np.array([where[int(b)] for b in self.subset], dtype=np.int64)
        self.sampled_index = {bones[int(b)].name: i for i, b in enumerate(self.sampled)}
        # The bones a sweep reads: the sampled ones, then (onto controls) the keyed controls
        # not among them, whose authored local bases the controls' solve starts from.
        self.read = self.sampled
        self.control_cols = {}
        if self.controls is not None:
            have = set(self.sampled.tolist())
            more = [index[k] for k in self.controls.keyed if index[k] not in have]
            self.read = np.concatenate([self.sampled, np.array(more, dtype=np.int64)])
            column = {int(b): i for i, b in enumerate(self.read)}
            self.control_cols = {k: column[index[k]] for k in self.controls.keyed}
        ups = {self.parent[y] for y in self.followers} - {None}
        self.rest = {n: np.array(bones[n].matrix_local) for n in set(self.followers) | ups}
        keyed = self.keyed_names()
        self.pose_channels = record.channels_of(arm, set(keyed) | set(arm.get(record.CHANNELS, {}).keys()))

    def check_vehicle(self, vehicle, armature):
        """A warning (or None) when the rider travels far while the chosen vehicle frame barely
        moves (or the other way round), naming the vehicle it more likely rides."""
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
            return (
                f"the rider travels {rider:.1f} m but the vehicle {chosen} only {ride:.2f} m: "
                f"it does not ride that vehicle{likely}"
            )
        if ride > _TRAVEL and rider < _SHARE * ride:
            return (
                f"the vehicle {chosen} travels {ride:.1f} m but the rider only {rider:.2f} m: "
                f"it does not ride that vehicle{likely}"
            )
        return None

    def solve(self, inputs, fps, first_frame):
        """(solver Result, seconds)."""
        t = time.perf_counter()
        result = simulate(self.body, self.settings, inputs, fps, first_frame)
        return result, time.perf_counter() - t

    def solve_loop(self, inputs, frames, fps, first_frame, settings=None):
        """(solver.loop.Loop, seconds): the periodic solution of the `frames` frames from
        first_frame, one cycle; `inputs` hold the job's preroll before them and three frames
        after them (the next cycle's start, for the check that the shot repeats); settings: the
        job's unless given (the live preview's new ones)."""
        t = time.perf_counter()
        try:
            got = loop_mod.solve(
                self.body, settings or self.settings, inputs, self.settings.preroll_frames, frames, fps, first_frame
            )
        except loop_mod.LoopError as e:
            raise BakeError(f"{self.armature.name!r}: {e}") from None
        return got, time.perf_counter() - t

    def structure(self) -> tuple:
        """What a kept Solution must share with this job to be written for it: the bones
        simulated, followed and sampled (after analyse())."""
        return (tuple(self.body.names), tuple(self.followers), tuple(int(b) for b in self.sampled))

    def solution(self, result, sampled, seconds) -> Solution:
        """The Solution of a simulation `result` of what was `sampled` (a Sampled)."""
        return Solution(
            result, sampled.authored_pose, sampled.vehicle_warning, seconds, self.structure(), sampled.authored_basis
        )

    def keyed_names(self):
        """The bones a bake keys: the simulated ones, then the followers (onto controls: the
        controls)."""
        if self.controls is not None:
            return self.controls.keyed
        return [self.body.names[int(b)] for b in self.body.sim_bones] + self.followers

    def channel_steps(self, solution):
        """(bone, location (F, 3), quaternions (F, 4), scale (F, 3)) of every bone a bake keys,
        as a generator that yields after each follower."""
        result = solution.result
        bases = yield from followers_mod.base_steps(
            self.followers,
            self.graph,
            solution.authored_pose,
            self.sampled_index,
            result.pose,
            self.body.bone_index,
            self.rest,
            self.parent,
        )
        channels = channels_mod.bone_channels(self.body, result)
        for name, basis in bases:
            channels.extend(channels_mod.bone_channels(self.body, result, [(name, basis)])[len(self.body.sim_bones) :])
            yield
        return channels
