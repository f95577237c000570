"""The whole bake, headless: CLI and bake(), read back from the saved files."""

import json
import os
import tomllib

import bpy
import numpy as np
import pytest

from addon.blender import bake as bk
from addon.blender import job as job_mod
from addon.blender import keys
from addon.solver import Settings, preset

from .conftest import ROOT, md5, run_cli
from .helpers import action_keys, baked_actions, relative_to, world_joints


def _open(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    return bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene


def _frames(scene):
    return list(range(scene.frame_start, scene.frame_end + 1))


@pytest.fixture(scope="module")
def authored(demo_file):
    """World joints of every bone of the authored shot, and relative to the car."""
    rider, car, scene = _open(demo_file)
    frames = _frames(scene)
    w = world_joints(rider, frames)
    return frames, w, relative_to(car, frames, w), [b.name for b in rider.pose.bones]


def test_rigid_preset_reproduces_the_authored_pose(demo_file, authored, tmp_path):
    out = str(tmp_path / "rigid.blend")
    code, _o, err = run_cli(demo_file, "--armature", "rider", "--vehicle", "car", "--output", out, "--preset", "rigid")
    assert code == 0, err
    frames, w0, _rel, names = authored
    rider, _car, _scene = _open(out)
    assert keys.assigned(rider)[0].name == "rider_ridealong"
    w1 = world_joints(rider, frames, names)
    err = np.linalg.norm(w1 - w0, axis=-1).max()
    assert err < 1e-4, f"rigid bake moved a joint by {err * 1000:.3f} mm"


def test_braking_bake_moves_the_head_and_holds_the_hands(demo_file, authored, tmp_path):
    before = md5(demo_file)
    out = str(tmp_path / "braked.blend")
    report = str(tmp_path / "report.json")
    code, _o, err = run_cli(demo_file, "--armature", "rider", "--vehicle", "car", "--output", out, "--report", report)
    assert code == 0, err
    assert md5(demo_file) == before, "the input file must not change"
    frames, _w0, rel0, names = authored
    rider, car, scene = _open(out)
    action = keys.assigned(rider)[0]
    assert action is not None and action.name == "rider_ridealong", "the bake did not survive the save"
    rot = [fc for fc in keys.fcurves_of(action) if fc.data_path == 'pose.bones["spine.006"].rotation_quaternion']
    assert len(rot) == 4 and len(rot[0].keyframe_points) == len(frames)
    rel1 = relative_to(car, frames, world_joints(rider, frames, names))
    t = (np.array(frames) - frames[0]) / 24.0
    head = names.index("spine.006")
    forward = -(rel1[:, head, 1, 1] - rel0[:, head, 1, 1])  # the car drives along -Y
    braking = (t > 1.4) & (t < 2.7)
    assert forward[braking].min() > 0.01, (
        f"the head should be thrown forward by centimetres, got {forward[braking].min():.4f} m"
    )
    assert forward.max() < 0.3
    assert abs(forward[-1]) < 1e-3, "after the stop the head comes back"
    for hand in ("hand.L", "hand.R"):
        i = names.index(hand)
        d = np.linalg.norm(rel1[:, i] - rel0[:, i], axis=-1).max()
        assert d < 1e-3, f"{hand} left the wheel by {d * 1000:.2f} mm"
    data = json.load(open(report))
    assert data["family"] == "rigify_metarig" and not data["missing_roles"]
    assert data["frames"] == len(frames) and data["bones_keyed"] == 23
    with open(os.path.join(ROOT, "addon", "blender_manifest.toml"), "rb") as fh:
        assert data["ridealong_version"] == tomllib.load(fh)["version"], "the report names the baking version"


def test_cli_and_direct_bake_give_identical_keys(demo_file, tmp_path):
    out = str(tmp_path / "cli.blend")
    code, _o, err = run_cli(
        demo_file,
        "--armature",
        "rider",
        "--vehicle",
        "car",
        "--output",
        out,
        "--set",
        "stiffness_spine=0.07",
        "--frames",
        "5:90",
    )
    assert code == 0, err
    rider, _car, _scene = _open(out)
    cli = action_keys(keys.assigned(rider)[0])
    rider, car, scene = _open(demo_file)
    bk.bake(scene, [bk.Rider(rider, car, Settings(stiffness_spine=0.07))], 5, 90)
    direct = action_keys(keys.assigned(rider)[0])
    assert cli.keys() == direct.keys()
    for k in cli:
        assert np.array_equal(cli[k], direct[k]), f"{k} differs between the CLI and bake()"


def test_authored_action_is_kept_reverted_and_rebaked_cleanly(demo_file):
    rider, car, scene = _open(demo_file)
    authored = keys.assigned(rider)[0]
    before = action_keys(authored)
    bk.bake(scene, [bk.Rider(rider, car, Settings())], 1, 40)
    assert keys.assigned(rider)[0] != authored
    assert authored.use_fake_user, "an unassigned authored action must survive a save"
    first = {k for k in action_keys(keys.assigned(rider)[0])}
    bk.bake(scene, [bk.Rider(rider, car, Settings(stiffness_arms=0.2))], 1, 40)
    assert len(baked_actions()) == 1, "a re-bake must replace the previous bake"
    second = action_keys(keys.assigned(rider)[0])
    assert set(second) == first, "a re-bake must leave no stale curves"
    assert all(len(v) == 40 for k, v in second.items() if "spine" in k[0] and "rotation" in k[0])
    after = action_keys(authored)
    assert before.keys() == after.keys() and all(np.array_equal(before[k], after[k]) for k in before), (
        "the authored action was modified"
    )
    assert bk.revert(rider)
    assert keys.assigned(rider)[0] == authored and len(baked_actions()) == 1, "revert keeps the bake"
    assert not bk.revert(rider), "nothing left to revert"
    assert bk.show_bake(rider) and keys.assigned(rider)[0] == baked_actions()[0], "the kept bake comes back"
    bk.revert(rider)
    bk.bake(scene, [bk.Rider(rider, car, Settings())], 1, 40)
    assert len(baked_actions()) == 1, "baking after a revert replaces the kept bake"
    assert bk.clear(rider)
    assert keys.assigned(rider)[0] == authored and not baked_actions()
    assert not authored.use_fake_user, "clearing gives the authored action its fake-user state back"
    assert not bk.clear(rider), "nothing left to clear"


def test_unsimulated_bones_keep_their_authored_curves(demo_file):
    rider, car, scene = _open(demo_file)
    authored = action_keys(keys.assigned(rider)[0])
    bk.bake(scene, [bk.Rider(rider, car, Settings())], 1, 30)
    baked = action_keys(keys.assigned(rider)[0])
    finger = [k for k in authored if k[0].startswith('pose.bones["f_index.01.L"]')]
    assert finger, "the demo keys the fingers"
    for k in finger:
        assert np.array_equal(baked[k], authored[k]), f"{k} of an unsimulated bone changed"


def test_constraint_on_a_simulated_bone_is_baked_and_muted(demo_file):
    rider, car, scene = _open(demo_file)
    target = bpy.data.objects.new("look", None)
    scene.collection.objects.link(target)
    target.rotation_euler = (0.3, 0.0, 0.2)
    c = rider.pose.bones["spine.006"].constraints.new("COPY_ROTATION")
    c.target = target
    c.mix_mode = "ADD"
    c.owner_space = c.target_space = "LOCAL"
    frames = list(range(1, 21))
    constrained = world_joints(rider, frames, ["spine.006"])
    report = bk.bake(scene, [bk.Rider(rider, car, preset("rigid"))], 1, 20)[0]
    assert any("spine.006: Copy Rotation" in w for w in report.warnings), report.warnings
    assert c.mute, "the constraint must be muted so it does not apply twice"
    baked = world_joints(rider, frames, ["spine.006"])
    assert np.abs(baked - constrained).max() < 1e-4, "the constrained (visual) pose must be baked"
    bk.revert(rider)
    assert not c.mute, "revert unmutes what the bake muted"
    bk.show_bake(rider)
    assert c.mute, "showing the bake again mutes them again"


@pytest.mark.parametrize("parented", [True, False])
def test_scaled_rotated_rider_parented_or_not(demo_file, parented):
    rider, car, scene = _open(demo_file)
    if not parented:
        rider.parent = None
        follow = rider.constraints.new("CHILD_OF")
        follow.target = car
        follow.set_inverse_pending = False
        follow.inverse_matrix.identity()
    rider.scale = (0.5, 0.5, 0.5)
    rider.rotation_euler = (0.0, 0.0, 0.4)
    frames = list(range(1, 61))
    names = ["spine.006", "hand.L", "spine.003"]
    w0 = world_joints(rider, frames, names)
    rel0 = relative_to(car, frames, w0)
    bk.bake(scene, [bk.Rider(rider, car, preset("rigid"))], 1, 60)
    assert np.abs(world_joints(rider, frames, names) - w0).max() < 1e-4
    bk.bake(scene, [bk.Rider(rider, car, Settings())], 1, 60)
    rel1 = relative_to(car, frames, world_joints(rider, frames, names))
    moved = np.linalg.norm(rel1[:, 0, 1] - rel0[:, 0, 1], axis=-1).max()
    assert 0.005 < moved < 0.2, f"the head of the half-size rider moved {moved:.4f} m"
    assert np.linalg.norm(rel1[:, 1] - rel0[:, 1], axis=-1).max() < 1e-3, "the hand left the wheel"


def test_bad_bake_requests_leave_the_scene_alone(demo_file):
    rider, car, scene = _open(demo_file)
    authored = keys.assigned(rider)[0]
    cases = [
        (lambda: bk.bake(scene, [bk.Rider(car, rider, Settings())]), "not an armature"),
        (lambda: bk.bake(scene, [bk.Rider(rider, rider, Settings())]), "same object"),
        (lambda: bk.bake(scene, [bk.Rider(rider, car, Settings())], 20, 10), "reversed"),
    ]
    for call, words in cases:
        with pytest.raises(bk.BakeError, match=words):
            call()
    assert keys.assigned(rider)[0] == authored and not baked_actions()
    # With no vehicle given, the rider's parent is the default; a rider with none is refused.
    assert bk.default_vehicle(rider) == (rider.parent, None)
    world = rider.matrix_world.copy()
    rider.parent = None
    rider.matrix_world = world
    with pytest.raises(bk.BakeError, match="vehicle"):
        bk.bake(scene, [bk.Rider(rider, None, Settings())])
    assert keys.assigned(rider)[0] == authored and not baked_actions()


def test_a_failing_bake_restores_the_previous_bake(demo_file, monkeypatch):
    rider, car, scene = _open(demo_file)
    bk.bake(scene, [bk.Rider(rider, car, Settings())], 1, 20)
    first = keys.assigned(rider)[0]
    first_keys = action_keys(first)

    def boom(*a, **k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(job_mod, "simulate", boom)  # the solver, as the job calls it
    with pytest.raises(RuntimeError):
        bk.bake(scene, [bk.Rider(rider, car, Settings(stiffness_arms=0.3))], 1, 20)
    assert keys.assigned(rider)[0] == first and baked_actions() == [first]
    assert action_keys(first).keys() == first_keys.keys()


@pytest.mark.parametrize(
    "args, words",
    [
        (["MISSING.blend", "--armature", "rider", "--vehicle", "car"], "not found"),
        (["IN", "--armature", "nobody", "--vehicle", "car"], "'nobody'"),
        (["IN", "--armature", "rider", "--vehicle", "nothing"], "'nothing'"),
        (["IN", "--armature", "car", "--vehicle", "rider"], "not an armature"),
        (["IN", "--armature", "rider", "--vehicle", "rider"], "same object"),
        (["IN", "--armature", "rider", "--vehicle", "car", "--frames", "30:10"], "reversed"),
        (["IN", "--armature", "rider", "--vehicle", "car", "--frames", "a:b"], "START:END"),
        (["IN", "--armature", "rider", "--vehicle", "car", "--set", "stifness=1"], "'stifness'"),
        (["IN", "--armature", "rider", "--vehicle", "car", "--set", "stiffness_arms=1.5"], "stiffness_arms"),
        (["IN", "--armature", "rider", "--vehicle", "car", "--set", "calm_enabled=maybe"], "calm_enabled"),
        (["IN", "--armature", "rider", "--vehicle", "car", "--preset", "bouncy"], "'bouncy'"),
    ],
)
def test_cli_bad_input(demo_file, tmp_path, args, words):
    before = md5(demo_file)
    out = str(tmp_path / "out.blend")
    args = [demo_file if a == "IN" else str(tmp_path / a) if a.endswith(".blend") else a for a in args]
    code, _o, err = run_cli(*args, "--output", out)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (code, err)
    assert len(lines) == 1 and words in lines[0], err
    assert not os.path.exists(out), "no output may be written on bad input"
    assert md5(demo_file) == before


def test_cli_refuses_to_overwrite_the_input_without_in_place(demo_file, tmp_path):
    import shutil

    copy = str(tmp_path / "copy.blend")
    shutil.copy(demo_file, copy)
    before = md5(copy)
    code, _o, err = run_cli(copy, "--armature", "rider", "--vehicle", "car", "--output", copy)
    assert code == 2 and "--in-place" in err and md5(copy) == before
    code, _o, err = run_cli(copy, "--armature", "rider", "--vehicle", "car", "--in-place", "--frames", "1:10")
    assert code == 0, err
    assert md5(copy) != before


def test_cli_lists_settings_and_presets():
    code, out, _e = run_cli("--list-settings")
    assert code == 0 and "stiffness_spine" in out and "m/s^2" in out
    rows = [ln for ln in out.splitlines() if ln.strip()]
    assert len(rows) == len(Settings.__dataclass_fields__)
    code, out, _e = run_cli("--list-presets")
    assert code == 0 and "rigid" in out


def test_cancelling_a_bake_midway_leaves_the_scene_as_it_was(demo_file):
    """What Esc does in the modal operator: close the bake generator part way."""
    rider, car, scene = _open(demo_file)
    bk.bake(scene, [bk.Rider(rider, car, Settings())], 1, 30)
    shown = keys.assigned(rider)[0]
    scene.frame_set(17)
    names = set(bpy.data.actions.keys())
    steps = bk.bake_steps(scene, bk.Rider(rider, car, Settings(stiffness_arms=0.3)))
    for fraction, stage in steps:
        if stage == "sampling" and fraction > 0.2:
            break
    steps.close()
    assert scene.frame_current == 17, "the current frame must come back"
    assert keys.assigned(rider)[0] == shown and set(bpy.data.actions.keys()) == names
    assert bk.is_baked(rider)


def test_riders_baked_in_one_sweep_get_the_keys_of_separate_bakes(tmp_path):

    import bench

    car, arms = bench.build(40, 2)
    path = str(tmp_path / "two.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene = bpy.context.scene
    reports = bk.bake(scene, [bk.Rider(a, car, Settings(stiffness_arms=0.1)) for a in arms])
    assert [r.armature for r in reports] == ["rider0", "rider1"]
    together = [action_keys(keys.assigned(a)[0]) for a in arms]
    bpy.ops.wm.open_mainfile(filepath=path)
    car = bpy.data.objects["car"]
    for i, name in enumerate(("rider0", "rider1")):
        arm = bpy.data.objects[name]
        bk.bake(bpy.context.scene, [bk.Rider(arm, car, Settings(stiffness_arms=0.1))])
        alone = action_keys(keys.assigned(arm)[0])
        assert alone.keys() == together[i].keys()
        assert all(np.array_equal(alone[k], together[i][k]) for k in alone), f"{name} differs"
    with pytest.raises(bk.BakeError, match="twice"):
        bk.bake(bpy.context.scene, [bk.Rider(arm, car, Settings()), bk.Rider(arm, car, Settings())])
