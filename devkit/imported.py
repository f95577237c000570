"""Shots of rigs as importers leave them (issue 27): a glTF or FBX character imported with
Blender's own importer and nothing else done to it, standing on a braking truck bed or seated
in the crash sample's car, and the measurements the tests and the bench report.

Nothing here changes the imported rig's objects, bones or transforms: the standing rider keeps
its rest pose; the seated one is posed through its pose bones only (keyed once, its authored
animation), and the top object of its hierarchy is parented to the vehicle keeping its world
transform.
"""

from __future__ import annotations

import os

import bpy
import numpy as np

from addon.solver import pose as posemod
from devkit import demo_scene
from devkit.demo_scene import set_pose

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLES = os.path.join(ROOT, "blend_samples")

# World directions of the seated pose in the crash sample's car (it faces -Y, +X is the
# driver's left; '.R' mirrors X), by base role: the demo driver's limbs, its lower spine for the
# whole spine, the neck and head upright.
SEATED = {
    **{role: d for role, d in demo_scene.SEATED.items() if "." not in role},
    "spine": demo_scene.SEATED["spine.001"],
    "neck": (0.0, -0.05, 1.0),
    "head": (0.0, -0.05, 1.0),
}


def import_rig(path):
    """Import a .glb/.gltf or .fbx with Blender's importer, default options, into the current
    scene; returns the (first) armature object it made."""
    before = set(bpy.data.objects)
    if path.lower().endswith(".fbx"):
        bpy.ops.import_scene.fbx(filepath=path)
    else:
        bpy.ops.import_scene.gltf(filepath=path)
    arms = [o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"]
    if not arms:
        raise RuntimeError(f"{os.path.basename(path)} holds no armature")
    arm = arms[0]
    if arm.animation_data is not None:  # the file's own clips are not the shot's animation
        arm.animation_data.action = None
        for track in list(arm.animation_data.nla_tracks):
            arm.animation_data.nla_tracks.remove(track)
    bpy.context.view_layer.update()
    return arm


def top_of(obj):
    while obj.parent is not None:
        obj = obj.parent
    return obj


def _ride(top, vehicle):
    """Parent `top` to `vehicle`, keeping where it is in the world."""
    world = top.matrix_world.copy()
    top.parent = vehicle
    top.matrix_parent_inverse = vehicle.matrix_world.inverted()
    top.matrix_world = world
    bpy.context.view_layer.update()


def _world_points(arm, local):
    m = np.array(arm.matrix_world)
    return (m[:3, :3] @ np.asarray(local, float).T).T + m[:3, 3]


def _mapping(arm):
    from addon.blender import rig_mapping

    return rig_mapping.detect(arm, None)


def key_pose(arm, frame=1):
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION"
        pb.keyframe_insert("rotation_quaternion", frame=frame, group=pb.name)
        pb.keyframe_insert("location", frame=frame, group=pb.name)


def pose_seated(arm, directions=None):
    """Pose the rig seated through its pose bones: every mapped bone of a role in `directions`
    turned (shortest arc, parents first) so that the segment the solver sees (head to where it
    carries its children, see Body.carries) points along the role's world direction."""
    from addon.blender import sampling

    directions = SEATED if directions is None else directions
    m = _mapping(arm)
    body = sampling.rest_body(arm, m.roles)
    bones = arm.data.bones
    names = [b.name for b in bones]
    parents = [names.index(b.parent.name) if b.parent else -1 for b in bones]
    rest = np.array([np.array(b.matrix_local) for b in bones])
    rot = np.array(arm.matrix_world)[:3, :3]
    rot = rot / np.linalg.norm(rot, axis=0)
    pose = rest.copy()
    for b in body.order:
        p = parents[b]
        if p >= 0:
            pose[b] = pose[p] @ np.linalg.solve(rest[p], rest[b])
        role = body.roles[b]
        base = role[:-2] if role.endswith((".L", ".R")) else role
        if base not in directions:
            continue
        want = np.array(directions[base], float)
        if role.endswith(".R"):
            want[0] = -want[0]
        want = rot.T @ (want / np.linalg.norm(want))  # armature space
        offset = body.tail_offset[b] if body.tail_particle[b] >= 0 else np.array([0.0, 1.0, 0.0])
        cur = pose[b][:3, :3] @ offset
        pose[b][:3, :3] = posemod.shortest_arc(cur / np.linalg.norm(cur), want) @ pose[b][:3, :3]
    set_pose(arm, pose, rest, parents)
    bpy.context.view_layer.update()


def seat(arm, vehicle, pelvis_at):
    """Seat the rig (pose_seated) with its pelvis at the world point `pelvis_at`, riding the
    vehicle; the seated pose keyed as its authored animation."""
    pose_seated(arm)
    pelvis = _mapping(arm).found["pelvis"][0]
    top = top_of(arm)
    top.location = np.array(top.location) + (np.asarray(pelvis_at) - _pose_head(arm, pelvis)[:3])
    bpy.context.view_layer.update()
    _ride(top, vehicle)
    key_pose(arm)


def write_fbx(arm, path, centimetres=False):
    """Write the armature alone as an FBX laid out as Mixamo's are: its data Y-up under an
    object turned 90 degrees about X, and with `centimetres` its unit the centimetre (bones in
    centimetres), which Blender's importer gives back as an object scaled 0.01. Changes the
    armature object and the scene's unit scale (do it on a scene made for it)."""
    import math

    arm.parent = None
    for obj in bpy.data.objects:
        obj.select_set(obj == arm)
    bpy.context.view_layer.objects.active = arm
    arm.rotation_mode = "XYZ"
    arm.rotation_euler = (-math.pi / 2, 0.0, 0.0)
    bpy.ops.object.transform_apply(location=False, rotation=True, scale=False)
    arm.rotation_euler = (math.pi / 2, 0.0, 0.0)
    if centimetres:
        arm.location = np.array(arm.location) * 100.0
        arm.scale = (100.0, 100.0, 100.0)
        bpy.ops.object.transform_apply(location=False, rotation=False, scale=True)
        bpy.context.scene.unit_settings.scale_length = 0.01
    bpy.ops.export_scene.fbx(
        filepath=path,
        use_selection=True,
        add_leaf_bones=False,
        bake_anim=False,
        apply_unit_scale=True,
        apply_scale_options="FBX_SCALE_NONE",
    )
    bpy.context.scene.unit_settings.scale_length = 1.0


def _pose_head(arm, bone):
    return np.array(arm.matrix_world) @ np.append(np.array(arm.pose.bones[bone].head), 1.0)


def truck_bed_shot(rig_path, out_path, fps=30, duration=3.0, v0=14.0, decel=8.0, t_brake=0.5, apply_scale=False):
    """A fresh scene: the rig standing in its rest pose on a flat bed that drives forward (-Y)
    at v0 m/s and brakes at `decel` m/s^2; saved to out_path. apply_scale: Object > Apply >
    All Transforms on the rig's objects first (its applied twin). Returns the armature name."""
    from devkit.synthetic import braking_distance

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(fps), 1.0
    n = int(round(duration * fps)) + 1
    scene.frame_start, scene.frame_end = 1, n
    arm = import_rig(rig_path)
    if apply_scale:
        bpy.ops.object.select_all(action="DESELECT")
        for obj in scene.objects:
            obj.select_set(True)
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.transform_apply(location=False, rotation=True, scale=True)
        bpy.context.view_layer.update()
    m = _mapping(arm)
    feet = [_pose_head(arm, m.found[r][0])[:3] for r in ("foot.L", "foot.R") if r in m.found]
    bed_z = min(f[2] for f in feet) - 0.08 if feet else 0.0
    bed = bpy.data.objects.new("bed", bpy.data.meshes.new("bed"))
    scene.collection.objects.link(bed)
    bed.location = (0.0, 0.0, bed_z)
    bpy.context.view_layer.update()
    _ride(top_of(arm), bed)
    key_pose(arm)
    t = np.arange(n) / fps
    y = -braking_distance(t, v0, decel, t_brake)
    for i in range(n):
        bed.location = (0.0, float(y[i]), bed_z)
        bed.keyframe_insert("location", frame=i + 1)
    scene.frame_set(1)
    bpy.ops.wm.save_as_mainfile(filepath=out_path)
    return arm.name


def crash_car_shot(rig_path, out_path):
    """The crash sample (car_crash.blend) with its driver replaced by the rig, seated (see
    pose_seated) with its pelvis where the sample's driver has its own, parented to the car;
    saved to out_path. Returns the armature name; the car's colliders are the collection
    `car_colliders` (the sample driver's)."""
    bpy.ops.wm.open_mainfile(filepath=os.path.join(SAMPLES, "car_crash.blend"))
    scene = bpy.context.scene
    scene.frame_set(1)
    old = bpy.data.objects["rider"]
    target = np.array(old.matrix_world) @ np.append(np.array(old.pose.bones["spine"].head), 1.0)
    for obj in [o for o in bpy.data.objects if o == old or o.parent == old]:
        bpy.data.objects.remove(obj)
    arm = import_rig(rig_path)
    seat(arm, bpy.data.objects["car"], target[:3])
    scene.frame_set(1)
    bpy.ops.wm.save_as_mainfile(filepath=out_path)
    return arm.name


def head_local(arm, head_bone):
    """A point fixed in the head bone (its local rest frame): the centroid of the mesh vertices
    that the head bone moves most, or the bone's tail on a rig with no skin."""
    pts = []
    for obj in bpy.data.objects:
        if obj.type != "MESH" or head_bone not in obj.vertex_groups:
            continue
        gi = obj.vertex_groups[head_bone].index
        mw = np.array(obj.matrix_world)
        for v in obj.data.vertices:
            ws = {g.group: g.weight for g in v.groups}
            if ws and max(ws, key=ws.get) == gi:
                pts.append((mw @ np.append(np.array(v.co), 1.0))[:3])
    bone = arm.data.bones[head_bone]
    rest_world = np.array(arm.matrix_world) @ np.array(bone.matrix_local)
    if not pts:
        return np.array([0.0, bone.length, 0.0])
    return (np.linalg.inv(rest_world) @ np.append(np.mean(pts, axis=0), 1.0))[:3]


def track(arm, vehicle, frames, bones, points=None):
    """(F, n, 3) bone heads (or the given points in each bone's frame) in the vehicle's frame at
    the scene's frames, as Blender evaluates them."""
    scene = bpy.context.scene
    out = np.empty((len(frames), len(bones), 3))
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        inv = np.linalg.inv(np.array(vehicle.matrix_world))
        mw = np.array(arm.matrix_world)
        for j, name in enumerate(bones):
            local = np.zeros(3) if points is None or points[j] is None else points[j]
            m = mw @ np.array(arm.pose.bones[name].matrix)
            out[i, j] = (inv @ m @ np.append(local, 1.0))[:3]
    return out


def mesh_points(frames):
    """(F, V, 3) every skinned mesh's evaluated vertices (world) at the scene's frames."""
    scene = bpy.context.scene
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    out = []
    for f in frames:
        scene.frame_set(int(f))
        dg = bpy.context.evaluated_depsgraph_get()
        rows = []
        for o in meshes:
            ev = o.evaluated_get(dg)
            me = ev.to_mesh()
            co = np.empty(3 * len(me.vertices))
            me.vertices.foreach_get("co", co)
            mw = np.array(ev.matrix_world)
            rows.append(co.reshape(-1, 3) @ mw[:3, :3].T + mw[:3, 3])
            ev.to_mesh_clear()
        out.append(np.vstack(rows) if rows else np.zeros((0, 3)))
    return np.array(out)


def bone_rotations(arm, frames, bones):
    """(F, n, 3, 3) world rotations (scale taken out) of the named bones at the scene's frames."""
    scene = bpy.context.scene
    out = np.empty((len(frames), len(bones), 3, 3))
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        mw = np.array(arm.matrix_world)
        for j, name in enumerate(bones):
            r = (mw @ np.array(arm.pose.bones[name].matrix))[:3, :3]
            out[i, j] = r / np.linalg.norm(r, axis=0)
    return out


def _bake_cli(path, arm, vehicle, preset, out, colliders=None, sets=()):
    import json
    import subprocess
    import sys

    args = [sys.executable, os.path.join(ROOT, "scripts", "bake.py"), path, "--armature", arm, "--vehicle", vehicle]
    args += ["--preset", preset, "--output", out, "--report", out + ".json"]
    if colliders:
        args += ["--colliders", colliders]
    for kv in sets:
        args += ["--set", kv]
    p = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        raise RuntimeError(f"bake of {os.path.basename(path)} failed: {p.stderr.strip()}")
    with open(out + ".json") as fh:
        return json.load(fh)


def _evaluate(path, arm_name, vehicle_name, head_point=None):
    """What a shot's file shows: the head point, the hands and feet (in the vehicle's frame),
    the mapped bones' world rotations and the skinned meshes' vertices, at every frame."""
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    arm, veh = bpy.data.objects[arm_name], bpy.data.objects[vehicle_name]
    m = _mapping(arm)
    head = m.found["head"][-1]
    if head_point is None:
        head_point = head_local(arm, head)
    frames = range(scene.frame_start, scene.frame_end + 1)
    ends = [m.found[r][0] for r in ("hand.L", "hand.R", "foot.L", "foot.R")]
    bones = [b for bs in m.found.values() for b in bs]
    return {
        "head_point": head_point,
        "points": track(arm, veh, frames, [head, *ends], [head_point, None, None, None, None]),
        "rotations": bone_rotations(arm, frames, bones),
        "mesh": mesh_points(frames),
        "roles": {r: list(b) for r, b in m.found.items()},
        "missing": list(m.missing),
    }


def _stepped(authored, baked, steps, first_frame):
    """A stepping rider's feet (points 3 and 4, the vehicle's frame) against its report's steps:
    how far the feet are from authored before the first step, the most a planted foot slides
    (from where it landed, over each stretch it stands), and each step's lift (up from where it
    lifted) and length (from where it lifted to where it planted)."""
    feet = {"foot.L": 3, "foot.R": 4}
    p, a = baked["points"], authored["points"]
    F = len(p)
    swings = {g: [] for g in feet}
    for s in steps:
        first, last = (int(f) - first_frame for f in s["frames"])
        swings[s["foot"]].append((first, min(last, F - 1)))
    start = min([f for g in swings for f, _ in swings[g]], default=F)
    out = {
        "feet_before_steps": float(np.linalg.norm(p[:start, 3:] - a[:start, 3:], axis=-1).max()),
        "slide": 0.0,
        "lifts": [],
        "lengths": [],
    }
    for s in steps:  # in the order they are taken
        i = feet[s["foot"]]
        first, last = (min(int(f) - first_frame, F - 1) for f in s["frames"])
        before = p[max(first - 1, 0), i]
        out["lifts"].append(float((p[first : last + 1, i, 2] - before[2]).max()))
        out["lengths"].append(float(np.linalg.norm(p[last, i, :2] - before[:2])))
    for g, i in feet.items():
        moving = np.zeros(F, dtype=bool)
        for first, last in swings[g]:
            moving[first : last + 1] = True
        # Each stretch of planted frames: from its first frame, the foot stays put.
        f = 0
        while f < F:
            if moving[f]:
                f += 1
                continue
            e = f
            while e < F and not moving[e]:
                e += 1
            out["slide"] = max(out["slide"], float(np.linalg.norm(p[f:e, i] - p[f, i], axis=-1).max()))
            f = e
    return out


def _compare(authored, baked):
    d = np.linalg.norm(baked["points"] - authored["points"], axis=-1)
    r = np.swapaxes(authored["rotations"], -1, -2) @ baked["rotations"]
    turn = np.degrees(np.arccos(np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    along = -(baked["points"][:, 0, 1] - authored["points"][:, 0, 1])  # with a braking bed's pull (-Y)
    return {
        "head_peak": float(d[:, 0].max()),
        "head_forward": float(along.max()),
        "head_back": float(max(0.0, -along.min())),
        "hands": float(d[:, 1:3].max()),
        "feet": float(d[:, 3:].max()),
        "turn": float(turn.max()),
        "mesh": float(np.linalg.norm(baked["mesh"] - authored["mesh"], axis=-1).max()),
    }


def measure(rig_path, workdir):
    """Bake one rig as an animator would (imported and nothing else done to it) and measure
    it: standing on a braking truck bed (truck_bed_standing, the same not leaning back against
    the braking, and rigid), the same after Apply All Transforms, and seated in the crash car
    with its colliders (car_driver, and rigid). Returns {'roles', 'missing', shot name:
    figures (metres, degrees)}; the baked files and reports stay in workdir."""
    name = os.path.splitext(os.path.basename(rig_path))[0]
    out = {}
    shots = {
        "standing": (truck_bed_shot, {}, "bed", "truck_bed_standing", None),
        "applied": (truck_bed_shot, {"apply_scale": True}, "bed", "truck_bed_standing", None),
        "seated": (crash_car_shot, {}, "car", "car_driver", "car_colliders"),
    }
    for shot, (build, kw, vehicle, preset, colliders) in shots.items():
        path = os.path.join(workdir, f"{name}_{shot}.blend")
        arm = build(rig_path, path, **kw)
        authored = _evaluate(path, arm, vehicle)
        out["roles"], out["missing"] = authored["roles"], authored["missing"]
        for p in (preset, "rigid") if shot != "applied" else (preset,):
            baked_path = os.path.join(workdir, f"{name}_{shot}_{p}.blend")
            report = _bake_cli(path, arm, vehicle, p, baked_path, colliders)
            evaluated = _evaluate(baked_path, arm, vehicle, authored["head_point"])
            figures = _compare(authored, evaluated)
            figures["steps"] = report.get("steps", [])
            figures.update(_stepped(authored, evaluated, figures["steps"], report["frame_start"]))
            figures["contact_error"] = report["solver"]["max_contact_error"]
            figures["body_size"] = report["solver"]["body_size"]
            figures["file"], figures["armature"], figures["source"] = baked_path, arm, path
            out[f"{shot} {p}" if p == "rigid" else shot] = figures
        if shot == "standing":
            # The same rider not leaning back against the braking: the lurch alone.
            thrown = os.path.join(workdir, f"{name}_{shot}_thrown.blend")
            _bake_cli(path, arm, vehicle, preset, thrown, colliders, ("lean_into_acceleration=0",))
            out["standing thrown"] = _compare(authored, _evaluate(thrown, arm, vehicle, authored["head_point"]))
    return out


def synthetic_stander(fps=30, duration=3.0, v0=14.0, decel=8.0, t_brake=0.5):
    """The yardstick for the standing figures: the standing rider of devkit.synthetic (a rig
    built with the metarig's topology) on the bed of truck_bed_shot, simulated with
    truck_bed_standing; {'head_peak': the farthest the middle of its head bone gets from where
    the authored pose has it, in the bed's frame (m)}."""
    from addon.solver import preset, simulate
    from addon.solver.pose import joint_points
    from devkit import synthetic as syn

    body = syn.standing_rider()
    t = np.arange(int(round(duration * fps)) + 1) / fps
    bed = syn.translation_track(syn.braking_distance(t, v0, decel, t_brake)[:, None] * syn.FORWARD)
    inputs = syn.static_inputs(body, bed)
    res = simulate(body, preset("truck_bed_standing"), inputs, fps)
    b = body.bone_index("spine.006")
    parts = [body.head_particle[b], body.tail_particle[b]]
    sim = syn.relative_to_vehicle(res.positions, bed)[:, parts].mean(axis=1)
    auth = syn.relative_to_vehicle(joint_points(body, inputs.armature[:, None] @ inputs.pose), bed)[:, parts].mean(
        axis=1
    )
    return {"head_peak": float(np.linalg.norm(sim - auth, axis=-1).max()), "body_size": float(body.size)}


def sample_driver(workdir):
    """The crash sample's own driver, baked with its preset and colliders and measured as
    measure() measures a rig seated in its place: the yardstick for the seated figures."""
    path = os.path.join(SAMPLES, "car_crash.blend")
    baked = os.path.join(workdir, "sample_driver.blend")
    report = _bake_cli(path, "rider", "car", "car_driver", baked, "car_colliders")
    authored = _evaluate(path, "rider", "car")
    figures = _compare(authored, _evaluate(baked, "rider", "car", authored["head_point"]))
    figures["contact_error"] = report["solver"]["max_contact_error"]
    figures["body_size"] = report["solver"]["body_size"]
    return figures
