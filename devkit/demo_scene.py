"""A demo shot built from code: a car that brakes hard, a seated Rigify-metarig driver.

The driver is Blender's own human metarig (face and fingers included), posed seated with the
hands on the wheel and the feet on the pedals, parented to the car. The car is simple geometry
(floor, seat, dashboard, steering wheel) whose motion is keyed on every frame.
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from addon.solver import pose as posemod
from devkit.synthetic import braking_distance

# Desired directions (armature space; the rig faces -Y, +X is its left) of the seated pose.
SEATED = {
    "spine.001": (0.0, 0.08, 1.0),
    "spine.002": (0.0, 0.06, 1.0),
    "thigh": (0.0, -0.97, -0.1),
    "shin": (0.0, -0.35, -0.94),
    "foot": (0.0, -0.8, -0.6),
    "toe": (0.0, -1.0, 0.0),
    "upper_arm": (0.15, -0.75, -0.6),
    "forearm": (-0.05, -0.85, 0.3),
    "hand": (0.0, -0.95, 0.2),
}
SEAT_HEIGHT = 0.45


def ensure_rigify():
    import addon_utils

    addon_utils.enable("rigify", default_set=True)


def add_metarig(name="rider"):
    """Blender's human metarig, as an armature object named `name`."""
    ensure_rigify()
    bpy.ops.object.armature_human_metarig_add()
    arm = bpy.context.active_object
    arm.name = name
    arm.data.name = name
    return arm


def pose_by_directions(arm, directions=None):
    """Pose the metarig through its local bases so the named bones point along the given
    armature-space directions (SEATED by default; '.R' mirrors a side role's X); returns the
    armature-space pose matrices, the bone tails and the bone names."""
    directions = SEATED if directions is None else directions
    bones = arm.data.bones
    names = [b.name for b in bones]
    parents = [names.index(b.parent.name) if b.parent else -1 for b in bones]
    rest = np.array([np.array(b.matrix_local) for b in bones])
    lengths = np.array([b.length for b in bones])
    pose = rest.copy()
    for b in _order(parents):
        p = parents[b]
        if p >= 0:
            pose[b] = pose[p] @ np.linalg.solve(rest[p], rest[b])
        name = names[b]
        key = name if name in directions else name.rsplit(".", 1)[0] if name.endswith((".L", ".R")) else None
        if key in directions:
            want = np.array(directions[key], float)
            if name.endswith(".R"):
                want[0] = -want[0]
            want /= np.linalg.norm(want)
            cur = pose[b][:3, 1] / np.linalg.norm(pose[b][:3, 1])
            pose[b][:3, :3] = posemod.shortest_arc(cur, want) @ pose[b][:3, :3]
    set_pose(arm, pose, rest, parents)
    tails = pose[:, :3, 3] + pose[:, :3, 1] * lengths[:, None]
    return pose, tails, names


def set_pose(arm, pose, rest, parents):
    """Give every pose bone the local basis (quaternion and location) that puts it at `pose`
    (B, 4, 4, armature space), from the rest matrices and parent indices."""
    for b, pb in enumerate(arm.pose.bones):
        p = parents[b]
        if p >= 0:
            basis = np.linalg.solve(np.linalg.solve(rest[p], rest[b]), np.linalg.solve(pose[p], pose[b]))
        else:
            basis = np.linalg.solve(rest[b], pose[b])
        pb.rotation_mode = "QUATERNION"
        pb.rotation_quaternion = tuple(posemod.quat_from_matrix(basis[:3, :3]))
        pb.location = tuple(basis[:3, 3])


MANNEQUIN_BONES = {
    "spine": 0.30,
    "spine.001": 0.28,
    "spine.002": 0.30,
    "spine.003": 0.34,
    "spine.004": 0.08,
    "spine.005": 0.08,
    "spine.006": 0.18,
    "shoulder": 0.07,
    "upper_arm": 0.09,
    "forearm": 0.07,
    "hand": 0.06,
    "thigh": 0.14,
    "shin": 0.10,
    "foot": 0.08,
    "toe": 0.07,
}


def add_mannequin(arm, name=None):
    """A simple box-per-bone mesh skinned rigidly to the metarig (armatures do not render)."""
    verts, faces, groups = [], [], []
    for bone in arm.data.bones:
        if bone.name in MANNEQUIN_BONES:
            key = bone.name
        elif bone.name.endswith((".L", ".R")) and bone.name[:-2] in MANNEQUIN_BONES:
            key = bone.name[:-2]
        else:
            continue
        width = MANNEQUIN_BONES[key]
        m = np.array(bone.matrix_local)
        depth = width * (0.6 if key.startswith("spine") and key != "spine.006" else 1.0)
        base = len(verts)
        for y in (0.0, bone.length):
            for x in (-0.5, 0.5):
                for z in (-0.5, 0.5):
                    p = m @ np.array([x * width, y, z * depth, 1.0])
                    verts.append(tuple(p[:3]))
        faces += [
            tuple(base + i for i in f)
            for f in ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))
        ]
        groups.append((bone.name, range(base, base + 8)))
    me = bpy.data.meshes.new(name or arm.name + "_mannequin")
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name or arm.name + "_mannequin", me)
    bpy.context.scene.collection.objects.link(ob)
    ob.parent = arm
    for bone_name, idx in groups:
        vg = ob.vertex_groups.new(name=bone_name)
        vg.add(list(idx), 1.0, "REPLACE")
    mod = ob.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    return ob


def add_camera_and_light(target, offset=(4.0, 0.6, 1.3), look_at=(0.0, -0.2, 0.9), lens=35.0):
    """A camera riding with `target` (parented, so the rider stays in frame) and a sun."""
    scene = bpy.context.scene
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    cam.data.lens = lens
    cam.parent = target
    cam.location = offset
    d = np.asarray(look_at, float) - np.asarray(offset, float)
    d /= np.linalg.norm(d)
    cam.rotation_euler = (math.acos(-d[2]) if abs(d[2]) < 1 else 0.0, 0.0, math.atan2(d[0], -d[1]) + math.pi)
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    scene.collection.objects.link(sun)
    sun.rotation_euler = (0.7, 0.2, 0.6)
    return cam, sun


def _order(parents):
    kids = [[] for _ in parents]
    roots = []
    for i, p in enumerate(parents):
        (kids[p] if p >= 0 else roots).append(i)
    out, stack = [], roots[::-1]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(kids[b][::-1])
    return out


def box(name, center, size, parent=None):
    cx, cy, cz = center
    sx, sy, sz = (s / 2 for s in size)
    verts = [(cx + x * sx, cy + y * sy, cz + z * sz) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return mesh(name, verts, faces, parent)


def ring(name, center, radius, normal, parent=None, tube=0.015, n=24, m=6):
    """A steering wheel's rim: a torus of `radius` around `center` facing `normal`, as an object
    whose own Z is the normal and whose origin is the centre (so its bounding box is the wheel's
    disc, the box a collider fits to it)."""
    z = np.asarray(normal, float) / np.linalg.norm(normal)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([0.0, 1.0, 0.0])
    y = np.cross(z, x)
    verts, faces = [], []
    for i in range(n):
        t = 2 * math.pi * i / n
        d = np.array([math.cos(t), math.sin(t), 0.0])
        for j in range(m):
            s = 2 * math.pi * j / m
            verts.append(tuple(radius * d + tube * (math.cos(s) * d + math.sin(s) * np.array([0.0, 0.0, 1.0]))))
    for i in range(n):
        for j in range(m):
            i2, j2 = (i + 1) % n, (j + 1) % m
            faces.append((i * m + j, i2 * m + j, i2 * m + j2, i * m + j2))
    ob = mesh(name, verts, faces, parent)
    basis = np.eye(4)
    basis[:3, 0], basis[:3, 1], basis[:3, 2], basis[:3, 3] = x, y, z, center
    from mathutils import Matrix

    ob.matrix_basis = Matrix(basis.tolist())
    bpy.context.view_layer.update()
    return ob


def mesh(name, verts, faces, parent):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    if parent is not None:
        ob.parent = parent
    return ob


def build_braking_scene(fps=24, duration=5.0, v0=14.0, decel=8.0, t_brake=1.0, rider_name="rider", car_name="car"):
    """Build the shot in the current (empty) scene; returns (car, rider)."""
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(fps), 1.0
    frames = int(round(duration * fps)) + 1
    scene.frame_start, scene.frame_end = 1, frames
    scene.frame_set(1)

    car = box(car_name, (0, -0.4, 0.05), (1.6, 3.6, 0.1))
    rider = add_metarig(rider_name)
    rider.parent = car
    _pose, tails, names = pose_by_directions(rider)
    pelvis_z = rider.data.bones["spine"].head_local.z
    rider.location = (0.0, 0.0, SEAT_HEIGHT + 0.08 - pelvis_z)
    offset = np.array(rider.location)
    box("seat", (0, 0.05, SEAT_HEIGHT / 2), (0.5, 0.5, SEAT_HEIGHT), car)
    hands = np.array([tails[names.index("forearm.L")], tails[names.index("forearm.R")]]) + offset
    center = hands.mean(axis=0) + np.array([0.0, -0.03, 0.0])
    radius = float(np.linalg.norm(hands[0] - hands[1]) / 2)
    ring("steering_wheel", center, radius, (0.0, 0.9, -0.45), car)
    feet = np.array([tails[names.index("shin.L")], tails[names.index("shin.R")]]) + offset
    box("dashboard", (0, feet[0][1] - 0.25, 0.35), (1.5, 0.3, 0.6), car)
    for side, f in zip("LR", feet):
        box(f"pedal.{side}", (f[0], f[1] - 0.1, max(f[2] - 0.1, 0.08)), (0.1, 0.04, 0.2), car)

    # The authored pose: keyed once on the rider's pose bones.
    for pb in rider.pose.bones:
        pb.keyframe_insert("rotation_quaternion", frame=1, group=pb.name)
        pb.keyframe_insert("location", frame=1, group=pb.name)
    rider.animation_data.action.name = "rider_seated"

    # The car's motion, keyed on every frame.
    t = (np.arange(frames)) / fps
    y = -braking_distance(t, v0, decel, t_brake)
    for i, f in enumerate(range(1, frames + 1)):
        car.location = (0.0, float(y[i]), 0.0)
        car.keyframe_insert("location", index=1, frame=f)
    car.animation_data.action.name = "car_braking"
    scene.frame_set(1)
    bpy.context.view_layer.update()
    return car, rider


def rough_road_cycle(
    car, fps, start, frames, speed=6.0, hz=1.5, roll_hz=0.5, surge=0.5, heave=0.04, pitch=0.03, roll=0.03, past=8
):
    """Key the car (its previous motion cleared) to drive forward (-Y) over a repeating rough road
    for `frames` frames from `start`, one cycle: a surge of speed, heave and pitch at `hz`, roll at
    `roll_hz` (whole cycles in the range, so frame start + frames starts the next cycle); keyed
    on every frame up to `past` frames after the range, as Blender plays the road on."""
    import math

    if car.animation_data is not None:
        car.animation_data_clear()
    car.rotation_mode = "XYZ"
    w, wr = 2 * math.pi * hz, 2 * math.pi * roll_hz
    for f in range(start, start + frames + past):
        t = (f - start) / fps
        car.location = (0.0, -(speed * t + surge / w * math.sin(w * t)), heave * math.sin(w * t + 0.7))
        car.rotation_euler = (pitch * math.sin(w * t), roll * math.sin(wr * t), 0.0)
        car.keyframe_insert("location", frame=f)
        car.keyframe_insert("rotation_euler", frame=f)
    car.animation_data.action.name = "car_rough_road"
