"""Rigs animated through their controls (issue 11): a generated Rigify rig, and a game-export
rig whose deform hierarchy copies a control hierarchy. The deform bones follow constraints and
hang off mechanism bones; the bake must reproduce the simulated pose on them, make the mesh and
the face follow, mute exactly what it must, and revert to the rig exactly as it was."""

import json
import os

import bpy
import numpy as np
import pytest
import rigify_scene  # noqa: E402

import addon
from addon.blender import bake as bk
from addon.blender import keys
from addon.solver import Settings, preset

from .conftest import fresh_scene, md5, run_cli
from .helpers import action_keys, build_armature

FPS = 24


@pytest.fixture(scope="module")
def rigify_file(tmp_path_factory):
    """The Rigify driver shot (generated once: Rigify takes about 20 s), saved."""
    fresh_scene()
    _car, rig = rigify_scene.build_rigify_driver(fps=FPS)
    rigify_scene.add_deform_mannequin(rig)
    path = str(tmp_path_factory.mktemp("rigify") / "rigify_driver.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    fresh_scene()
    return path


def _open(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    return bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene


def _evaluate(rig, car, scene, names=None, mesh=None):
    """Per frame: armature-space matrices of the named bones (all by default), the car's world
    matrix, the rig's world matrix, and the evaluated world vertices of `mesh`."""
    names = names or [b.name for b in rig.pose.bones]
    frames = range(scene.frame_start, scene.frame_end + 1)
    poses, cars, rigs, verts = [], [], [], []
    buf = np.empty(16 * len(rig.pose.bones), dtype=np.float32)
    index = [rig.pose.bones.find(n) for n in names]
    for f in frames:
        scene.frame_set(f)
        rig.pose.bones.foreach_get("matrix", buf)
        poses.append(buf.reshape(-1, 4, 4).transpose(0, 2, 1)[index].astype(np.float64))
        cars.append(np.array(car.matrix_world))
        rigs.append(np.array(rig.matrix_world))
        if mesh is not None:
            ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
            me = ev.to_mesh()
            co = np.empty(3 * len(me.vertices))
            me.vertices.foreach_get("co", co)
            verts.append(co.reshape(-1, 3) @ np.array(mesh.matrix_world)[:3, :3].T + np.array(mesh.matrix_world)[:3, 3])
            ev.to_mesh_clear()
    return names, np.array(poses), np.array(cars), np.array(rigs), (np.array(verts) if verts else None)


def _in_car(poses, cars, rigs):
    """Bone matrices (F, n, 4, 4) in the car's frame."""
    return np.linalg.inv(cars)[:, None] @ rigs[:, None] @ poses


def _constraint_state(rig):
    return {(pb.name, c.name): (c.mute, round(c.influence, 6)) for pb in rig.pose.bones for c in pb.constraints}


def _check_bake(before, after, names, lengths, head="DEF-spine.006", hands=("DEF-hand.L", "DEF-hand.R")):
    """The issue's properties, from two _evaluate results (authored, baked)."""
    _n, p0, cars, rigs0, v0 = before
    _n, p1, _c, rigs1, v1 = after
    rel0, rel1 = _in_car(p0, cars, rigs0), _in_car(p1, cars, rigs1)
    t = np.arange(len(cars)) / FPS
    h = names.index(head)
    forward = -(rel1[:, h, 1, 3] - rel0[:, h, 1, 3])  # the car drives along -Y
    braking = (t > 2.7) & (t < 4.2)
    assert forward[braking].max() > 0.01, f"braking moves the head by {forward[braking].max() * 100:.2f} cm"
    for hand in hands:
        i = names.index(hand)
        for end in (0.0, 1.0):  # the wrist and the hand's tip
            tip0 = rel0[:, i, :3, 3] + end * rel0[:, i, :3, 1] * lengths[hand]
            tip1 = rel1[:, i, :3, 3] + end * rel1[:, i, :3, 1] * lengths[hand]
            d = np.linalg.norm(tip1 - tip0, axis=-1).max()
            assert d < 1e-3, f"{hand} leaves the wheel by {d * 1000:.2f} mm"
    for n, L in lengths.items():
        i = names.index(n)
        got = np.linalg.norm(p1[:, i, :3, 1], axis=-1) * L
        want = np.linalg.norm(p0[:, i, :3, 1], axis=-1) * L
        assert np.abs(got - want).max() < 1e-5, f"{n} changes length by {np.abs(got - want).max():.2e} m"
    return forward, rel0, rel1


def _deform_lengths(rig, names):
    return {n: rig.data.bones[n].length for n in names}


BODY = [f"DEF-spine{k}" for k in ("", ".001", ".002", ".003", ".004", ".005", ".006")] + [
    f"DEF-{b}.{s}{half}"
    for s in "LR"
    for b, halves in (
        ("shoulder", ("",)),
        ("upper_arm", ("", ".001")),
        ("forearm", ("", ".001")),
        ("hand", ("",)),
        ("thigh", ("", ".001")),
        ("shin", ("", ".001")),
        ("foot", ("",)),
        ("toe", ("",)),
    )
    for half in halves
]


def test_generated_rigify_rig_bakes_from_the_command_line(rigify_file, tmp_path):
    before_md5 = md5(rigify_file)
    rig, car, scene = _open(rigify_file)
    mesh = bpy.data.objects["rider_mannequin"]
    authored = _evaluate(rig, car, scene, mesh=mesh)
    lengths = _deform_lengths(rig, BODY)
    out, report = str(tmp_path / "baked.blend"), str(tmp_path / "report.json")
    code, _o, err = run_cli(
        rigify_file, "--armature", "rider", "--vehicle", "car", "--onto", "deform", "--output", out, "--report", report
    )
    assert code == 0, err
    assert md5(rigify_file) == before_md5
    data = json.load(open(report))
    assert data["family"] == "rigify_deform" and not data["missing_roles"], data["missing_roles"]
    assert "DEF-jaw" in data["followers"], "the face's deform bones are baked to follow the head"
    rig, car, scene = _open(out)
    baked = _evaluate(rig, car, scene, mesh=bpy.data.objects["rider_mannequin"])
    names = authored[0]
    forward, rel0, rel1 = _check_bake(authored, baked, names, lengths)
    # The face, the small pelvis bones and the fingers keep their authored place relative to
    # the bone they follow (their ends within a millimetre; under the IK-stretched forearm the
    # hand's twist can be off by about a degree, see keyable_channels); the controls stay.
    for follower, leader in (
        ("DEF-jaw", "DEF-spine.006"),
        ("DEF-pelvis.L", "DEF-spine"),
        ("DEF-f_index.03.L", "DEF-hand.L"),
        ("DEF-thumb.03.R", "DEF-hand.R"),
        ("DEF-breast.L", "DEF-spine.003"),
    ):
        i, j = names.index(follower), names.index(leader)
        length = rig.data.bones[follower].length
        a = np.linalg.inv(rel0[:, j]) @ rel0[:, i]
        b = np.linalg.inv(rel1[:, j]) @ rel1[:, i]
        for end in (0.0, length):
            d = np.linalg.norm((a[:, :3, 3] + end * a[:, :3, 1]) - (b[:, :3, 3] + end * b[:, :3, 1]), axis=-1).max()
            assert d < 1e-3, f"{follower} leaves its place on {leader} by {d * 1000:.2f} mm"
    for control in ("torso", "hand_ik.L", "foot_ik.R", "head"):
        i = names.index(control)
        assert np.abs(authored[1][:, i] - baked[1][:, i]).max() < 1e-5, f"the control {control} moved"
    # The skinned mesh follows: the head's box moves with the head, by centimetres.
    v0, v1 = authored[4], baked[4]
    h = names.index("DEF-spine.006")
    group = mesh_group(bpy.data.objects["rider_mannequin"], "DEF-spine.006")
    moved = np.linalg.norm(v1[:, group] - v0[:, group], axis=-1).max()
    assert moved > 0.01, f"the head's mesh moves by {moved * 100:.2f} cm"
    world0 = authored[3][:, None] @ authored[1][:, h : h + 1]
    world1 = baked[3][:, None] @ baked[1][:, h : h + 1]
    carried = np.einsum(
        "fij,fnj->fni",
        (world1 @ np.linalg.inv(world0))[:, 0],
        np.concatenate([v0[:, group], np.ones(v0[:, group].shape[:2] + (1,))], -1),
    )[..., :3]
    assert np.abs(carried - v1[:, group]).max() < 1e-4, "the head's vertices ride on the baked head bone"


def mesh_group(mesh, bone):
    g = mesh.vertex_groups[bone].index
    return [v.index for v in mesh.data.vertices if any(e.group == g for e in v.groups)]


def test_operator_bake_equals_the_command_line_and_revert_restores_the_rig(rigify_file, tmp_path):
    out = str(tmp_path / "cli.blend")
    code, _o, err = run_cli(rigify_file, "--armature", "rider", "--vehicle", "car", "--onto", "deform", "--output", out)
    assert code == 0, err
    rig, _car, _scene = _open(out)
    cli = action_keys(keys.assigned(rig)[0])
    rig, car, scene = _open(rigify_file)
    authored_action = keys.assigned(rig)[0]
    before_keys = action_keys(authored_action)
    before_constraints = _constraint_state(rig)
    before = _evaluate(rig, car, scene)
    addon.register()
    try:
        rig.ridealong.vehicle = car
        rig.ridealong.bake_onto = "DEFORM"
        bpy.context.view_layer.objects.active = rig
        assert bpy.ops.ridealong.bake() == {"FINISHED"}
        ui = action_keys(keys.assigned(rig)[0])
        assert ui.keys() == cli.keys() and all(np.array_equal(ui[k], cli[k]) for k in ui), (
            "the operator and the command line bake differently"
        )
        muted = [k for k, v in _constraint_state(rig).items() if v[0] and not before_constraints[k][0]]
        assert muted and all(k[0].startswith("DEF-") for k in muted), (
            "only the baked deform bones' constraints are muted"
        )
        assert bpy.ops.ridealong.revert() == {"FINISHED"}
    finally:
        addon.unregister()
    assert keys.assigned(rig)[0] == authored_action
    assert _constraint_state(rig) == before_constraints, "revert must unmute exactly what the bake muted"
    after_keys = action_keys(authored_action)
    assert after_keys.keys() == before_keys.keys() and all(
        np.array_equal(after_keys[k], before_keys[k]) for k in after_keys
    ), "the controls' keys changed"
    after = _evaluate(rig, car, scene)
    d = np.abs(after[1] - before[1]).max()
    assert d < 1e-6, f"after revert a bone's evaluated matrix is off by {d:.2e}"


def test_rigid_preset_reproduces_the_rigify_rig(rigify_file):
    """Every deform bone's head and tail exact; its whole matrix exact too, except under a
    parent the IK stretch scales unevenly, where keys cannot hold the shear a turned child
    inherits (keyable_channels keeps its Y axis exact, its twist within a few degrees)."""
    rig, car, scene = _open(rigify_file)
    before = _evaluate(rig, car, scene)
    report = bk.bake(scene, [bk.Rider(rig, car, preset("rigid"))])[0]
    after = _evaluate(rig, car, scene)
    names, p0, p1 = before[0], before[1], after[1]
    keyed = set(report.followers) | {b for bones in report.roles.values() for b in bones}
    for i, n in enumerate(names):
        bone = rig.data.bones[n]
        if not bone.use_deform:
            continue
        # Bones that ride on a baked one by themselves (fingers under the hand) inherit its
        # twist: within half a millimetre.
        limit = 1e-5 if n in keyed else 5e-4
        for end in (0.0, bone.length):
            d = np.linalg.norm(
                (p1[:, i, :3, 3] + end * p1[:, i, :3, 1]) - (p0[:, i, :3, 3] + end * p0[:, i, :3, 1]), axis=-1
            ).max()
            assert d < limit, f"the rigid preset moves {n} by {d * 1000:.3f} mm"
        if n not in keyed:
            continue
        parent = names.index(bone.parent.name) if bone.parent else None
        scale = np.linalg.norm(p0[:, parent, :3, :3], axis=-2) if parent is not None else np.ones((1, 3))
        uneven = np.abs(scale - scale[:, 1:2]).max() > 1e-4
        c0 = p0[:, i, :3, :3] / np.linalg.norm(p0[:, i, :3, :3], axis=-2, keepdims=True)
        c1 = p1[:, i, :3, :3] / np.linalg.norm(p1[:, i, :3, :3], axis=-2, keepdims=True)
        angle = np.degrees(np.arccos(np.clip(np.sum(c0 * c1, axis=-2), -1, 1))).max()
        assert angle < (3.0 if uneven else 0.01), f"the rigid preset turns {n} by {angle:.3f} degrees"


def test_a_failed_bake_still_writes_its_report(rigify_file, tmp_path):
    report = tmp_path / "failed.json"
    code, _o, err = run_cli(
        rigify_file,
        "--armature",
        "rider",
        "--vehicle",
        "car",
        "--output",
        str(tmp_path / "o.blend"),
        "--report",
        str(report),
        "--frames",
        "1048570:1048600",
    )
    assert code == 2 and "outside the frames" in err
    data = json.load(open(report))
    assert data["status"] == "failed" and "outside the frames" in data["error"]
    assert data["family"] == "rigify_deform" and "DEF-spine" in data["roles"]["pelvis"]
    assert not os.path.exists(tmp_path / "o.blend")


# A game-export rig: a control hierarchy animated by the animator, and a separate deform
# hierarchy (the one the engine gets) that copies it bone by bone with Copy Transforms.

_GAME = [  # (name, parent, head, tail)
    ("spine", None, (0, 0.05, 0.55), (0, 0.04, 0.68)),
    ("spine.001", "spine", (0, 0.04, 0.68), (0, 0.045, 0.80)),
    ("spine.002", "spine.001", (0, 0.045, 0.80), (0, 0.05, 0.92)),
    ("spine.003", "spine.002", (0, 0.05, 0.92), (0, 0.06, 1.08)),
    ("spine.004", "spine.003", (0, 0.06, 1.08), (0, 0.05, 1.16)),
    ("spine.006", "spine.004", (0, 0.05, 1.16), (0, 0.03, 1.42)),
    ("shoulder.L", "spine.003", (0.02, 0.02, 1.04), (0.17, 0.05, 1.05)),
    ("upper_arm.L", "shoulder.L", (0.19, 0.05, 1.03), (0.25, -0.16, 0.86)),
    ("forearm.L", "upper_arm.L", (0.25, -0.16, 0.86), (0.22, -0.42, 0.96)),
    ("hand.L", "forearm.L", (0.22, -0.42, 0.96), (0.21, -0.50, 0.98)),
    ("f_index.01.L", "hand.L", (0.21, -0.50, 0.98), (0.21, -0.53, 0.975)),
    ("thigh.L", "spine", (0.10, 0.05, 0.53), (0.12, -0.38, 0.56)),
    ("shin.L", "thigh.L", (0.12, -0.38, 0.56), (0.12, -0.47, 0.13)),
    ("foot.L", "shin.L", (0.12, -0.47, 0.13), (0.12, -0.60, 0.07)),
]


def _mirrored(rows):
    out = []
    for n, p, h, t in rows:
        out.append((n, p, h, t))
        if n.endswith(".L"):
            mp = p[:-2] + ".R" if p and p.endswith(".L") else p
            out.append((n[:-2] + ".R", mp, (-h[0],) + h[1:], (-t[0],) + t[1:]))
    return out


def _game_rig_shot(path):
    fresh_scene()
    scene = bpy.context.scene
    scene.render.fps, scene.frame_start, scene.frame_end = FPS, 1, 133
    from devkit import demo_scene

    car = demo_scene.box("car", (0, -0.4, 0.05), (1.6, 3.6, 0.1))
    rows = _mirrored(_GAME)
    bones = [("CTRL-" + n, "CTRL-" + p if p else None, h, t, False) for n, p, h, t in rows]
    bones += [("DEF-" + n, "DEF-" + p if p else None, h, t, False) for n, p, h, t in rows]
    rig = build_armature("rider", bones)
    rig.parent = car
    rig.location = (0, 0, 0.0)
    for n, _p, _h, _t in rows:
        rig.data.bones["CTRL-" + n].use_deform = False
        c = rig.pose.bones["DEF-" + n].constraints.new("COPY_TRANSFORMS")
        c.target, c.subtarget = rig, "CTRL-" + n
    # The animator's keys on the controls: a nod of the head, a finger curl.
    for f, ang in ((1, 0.0), (60, 0.2), (133, 0.0)):
        for n in ("CTRL-spine.006", "CTRL-f_index.01.L"):
            pb = rig.pose.bones[n]
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = (ang, 0.0, 0.0)
            pb.keyframe_insert("rotation_euler", frame=f)
    t = np.arange(133) / FPS
    loc, rot = rigify_scene.car_motion(t)
    for i, f in enumerate(range(1, 134)):
        car.location = tuple(loc[i])
        car.rotation_euler = tuple(rot[i])
        car.keyframe_insert("location", frame=f)
        car.keyframe_insert("rotation_euler", frame=f)
    scene.frame_set(1)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return rig, car


def test_deform_hierarchy_copying_controls_bakes_and_reverts(tmp_path):
    path = str(tmp_path / "game.blend")
    rig, car = _game_rig_shot(path)
    scene = bpy.context.scene
    before = _evaluate(rig, car, scene)
    constraints = _constraint_state(rig)
    authored = keys.assigned(rig)[0]
    authored_keys = action_keys(authored)
    names = before[0]
    lengths = {n: rig.data.bones[n].length for n in names if n.startswith("DEF-")}
    report = bk.bake(scene, [bk.Rider(rig, car, Settings(), onto="deform")])[0]
    assert report.family == "rigify_deform" and "DEF-f_index.01.L" in report.followers
    assert set(report.followers) == {"DEF-f_index.01.L", "DEF-f_index.01.R"}
    after = _evaluate(rig, car, scene)
    _fwd, rel0, rel1 = _check_bake(before, after, names, lengths)
    i, j = names.index("DEF-f_index.01.L"), names.index("DEF-hand.L")
    a = np.linalg.inv(rel0[:, j]) @ rel0[:, i]
    b = np.linalg.inv(rel1[:, j]) @ rel1[:, i]
    assert np.abs(a - b).max() < 1e-4, "the finger's curl rides on the simulated hand"
    assert np.abs(a[0] - a[59]).max() > 0.01, "the finger is animated relative to the hand"
    assert bk.revert(rig)
    assert _constraint_state(rig) == constraints
    again = action_keys(authored)
    assert again.keys() == authored_keys.keys() and all(np.array_equal(again[k], authored_keys[k]) for k in again)
    d = np.abs(_evaluate(rig, car, scene)[1] - before[1]).max()
    assert d < 1e-6, f"after revert a bone is off by {d:.2e}"
