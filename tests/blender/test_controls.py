"""A bake onto the animator's controls (issue 44, in part): a Rigify rider and a game rig whose
DEF- bones copy CTRL- bones are keyed on their controls, nothing is muted, the deform bones go
where a bake onto them puts them, and the rig stays live: an edit of the torso after the bake
moves the body whole."""

from dataclasses import replace

import bpy
import numpy as np
import pytest

from addon.blender import bake as bk
from addon.blender import keys, properties, request
from addon.solver import Settings, preset

from .conftest import ROOT
from .test_rigify import _game_rig_shot

SAMPLE = f"{ROOT}/blend_samples/rigify_driver.blend"
MECHANISM = ("DEF-", "ORG-", "MCH-")


def _deform_joints(arm, frames):
    """(F, D, 2, 3) every deform bone's head and tail, armature space, as Blender plays it."""
    scene = bpy.context.scene
    deform = [b.name for b in arm.data.bones if b.use_deform]
    out = []
    for f in frames:
        scene.frame_set(f)
        out.append([[np.array(arm.pose.bones[n].head), np.array(arm.pose.bones[n].tail)] for n in deform])
    return np.array(out)


def _keyed_bones(arm):
    action, slot = keys.assigned(arm)
    return {fc.data_path.split('"')[1] for fc in keys.fcurves_of(action, slot) if fc.data_path.startswith("pose.bones")}


def _muted(arm):
    return [(pb.name, c.name) for pb in arm.pose.bones for c in pb.constraints if c.mute]


def _bake(path, onto, settings=None):
    bpy.ops.wm.open_mainfile(filepath=path)
    arm = bpy.data.objects["rider"]
    if settings is not None:
        properties.set_from_settings(arm.ridealong, settings)
    rider, _s, _e = request.request_of(arm)
    muted_before = _muted(arm)
    (rep,) = bk.bake(bpy.context.scene, replace(rider, onto=onto))
    return arm, rep, muted_before


@pytest.mark.parametrize("kind", ["car_driver", "car_passenger"])
def test_a_rigify_rider_bakes_onto_its_controls_by_default(registered, kind):
    """The Rigify driver (hands on the wheel) and the same shot as a passenger (hands free): by
    default the keys go onto the controls (the report says so and why), no constraint is muted,
    no DEF-, ORG- or MCH- bone is keyed, and every deform bone's head and tail is within 2 mm of
    where a bake onto the deform bones puts it, at every frame."""
    scene_frames = None
    arm, deform_rep, _m = _bake(SAMPLE, "deform", preset(kind))
    scene = bpy.context.scene
    scene_frames = list(range(scene.frame_start, scene.frame_end + 1))
    want = _deform_joints(arm, scene_frames)
    assert deform_rep.onto == "deform" and deform_rep.muted
    arm, rep, muted_before = _bake(SAMPLE, None, preset(kind))
    assert rep.onto == "controls" and "Rigify" in rep.onto_why, (rep.onto, rep.onto_why)
    assert not rep.muted and _muted(arm) == muted_before
    keyed = _keyed_bones(arm)
    assert keyed and not [b for b in keyed if b.startswith(MECHANISM)], sorted(keyed)
    got = _deform_joints(arm, scene_frames)
    off = np.linalg.norm(got - want, axis=-1).max()
    assert off <= 2e-3, f"a deform joint is {off * 1000:.2f} mm from the deform bake"
    assert rep.controls_error_mm is not None and rep.controls_error_mm <= 2.0


def test_the_rig_stays_live_after_a_bake_onto_the_controls(registered):
    """After the bake, the torso control raised 10 cm at every frame (its keys in the baked
    action edited, as an animator does): the pelvis goes up 10 cm, and every joint keeps its
    place on the bone it hangs from within 2 mm (the body does not tear)."""
    arm, rep, _m = _bake(SAMPLE, "controls")
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1, 4))
    from scripts.controls_table import _joints_on_parents

    def measure():
        return _joints_on_parents(arm, frames)

    before = measure()
    action, slot = keys.assigned(arm)
    torso = [fc for fc in keys.fcurves_of(action, slot) if fc.data_path == 'pose.bones["torso"].location']
    assert torso, "the torso's keys are not in the baked action"
    # The torso's up axis in its own space: the rest Y of Rigify's torso points up.
    rest = np.array(arm.data.bones["torso"].matrix_local)[:3, :3]
    up = rest.T @ np.array([0.0, 0.0, 1.0])
    for fc in torso:
        for k in fc.keyframe_points:
            k.co[1] += 0.1 * up[fc.array_index]
            k.handle_left[1] += 0.1 * up[fc.array_index]
            k.handle_right[1] += 0.1 * up[fc.array_index]
        fc.update()
    after = measure()
    rise = after[:, 0, 2] - before[:, 0, 2]
    assert np.all(np.abs(rise - 0.1) <= 0.01), f"the pelvis rises {rise.min() * 100:.1f} to {rise.max() * 100:.1f} cm"
    tear = np.linalg.norm(after[:, 1:] - before[:, 1:], axis=-1).max()
    assert tear <= 2e-3, f"a joint leaves the bone it hangs from by {tear * 1000:.2f} mm"


def test_a_game_rig_bakes_onto_its_ctrl_bones(registered, tmp_path):
    """A game rig whose DEF- bones copy CTRL- bones in FK (its action keys the CTRL- bones): by
    default onto the CTRL- bones, nothing muted, no DEF- bone keyed, the deform bones within
    2 mm of a bake onto them."""
    path = str(tmp_path / "game.blend")
    rig, car = _game_rig_shot(path)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1, 2))
    (deform,) = bk.bake(scene, [bk.Rider(rig, car, Settings(), onto="deform")])
    want = _deform_joints(rig, frames)
    assert bk.revert(rig)
    muted = _muted(rig)
    (rep,) = bk.bake(scene, [bk.Rider(rig, car, Settings())])
    assert rep.onto == "controls" and "keys" in rep.onto_why, rep.onto_why
    assert not rep.muted and _muted(rig) == muted
    keyed = _keyed_bones(rig)
    assert keyed and all(b.startswith("CTRL-") for b in keyed), sorted(keyed)
    off = np.linalg.norm(_deform_joints(rig, frames) - want, axis=-1).max()
    assert off <= 2e-3, f"a deform joint is {off * 1000:.2f} mm from the deform bake"


def test_a_deform_bone_no_control_reaches_is_refused_by_name(registered, tmp_path):
    """A control the plan cannot invert (a Damped Track on it): the bake onto the controls, asked
    for or chosen by default, is refused naming the deform bone and the constraint, and the scene
    is left as it was; --onto deform still bakes it."""
    path = str(tmp_path / "game.blend")
    rig, car = _game_rig_shot(path)
    c = rig.pose.bones["CTRL-spine.002"].constraints.new("DAMPED_TRACK")
    c.target, c.subtarget = rig, "CTRL-spine.003"
    action = keys.assigned(rig)[0]
    for onto in (None, "controls"):
        with pytest.raises(bk.BakeError, match=r"DEF-spine\.002.*damped_track") as e:
            bk.bake(bpy.context.scene, [bk.Rider(rig, car, Settings(), onto=onto)])
        assert "--onto deform" in str(e.value)
        assert keys.assigned(rig)[0] == action and not _muted(rig)
    (rep,) = bk.bake(bpy.context.scene, [bk.Rider(rig, car, Settings(), onto="deform")])
    assert rep.onto == "deform"


def test_a_rig_the_frame_does_not_move_is_solved_on_the_rig_itself(registered, tmp_path, monkeypatch):
    """The solve writes the controls on the rig's evaluated copy and evaluates the frame again,
    which moves only what the frame moves. A game rig with no animation and no parent (nothing
    the frame moves) does not follow that way: the solve goes on with the rig itself, and the
    deform bones still go where a bake onto them puts them."""
    from addon.blender import controls

    path = str(tmp_path / "game.blend")
    rig, car = _game_rig_shot(path)
    rig.animation_data.action = None
    world = rig.matrix_world.copy()
    rig.parent = None
    rig.matrix_world = world
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1, 3))
    bk.bake(scene, [bk.Rider(rig, car, Settings(), onto="deform")])
    want = _deform_joints(rig, frames)
    assert bk.revert(rig)
    switched = []
    whole = controls._Rig.whole
    monkeypatch.setattr(controls._Rig, "whole", lambda self: (switched.append(1), whole(self))[1])
    (rep,) = bk.bake(scene, [bk.Rider(rig, car, Settings(), onto="controls")])
    assert switched, "the frame moved the rig after all: this test no longer reaches the whole-rig solve"
    assert rep.onto == "controls" and not _muted(rig)
    off = np.linalg.norm(_deform_joints(rig, frames) - want, axis=-1).max()
    assert off <= 2e-3, f"a deform joint is {off * 1000:.2f} mm from the deform bake"


def test_a_bake_refused_after_the_solve_leaves_the_rig_as_it_was(registered, monkeypatch):
    """A bake onto the controls refused once they are solved (their deform bones too far from
    the simulation; here every bake, the limit set to nothing): the rig evaluates as before at
    every frame, its constraints and the authored action's curves as they were (the solve held
    their animation on Blender's evaluated copy, never on the file's)."""
    from addon.blender import controls

    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    arm = bpy.data.objects["rider"]
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1, 4))
    before = _deform_joints(arm, frames)
    action = keys.assigned(arm)[0]
    curves = [(fc.data_path, fc.array_index, fc.mute) for fc in keys.fcurves_of(action)]
    muted = _muted(arm)
    frame = scene.frame_current
    monkeypatch.setattr(controls, "LIMIT", 0.0)
    rider, _s, _e = request.request_of(arm)
    with pytest.raises(bk.BakeError, match="do not put the deform bones"):
        bk.bake(scene, replace(rider, onto="controls"))
    assert scene.frame_current == frame
    assert keys.assigned(arm)[0] == action and _muted(arm) == muted
    assert [(fc.data_path, fc.array_index, fc.mute) for fc in keys.fcurves_of(action)] == curves
    ev = keys.assigned(arm.evaluated_get(bpy.context.evaluated_depsgraph_get()))[0]
    assert not any(fc.mute for fc in keys.fcurves_of(ev)), "a curve is left muted on the evaluated copy"
    off = np.abs(_deform_joints(arm, frames) - before).max()
    assert off < 1e-6, f"after the refused bake a deform joint is {off * 1000:.4f} mm off"


def _key_count(arm, layer=False):
    """The keys of the bake: its action's, or its layer strip's (as Layer)."""
    if layer:
        (strip,) = [s for t in arm.animation_data.nla_tracks if t.name == "Ridealong layer" for s in t.strips]
        action, slot = strip.action, getattr(strip, "action_slot", None)
    else:
        action, slot = keys.assigned(arm)
    return sum(len(fc.keyframe_points) for fc in keys.fcurves_of(action, slot) if fc.data_path.startswith("pose.bones"))


@pytest.mark.parametrize("amount", [0.0, 0.5])
def test_amount_works_onto_the_controls(registered, amount):
    """Amount onto the controls: the deform bones go where the same Amount onto them puts them
    (within 2 mm at every frame), and at 0 where the authored animation has them."""
    frames = list(range(1, 134, 3))
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    authored = _deform_joints(bpy.data.objects["rider"], frames)
    settings = replace(preset("car_driver"), amount=amount)
    arm, _rep, _m = _bake(SAMPLE, "deform", settings)
    want = _deform_joints(arm, frames)
    arm, rep, _m = _bake(SAMPLE, "controls", settings)
    assert rep.onto == "controls"
    got = _deform_joints(arm, frames)
    off = np.linalg.norm(got - want, axis=-1).max()
    assert off <= 2e-3, f"a deform joint is {off * 1000:.2f} mm from the deform bake at amount {amount}"
    moved = np.linalg.norm(got - authored, axis=-1).max()
    if amount == 0.0:
        assert moved <= 2e-3, f"at amount 0 a deform joint is {moved * 1000:.2f} mm from the authored pose"
    else:
        assert moved > 5e-3, f"at amount {amount} the ride moves no deform joint 5 mm ({moved * 1000:.2f})"


def test_a_loop_onto_the_controls_closes_its_cycle(registered):
    """Loop onto the controls (the car on a repeating rough road): every control's curve ends on
    its first key again, so the cycle closes on the controls too (not only on the deform
    bones), and the deform bones go where a loop onto them puts them, within 2 mm."""
    from devkit import demo_scene

    def bake(onto):
        bpy.ops.wm.open_mainfile(filepath=SAMPLE)
        arm, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
        demo_scene.rough_road_cycle(car, scene.render.fps, 1, 48)
        (rep,) = bk.bake(scene, replace(request.request_of(arm)[0], onto=onto, loop=True), 1, 48)
        return arm, rep

    frames = list(range(1, 50))
    arm, _rep = bake("deform")
    want = _deform_joints(arm, frames)
    arm, rep = bake("controls")
    assert rep.onto == "controls"
    action, slot = keys.assigned(arm)
    seams = []
    for fc in keys.fcurves_of(action, slot):
        k = keys.curve_keys(fc)
        if fc.data_path.startswith("pose.bones") and len(k) > 1:
            assert k[-1, 0] == 49, (fc.data_path, k[-1])
            seams.append(abs(float(k[-1, 1] - k[0, 1])))
    assert seams and max(seams) < 1e-6, f"a control's curve does not close its cycle: {max(seams):.2e}"
    got = _deform_joints(arm, frames)
    off = np.linalg.norm(got - want, axis=-1).max()
    assert off <= 2e-3, f"a deform joint is {off * 1000:.2f} mm from the loop onto the deform bones"
    assert np.linalg.norm(got[-1] - got[0], axis=-1).max() < 1e-4, "the deform bones do not close the cycle"


@pytest.mark.parametrize("layer", [False, True], ids=["action", "layer"])
def test_reduce_keys_works_onto_the_controls(registered, layer):
    """Reduce Keys onto the controls (0.5 degrees), as an action and as a layer: the driver's
    controls keep far fewer keys than a key per frame, the report has no warning of it, and the
    hands, feet and pelvis (the deform bones of the contacts) stay within 0.5 mm of where the
    dense keys put them, as Blender plays the reduced keys (the rig's own evaluation checks them;
    keys are added where they are not)."""
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    arm = bpy.data.objects["rider"]
    rider, _s, _e = request.request_of(arm)
    bk.bake(bpy.context.scene, replace(rider, onto="controls", layer=layer))
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    contacts = [f"DEF-{b}" for b in ("hand.L", "hand.R", "foot.L", "foot.R", "spine")]
    names = [b.name for b in arm.data.bones if b.use_deform]
    index = [names.index(c) for c in contacts]
    want, dense_keys = _deform_joints(arm, frames), _key_count(arm, layer)
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    arm = bpy.data.objects["rider"]
    rider, _s, _e = request.request_of(arm)
    (rep,) = bk.bake(bpy.context.scene, replace(rider, onto="controls", reduce=0.5, layer=layer))
    assert rep.onto == "controls" and not [w for w in rep.warnings if "Reduce" in w], rep.warnings
    got, reduced_keys = _deform_joints(arm, frames), _key_count(arm, layer)
    assert reduced_keys <= 0.5 * dense_keys, f"{reduced_keys} keys against {dense_keys} dense"
    held = np.linalg.norm(got[:, index, 0] - want[:, index, 0], axis=-1).max()
    assert held <= 0.5e-3 + 1e-6, f"a contact is {held * 1000:.3f} mm from the dense keys'"


def test_two_rigify_riders_bake_onto_their_controls_in_one_sweep(registered):
    """A second Rigify rider (the driver duplicated as Blender duplicates it, its constraints
    retargeted to its own bones, moved 0.5 m aside), baked as a passenger in one sweep with the
    driver: each is keyed on its own controls, nothing muted, and each one's deform bones go
    where a bake of it alone puts them (within 2 mm at every frame)."""

    def scene_with_two():
        bpy.ops.wm.open_mainfile(filepath=SAMPLE)
        arm = bpy.data.objects["rider"]
        bpy.ops.object.select_all(action="DESELECT")
        arm.select_set(True)
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.duplicate()
        other = bpy.context.view_layer.objects.active
        assert other is not arm and other.type == "ARMATURE"
        other.name = "second"
        other.location.x += 0.5
        return arm, other

    def riders(arm, other):
        first, _s, _e = request.request_of(arm)
        second, _s, _e = request.request_of(other)
        return replace(first, onto="controls"), replace(second, onto="controls", settings=preset("car_passenger"))

    frames = None
    alone = {}
    for name in ("rider", "second"):
        arm, other = scene_with_two()
        scene = bpy.context.scene
        frames = list(range(scene.frame_start, scene.frame_end + 1))
        first, second = riders(arm, other)
        (rep,) = bk.bake(scene, first if name == "rider" else second)
        alone[name] = _deform_joints(bpy.data.objects[name], frames)
    arm, other = scene_with_two()
    muted_before = _muted(arm) + _muted(other)
    reps = bk.bake(bpy.context.scene, list(riders(arm, other)))
    assert [r.onto for r in reps] == ["controls", "controls"] and not any(r.muted for r in reps)
    assert _muted(arm) + _muted(other) == muted_before
    for a in (arm, other):
        keyed = _keyed_bones(a)
        assert keyed and not [b for b in keyed if b.startswith(MECHANISM)], (a.name, sorted(keyed))
        off = np.linalg.norm(_deform_joints(a, frames) - alone[a.name], axis=-1).max()
        assert off <= 2e-3, f"{a.name}: a deform joint is {off * 1000:.2f} mm from its bake alone"


def _tweak_offsets(arm, names, frames):
    """{bone: the largest distance its local basis moves it from its rest, armature units}."""
    scene, out = bpy.context.scene, dict.fromkeys(names, 0.0)
    for f in frames:
        scene.frame_set(f)
        for n in names:
            out[n] = max(out[n], float(np.linalg.norm(np.array(arm.pose.bones[n].matrix_basis)[:3, 3])))
    return out


def _switch_to_fk(arm, switch):
    """Rigify's IK/FK switch of a limb set to FK, as the panel's slider does (the rig's drivers
    read it once the armature is tagged)."""
    arm.pose.bones[switch]["IK_FK"] = 1.0
    arm.update_tag()
    bpy.context.view_layer.update()


def _deform_then_controls(opened):
    """A shot (opened() -> (armature, Rider), the file opened afresh) baked onto its deform bones
    and then, opened again, onto its controls: (the deform bake's deform joints, the frames, the
    armature baked onto its controls, its report)."""
    arm, rider = opened()
    bk.bake(bpy.context.scene, replace(rider, onto="deform"))
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    want = _deform_joints(arm, frames)
    arm, rider = opened()
    (rep,) = bk.bake(bpy.context.scene, replace(rider, onto="controls"))
    return want, frames, arm, rep


def _authored_curves(arm, bones):
    action, slot = keys.assigned(arm)
    return {
        (fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points]
        for fc in keys.fcurves_of(action, slot)
        if fc.data_path.split('"')[1] in bones
    }


@pytest.mark.parametrize(
    "left, kind", [("IK", "car_driver"), ("FK", "car_driver"), ("IK", "car_passenger")], ids=["ik", "fk_left", "free"]
)
def test_each_limb_is_keyed_on_the_controls_of_its_mode(registered, left, kind):
    """The Rigify rider's limbs, each in the mode its IK_FK switch says (the left arm switched to
    FK, or left in IK):
    - a limb in IK whose hand or foot is held keeps its IK control as the animator keyed it (on
      the wheel, the pedal), and takes the simulated elbow or knee on its IK chain's rotation
      control (upper_arm_ik, thigh_ik: pole_vector is off), its elbow tweak within 3 mm of rest
      (5.0 before, when the tweak carried the elbow);
    - a free hand in IK (the passenger) is keyed on its IK control where the simulated hand goes,
      its hand tweak within 1 mm of rest (23 mm before, when the tweak carried the swing);
    - the arm in FK is keyed on its FK controls, its tweaks within 1 mm of rest (33 and 44 mm
      before, when its FK controls stayed as authored and the tweaks carried the whole swing).
    The deform bones go where a bake onto them puts them (within 2 mm)."""

    def opened():
        bpy.ops.wm.open_mainfile(filepath=SAMPLE)
        arm = bpy.data.objects["rider"]
        properties.set_from_settings(arm.ridealong, preset(kind))
        if left == "FK":
            _switch_to_fk(arm, "upper_arm_parent.L")
        rider, _s, _e = request.request_of(arm)
        return arm, rider

    hands, feet = ["hand_ik.L", "hand_ik.R"], ["foot_ik.L", "foot_ik.R"]
    authored = _authored_curves(opened()[0], hands + feet)
    want, frames, arm, rep = _deform_then_controls(opened)
    assert rep.onto == "controls" and not rep.muted
    keyed = _keyed_bones(arm)
    ik_chain = {"upper_arm_ik.R", "thigh_ik.L", "thigh_ik.R"} | ({"upper_arm_ik.L"} if left == "IK" else set())
    assert ik_chain <= keyed, sorted(ik_chain - keyed)
    if left == "FK":
        fk = {"upper_arm_fk.L", "forearm_fk.L", "hand_fk.L"}
        assert fk <= keyed, sorted(fk - keyed)
        tweaks = _tweak_offsets(arm, ["upper_arm_tweak.L", "forearm_tweak.L", "hand_tweak.L"], frames)
        assert max(tweaks.values()) <= 1e-3, tweaks
    now = _authored_curves(arm, hands + feet)
    held = feet + (hands if kind == "car_driver" else [])
    if left == "FK":
        held.remove("hand_ik.L")  # the FK arm's IK control does nothing
    for k, v in authored.items():
        if k[0].split('"')[1] in held:
            assert now[k] == v, f"a held IK control's keys changed: {k}"
    if kind == "car_passenger":
        for h in hands:
            moved = [k for k in authored if k[0].split('"')[1] == h and now[k] != authored[k]]
            assert moved, f"the free hand's IK control {h} is not keyed where the hand goes"
        tweaks = _tweak_offsets(arm, ["hand_tweak.L", "hand_tweak.R"], frames)
        assert max(tweaks.values()) <= 1e-3, tweaks
    elbows = _tweak_offsets(arm, ["forearm_tweak.R"] + (["forearm_tweak.L"] if left == "IK" else []), frames)
    assert max(elbows.values()) <= 3e-3, elbows
    names = [b.name for b in arm.data.bones if b.use_deform]
    d = np.linalg.norm(_deform_joints(arm, frames) - want, axis=-1)
    f, j, _e = np.unravel_index(np.argmax(d), d.shape)
    assert d.max() <= 2e-3, f"{names[j]} at frame {frames[f]} is {d.max() * 1000:.2f} mm from the deform bake"


def test_a_limb_with_its_pole_on_takes_its_elbow_or_knee_on_its_pole(registered):
    """With Rigify's pole_vector on for all four limbs, the elbows and knees go onto the IK
    poles (upper_arm_ik_target, thigh_ik_target, keyed), the IK chains' rotation controls are not
    keyed (the pole decides the plane), and the deform bones go where a bake onto them puts them
    (within 2 mm)."""

    def opened():
        bpy.ops.wm.open_mainfile(filepath=SAMPLE)
        arm = bpy.data.objects["rider"]
        for side in "LR":
            for limb in ("upper_arm", "thigh"):
                arm.pose.bones[f"{limb}_parent.{side}"]["pole_vector"] = True
        arm.update_tag()
        bpy.context.view_layer.update()
        rider, _s, _e = request.request_of(arm)
        return arm, rider

    want, frames, arm, rep = _deform_then_controls(opened)
    keyed = _keyed_bones(arm)
    poles = {f"{limb}_ik_target.{side}" for limb in ("upper_arm", "thigh") for side in "LR"}
    chains = {f"{limb}_ik.{side}" for limb in ("upper_arm", "thigh") for side in "LR"}
    assert poles <= keyed and not chains & keyed, (sorted(poles - keyed), sorted(chains & keyed))
    off = np.linalg.norm(_deform_joints(arm, frames) - want, axis=-1).max()
    assert rep.onto == "controls" and off <= 2e-3, f"a deform joint is {off * 1000:.2f} mm from the deform bake"
