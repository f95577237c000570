"""Vehicles as studios rig them (issue 13): a car rig's body bone as the vehicle, found from the
rider's parent bone; a warning when the chosen vehicle is not the one the rider rides; cars moved
by a Follow Path constraint and by Blender's rigid-body simulation; a bus of riders in one sweep.

The yardstick of "the same motion" is the rider's head: its baked displacement from the
authored pose, in the vehicle's frame, on every frame."""

import json
import math

import bpy
import numpy as np
import pytest
from mathutils import Matrix

from addon.blender import bake as bk
from addon.blender import keys, sampling
from addon.solver import Settings, preset
from devkit import demo_scene
from devkit.synthetic import braking_distance

from .conftest import run_cli
from .helpers import action_keys
from .test_naming import SCHEMES, _build

FRAMES = 72
BRAKE = 8.0  # m/s^2, the car rig


def _mixamo(name, parent, bone=None, at=(0.0, 0.0, 0.0)):
    """The Mixamo-named seated rider of test_naming, parented to `parent` (to its bone when
    given) and placed at `at` on frame 1. Returns (armature, head bone name)."""
    arm, roles = _build(name, SCHEMES["mixamo_prefix"])
    bpy.context.scene.frame_set(1)
    arm.parent = parent
    if bone:
        arm.parent_type, arm.parent_bone = "BONE", bone
    bpy.context.view_layer.update()
    arm.matrix_world = Matrix.Translation(at)
    bpy.context.view_layer.update()
    return arm, next(b for b, r in roles.items() if r == "head")


def _car_rig(name="CarRig"):
    """A car rig: root, a body bone that carries the motion (pointing up the car's nose, -Y,
    so its own axes are not the world's) and four wheels. The body brakes from 14 m/s at 8 m/s^2
    and dives 2 degrees nose down while it brakes."""
    data = bpy.data.armatures.new(name)
    rig = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    root = data.edit_bones.new("root")
    root.head, root.tail = (0, 0, 0), (0, -1.0, 0)
    body = data.edit_bones.new("body")
    body.head, body.tail, body.parent = (0, 0.6, 0.5), (0, -1.4, 0.5), root
    for side, x in (("L", 0.8), ("R", -0.8)):
        for end, y in (("front", -1.3), ("rear", 1.3)):
            w = data.edit_bones.new(f"wheel_{end}.{side}")
            w.head, w.tail, w.parent = (x, y, 0.3), (x + 0.2 * np.sign(x), y, 0.3), root
    bpy.ops.object.mode_set(mode="OBJECT")
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, FRAMES
    t = np.arange(FRAMES) / 24.0
    travel = -braking_distance(t, 14.0, BRAKE, 0.5)
    dive = np.radians(2.0) * np.clip((t - 0.5) / 0.3, 0.0, 1.0) * (travel[-1] - travel > 0.05)
    rest = np.array(data.bones["body"].matrix_local)[:3, :3]
    pb = rig.pose.bones["body"]
    pb.rotation_mode = "QUATERNION"
    for i in range(FRAMES):
        pb.location = rest.T @ np.array([0.0, travel[i], 0.0])  # world -Y in the bone's axes
        axis = rest.T @ np.array([1.0, 0.0, 0.0])
        pb.rotation_quaternion = Matrix.Rotation(-dive[i], 4, axis).to_quaternion()
        pb.keyframe_insert("location", frame=i + 1, group="body")
        pb.keyframe_insert("rotation_quaternion", frame=i + 1, group="body")
    return rig


def _frames_of(obj, bone=None, frames=None):
    """(F, 4, 4) world frames of a vehicle (a bone of an armature, or an object) per frame."""
    scene = bpy.context.scene
    frames = frames if frames is not None else range(scene.frame_start, scene.frame_end + 1)
    out = []
    for f in frames:
        scene.frame_set(int(f))
        out.append(sampling.vehicle_frame(obj, bone, bpy.context.evaluated_depsgraph_get()))
    return np.array(out)


def _twin(name, frames_world, first=1):
    """An object keyed by hand, on every frame, with the given world frames."""
    twin = demo_scene.box(name, (0, 0, 0.0), (1.6, 3.6, 0.1))
    twin.rotation_mode = "XYZ"
    prev = None
    for i, m in enumerate(frames_world):
        mm = Matrix([list(r) for r in m])
        twin.location = mm.to_translation()
        prev = mm.to_euler("XYZ", prev) if prev is not None else mm.to_euler("XYZ")
        twin.rotation_euler = prev
        twin.keyframe_insert("location", frame=first + i)
        twin.keyframe_insert("rotation_euler", frame=first + i)
    for fc in keys.fcurves_of(twin.animation_data.action):
        for k in fc.keyframe_points:
            k.interpolation = "LINEAR"
    return twin


def _head(arm, head, vehicle_frames, frames):
    """(F, 3) the head bone's tail in the vehicle's frame per frame."""
    scene = bpy.context.scene
    out = []
    for f, v in zip(frames, vehicle_frames):
        scene.frame_set(int(f))
        p = np.array(arm.matrix_world) @ np.append(np.array(arm.pose.bones[head].tail), 1.0)
        out.append((np.linalg.inv(v) @ p)[:3])
    return np.array(out)


def _agree(moved, reference, what):
    """The head's baked displacement on one vehicle is within 1 % of the reference's."""
    size = np.linalg.norm(reference, axis=-1).max()
    assert size > 0.01, f"{what}: the reference head moved only {size * 100:.2f} cm"
    err = np.linalg.norm(moved - reference, axis=-1).max()
    assert err <= 0.01 * size, f"{what}: the head's motion differs by {err * 100:.3f} cm of {size * 100:.2f} cm"
    return size


@pytest.fixture
def car_rig_file(fresh, tmp_path):
    """The issue's car rig with a Mixamo rider parented to its body bone, and the same motion
    keyed by hand on a plain object carrying a second, identical rider."""
    rig = _car_rig()
    frames = range(1, FRAMES + 1)
    body = _frames_of(rig, "body", frames)
    car = _twin("car", body)
    _mixamo("rider", rig, "body")
    _mixamo("twin_rider", car)
    ground = demo_scene.box("Ground", (0, 0, -0.05), (40, 80, 0.1))
    ground.hide_render = True
    path = str(tmp_path / "car_rig.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path, body


def _reference(path, body):
    """The head's displacement of the twin rider baked on the plain object car."""
    bpy.ops.wm.open_mainfile(filepath=path)
    arm, car = bpy.data.objects["twin_rider"], bpy.data.objects["car"]
    head = next(b.name for b in arm.data.bones if b.name.endswith("Head"))
    frames = range(1, FRAMES + 1)
    before = _head(arm, head, body, frames)
    report = bk.bake(bpy.context.scene, [bk.Rider(arm, car, preset("car_driver"))])[0]
    assert not [w for w in report.warnings if "does not ride" in w], report.warnings
    return _head(arm, head, body, frames) - before, before


def test_car_rig_body_bone_from_the_parent_bone_matches_an_object_vehicle(car_rig_file, tmp_path):
    path, body = car_rig_file
    reference, _ = _reference(path, body)
    frames = range(1, FRAMES + 1)
    for extra in ([], ["--vehicle", "CarRig"], ["--vehicle", "CarRig", "--vehicle-bone", "body"]):
        out, rep = str(tmp_path / "out.blend"), str(tmp_path / "out.json")
        code, so, se = run_cli(
            path, "--armature", "rider", *extra, "--preset", "car_driver", "--output", out, "--report", rep
        )
        assert code == 0, se
        data = json.load(open(rep))
        assert (data["vehicle"], data["vehicle_bone"]) == ("CarRig", "body"), (extra, data)
        assert "on CarRig bone body" in so and "does not ride" not in so, so
        bpy.ops.wm.open_mainfile(filepath=path)
        arm = bpy.data.objects["rider"]
        before = _head(arm, "mixamorig:Head", body, frames)
        bpy.ops.wm.open_mainfile(filepath=out)
        moved = _head(bpy.data.objects["rider"], "mixamorig:Head", body, frames) - before
        size = _agree(moved, reference, f"the CLI with {extra or 'no vehicle'}")
    assert size > 0.02, (
        f"braking at 8 m/s^2 must move the head by centimetres (0.17 cm was the bug), not {size * 100:.2f} cm"
    )


def test_car_rig_bone_picked_in_the_panel(car_rig_file):
    import addon

    path, body = car_rig_file
    reference, _ = _reference(path, body)
    bpy.ops.wm.open_mainfile(filepath=path)
    addon.register()
    try:
        arm, rig = bpy.data.objects["rider"], bpy.data.objects["CarRig"]
        props = arm.ridealong
        props.vehicle = rig
        assert props.vehicle_bone == "body", "picking the rig must pick the bone the rider is parented to"
        props.vehicle_bone = ""
        props.vehicle_bone = "body"
        frames = range(1, FRAMES + 1)
        before = _head(arm, "mixamorig:Head", body, frames)
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        bpy.context.view_layer.objects.active = arm
        arm.select_set(True)
        assert bpy.ops.ridealong.apply_preset(name="car_driver") == {"FINISHED"}
        assert addon.blender.request.to_settings(props) == preset("car_driver")
        assert bpy.ops.ridealong.bake() == {"FINISHED"}
        _agree(_head(arm, "mixamorig:Head", body, frames) - before, reference, "the panel's bone")
        path2 = path.replace(".blend", "_saved.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path2)
        bpy.ops.wm.open_mainfile(filepath=path2)
        assert bpy.data.objects["rider"].ridealong.vehicle_bone == "body", "the bone is saved with the rider"
    finally:
        addon.unregister()


def test_the_wrong_vehicle_is_named(car_rig_file):
    path, _ = car_rig_file
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    arm, rig, ground = bpy.data.objects["rider"], bpy.data.objects["CarRig"], bpy.data.objects["Ground"]
    for vehicle, words in ((rig, "'CarRig' only"), (ground, "'Ground' only")):
        report = bk.bake(scene, [bk.Rider(arm, vehicle, preset("car_driver"))], 1, 30)[0]
        warned = [w for w in report.warnings if "does not ride" in w]
        assert len(warned) == 1 and words in warned[0], report.warnings
        assert "'CarRig' bone 'body'" in warned[0], "the warning must name the likely vehicle"
        bk.revert(arm)
    # The other way round: a rider that stays put while its "vehicle" drives off.
    arm.parent = None
    report = bk.bake(scene, [bk.Rider(arm, bpy.data.objects["car"], Settings())], 1, 30)[0]
    assert any("the vehicle 'car' travels" in w for w in report.warnings), report.warnings
    bk.revert(arm)
    # And on the CLI: a warning line, exit 0 (the bake is the user's call).
    code, so, se = run_cli(
        path,
        "--armature",
        "rider",
        "--vehicle",
        "Ground",
        "--frames",
        "1:30",
        "--output",
        path.replace(".blend", "_ground.blend"),
    )
    assert code == 0 and "warning: the rider travels" in so and "'CarRig' bone 'body'" in so, (so, se)


def _path_car():
    """A car on a Follow Path constraint: a 30 m bezier path that bends left, driven by the
    path's eval_time keyed with ease in and out over the shot."""
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, FRAMES
    curve = bpy.data.curves.new("road", "CURVE")
    curve.dimensions = "3D"
    spline = curve.splines.new("BEZIER")
    spline.bezier_points.add(2)
    for p, co in zip(spline.bezier_points, ((0, 0, 0), (0, -15, 0), (10, -25, 0))):
        p.co = co
        p.handle_left_type = p.handle_right_type = "AUTO"
    curve.use_path = True
    curve.path_duration = 100
    road = bpy.data.objects.new("road", curve)
    scene.collection.objects.link(road)
    curve.eval_time = 0.0
    curve.keyframe_insert("eval_time", frame=1)
    curve.eval_time = 100.0
    curve.keyframe_insert("eval_time", frame=FRAMES)
    car = demo_scene.box("path_car", (0, 0, 0.05), (1.6, 3.6, 0.1))
    c = car.constraints.new("FOLLOW_PATH")
    c.target, c.use_curve_follow = road, True
    c.forward_axis, c.up_axis = "TRACK_NEGATIVE_Y", "UP_Z"
    return car


def _rigid_body_car():
    """A box dropped 0.3 m onto a 15 degree ramp, sliding down it (friction 0.1), simulated by
    the scene's rigid body world from frame 1."""
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, FRAMES
    bpy.ops.rigidbody.world_add()
    world = scene.rigidbody_world
    world.point_cache.frame_start, world.point_cache.frame_end = 1, FRAMES
    ramp = demo_scene.box("ramp", (0, 0, 0), (6, 30, 0.4))
    ramp.rotation_euler = (math.radians(-15), 0, 0)  # descends toward -Y, the car's nose
    car = demo_scene.box("rb_car", (0, 0, 0), (1.6, 3.6, 0.3))
    car.location = (0, 8.0, 0.2 + 8.0 * math.tan(math.radians(15)) + 0.3)
    car.rotation_euler = (math.radians(-15), 0, 0)
    for obj, kind in ((ramp, "PASSIVE"), (car, "ACTIVE")):
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
        bpy.ops.rigidbody.object_add(type=kind)
        obj.rigid_body.friction = 0.1
        obj.rigid_body.collision_shape = "BOX"
    car.rigid_body.mass = 1200.0
    return car


@pytest.mark.parametrize("kind", ["follow_path", "rigid_body"])
def test_cars_moved_by_what_blender_evaluates(fresh, kind):
    """A Follow Path car, and a rigid-body car whose cache is freed and whose current frame is
    mid-shot before the bake: the head responds as on the same motion keyed by hand."""
    scene = bpy.context.scene
    car = _path_car() if kind == "follow_path" else _rigid_body_car()
    frames = range(1, FRAMES + 1)
    truth = _frames_of(car, None, frames)  # stepped in order from the start
    travel = np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=-1).sum()
    assert travel > 3.0, f"the {kind} car must move, it travelled {travel:.2f} m"
    twin = _twin("keyed_car", truth)
    scene.frame_set(1)
    start = truth[0][:3, 3] + truth[0][:3, :3] @ np.array([0.0, 0.0, 0.2])
    arm, head = _mixamo("rider", car, at=tuple(start))
    twin_arm, _ = _mixamo("twin_rider", twin, at=tuple(start))
    first, last = (1, FRAMES) if kind == "follow_path" else (30, FRAMES)
    window = range(first, last + 1)
    sub = truth[first - 1 :]
    _frames_of(car, None, frames)  # the simulation right, to read the authored pose
    before = _head(arm, head, sub, window), _head(twin_arm, head, sub, window)
    if kind == "rigid_body":
        car.rigid_body.friction = car.rigid_body.friction  # any change frees the cache
        scene.frame_set(40)  # and the shot is looked at mid-way
        stale = _frames_of(car, None, [45])[0]
        assert np.abs(stale - truth[44]).max() > 0.1, "the freed cache must not know frame 45"
        scene.frame_set(40)
    reports = bk.bake(
        scene, [bk.Rider(arm, car, preset("car_driver")), bk.Rider(twin_arm, twin, preset("car_driver"))], first, last
    )
    for r in reports:
        assert not [w for w in r.warnings if "does not ride" in w], r.warnings
    if kind == "rigid_body":
        sampled = _frames_of(car, None, window)
        assert np.abs(sampled - sub).max() < 1e-4, "the sweep must leave the simulation right"
    after = _head(arm, head, sub, window), _head(twin_arm, head, sub, window)
    _agree(after[0] - before[0], after[1] - before[1], kind)


def test_a_bus_of_twelve_riders_bakes_in_one_sweep_as_twelve_bakes(fresh, tmp_path):
    import bench

    import addon

    car, arms = bench.build(30, 12)
    path = str(tmp_path / "bus.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    alone = []
    for i in range(12):
        bpy.ops.wm.open_mainfile(filepath=path)
        arm = bpy.data.objects[f"rider{i}"]
        bk.bake(bpy.context.scene, [bk.Rider(arm, None, Settings())])  # the car it is parented to
        alone.append(action_keys(keys.assigned(arm)[0]))
    bpy.ops.wm.open_mainfile(filepath=path)
    addon.register()
    try:
        arms = [bpy.data.objects[f"rider{i}"] for i in range(12)]
        bpy.data.objects["car"].select_set(True)  # a selected non-rider is left alone
        for a in arms:
            a.select_set(True)
        bpy.context.view_layer.objects.active = arms[5]
        assert bpy.ops.ridealong.bake() == {"FINISHED"}
        for i, arm in enumerate(arms):
            got = action_keys(keys.assigned(arm)[0])
            assert got.keys() == alone[i].keys(), f"rider{i}: other channels"
            same = all(np.array_equal(got[k], alone[i][k]) for k in got)
            assert same, f"rider{i}: the bus bake differs from its own bake"
    finally:
        addon.unregister()


def test_cli_and_manifest_take_several_armatures(fresh, tmp_path):
    import bench

    bench.build(20, 3)
    path = str(tmp_path / "three.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    out, rep = str(tmp_path / "out.blend"), str(tmp_path / "out.json")
    args = [path, "--output", out, "--report", rep]
    for i in range(3):
        args += ["--armature", f"rider{i}"]
    code, so, se = run_cli(*args)
    assert code == 0, se
    data = json.load(open(rep))
    assert [r["armature"] for r in data["riders"]] == ["rider0", "rider1", "rider2"]
    assert all(r["vehicle"] == "car" for r in data["riders"]) and so.count("baked rider") == 3
    manifest = tmp_path / "shots.json"
    manifest.write_text(
        json.dumps(
            {
                "shots": [
                    {
                        "input": path,
                        "armature": ["rider0", "rider2"],
                        "vehicle": "car",
                        "output": str(tmp_path / "m.blend"),
                    }
                ]
            }
        )
    )
    code, so, se = run_cli("--batch", str(manifest))
    assert code == 0, so + se
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "m.blend"))
    m = {n: action_keys(keys.assigned(bpy.data.objects[n])[0]) for n in ("rider0", "rider2")}
    bpy.ops.wm.open_mainfile(filepath=out)
    for n, got in m.items():
        want = action_keys(keys.assigned(bpy.data.objects[n])[0])
        assert all(np.array_equal(got[k], want[k]) for k in want), f"{n}: manifest and CLI differ"
