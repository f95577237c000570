"""Build blend_samples/ from code: eleven samples, six reproducing a case of the talk, one a
generated Rigify rig animated through its controls, one a driving loop, one an emergency stop
with standing passengers, one a skinned character from glTF in a hard stop.

    .venv/bin/python scripts/make_samples.py [--out blend_samples] [--only NAME]

Every sample has a modelled vehicle (simple boxes with a seat and a wheel, handlebar or bed),
a rider built from Blender's Rigify human metarig (face and fingers kept) with a box mannequin
skinned to it so it renders (skinned_stop: a skinned character imported from glTF instead), an
authored pose for that vehicle, a camera riding with the vehicle, a sun, and the vehicle's motion
keyed on every frame. The list of shots (file, armature,
vehicle, preset, frames to check) is written to blend_samples/samples.json.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import sys

import numpy as np

FPS = 24
G = 9.81

from devkit.demo_scene import SEATED  # noqa: E402  (the driver's pose, shared with the demo scene)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

WHEEL_RADIUS = 0.25  # m: the hands (at the wrists) hold it at ten to two
PASSENGER = dict(SEATED, upper_arm=(0.12, -0.25, -0.96), forearm=(0.02, -0.95, -0.25), hand=(0.0, -0.9, -0.4))
MOTORBIKE = {
    "spine.001": (0.0, -0.35, 1.0),
    "spine.002": (0.0, -0.45, 1.0),
    "spine.003": (0.0, -0.35, 1.0),
    "spine.004": (0.0, -0.2, 1.0),
    "thigh": (0.05, -0.8, -0.45),
    "shin": (0.0, 0.35, -0.94),
    "foot": (0.0, -0.75, -0.65),
    "toe": (0.0, -1.0, 0.0),
    "upper_arm": (0.25, -0.75, -0.45),
    "forearm": (0.05, -0.97, -0.1),
    "hand": (0.0, -1.0, 0.0),
}
STANDING = {"upper_arm": (0.15, 0.02, -1.0), "forearm": (0.08, -0.25, -1.0), "hand": (0.02, -0.2, -1.0)}
# Standing, both hands on a rail in front at the height of the lower chest.
HOLDING = dict(STANDING, upper_arm=(0.1, -0.55, -0.83), forearm=(0.0, -0.97, 0.1), hand=(0.0, -1.0, 0.0))


def smoothstep(t, a, b):
    x = np.clip((np.asarray(t, float) - a) / (b - a), 0.0, 1.0)
    return x * x * (3 - 2 * x)


def key_transform(obj, frames, loc, rot):
    """Key location and rotation_euler (XYZ) of `obj` on every frame, in bulk."""
    import bpy

    from addon.blender import keys

    obj.rotation_mode = "XYZ"
    obj.animation_data_create()
    action, bag = keys.new_action(obj, obj.name + "_motion")
    ff = np.asarray(frames, np.float32)
    for i in range(3):
        keys.write_curve(bag, "location", i, "Object Transforms", ff, loc[:, i])
        keys.write_curve(bag, "rotation_euler", i, "Object Transforms", ff, rot[:, i])
    keys.assign(obj, action)
    bpy.context.view_layer.update()


def integrate_path(t, speed, yaw, pitch):
    """Positions of a vehicle driving forward (-Y when yaw = 0) at speed(t) along yaw(t) with
    its nose pitched by pitch(t) (negative = nose up, climbing)."""
    dt = np.diff(t, prepend=t[0])
    heading = np.stack([np.sin(yaw) * np.cos(pitch), -np.cos(yaw) * np.cos(pitch), -np.sin(pitch)], -1)
    return np.cumsum(heading * (speed * dt)[:, None], axis=0)


def new_scene(seconds):
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    n = int(round(seconds * FPS)) + 1
    scene.frame_start, scene.frame_end = 1, n
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "OBJECT"
    scene.view_settings.view_transform = "Standard"
    scene.render.resolution_x, scene.render.resolution_y = 320, 240
    scene.render.resolution_percentage = 100
    return scene, np.arange(n) / FPS, np.arange(1, n + 1)


def ground(size=400.0):
    from devkit.demo_scene import box

    g = box("ground", (0, 0, -0.02), (size, size, 0.04))
    g.color = (0.45, 0.5, 0.42, 1)
    return g


def seated_rider(vehicle, directions, seat_height, name="rider"):
    """A posed metarig on `vehicle` with its mannequin; returns (rider, bone tails in vehicle space)."""
    from devkit import demo_scene

    rider = demo_scene.add_metarig(name)
    rider.parent = vehicle
    _pose, tails, names = demo_scene.pose_by_directions(rider, directions)
    pelvis_z = rider.data.bones["spine"].head_local.z
    rider.location = (0.0, 0.0, seat_height + 0.08 - pelvis_z)
    for pb in rider.pose.bones:
        pb.keyframe_insert("rotation_quaternion", frame=1, group=pb.name)
        pb.keyframe_insert("location", frame=1, group=pb.name)
    rider.animation_data.action.name = name + "_authored"
    man = demo_scene.add_mannequin(rider)
    man.color = (0.85, 0.55, 0.35, 1)
    offset = np.array(rider.location)
    return rider, {n: t + offset for n, t in zip(names, tails)}


def car(name="car", seat_height=0.45):
    """A car floor with a seat (its top 1 cm under the seated pelvis's collision capsule) and a
    seat back (1 cm behind the back's)."""
    from devkit.demo_scene import box

    body = box(name, (0, -0.4, 0.05), (1.6, 3.6, 0.1))
    body.color = (0.25, 0.35, 0.6, 1)
    top = seat_height - 0.01
    box(name + "_seat", (0, 0.05, top / 2), (0.5, 0.5, top), body)
    box(name + "_seat_back", (0, 0.2, seat_height + 0.35), (0.5, 0.08, 0.7), body).color = (0.2, 0.2, 0.22, 1)
    return body


def wheel_and_pedals(vehicle, tails, name):
    """The steering wheel at the hands, its column, and the dashboard in front of the toes."""
    from devkit.demo_scene import box, ring

    hands = np.array([tails["forearm.L"], tails["forearm.R"]])
    # The hands at ten to two on a wheel of WHEEL_RADIUS: its centre is below them in its plane.
    normal = np.array([0.0, 0.9, -0.45]) / np.linalg.norm([0.0, 0.9, -0.45])
    up = np.cross(normal, [1.0, 0.0, 0.0])
    up = up if up[2] > 0 else -up
    half = float(np.linalg.norm(hands[0] - hands[1]) / 2)
    center = hands.mean(axis=0) + np.array([0.0, -0.03, 0.0]) - math.sqrt(WHEEL_RADIUS**2 - half**2) * up
    ring(name + "_wheel", center, WHEEL_RADIUS, normal, vehicle)
    box(name + "_column", (0, center[1] - 0.25, center[2] - 0.25), (0.05, 0.5, 0.05), vehicle)
    # The dashboard's back face 1 cm in front of the toes' collision capsules.
    toes = float(min(tails["toe.L"][1], tails["toe.R"][1]))
    box(name + "_dashboard", (0, toes - 0.03 - 0.01 - 0.15, 0.35), (1.5, 0.3, 0.6), vehicle)


def colliders(rider, name, parts):
    """A collection `name` of the vehicle's parts the rider collides with, saved as the rider's
    colliders (the panel's Colliders, what the command line bakes with by default)."""
    import bpy

    coll = bpy.data.collections.new(name)
    bpy.context.scene.collection.children.link(coll)
    for part in parts:
        coll.objects.link(bpy.data.objects[part])
    rider.ridealong.colliders = coll
    return coll


def sample_car_crash():
    """A car at 50 km/h hits a wall and stops within 0.15 s (talk figure 1)."""
    scene, t, frames = new_scene(3.0)
    ground()
    v0, t_hit, stop = 50 / 3.6, 1.0, 0.15
    a = v0 / stop
    tb = np.clip(t - t_hit, 0, stop)
    d = v0 * np.minimum(t, t_hit) + v0 * tb - 0.5 * a * tb**2
    veh = car()
    rider, tails = seated_rider(veh, SEATED, 0.45)
    wheel_and_pedals(veh, tails, "car")
    colliders(rider, "car_colliders", ("car_wheel", "car_dashboard", "car_seat", "car_seat_back"))
    from devkit.demo_scene import add_camera_and_light, box

    wall = box("wall", (0, -d[-1] - 2.35, 1.0), (6.0, 0.4, 2.0))
    wall.color = (0.6, 0.6, 0.6, 1)
    key_transform(veh, frames, np.outer(d, [0, -1, 0]), np.zeros((len(t), 3)))
    add_camera_and_light(veh)
    return {
        "shots": [{"armature": "rider", "vehicle": "car", "preset": "car_driver"}],
        "check_frames": [20, 27, 32, 40, 60],
    }


def sample_rough_terrain():
    """A tractor over bumps: the hips leave the seat (talk figure 2)."""
    scene, t, frames = new_scene(4.0)
    ground()
    from devkit.demo_scene import add_camera_and_light, box

    veh = car("tractor", seat_height=0.7)
    veh.color = (0.7, 0.25, 0.15, 1)
    for x in (-0.9, 0.9):
        for y, r in ((-1.6, 0.35), (0.6, 0.65)):
            box(f"tractor_tyre_{x}_{y}", (x, y, r - 0.5), (0.35, 2 * r, 2 * r), veh).color = (0.1, 0.1, 0.1, 1)
    rider, tails = seated_rider(veh, SEATED, 0.7)
    wheel_and_pedals(veh, tails, "tractor")
    colliders(rider, "tractor_colliders", ("tractor_wheel", "tractor_dashboard", "tractor_seat", "tractor_seat_back"))
    z = 0.5 + 0.07 * np.sin(2 * math.pi * 1.3 * t) + 0.04 * np.sin(2 * math.pi * 2.9 * t + 1.0)
    pitch = 0.06 * np.sin(2 * math.pi * 1.3 * t + 0.6)
    roll = 0.05 * np.sin(2 * math.pi * 0.9 * t)
    loc = np.stack([0 * t, -3.0 * t, z], -1)
    key_transform(veh, frames, loc, np.stack([pitch, roll, 0 * t], -1))
    add_camera_and_light(veh, offset=(4.5, 0.6, 1.6), look_at=(0, -0.2, 1.2))
    return {
        "shots": [{"armature": "rider", "vehicle": "tractor", "preset": "tractor_driver"}],
        "check_frames": [10, 30, 50, 70, 90],
    }


def sample_slopes():
    """A rider standing on a flatbed up a 15 degree slope, down it and across a side slope, and
    the same rider standing on sloped ground (talk figure 3)."""
    scene, t, frames = new_scene(8.0)
    ground()
    from devkit.demo_scene import add_camera_and_light, add_mannequin, add_metarig, box, pose_by_directions

    bed = box("flatbed", (0, 0, 0.45), (2.2, 4.0, 0.1))
    bed.color = (0.3, 0.45, 0.3, 1)
    box("flatbed_cab", (0, -2.8, 1.0), (2.2, 1.5, 1.6), bed)
    ang = math.radians(15)
    pitch = -ang * (smoothstep(t, 1.0, 1.6) - smoothstep(t, 3.0, 3.6)) + ang * (
        smoothstep(t, 4.0, 4.6) - smoothstep(t, 5.4, 6.0)
    )
    roll = math.radians(10) * smoothstep(t, 6.0, 6.6)
    loc = integrate_path(t, np.full_like(t, 3.0), 0 * t, pitch) + [0, 0, 0.0]
    rider = add_metarig("rider")
    rider.parent = bed
    rider.location = (0.0, 0.3, 0.5)
    pose_by_directions(rider, STANDING)
    for pb in rider.pose.bones:
        pb.keyframe_insert("rotation_quaternion", frame=1, group=pb.name)
    rider.animation_data.action.name = "rider_authored"
    add_mannequin(rider).color = (0.85, 0.55, 0.35, 1)
    key_transform(bed, frames, loc, np.stack([pitch, roll, 0 * t], -1))

    slope = box("slope_ground", (0, 0, -0.05), (3.0, 3.0, 0.1))
    slope.color = (0.5, 0.45, 0.35, 1)
    slope.location = (4.0, 6.0, 0.8)
    slope.rotation_euler = (-ang, 0.0, 0.0)
    walker = add_metarig("rider_ground")
    walker.parent = slope
    pose_by_directions(walker, STANDING)
    for pb in walker.pose.bones:
        pb.keyframe_insert("rotation_quaternion", frame=1, group=pb.name)
    walker.animation_data.action.name = "rider_ground_authored"
    add_mannequin(walker).color = (0.35, 0.55, 0.85, 1)
    add_camera_and_light(bed, offset=(6.0, 1.0, 2.2), look_at=(0, 0.3, 1.3))
    return {
        "shots": [
            {"armature": "rider", "vehicle": "flatbed", "preset": "truck_bed_standing"},
            {"armature": "rider_ground", "vehicle": "slope_ground", "preset": "truck_bed_standing"},
        ],
        "check_frames": [10, 60, 120, 170],
    }


def sample_motorbike():
    """A motorbike rider through S-bends, leaning into the turns."""
    scene, t, frames = new_scene(6.0)
    ground()
    from devkit.demo_scene import add_camera_and_light, box

    bike = box("motorbike", (0, -0.35, 0.45), (0.3, 1.5, 0.45))
    bike.color = (0.7, 0.1, 0.1, 1)
    for y in (-1.05, 0.4):
        box(f"motorbike_tyre_{y}", (0, y, 0.32), (0.12, 0.64, 0.64), bike).color = (0.1, 0.1, 0.1, 1)
    rider, tails = seated_rider(bike, MOTORBIKE, 0.7)
    hands = np.array([tails["forearm.L"], tails["forearm.R"]])
    c = hands.mean(axis=0)
    box(
        "motorbike_bars",
        (c[0], c[1] - 0.02, c[2] - 0.02),
        (float(abs(hands[0][0] - hands[1][0])) + 0.1, 0.04, 0.04),
        bike,
    )
    for side in ("L", "R"):
        a = tails[f"shin.{side}"]
        box(f"motorbike_peg.{side}", (a[0], a[1], a[2] - 0.08), (0.12, 0.06, 0.03), bike)
    speed = 12.0
    rate = 0.45 * np.sin(2 * math.pi * t / 3.0) * smoothstep(t, 0.5, 1.0)
    yaw = np.cumsum(rate) / FPS
    bank = np.arctan2(speed * rate, G)
    loc = integrate_path(t, np.full_like(t, speed), yaw, 0 * t)
    key_transform(bike, frames, loc, np.stack([0 * t, bank, yaw], -1))
    add_camera_and_light(bike, offset=(0.3, 4.5, 1.4), look_at=(0, -0.2, 1.1))
    return {
        "shots": [{"armature": "rider", "vehicle": "motorbike", "preset": "motorbike_rider"}],
        "check_frames": [30, 50, 70, 100, 130],
    }


def sample_speedboat():
    """A passenger over waves (pitch and heave)."""
    scene, t, frames = new_scene(5.0)
    from devkit.demo_scene import add_camera_and_light, box

    water = box("water", (0, 0, -0.2), (400, 400, 0.04))
    water.color = (0.2, 0.35, 0.55, 1)
    hull = box("speedboat", (0, -0.6, 0.1), (1.8, 4.5, 0.5))
    hull.color = (0.9, 0.9, 0.9, 1)
    box("speedboat_seat", (0, 0.05, 0.345), (0.6, 0.5, 0.29), hull)  # its top 1 cm under the pelvis's capsule
    rider, tails = seated_rider(hull, PASSENGER, 0.5)
    box("speedboat_screen", (0, -1.2, 0.8), (1.6, 0.05, 0.5), hull)
    colliders(rider, "speedboat_colliders", ("speedboat_seat", "speedboat_screen"))
    z = 0.22 * np.sin(2 * math.pi * 0.7 * t)
    pitch = 0.09 * np.sin(2 * math.pi * 0.7 * t + 1.2)
    roll = 0.035 * np.sin(2 * math.pi * 0.45 * t)
    loc = integrate_path(t, np.full_like(t, 10.0), 0 * t, 0 * t) + np.stack([0 * t, 0 * t, z], -1)
    key_transform(hull, frames, loc, np.stack([pitch, roll, 0 * t], -1))
    add_camera_and_light(hull, offset=(4.0, 0.8, 1.5))
    return {
        "shots": [{"armature": "rider", "vehicle": "speedboat", "preset": "speedboat_passenger"}],
        "check_frames": [15, 35, 55, 80, 110],
    }


def sample_city_braking():
    """A car pulling away, braking at a light, pulling away again."""
    scene, t, frames = new_scene(10.0)
    ground()
    speed = (
        2.5 * (np.clip(t, 0.5, 4.5) - 0.5) - 5.0 * (np.clip(t, 6.0, 8.0) - 6.0) + 2.5 * (np.clip(t, 9.0, 10.0) - 9.0)
    )
    veh = car()
    rider, tails = seated_rider(veh, SEATED, 0.45)
    wheel_and_pedals(veh, tails, "car")
    colliders(rider, "car_colliders", ("car_wheel", "car_dashboard", "car_seat", "car_seat_back"))
    from devkit.demo_scene import add_camera_and_light

    d = np.cumsum(speed) / FPS
    key_transform(veh, frames, np.outer(d, [0, -1, 0]), np.zeros((len(t), 3)))
    add_camera_and_light(veh)
    return {
        "shots": [{"armature": "rider", "vehicle": "car", "preset": "car_driver"}],
        "check_frames": [20, 60, 150, 185, 200, 235],
    }


def sample_real_drive():
    """A car that rolls and pitches on its suspension (1.3 Hz, damping ratio 0.35: roll 0.55
    degrees and dive 0.39 degrees per m/s^2, bumps felt by the front wheels and then the rear):
    a lane change, a left turn, a speed bump and a stop at 72 km/h, with its driver (keeping
    the head level, head_level 0.7) and a belted passenger."""
    from devkit.synthetic import suspension

    scene, t, frames = new_scene(12.0)
    ground()
    fine = np.arange(int(12.0 * 1000) + 1) / 1000.0
    dt = 1e-3
    v0, decel, t_stop = 20.0, 8.0, 9.0
    lateral = np.zeros_like(fine)
    for k, sign in enumerate((1, -1, -1, 1)):  # the lane change: four sin^2 lobes of 0.75 s
        u = (fine - 1.0 - 0.75 * k) / 0.75
        on = (u >= 0) & (u < 1)
        lateral[on] += sign * 4.0 * np.sin(np.pi * u[on]) ** 2
    up, down = np.clip(fine - 4.5, 0, 1), np.clip(fine - 6.5, 0, 1)  # the turn: ramp, hold, release
    lateral += 4.0 * 0.5 * ((1 - np.cos(np.pi * up)) - (1 - np.cos(np.pi * down)))
    braking = np.where((fine >= t_stop) & (fine < t_stop + v0 / decel), decel, 0.0)
    speed = np.maximum(v0 - decel * np.clip(fine - t_stop, 0, None), 0.0)
    wheelbase = 2.7
    front = (fine >= 8.0) & (fine < 8.0 + 0.25 * 20.0 / v0)
    bump_front = np.where(front, 0.06 * np.sin(np.pi * np.clip((fine - 8.0) / 0.25, 0, 1)), 0.0)
    bump_rear = np.interp(fine - wheelbase / v0, fine, bump_front, left=0.0)
    z_front, z_rear = suspension(bump_front, dt), suspension(bump_rear, dt)
    roll = suspension(math.radians(0.55) * lateral, dt)  # + lifts the left side: outward
    pitch = suspension(math.radians(3.5 / 9.0) * braking, dt) + np.arctan2(z_rear - z_front, wheelbase)
    heave = 0.5 * (z_front + z_rear)
    yaw = np.concatenate(
        [
            [0.0],
            np.cumsum(
                0.5 * (lateral[1:] / np.maximum(speed[1:], 1e-3) + lateral[:-1] / np.maximum(speed[:-1], 1e-3)) * dt
            ),
        ]
    )
    at = lambda v: np.interp(t, fine, v)  # noqa: E731
    loc = integrate_path(fine, speed, yaw, 0 * fine)
    loc = np.stack([at(loc[:, k]) for k in range(3)], -1)
    loc[:, 2] += at(heave)
    veh = car()
    rider, tails = seated_rider(veh, SEATED, 0.45)
    wheel_and_pedals(veh, tails, "car")
    colliders(rider, "car_colliders", ("car_wheel", "car_dashboard", "car_seat", "car_seat_back"))
    from devkit.demo_scene import add_camera_and_light, box

    # The passenger on the right-hand seat, hands on its lap, feet on the floor.
    seat = box("car_seat_right", (-0.7, 0.05, 0.22), (0.5, 0.5, 0.44), veh)
    back = box("car_seat_back_right", (-0.7, 0.2, 0.8), (0.5, 0.08, 0.7), veh)
    back.color = (0.2, 0.2, 0.22, 1)
    passenger, _tails = seated_rider(veh, PASSENGER, 0.45, name="passenger")
    passenger.location.x = -0.7
    colliders(passenger, "passenger_colliders", (seat.name, back.name))
    import bpy

    for m in bpy.data.objects:
        if m.name.startswith("passenger") and m.type == "MESH":
            m.color = (0.35, 0.55, 0.85, 1)
    key_transform(veh, frames, loc, np.stack([at(pitch), -at(roll), at(yaw)], -1))
    add_camera_and_light(veh, offset=(-0.35, -2.6, 1.75), look_at=(-0.35, 0.1, 1.0))
    return {
        "shots": [
            {"armature": "rider", "vehicle": "car", "preset": "car_driver", "set": ["head_level=0.7"]},
            {"armature": "passenger", "vehicle": "car", "preset": "car_passenger_belted"},
        ],
        "check_frames": [40, 60, 130, 195, 230, 262],
    }


def sample_rigify_driver():
    """A generated Rigify rig (face and fingers), posed seated through its controls with IK
    hands held on the wheel, driving over a speed bump and braking at 8 m/s^2."""
    new_scene(5.5)
    ground()
    import rigify_scene

    from devkit.demo_scene import add_camera_and_light

    car, rig = rigify_scene.build_rigify_driver(fps=FPS)
    rigify_scene.add_deform_mannequin(rig).color = (0.85, 0.55, 0.35, 1)
    colliders(rig, "car_colliders", ("car_wheel", "car_dashboard", "car_seat"))
    add_camera_and_light(car)
    # Rigify's metarig and generator differ between Blender versions: the file is what this
    # version builds (see references/blender_version.txt for the one that built it).
    return {
        "shots": [{"armature": "rider", "vehicle": "car", "preset": "car_driver"}],
        "check_frames": [20, 30, 70, 90, 120],
        "version_dependent": True,
    }


def sample_rough_road_loop():
    """A car on a rough road that repeats every 2 s (surge, heave and pitch at 1.5 Hz, roll at
    0.5 Hz), the range one cycle: a driving loop for an engine, baked with --loop."""
    scene, t, frames = new_scene(2.0)
    cycle = len(frames) - 1  # frames 1-48; frame 49 starts the next cycle
    scene.frame_end = cycle
    past = 8  # the road keyed on past the range's end, as Blender plays it on
    t = np.arange(cycle + past) / FPS
    frames = np.arange(1, cycle + past + 1)
    ground()
    veh = car()
    rider, tails = seated_rider(veh, SEATED, 0.45)
    wheel_and_pedals(veh, tails, "car")
    colliders(rider, "car_colliders", ("car_wheel", "car_dashboard", "car_seat", "car_seat_back"))
    from devkit.demo_scene import add_camera_and_light

    w, wr = 2 * math.pi * 1.5, 2 * math.pi * 0.5
    d = 8.0 * t + 0.5 / w * np.sin(w * t)
    z = 0.04 * np.sin(w * t + 0.7)
    loc = np.stack([0 * t, -d, z], -1)
    key_transform(veh, frames, loc, np.stack([0.03 * np.sin(w * t), 0.03 * np.sin(wr * t), 0 * t], -1))
    add_camera_and_light(veh)
    return {
        "shots": [{"armature": "rider", "vehicle": "car", "preset": "car_driver", "loop": True}],
        "check_frames": [1, 12, 24, 36, 48, 49],
    }


def sample_bus_stop():
    """An emergency stop on a bus floor: 14 m/s to a standstill at 8 m/s^2 (0.3 s ramps), two
    standing passengers, one holding a rail in front of it and one with nothing to hold (it
    steps forward, twice, and back when the bus has stopped)."""
    scene, t, frames = new_scene(6.0)
    ground()
    from devkit.demo_scene import add_camera_and_light, add_mannequin, add_metarig, box, pose_by_directions

    bus = box("bus", (0, -0.5, 0.35), (2.4, 6.0, 0.1))
    bus.color = (0.55, 0.55, 0.6, 1)
    box("bus_front", (0, -3.4, 1.4), (2.4, 0.2, 2.0), bus).color = (0.3, 0.35, 0.5, 1)
    riders = []
    for name, x, dirs, color in (
        ("holding", -0.45, HOLDING, (0.35, 0.55, 0.85, 1)),
        ("standing", 0.45, STANDING, (0.85, 0.55, 0.35, 1)),
    ):
        rider = add_metarig(name)
        rider.parent = bus
        rider.location = (x, 0.3, 0.4)
        _pose, tails, names = pose_by_directions(rider, dirs)
        for pb in rider.pose.bones:
            pb.keyframe_insert("rotation_quaternion", frame=1, group=pb.name)
        rider.animation_data.action.name = name + "_authored"
        add_mannequin(rider).color = color
        riders.append((rider, {n: tl + np.array(rider.location) for n, tl in zip(names, tails)}))
    # The rail the holding passenger's hands are on (at the hands' middle), on two posts.
    hands = riders[0][1]
    grip = (hands["forearm.L"] + hands["forearm.R"]) / 2 + (hands["hand.L"] - hands["forearm.L"]) / 2
    rail_x, rail_y, rail_z = float(grip[0]), float(grip[1]), float(grip[2])
    box("bus_rail", (rail_x, rail_y, rail_z), (0.8, 0.04, 0.04), bus).color = (0.8, 0.7, 0.2, 1)
    for side in (-1, 1):
        post_h = rail_z - 0.4
        box(f"bus_post_{side}", (rail_x + side * 0.4, rail_y, 0.4 + post_h / 2), (0.04, 0.04, post_h), bus)
    from devkit.synthetic import ramped_braking_distance

    d = ramped_braking_distance(t, v0=14.0, decel=8.0, t_brake=1.0, ramp=0.3)
    key_transform(bus, frames, np.outer(d, [0, -1, 0]), np.zeros((len(t), 3)))
    add_camera_and_light(bus, offset=(3.6, -1.6, 1.6), look_at=(0.0, 0.1, 1.0))
    return {
        "shots": [
            {"armature": "holding", "vehicle": "bus", "preset": "standing_holding_on"},
            {"armature": "standing", "vehicle": "bus", "preset": "truck_bed_standing"},
        ],
        "check_frames": [20, 32, 44, 60, 80, 110, 140],
    }


SKINNED_RIG = os.path.join(ROOT, "tests", "data", "rigs", "quaternius_casual.glb")


def sample_skinned_stop():
    """A skinned character driving at 50 km/h and stopping as hard as the tyres allow (9 m/s^2,
    0.2 s ramps): Quaternius' "Casual" man (CC0), imported from glTF as it is (its object scaled
    x100 under a turned parent, bones 1 mm long), seated through its pose bones, so that the
    render checks see a skin bend at the shoulders, neck and elbows."""
    import bpy

    from devkit import imported
    from devkit.demo_scene import add_camera_and_light
    from devkit.synthetic import ramped_braking_distance

    scene, t, frames = new_scene(3.5)
    ground()
    veh = car()
    # The wheel and dashboard where the metarig driver's hands and toes are (car_crash's), then
    # the character seated with its pelvis where that driver has its own.
    ref, tails = seated_rider(veh, SEATED, 0.45, name="placeholder")
    wheel_and_pedals(veh, tails, "car")
    bpy.context.view_layer.update()
    pelvis = np.array(ref.matrix_world) @ np.append(np.array(ref.pose.bones["spine"].head), 1.0)
    action = ref.animation_data.action
    for obj in [o for o in bpy.data.objects if o == ref or o.parent == ref]:
        data = obj.data
        bpy.data.objects.remove(obj)
        if data is not None and data.users == 0:
            (bpy.data.armatures if isinstance(data, bpy.types.Armature) else bpy.data.meshes).remove(data)
    bpy.data.actions.remove(action)
    arm = imported.import_rig(SKINNED_RIG)
    imported.seat(arm, veh, pelvis[:3])
    for obj in bpy.data.objects:
        if obj.type == "MESH" and any(m.type == "ARMATURE" for m in obj.modifiers):
            obj.color = (0.85, 0.55, 0.35, 1)
    # Its back is thicker than the metarig's: the seat back goes 1 cm behind its back's capsules
    # (measured: the chest's was 58 mm into the metarig driver's seat back).
    bpy.data.objects["car_seat_back"].location.y += 0.068
    colliders(arm, "car_colliders", ("car_wheel", "car_dashboard", "car_seat", "car_seat_back"))
    # It hangs from the glTF's root (under the car, not the car itself): the vehicle is saved.
    arm.ridealong.vehicle = veh
    d = ramped_braking_distance(t, v0=50 / 3.6, decel=9.0, t_brake=1.0, ramp=0.2)
    key_transform(veh, frames, np.outer(d, [0, -1, 0]), np.zeros((len(t), 3)))
    add_camera_and_light(veh)
    # The glTF importer differs between Blender versions: the file is what this version builds.
    return {
        "shots": [{"armature": arm.name, "vehicle": "car", "preset": "car_driver"}],
        "check_frames": [20, 30, 40, 50, 70],
        "version_dependent": True,
        "credit": 'rider: "Casual" by Quaternius (CC0 1.0), tests/data/rigs/quaternius_casual.glb',
        "missing_roles": ["toe.L", "toe.R"],  # the character has no toe bones
    }


SAMPLES = {
    "car_crash": sample_car_crash,
    "rough_terrain": sample_rough_terrain,
    "slopes": sample_slopes,
    "motorbike": sample_motorbike,
    "speedboat": sample_speedboat,
    "city_braking": sample_city_braking,
    "real_drive": sample_real_drive,
    "rigify_driver": sample_rigify_driver,
    "rough_road_loop": sample_rough_road_loop,
    "bus_stop": sample_bus_stop,
    "skinned_stop": sample_skinned_stop,
}


def _carry_settings(shots):
    """Each shot's rider saved with the settings the shot bakes with (its preset, its `set`, a
    loop), so that Bake in the opened file bakes what the sample's shot bakes."""
    import bpy

    from addon.blender import properties
    from addon.cli.options import build_settings

    for shot in shots:
        props = bpy.data.objects[shot["armature"]].ridealong
        properties.set_from_settings(props, build_settings(shot["preset"], list(shot.get("set", []))))
        props.preset_name = shot["preset"]
        props.bake_loop = bool(shot.get("loop"))


def _settings_only(out, names) -> int:
    """The samples as built, their riders saved with their shots' settings (a rebuild is not
    bit for bit: Rigify's metarig gives its face bones' rests to within 1e-17)."""
    import bpy

    from addon.blender import properties

    own = not hasattr(bpy.types.Object, "ridealong")
    if own:
        properties.register()
    try:
        manifest = json.load(open(os.path.join(out, "samples.json")))
        for name in names:
            path = os.path.join(out, manifest[name]["file"])
            bpy.ops.wm.open_mainfile(filepath=path)
            _carry_settings(manifest[name]["shots"])
            bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
            print(f"{name}: the riders' settings saved")
    finally:
        if own:
            properties.unregister()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "blend_samples"))
    ap.add_argument("--only", action="append", choices=sorted(SAMPLES))
    ap.add_argument(
        "--settings-only",
        action="store_true",
        help="open the built samples and save their riders with their shots' settings, nothing else changed",
    )
    args = ap.parse_args(argv)
    import bpy

    from addon.blender import properties

    if args.settings_only:
        return _settings_only(args.out, args.only or list(SAMPLES))

    # The riders' saved settings (their colliders); unregistered at the end, since the Blender
    # 4.5 module hangs at exit with classes left registered.
    own = not hasattr(bpy.types.Object, "ridealong")
    if own:
        properties.register()
    os.makedirs(args.out, exist_ok=True)
    manifest = {}
    try:
        for name in args.only or SAMPLES:
            info = SAMPLES[name]()
            _carry_settings(info["shots"])
            info["file"] = f"{name}.blend"
            info["doc"] = inspect.cleandoc(SAMPLES[name].__doc__)  # the same text on every Python
            bpy.context.scene.frame_set(1)
            bpy.ops.wm.save_as_mainfile(filepath=os.path.join(args.out, info["file"]), compress=True)
            manifest[name] = info
            print(f"{name}: {info['file']}, frames {bpy.context.scene.frame_start}-{bpy.context.scene.frame_end}")
    finally:
        if own:
            properties.unregister()
    path = os.path.join(args.out, "samples.json")
    if args.only and os.path.exists(path):
        manifest = {**json.load(open(path)), **manifest}
    with open(path, "w") as fh:
        json.dump({k: manifest[k] for k in SAMPLES if k in manifest}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
