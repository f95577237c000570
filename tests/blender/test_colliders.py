"""Colliders in Blender (issue 15): objects as shapes, the rider's collider collection, the
command line's --colliders, and the crash sample's driver stopped by the wheel.

Penetrations are measured against the collider objects themselves: each object's bounding box
in its evaluated world matrix at every frame, the capsules around the baked bones, the depth by
sampling each capsule's axis densely."""

import json
import os

import bpy
import numpy as np
import pytest

from addon.blender import colliders as coll_mod
from addon.solver import collide

from .conftest import ROOT, md5, run_cli

SAMPLE = os.path.join(ROOT, "blend_samples", "car_crash.blend")


def box_sdf(local, half):
    q = np.abs(local) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def rider_geometry(path, frames, collider_names=None):
    """Per frame: the rider's capsules ((F, N, 2, 3) ends, (N,) radii, names) as Blender
    evaluates the file, each collider's (F, 4, 4) world matrix with its bounding box (the
    rider's collider collection, or the objects named), and the car's (F, 4, 4) world matrix."""
    from addon.blender import rig_mapping, sampling

    bpy.ops.wm.open_mainfile(filepath=path)
    arm, car = bpy.data.objects["rider"], bpy.data.objects["car"]
    mapping = rig_mapping.detect(arm)
    body = sampling.rest_body(arm, mapping.roles, sampling.needed_bones(arm, mapping.roles))
    where = {}  # particle -> (bone, 'head' or 'tail')
    for b in body.sim_bones:
        where.setdefault(int(body.head_particle[b]), (body.names[b], "head"))
        where.setdefault(int(body.tail_particle[b]), (body.names[b], "tail"))
    caps = []
    for u in body.units:
        r = collide.radius(body.roles[u.bone], body.size, collide_settings())
        caps += [(u.head, c, r, body.names[u.bone]) for c in u.points]
    if collider_names is None:
        objs = sorted(arm.ridealong.colliders.all_objects, key=lambda o: o.name)
    else:
        objs = [bpy.data.objects[n] for n in collider_names]
    ends = np.empty((len(frames), len(caps), 2, 3))
    mats = np.empty((len(frames), len(objs), 4, 4))
    carm = np.empty((len(frames), 4, 4))
    scene = bpy.context.scene
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        m = np.array(arm.matrix_world)
        for n, (a, b, _r, _name) in enumerate(caps):
            for k, p in enumerate((a, b)):
                bone, end = where[p]
                ends[i, n, k] = (m @ np.append(np.array(getattr(arm.pose.bones[bone], end)), 1.0))[:3]
        for c, o in enumerate(objs):
            mats[i, c] = np.array(o.matrix_world)
        carm[i] = np.array(car.matrix_world)
    boxes = [np.array([tuple(v) for v in o.bound_box]) for o in objs]
    return ends, np.array([c[2] for c in caps]), [c[3] for c in caps], [o.name for o in objs], mats, boxes, carm


def collide_settings():
    from addon.solver import preset

    return preset("car_driver")


def depths(ends, radii, mats, boxes, samples=201):
    """(F, N) how deep each capsule is in the deepest collider box."""
    s = np.linspace(0.0, 1.0, samples)
    pts = ends[:, :, None, 0] + s[None, None, :, None] * (ends[:, :, None, 1] - ends[:, :, None, 0])
    out = np.zeros(ends.shape[:2])
    for c, corners in enumerate(boxes):
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        inv = np.linalg.inv(mats[:, c])
        local = np.einsum("fij,fnsj->fnsi", inv[:, :3, :3], pts) + inv[:, None, None, :3, 3]
        # Scale is in the matrix: measure in world units along each axis.
        scale = np.linalg.norm(mats[:, c, :3, :3], axis=1)[:, None, None, :]
        d = box_sdf((local - (lo + hi) / 2) * scale, (hi - lo) / 2 * scale).min(axis=-1)
        out = np.maximum(out, np.maximum(0.0, radii - d))
    return out


@pytest.fixture(scope="module")
def crash_baked(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("crash") / "baked.blend")
    report = out.replace(".blend", ".json")
    code, _o, err = run_cli(
        SAMPLE, "--armature", "rider", "--preset", "car_driver", "--output", out, "--report", report
    )
    assert code == 0, err
    return out, json.load(open(report))


def test_the_crash_sample_driver_is_stopped_by_the_wheel_and_stays_out_of_the_car(crash_baked, fresh):
    from addon.blender import properties

    path, report = crash_baked
    assert sorted(c.split(":")[0] for c in report["colliders"]) == [
        "car_dashboard",
        "car_seat",
        "car_seat_back",
        "car_wheel",
    ]
    assert not report["warnings"], report["warnings"]
    properties.register()
    try:
        frames = range(1, 74)
        before = rider_geometry(SAMPLE, frames)
        after = rider_geometry(path, frames)
    finally:
        properties.unregister()
    ends, radii, names, _objs, mats, boxes, carm = after
    deep = depths(ends, radii, mats, boxes) - depths(before[0], radii, before[4], before[5])
    f, n = np.unravel_index(np.argmax(deep), deep.shape)
    assert deep.max() <= 0.005, f"{names[n]} is {deep.max() * 1000:.1f} mm in a collider at frame {f + 1}"

    def in_car(points, car):
        inv = np.linalg.inv(car)
        return np.einsum("fij,fnj->fni", inv[:, :3, :3], points) + inv[:, None, :3, 3]

    head = names.index(report["roles"]["head"][-1])
    forward = -(in_car(ends[:, :, 1], carm)[:, head, 1] - in_car(before[0][:, :, 1], before[6])[:, head, 1])
    assert 0.20 <= forward.max() <= 0.50, f"head peak {forward.max() * 100:.1f} cm"
    hands = [names.index(report["roles"][h][0]) for h in ("hand.L", "hand.R")]
    moved = np.linalg.norm(in_car(ends[:, hands, 0], carm) - in_car(before[0][:, hands, 0], before[6]), axis=-1)
    assert moved.max() <= 1e-3, f"the hands left the wheel by {moved.max() * 1000:.2f} mm"


def test_colliders_none_bakes_as_a_rider_without_colliders(tmp_path, fresh):
    from addon.blender import properties
    from addon.blender.bake import Rider, bake
    from addon.blender.keys import fcurves_of
    from addon.solver import preset

    out = str(tmp_path / "none.blend")
    code, _o, err = run_cli(
        SAMPLE, "--armature", "rider", "--preset", "car_driver", "--colliders", "none", "--output", out
    )
    assert code == 0, err
    with_none = _baked_keys(out)
    properties.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=SAMPLE)
        arm = bpy.data.objects["rider"]
        bake(bpy.context.scene, Rider(arm, bpy.data.objects["car"], preset("car_driver")))
        api = {(fc.data_path, fc.array_index): _keys(fc) for fc in fcurves_of(arm.animation_data.action)}
    finally:
        properties.unregister()
    assert api.keys() == with_none.keys()
    assert all(np.array_equal(api[k], with_none[k]) for k in api)
    code, _o, err = run_cli(
        SAMPLE, "--armature", "rider", "--preset", "car_driver", "--output", str(tmp_path / "c.blend")
    )
    assert code == 0, err
    collided = _baked_keys(str(tmp_path / "c.blend"))
    assert any(not np.array_equal(collided[k], with_none[k]) for k in with_none), "the colliders changed nothing"


def _keys(fc):
    from addon.blender.keys import curve_keys

    return curve_keys(fc)


def _baked_keys(path):
    from addon.blender.keys import fcurves_of

    bpy.ops.wm.open_mainfile(filepath=path)
    arm = bpy.data.objects["rider"]
    return {(fc.data_path, fc.array_index): _keys(fc) for fc in fcurves_of(arm.animation_data.action)}


def _track(obj):
    """The solver Collider of one object over one frame."""
    dg = bpy.context.evaluated_depsgraph_get()
    fitted = [(obj,) + coll_mod.fit(obj, None, dg)]
    return coll_mod.tracks(fitted, np.array(obj.matrix_world)[None, None])[0]


def test_objects_become_the_shapes_they_show(fresh):
    from mathutils import Euler

    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(1.0, 2.0, 3.0))
    cube = bpy.context.active_object
    cube.scale = (0.5, 1.0, 2.0)
    cube.rotation_euler = Euler((0.0, 0.0, 0.5))
    bpy.context.view_layer.update()
    c = _track(cube)
    assert c.kind == "box" and np.allclose(c.size, (0.5, 1.0, 2.0))
    assert np.allclose(c.matrices[0, :3, 3], (1.0, 2.0, 3.0))
    assert np.allclose(c.matrices[0, :3, :3], np.array(cube.matrix_world)[:3, :3] / (0.5, 1.0, 2.0))

    empty = bpy.data.objects.new("e", None)
    bpy.context.scene.collection.objects.link(empty)
    empty.empty_display_type, empty.empty_display_size = "SPHERE", 0.2
    empty.scale = (1.5, 1.5, 1.5)
    bpy.context.view_layer.update()
    c = _track(empty)
    assert c.kind == "sphere" and c.size == pytest.approx((0.3,))
    empty.empty_display_type = "CUBE"
    c = _track(empty)
    assert c.kind == "box" and np.allclose(c.size, (0.3, 0.3, 0.3))

    bpy.ops.mesh.primitive_cylinder_add(radius=0.05, depth=0.6)
    bar = bpy.context.active_object
    bar["ridealong_shape"] = "capsule"
    c = _track(bar)
    assert c.kind == "capsule" and np.allclose(c.size, (0.05, 0.25), atol=1e-6)
    assert np.allclose(c.matrices[0, :3, 2], (0.0, 0.0, 1.0))  # along its longest axis

    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.0, 0.4))
    plane = bpy.context.active_object
    c = _track(plane)
    assert c.kind == "box" and np.allclose(c.size, (1.0, 1.0, 0.0)), "a flat mesh is a panel, solid from both sides"
    plane["ridealong_shape"] = "plane"
    c = _track(plane)
    assert c.kind == "plane" and np.allclose(c.size, (1.0, 1.0)) and np.allclose(c.matrices[0, :3, 3], (0, 0, 0.4))


@pytest.mark.parametrize(
    "what,message",
    [
        ("nosuch", "no object or collection named 'nosuch'"),
        ("axes", "shown as Plain Axes"),
        ("mannequin", "moves with the rider"),
        ("shape", "ridealong_shape = 'torus'"),
        ("grows", "changes its scale during the shot"),
        ("excluded", "is not in the view layer"),
    ],
)
def test_a_bad_collider_is_refused_with_one_line_and_no_file(what, message, tmp_path, fresh):
    src = str(tmp_path / "in.blend")
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    name = what
    if what == "axes":
        e = bpy.data.objects.new("axes", None)
        bpy.context.scene.collection.objects.link(e)
    elif what == "mannequin":
        name = "rider_mannequin"
    elif what == "shape":
        bpy.data.objects["car_seat"]["ridealong_shape"] = "torus"
        name = "car_seat"
    elif what == "excluded":
        from devkit import demo_scene

        box = demo_scene.box("excluded_box", (0.0, -0.6, 1.0), (0.3, 0.1, 0.3), None)
        coll = bpy.data.collections.new("helpers")
        bpy.context.scene.collection.children.link(coll)
        coll.objects.link(box)
        bpy.context.scene.collection.objects.unlink(box)
        bpy.context.view_layer.layer_collection.children["helpers"].exclude = True
        name = "excluded_box"
    elif what == "grows":
        o = bpy.data.objects["car_dashboard"]
        o.animation_data_create()
        o.scale = (1.0, 1.0, 1.0)
        o.keyframe_insert("scale", frame=1)
        o.scale = (1.0, 1.0, 1.5)
        o.keyframe_insert("scale", frame=40)
        name = "car_dashboard"
    bpy.ops.wm.save_as_mainfile(filepath=src)
    before = md5(src)
    out = str(tmp_path / "out.blend")
    code, _o, err = run_cli(src, "--armature", "rider", "--colliders", f"car_wheel,{name}", "--output", out)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not os.path.exists(out) and md5(src) == before


def test_the_collider_collection_is_saved_with_the_rider_and_the_panel_bakes_with_it(tmp_path, fresh):
    import addon
    from addon.blender import request

    addon.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=SAMPLE)
        arm = bpy.data.objects["rider"]
        assert arm.ridealong.colliders.name == "car_colliders"
        coll = bpy.data.collections.new("just_the_wheel")
        bpy.context.scene.collection.children.link(coll)
        coll.objects.link(bpy.data.objects["car_wheel"])
        arm.ridealong.colliders = coll
        path = str(tmp_path / "saved.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path)
        bpy.ops.wm.open_mainfile(filepath=path)
        arm = bpy.data.objects["rider"]
        assert [o.name for o in request.colliders_of(arm)] == ["car_wheel"]
        bpy.context.view_layer.objects.active = arm
        assert bpy.ops.ridealong.bake() == {"FINISHED"}
        from addon.blender.keys import fcurves_of

        ui = {(fc.data_path, fc.array_index): _keys(fc) for fc in fcurves_of(arm.animation_data.action)}
    finally:
        addon.unregister()
    out = str(tmp_path / "cli.blend")
    code, _o, err = run_cli(path, "--armature", "rider", "--output", out)
    assert code == 0, err
    cli = _baked_keys(out)
    assert ui.keys() == cli.keys() and all(np.array_equal(ui[k], cli[k]) for k in ui), "the panel and the CLI differ"


def test_a_collider_follows_its_animation(tmp_path, fresh):
    """A board keyed to swing down in front of the driver's face before the crash (a sun visor):
    the head stops at it, where it is at the crash, not where it was at the first frame."""
    from devkit import demo_scene

    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    bpy.context.scene.frame_set(1)
    car, rider = bpy.data.objects["car"], bpy.data.objects["rider"]
    inv = np.linalg.inv(np.array(car.matrix_world)) @ np.array(rider.matrix_world)
    top = (inv @ np.append(np.array(rider.pose.bones["spine.006"].tail), 1.0))[:3]  # in the car
    gap = 0.06  # the board's back face this far in front of the head's capsule
    y = top[1] - collide.radius("head", 2.5, collide_settings()) - gap - 0.01
    board = demo_scene.box("visor", (0.0, 0.0, 0.0), (0.24, 0.02, 0.8), car)  # narrower than the shoulders
    board.location = (0.0, y, top[2] + 0.6)
    board.keyframe_insert("location", frame=1)
    board.location = (0.0, y, top[2] - 0.3)
    board.keyframe_insert("location", frame=15)
    src = str(tmp_path / "visor.blend")
    bpy.ops.wm.save_as_mainfile(filepath=src)
    out = str(tmp_path / "out.blend")
    code, _o, err = run_cli(src, "--armature", "rider", "--colliders", "visor", "--frames", "1:45", "--output", out)
    assert code == 0, err
    # The board sweeps down through the chest of the authored pose, which is kept where it is
    # (the bake warns): no part may go deeper than the authored pose puts it.
    a_ends, a_radii, _names, _a, a_mats, a_boxes, _car = rider_geometry(src, range(1, 46), ["visor"])
    authored = depths(a_ends, a_radii, a_mats, a_boxes)
    ends, radii, names, _n, mats, boxes, carm = rider_geometry(out, range(1, 46), ["visor"])
    deeper = depths(ends, radii, mats, boxes) - authored
    f, n = np.unravel_index(np.argmax(deeper), deeper.shape)
    assert deeper.max() <= 0.001, (
        f"{names[n]} {deeper.max() * 1000:.1f} mm deeper in the visor than authored at frame {f + 1}"
    )
    h = names.index("spine.006")
    inv = np.linalg.inv(carm)
    head = np.einsum("fij,fj->fi", inv[:, :3, :3], ends[:, h, 1]) + inv[:, :3, 3]
    forward = top[1] - head[:, 1]
    assert forward.max() < gap + 0.03, (
        f"the head went {forward.max() * 100:.1f} cm with the visor {gap * 100:.0f} cm away"
    )


def test_a_batch_manifest_names_each_shots_colliders(tmp_path, fresh):
    shots = [
        {"input": SAMPLE, "armature": "rider", "frames": "1:30", "output": "saved.blend"},
        {"input": SAMPLE, "armature": "rider", "frames": "1:30", "output": "wheel.blend", "colliders": ["car_wheel"]},
        {"input": SAMPLE, "armature": "rider", "frames": "1:30", "output": "none.blend", "colliders": "none"},
    ]
    manifest = tmp_path / "shots.json"
    manifest.write_text(json.dumps(shots))
    reports = tmp_path / "reports"
    code, _o, err = run_cli("--batch", str(manifest), "--reports", str(reports))
    assert code == 0, err
    got = [json.load(open(reports / f"shot-{i}.json"))["colliders"] for i in (1, 2, 3)]
    assert [len(got[0]), got[1], got[2]] == [4, ["car_wheel: box"], []]


def test_a_collider_on_a_car_rigs_body_bone_rides_with_it(fresh):
    """A car rig whose motion is on its body bone, a Mixamo-named rider parented to that bone,
    and a pad parented to it too, 2 cm in front of the rider's face: as the body bone brakes,
    the head leans onto the pad where the bone carries it, and not into it."""
    from mathutils import Matrix

    from addon.blender import properties
    from addon.blender.bake import Rider, bake
    from addon.solver import preset

    from .test_vehicles import _car_rig, _mixamo

    rig = _car_rig()
    arm, head = _mixamo("rider", rig, "body")
    bpy.context.scene.frame_set(1)
    top = np.array(arm.matrix_world) @ np.append(np.array(arm.pose.bones[head].head), 1.0)
    from devkit import demo_scene

    pad = demo_scene.box("pad", (0.0, 0.0, 0.0), (0.5, 0.04, 0.4), None)
    pad.matrix_world = Matrix.Translation((top[0], top[1] - 0.145, top[2]))
    at = pad.matrix_world.copy()
    pad.parent, pad.parent_type, pad.parent_bone = rig, "BONE", "body"
    pad.matrix_world = at
    bpy.context.view_layer.update()
    properties.register()
    try:
        reps = [
            bake(bpy.context.scene, Rider(arm, rig, preset("car_driver"), None, "body", c))[0] for c in ((pad,), ())
        ]
    finally:
        properties.unregister()
    padded, free = reps
    assert padded.colliders == ["pad: box"] and padded.solver["collision_ticks"] > 20
    assert padded.solver["max_penetration"] <= 0.005 and padded.solver["max_contact_error"] <= 1e-3
    assert free.solver["collision_ticks"] == 0
