"""A bake as a layer (--layer, "As Layer") with an amount (--amount, "Amount"): a correction on the
"Ridealong layer" NLA track combined with the authored action, which stays the active action and
unchanged; the evaluated pose equals a plain bake's; the amount scales the motion inside the solve
so the hands stay on the wheel; Revert, Show, Clear, a second bake and the preview work with it."""

import bpy
import numpy as np
import pytest

from addon.blender import bake as bk
from addon.blender import edit, keys, preview, record
from addon.solver import Settings

from .conftest import ROOT
from .helpers import relative_to, world_joints

HANDS = ("hand.L", "hand.R")


def _open(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    return bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene


def _keys_of(action):
    return {(fc.data_path, fc.array_index): keys.curve_keys(fc).copy() for fc in keys.fcurves_of(action)}


def _in_car(rider, car, frames, names=None):
    return relative_to(car, frames, world_joints(rider, frames, names))


def _bake(scene, rider, car, frames, layer, amount=1.0):
    bk.bake(scene, [bk.Rider(rider, car, Settings(amount=amount), layer=layer)], frames[0], frames[-1])


@pytest.mark.parametrize("variant", ["quaternion", "euler", "scaled"])
def test_a_layer_plays_the_plain_bake_over_the_unchanged_authored_action(demo_file, variant):
    rider, car, scene = _open(demo_file)
    if variant == "euler":
        for pb in rider.pose.bones:
            pb.rotation_mode = "ZXY"
    if variant == "scaled":
        rider.scale = (0.5, 0.5, 0.5)
        rider.rotation_euler = (0.0, 0.0, 0.4)
    frames = list(range(1, 81))
    authored = keys.assigned(rider)[0]
    before = _keys_of(authored)
    _bake(scene, rider, car, frames, layer=False)
    plain = world_joints(rider, frames)
    _bake(scene, rider, car, frames, layer=True)
    ad = rider.animation_data
    assert ad.action == authored, f"the active action is {ad.action.name}, not the authored one"
    assert ad.action_blend_type == "COMBINE"
    track = ad.nla_tracks.get("Ridealong layer")
    assert track is not None and len(track.strips) == 1 and track.strips[0].blend_type == "COMBINE"
    assert [t.name for t in ad.nla_tracks] == ["Ridealong layer"], "the plain bake's track or action is left"
    assert len([a for a in bpy.data.actions if a.get(record.BAKED_TAG)]) == 1
    layered = world_joints(rider, frames)
    off = np.linalg.norm(layered - plain, axis=-1).max()
    assert off < 1e-3, f"the layer is {1000 * off:.3f} mm off the plain bake"
    moved = np.linalg.norm(plain - world_joints(rider, frames) * 0, axis=-1)  # (a bake that moves at all)
    assert moved.max() > 0
    after = _keys_of(authored)
    assert after.keys() == before.keys() and all(np.array_equal(after[k], before[k]) for k in before)


def test_the_amount_scales_the_motion_and_keeps_the_hands_on_the_wheel(demo_file):
    rider, car, scene = _open(demo_file)
    frames = list(range(1, 81))
    names = ["spine.006", *HANDS]
    authored = _in_car(rider, car, frames, names)
    got = {}
    for amount in (1.0, 0.5, 0.0):
        _bake(scene, rider, car, frames, layer=True, amount=amount)
        got[amount] = _in_car(rider, car, frames, names)
    head = {a: np.linalg.norm(g[:, 0, 1] - authored[:, 0, 1], axis=-1).max() for a, g in got.items()}
    assert head[1.0] > 0.03, f"the head moved only {head[1.0]:.3f} m"
    assert 0.45 <= head[0.5] / head[1.0] <= 0.55, f"amount 0.5 gave {head[0.5] / head[1.0]:.3f} of the head's peak"
    for a in (1.0, 0.5, 0.0):
        hands = np.linalg.norm(got[a][:, 1:] - authored[:, 1:], axis=-1).max()
        assert hands < 1e-3, f"at amount {a} a hand is {1000 * hands:.2f} mm off the wheel"
    zero = np.linalg.norm(got[0.0] - authored, axis=-1).max()
    assert zero < 1e-5, f"amount 0 is {1000 * zero:.4f} mm off the authored pose"


def test_an_edit_of_the_authored_action_shows_through_the_layer(demo_file):
    rider, car, scene = _open(demo_file)
    frames = list(range(1, 41))
    _bake(scene, rider, car, frames, layer=True)
    before = world_joints(rider, frames, ["spine", "f_index.01.L"])
    authored = keys.assigned(rider)[0]
    moved = 0
    for fc in keys.fcurves_of(authored, rider.animation_data.action_slot if keys.SLOTTED else None):
        if fc.data_path == 'pose.bones["spine"].location' and fc.array_index == 2:
            for k in fc.keyframe_points:
                k.co.y += 0.1
                k.handle_left.y += 0.1
                k.handle_right.y += 0.1
            moved += 1
    if not moved:  # the authored action has no such curve: add one, as an animator would
        rider.pose.bones["spine"].location.z += 0.1
        rider.pose.bones["spine"].keyframe_insert("location", index=2, frame=1)
    after = world_joints(rider, frames, ["spine", "f_index.01.L"])
    lift = (after - before)[..., 2]
    assert np.allclose(lift, lift[0, 0, 0], atol=2e-3) and abs(lift[0, 0, 0]) > 0.02, lift[:3]


def test_revert_show_clear_and_a_plain_bake_after_a_layer(registered, demo_file):
    rider, car, scene = _open(demo_file)
    frames = list(range(1, 41))
    authored = keys.assigned(rider)[0]
    rider.animation_data.action_blend_type = "ADD"  # the animator's, put back by Clear
    _bake(scene, rider, car, frames, layer=True)
    layered = world_joints(rider, frames, ["spine.006"])
    assert edit.is_baked(rider) and edit.revert(rider)
    track = rider.animation_data.nla_tracks["Ridealong layer"]
    assert track.mute and rider.animation_data.action_blend_type == "ADD" and not edit.is_baked(rider)
    assert edit.show_bake(rider) and not track.mute and edit.is_baked(rider)
    assert np.array_equal(world_joints(rider, frames, ["spine.006"]), layered)
    whole = [a for a in bpy.data.actions if a.get(record.WHOLE_TAG)]
    assert [a.name for a in whole] == ["rider_ridealong"] and whole[0].use_fake_user
    assert whole[0] != rider.animation_data.action and all(
        s.action != whole[0] for t in rider.animation_data.nla_tracks for s in t.strips
    ), "the whole action plays"
    _bake(scene, rider, car, frames, layer=True)  # a second layer replaces the first
    assert len(rider.animation_data.nla_tracks) == 1
    assert len([a for a in bpy.data.actions if a.get(record.BAKED_TAG)]) == 1
    assert [a.name for a in bpy.data.actions if a.get(record.WHOLE_TAG)] == ["rider_ridealong"]
    assert edit.clear(rider)
    ad = rider.animation_data
    assert "Ridealong layer" not in ad.nla_tracks and ad.action == authored and ad.action_blend_type == "ADD"
    assert not [a for a in bpy.data.actions if a.get(record.BAKED_TAG) or a.get(record.WHOLE_TAG)]
    assert record.LAYER not in rider and record.WHOLE not in rider
    _bake(scene, rider, car, frames, layer=True)
    _bake(scene, rider, car, frames, layer=False)  # a plain bake after a layer: no track left
    assert "Ridealong layer" not in rider.animation_data.nla_tracks
    assert rider.animation_data.action.get(record.BAKED_TAG) and rider.animation_data.action_blend_type == "ADD"
    assert not [a for a in bpy.data.actions if a.get(record.WHOLE_TAG)], "the layer's whole action is left"


def test_the_preview_over_a_layer_gives_it_back(registered, demo_file):
    rider, car, scene = _open(demo_file)
    frames = list(range(1, 41))
    rider.ridealong.vehicle = car
    scene.frame_start, scene.frame_end = frames[0], frames[-1]
    _bake(scene, rider, car, frames, layer=True)
    layered = world_joints(rider, frames, ["spine.006", "hand.L"])
    preview.enable(rider, scene)
    preview.work()
    assert preview.get(rider).phase == "showing", preview.get(rider).status()
    shown = world_joints(rider, frames, ["spine.006", "hand.L"])
    assert np.abs(shown - layered).max() < 1e-3, "the preview does not show the layer's motion"
    preview.disable(rider)
    assert edit.is_baked(rider) and rider.animation_data.action_blend_type == "COMBINE"
    assert np.array_equal(world_joints(rider, frames, ["spine.006", "hand.L"]), layered)


def test_a_layer_through_rigify_controls(tmp_path):
    rider, car, scene = _open(f"{ROOT}/blend_samples/rigify_driver.blend")
    frames = list(range(1, 61))
    names = [b.name for b in rider.pose.bones if b.name.startswith("DEF-")][:40]
    _bake(scene, rider, car, frames, layer=False)
    plain = world_joints(rider, frames, names)
    _bake(scene, rider, car, frames, layer=True)
    off = np.linalg.norm(world_joints(rider, frames, names) - plain, axis=-1).max()
    assert off < 1e-3, f"the layer through Rigify's controls is {1000 * off:.3f} mm off the plain bake"


def test_a_reduced_layer_keeps_the_hands_and_feet_of_the_plain_bake(demo_file):
    rider, car, scene = _open(demo_file)
    frames = list(range(1, 81))
    names = [*HANDS, "foot.L", "foot.R"]
    _bake(scene, rider, car, frames, layer=False)
    plain = world_joints(rider, frames, names)
    bk.bake(scene, [bk.Rider(rider, car, Settings(), layer=True, reduce=0.5)], frames[0], frames[-1])
    layer = rider.animation_data.nla_tracks["Ridealong layer"].strips[0].action
    n = sum(len(fc.keyframe_points) for fc in keys.fcurves_of(layer))
    dense = len(frames) * len(list(keys.fcurves_of(layer)))
    assert n < 0.5 * dense, f"{n} keys of {dense}"
    off = np.linalg.norm(world_joints(rider, frames, names) - plain, axis=-1).max()
    assert off < 1e-3, f"a hand or foot of the reduced layer is {1000 * off:.3f} mm off the plain bake"


def test_the_preview_shows_a_new_amount(registered, demo_file):
    rider, car, scene = _open(demo_file)
    frames = list(range(1, 41))
    rider.ridealong.vehicle = car
    scene.frame_start, scene.frame_end = frames[0], frames[-1]
    preview.enable(rider, scene)
    preview.work()
    rider.ridealong.amount = 0.5  # the slider: the preview simulates again
    preview.work()
    assert preview.get(rider).phase == "showing", preview.get(rider).status()
    shown = world_joints(rider, frames, ["spine.006", "hand.L"])
    preview.disable(rider)
    _bake(scene, rider, car, frames, layer=True, amount=0.5)
    assert np.abs(world_joints(rider, frames, ["spine.006", "hand.L"]) - shown).max() < 1e-3
