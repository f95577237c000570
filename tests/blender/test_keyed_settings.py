"""Settings keyed over a shot (issue 45, in part): the stiffnesses can be keyed on the rider, the
bake reads them at every frame from their F-curves (the solver's ticks between frames linearly),
a change acts from its frame on, and the keys keep playing after a plain bake and after Revert.
The settings that shape the solve itself refuse a keyframe."""

import bpy
import numpy as np
import pytest

from addon.blender import bake as bk
from addon.blender import keys, properties, request
from addon.solver import preset

from .conftest import ROOT, run_cli

SAMPLE = f"{ROOT}/blend_samples/car_crash.blend"


def _passenger(arm):
    """The crash's rider as a passenger (hands free), its arms at 0.08."""
    properties.set_from_settings(arm.ridealong, preset("car_passenger", stiffness_arms=0.08))


def _joints(arm, car, frames):
    scene = bpy.context.scene
    out = []
    for f in frames:
        scene.frame_set(f)
        m = np.linalg.inv(np.array(car.matrix_world)) @ np.array(arm.matrix_world)
        out.append([(m @ np.append(np.array(pb.head), 1.0))[:3] for pb in arm.pose.bones])
    return np.array(out)


def _bake(keyed):
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    arm, car = bpy.data.objects["rider"], bpy.data.objects["car"]
    _passenger(arm)
    if keyed:
        arm.ridealong.keyframe_insert("stiffness_arms", frame=24)
        arm.ridealong.stiffness_arms = 0.6
        arm.ridealong.keyframe_insert("stiffness_arms", frame=25)
    rider, _s, _e = request.request_of(arm)
    bk.bake(bpy.context.scene, rider)
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    return arm, car, frames, _joints(arm, car, frames)


def test_only_the_settings_the_ticks_read_take_a_keyframe(registered):
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    props = bpy.data.objects["rider"].ridealong
    assert props.keyframe_insert("stiffness_arms", frame=1)
    for name in ("solver_rate", "fabrik_iterations", "body_mass"):
        with pytest.raises(TypeError, match="not animatable"):
            props.keyframe_insert(name, frame=1)


def test_a_keyed_stiffness_acts_from_its_frame_and_keeps_playing_after_the_bake(registered):
    arm, car, frames, got = _bake(keyed=True)
    _arm, _car, _frames, base = _bake(keyed=False)
    i25 = frames.index(25)
    before = np.linalg.norm(got[:i25] - base[:i25], axis=-1).max()
    after = np.linalg.norm(got[i25 + 5 :] - base[i25 + 5 :], axis=-1).max()
    assert before <= 5e-5, f"the frames before the key moved {before * 1000:.3f} mm"
    assert after > 1e-3, f"the stiffer arms change nothing ({after * 1000:.3f} mm)"
    # The keys are in the baked action too, and play there; and again after Revert.
    arm, car, frames, _ = _bake(keyed=True)
    action, slot = keys.assigned(arm)
    assert action.name == "rider_ridealong"
    assert [fc.data_path for fc in keys.fcurves_of(action, slot) if fc.data_path.startswith("ridealong.")] == [
        "ridealong.stiffness_arms"
    ]
    bpy.context.scene.frame_set(30)
    assert abs(arm.ridealong.stiffness_arms - 0.6) < 1e-6
    assert bk.revert(arm)
    bpy.context.scene.frame_set(20)
    assert abs(arm.ridealong.stiffness_arms - 0.08) < 1e-6


def test_the_command_line_bakes_the_keyed_setting_as_the_panel_does(registered, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    arm = bpy.data.objects["rider"]
    _passenger(arm)
    arm.ridealong.keyframe_insert("stiffness_arms", frame=24)
    arm.ridealong.stiffness_arms = 0.6
    arm.ridealong.keyframe_insert("stiffness_arms", frame=25)
    src = str(tmp_path / "keyed.blend")
    bpy.ops.wm.save_as_mainfile(filepath=src)
    rider, _s, _e = request.request_of(arm)
    bk.bake(bpy.context.scene, rider)
    ui = {(fc.data_path, fc.array_index): keys.curve_keys(fc) for fc in keys.fcurves_of(*keys.assigned(arm))}
    out = str(tmp_path / "cli.blend")
    code, _o, err = run_cli(src, "--armature", "rider", "--output", out)
    assert code == 0, err
    bpy.ops.wm.open_mainfile(filepath=out)
    arm = bpy.data.objects["rider"]
    cli = {(fc.data_path, fc.array_index): keys.curve_keys(fc) for fc in keys.fcurves_of(*keys.assigned(arm))}
    assert ui.keys() == cli.keys()
    assert all(np.array_equal(ui[k], cli[k]) for k in ui), "the command line's keys differ from the panel's"


def test_the_preview_shows_a_keyed_setting_as_the_bake_does(registered):
    """A rider with a keyed stiffness: the settings the preview compares do not change as the
    frame does (a keyed setting is read from its curve, not from the frame on screen), so
    scrubbing over the key solves nothing again; the preview shows what the bake writes, and
    not what the same rider without the key gives."""
    from addon.blender import preview
    from addon.blender.operators import _rider_job

    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    scene, arm = bpy.context.scene, bpy.data.objects["rider"]
    bpy.context.view_layer.objects.active = arm
    _passenger(arm)
    frames = list(range(scene.frame_start, scene.frame_end + 1, 4))
    assert bpy.ops.ridealong.preview() == {"FINISHED"}
    while preview.work():
        pass
    plain = _joints(arm, bpy.data.objects["car"], frames)
    preview.disable(arm)
    arm.ridealong.keyframe_insert("stiffness_arms", frame=24)
    arm.ridealong.stiffness_arms = 0.6
    arm.ridealong.keyframe_insert("stiffness_arms", frame=25)
    seen = set()
    for f in (10, 30, 50):
        scene.frame_set(f)
        seen.add(request.to_settings(arm.ridealong))
    assert len(seen) == 1, f"the settings change with the frame on screen: {sorted(s.stiffness_arms for s in seen)}"
    assert bpy.ops.ridealong.preview() == {"FINISHED"}
    p = preview.get(arm)
    while preview.work():
        pass
    assert p.valid()
    shown = _joints(arm, bpy.data.objects["car"], frames)
    assert np.abs(shown - plain).max() > 1e-3, "the preview does not show the keyed stiffness"
    preview.disable(arm)
    bk.bake(scene, [_rider_job(arm)])
    assert np.abs(shown - _joints(arm, bpy.data.objects["car"], frames)).max() <= 1e-5


def test_a_keyed_amount_fades_the_bake_out_to_the_authored_pose(registered):
    """The amount keyed from 1 at frame 35 to 0 at frame 41 of the crash: from frame 41 on, the
    baked rider plays its authored pose (within 0.01 mm), and the keys play after the bake."""
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    scene, arm, car = bpy.context.scene, bpy.data.objects["rider"], bpy.data.objects["car"]
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    authored = _joints(arm, car, frames)
    arm.ridealong.amount = 1.0
    arm.ridealong.keyframe_insert("amount", frame=35)
    arm.ridealong.amount = 0.0
    arm.ridealong.keyframe_insert("amount", frame=41)
    rider, _s, _e = request.request_of(arm)
    bk.bake(scene, rider)
    got = _joints(arm, car, frames)
    i = frames.index(41)
    off = np.linalg.norm(got[i:] - authored[i:], axis=-1).max()
    assert off <= 1e-5, f"at amount 0 a joint is {off * 1000:.3f} mm from the authored pose"
    assert np.linalg.norm(got[: i - 10] - authored[: i - 10], axis=-1).max() > 0.01, "nothing was simulated"


def _contact_off(arm, car, frames, bone):
    """(F,) how far a bone's tail is from where the authored pose puts it in the car's frame."""
    return np.linalg.norm(_tails(arm, car, frames, bone) - _AUTHORED[bone], axis=-1)


def _tails(arm, car, frames, bone, end="tail"):
    """(F, 3) a bone's tail (or head) in the car's frame at each frame."""
    scene = bpy.context.scene
    out = []
    for f in frames:
        scene.frame_set(f)
        m = np.linalg.inv(np.array(car.matrix_world)) @ np.array(arm.matrix_world)
        out.append((m @ np.append(np.array(getattr(arm.pose.bones[bone], end)), 1.0))[:3])
    return np.array(out)


_AUTHORED = {}


def test_a_keyed_hold_lets_the_hand_go_and_grab_the_wheel_again(registered):
    """The crash's driver lets go with the left hand at frame 16 and grabs the wheel again at 31
    (hold_hand_l keyed 1, 0, 0, 1, constant between): before 16 the hand is held, from 31 plus
    hold_blend_time it is held again within 1 mm, the right hand is held throughout, and the
    report says where each hand was held."""
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    scene, arm, car = bpy.context.scene, bpy.data.objects["rider"], bpy.data.objects["car"]
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    hand = "hand.L"
    _AUTHORED[hand] = _tails(arm, car, frames, hand)
    props = arm.ridealong
    for f, v in ((15, 1.0), (16, 0.0), (30, 0.0), (31, 1.0)):
        props.hold_hand_l = v
        props.keyframe_insert("hold_hand_l", frame=f)
    for fc in keys.fcurves_of(*keys.assigned(arm)):
        if fc.data_path == "ridealong.hold_hand_l":
            for k in fc.keyframe_points:
                k.interpolation = "CONSTANT"
    rider, _s, _e = request.request_of(arm)
    (rep,) = bk.bake(scene, rider)
    off = _contact_off(arm, car, frames, hand)
    i16, i31 = frames.index(16), frames.index(31)
    blend = int(np.ceil(props.hold_blend_time * scene.render.fps))
    assert off[:i16].max() <= 1e-3
    assert off[i31 + blend :].max() <= 1e-3, f"not held again: {off[i31 + blend :].max() * 1000:.2f} mm"
    assert off[i16 + 1 : i31].max() > 1e-3, "the free hand stays on the wheel"
    held = rep.holds["hand.L"]
    assert held[0] == [frames[0], 15] and 31 <= held[1][0] <= 31 + blend and held[1][1] == frames[-1]
    assert rep.holds["hand.R"] == [[frames[0], frames[-1]]]
    assert not [w for w in rep.warnings if "let go" in w], rep.warnings


@pytest.mark.parametrize("sample", ["car_crash", "city_braking", "rigify_driver"])
def test_the_upper_body_only_on_the_samples(registered, sample):
    """amount_legs 0 (simulate the upper body only) on the seated samples: no hand or foot lets
    go, the knees stay nearer their authored place than with the whole body simulated, and the
    head still moves."""
    import json

    with open(f"{ROOT}/blend_samples/samples.json") as fh:
        shot = json.load(fh)[sample]["shots"][0]

    def bake(amount_legs):
        bpy.ops.wm.open_mainfile(filepath=f"{ROOT}/blend_samples/{sample}.blend")
        scene, arm = bpy.context.scene, bpy.data.objects[shot["armature"]]
        car = bpy.data.objects[shot["vehicle"]]
        frames = list(range(scene.frame_start, scene.frame_end + 1, 2))
        properties.set_from_settings(arm.ridealong, preset(shot["preset"], amount_legs=amount_legs))
        rider, _s, _e = request.request_of(arm)
        (rep,) = bk.bake(scene, rider)
        bones = {r: rep.roles[r][0] for r in ("shin.L", "shin.R", "head")}
        got = {r: _heads(arm, car, frames, b) for r, b in bones.items()}
        assert bk.revert(arm)
        before = {r: _heads(arm, car, frames, b) for r, b in bones.items()}
        return rep, {r: np.linalg.norm(got[r] - before[r], axis=-1).max() for r in bones}

    full_rep, full = bake(1.0)
    rep, upper = bake(0.0)
    assert not [w for w in rep.warnings if "let go" in w], rep.warnings
    for knee in ("shin.L", "shin.R"):
        assert upper[knee] < full[knee], f"{knee}: {upper[knee] * 1000:.2f} mm against {full[knee] * 1000:.2f} mm"
    assert upper["head"] > 0.5 * full["head"] > 1e-3, "the upper body does not move"


def _heads(arm, car, frames, bone):
    return _tails(arm, car, frames, bone, "head")


@pytest.mark.parametrize("name, first, last", [("hold_hand_l", 1.0, 0.0), ("stiffness_arms", 0.08, 0.3)])
def test_a_loop_whose_keys_do_not_repeat_is_refused_naming_the_setting(registered, tmp_path, name, first, last):
    """The driving loop with a setting keyed to change over the cycle: the command line refuses
    the loop in one line that names the setting, exits 2 and writes nothing."""
    import os

    bpy.ops.wm.open_mainfile(filepath=f"{ROOT}/blend_samples/rough_road_loop.blend")
    scene, arm = bpy.context.scene, bpy.data.objects["rider"]
    setattr(arm.ridealong, name, first)
    arm.ridealong.keyframe_insert(name, frame=scene.frame_start)
    setattr(arm.ridealong, name, last)
    arm.ridealong.keyframe_insert(name, frame=(scene.frame_start + scene.frame_end) // 2)
    src, out = str(tmp_path / "keyed_loop.blend"), str(tmp_path / "out.blend")
    bpy.ops.wm.save_as_mainfile(filepath=src)
    code, _o, err = run_cli(src, "--armature", "rider", "--loop", "--output", out)
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and name in lines[0], err
    assert not os.path.exists(out)


def test_the_lean_cap_is_keyed_through_its_angle_field(registered):
    """The lean cap shows in the panel as an angle (a proxy of balance_max_lean, in degrees):
    keyed there (I over the field keys the proxy, in radians), the bake reads the setting from
    that curve at every frame, as it does when balance_max_lean itself is keyed."""
    import math

    from addon.solver import preset

    def bake(path, scale):
        bpy.ops.wm.open_mainfile(filepath=f"{ROOT}/blend_samples/slopes.blend")
        arm = bpy.data.objects["rider"]
        properties.set_from_settings(arm.ridealong, preset("truck_bed_standing"))
        for frame, value in ((1, 10.0), (60, 2.0)):
            setattr(arm.ridealong, path, value * scale)
            assert arm.ridealong.keyframe_insert(path, frame=frame)
        rider, _s, _e = request.request_of(arm)
        assert abs(rider.settings.balance_max_lean - 10.0) < 1e-4
        bk.bake(bpy.context.scene, rider)
        return _joints(arm, bpy.data.objects["flatbed"], range(1, 120, 7))

    proxy = bake("balance_max_lean_angle", math.pi / 180.0)
    degrees = bake("balance_max_lean", 1.0)
    # Within 0.05 mm (as a change's frames before it): the proxy's keys are radians in single
    # precision, the setting's degrees.
    assert np.abs(proxy - degrees).max() <= 5e-5
    bpy.ops.wm.open_mainfile(filepath=f"{ROOT}/blend_samples/slopes.blend")
    arm = bpy.data.objects["rider"]
    properties.set_from_settings(arm.ridealong, preset("truck_bed_standing"))
    rider, _s, _e = request.request_of(arm)
    bk.bake(bpy.context.scene, rider)
    plain = _joints(arm, bpy.data.objects["flatbed"], range(1, 120, 7))
    assert np.abs(proxy - plain).max() > 1e-3, "the keyed lean cap changes nothing"
