"""Mapping humanoids by their names, tree and rest pose (issue 12): naming schemes written here
from the public conventions of Daz Genesis 8, Character Creator, VRM/VRoid, Unity's humanoid,
MakeHuman/MPFB, plain English with several side spellings, Unreal, Mixamo with and without its
prefix, CMU BVH and Rigify deform bones, each with twist and helper bones mixed in. Every
expected role must land on its bone, no other bone may get a role, and a braking bake must
keep the hands and feet on their contacts."""

import json
import os

import bpy
import numpy as np
import pytest

from addon.blender import bake as bk
from addon.blender import keys, rig_mapping
from addon.solver import preset
from devkit import demo_scene

from .conftest import md5, run_cli
from .helpers import action_keys, build_armature

# The seated rider's joints (armature space: it faces -Y, +X is its left), metres.
PELVIS = ((0, 0.05, 0.55), (0, 0.04, 0.68))
SPINE_TOP, NECK_TOP, HEAD_TOP = (0, 0.06, 1.08), (0, 0.035, 1.22), (0, 0.03, 1.42)
ARM = [
    (0.02, 0.02, 1.04),
    (0.17, 0.05, 1.05),
    (0.19, 0.05, 1.03),
    (0.25, -0.16, 0.86),
    (0.22, -0.42, 0.96),
    (0.21, -0.50, 0.98),
]  # clavicle head, tail; upper arm head, elbow, wrist, hand tip
LEG = [(0.10, 0.05, 0.53), (0.12, -0.38, 0.56), (0.12, -0.47, 0.13), (0.12, -0.60, 0.07), (0.12, -0.67, 0.07)]


def _lerp(a, b, t):
    return tuple(float(x) for x in np.add(a, np.multiply(t, np.subtract(b, a))))


def _mirror(p, side):
    return p if side == "L" else (-p[0],) + tuple(p[1:])


def skeleton(s):
    """Bones (name, parent, head, tail, role) of the scheme s: a dict of slot -> name, where
    '{L}' '{l}' '{Left}' stand for the side. Optional slots add the bones other rigs have."""
    bones = []

    def add(name, parent, head, tail, role=""):
        bones.append((name, parent, tuple(map(float, head)), tuple(map(float, tail)), role))
        return name

    root = add(s["root"], None, (0, 0.3, 0), (0, 0.3, 0.2)) if "root" in s else None
    pelvis = add(s["pelvis"], root, *PELVIS, "pelvis")
    legs_parent = add(s["pelvis_extra"], pelvis, PELVIS[0], _lerp(*PELVIS, -0.5)) if "pelvis_extra" in s else pelvis
    # The spine and the neck, split evenly.
    spine = s["spine"]
    pts = [_lerp(PELVIS[1], SPINE_TOP, k / len(spine)) for k in range(len(spine) + 1)]
    parent = pelvis
    for k, n in enumerate(spine):
        parent = add(n, parent, pts[k], pts[k + 1], "spine")
    chest = parent
    neck = s.get("neck", [])
    pts = [_lerp(SPINE_TOP, NECK_TOP, k / max(len(neck), 1)) for k in range(len(neck) + 1)]
    for k, n in enumerate(neck):
        parent = add(n, parent, pts[k], pts[k + 1], "neck")
    head = add(s["head"], parent, NECK_TOP if neck else SPINE_TOP, HEAD_TOP, "head")
    if "head_end" in s:
        add(s["head_end"], head, HEAD_TOP, _lerp(NECK_TOP, HEAD_TOP, 1.2))
    for extra in s.get("head_extras", []):
        for side in "LR":
            add(_sided(extra, side), head, _mirror((0.03, -0.08, 1.32), side), _mirror((0.03, -0.1, 1.32), side))
    for side in "LR":
        m = lambda p: _mirror(p, side)  # noqa: E731
        n = lambda key: _sided(s[key], side)  # noqa: E731
        # Arm.
        parent = chest
        if "clavicle" in s:
            clav_tail = ARM[1] if "shoulder2" not in s else _lerp(ARM[0], ARM[1], 0.6)
            parent = add(n("clavicle"), parent, m(ARM[0]), m(clav_tail), "clavicle." + side)
            if "shoulder2" in s:
                parent = add(n("shoulder2"), parent, m(clav_tail), m(ARM[1]), "clavicle." + side)
        elbow_mid = _lerp(ARM[2], ARM[3], 0.5)
        if "upper_arm_twist" in s:
            upper = add(n("upper_arm"), parent, m(ARM[2]), m(elbow_mid), "upper_arm." + side)
            upper = add(n("upper_arm_twist"), upper, m(elbow_mid), m(ARM[3]), "upper_arm." + side)
        else:
            upper = add(n("upper_arm"), parent, m(ARM[2]), m(ARM[3]), "upper_arm." + side)
        wrist_mid = _lerp(ARM[3], ARM[4], 0.5)
        if "forearm_twist" in s:
            fore = add(n("forearm"), upper, m(ARM[3]), m(wrist_mid), "forearm." + side)
            fore = add(n("forearm_twist"), fore, m(wrist_mid), m(ARM[4]), "forearm." + side)
        else:
            fore = add(n("forearm"), upper, m(ARM[3]), m(ARM[4]), "forearm." + side)
        hand = add(n("hand"), fore, m(ARM[4]), m(ARM[5]), "hand." + side)
        for k, finger in enumerate(s.get("fingers", [])):
            f0 = _lerp(ARM[4], ARM[5], 1.0)
            add(_sided(finger, side), hand, m(f0), m(_lerp(f0, (0.21 - 0.01 * k, -0.55, 0.97), 1.0)))
        for key, bone, a, b in (
            ("upper_twist_leaf", upper, ARM[2], ARM[3]),
            ("forearm_twist_leaf", fore, ARM[3], ARM[4]),
        ):
            if key in s:
                add(n(key), bone, m(_lerp(a, b, 0.5)), m(_lerp(a, b, 0.7)))
        # Leg.
        parent = legs_parent
        if "hip" in s:
            parent = add(n("hip"), parent, m((0.0, 0.05, 0.53)), m(LEG[0]))
        knee_mid = _lerp(LEG[0], LEG[1], 0.5)
        if "thigh_twist" in s:
            thigh = add(n("thigh"), parent, m(LEG[0]), m(knee_mid), "thigh." + side)
            thigh = add(n("thigh_twist"), thigh, m(knee_mid), m(LEG[1]), "thigh." + side)
        else:
            thigh = add(n("thigh"), parent, m(LEG[0]), m(LEG[1]), "thigh." + side)
        ankle_mid = _lerp(LEG[1], LEG[2], 0.5)
        if "shin_twist" in s:
            shin = add(n("shin"), thigh, m(LEG[1]), m(ankle_mid), "shin." + side)
            shin = add(n("shin_twist"), shin, m(ankle_mid), m(LEG[2]), "shin." + side)
        else:
            shin = add(n("shin"), thigh, m(LEG[1]), m(LEG[2]), "shin." + side)
        foot = add(n("foot"), shin, m(LEG[2]), m(LEG[3]), "foot." + side)
        if "toe" in s:
            parent = foot
            if "metatarsal" in s:
                parent = add(n("metatarsal"), foot, m(LEG[3]), m(_lerp(LEG[3], LEG[4], 0.5)), "toe." + side)
                add(n("toe"), parent, m(_lerp(LEG[3], LEG[4], 0.5)), m(LEG[4]), "toe." + side)
            else:
                add(n("toe"), foot, m(LEG[3]), m(LEG[4]), "toe." + side)
        for key, bone, a, b in (("thigh_twist_leaf", thigh, LEG[0], LEG[1]), ("shin_twist_leaf", shin, LEG[1], LEG[2])):
            if key in s:
                add(n(key), bone, m(_lerp(a, b, 0.5)), m(_lerp(a, b, 0.7)))
        for ik in s.get("ik", []):
            add(_sided(ik, side), root or pelvis, m(LEG[3]), m(_lerp(LEG[3], (0.12, -0.6, 0.3), 1.0)))
    return bones


def _sided(name, side):
    left = side == "L"
    return name.replace("{L}", side).replace("{l}", side.lower()).replace("{Left}", "Left" if left else "Right")


SCHEMES = {
    "daz_genesis8": dict(
        pelvis="hip",
        pelvis_extra="pelvis",
        thigh="{l}ThighBend",
        thigh_twist="{l}ThighTwist",
        shin="{l}Shin",
        foot="{l}Foot",
        metatarsal="{l}Metatarsals",
        toe="{l}Toe",
        spine=["abdomenLower", "abdomenUpper", "chestLower", "chestUpper"],
        neck=["neckLower", "neckUpper"],
        head="head",
        clavicle="{l}Collar",
        upper_arm="{l}ShldrBend",
        upper_arm_twist="{l}ShldrTwist",
        forearm="{l}ForearmBend",
        forearm_twist="{l}ForearmTwist",
        hand="{l}Hand",
        fingers=["{l}Index1", "{l}Thumb1"],
        head_extras=["{l}Eye"],
    ),
    "character_creator": dict(
        root="CC_Base_BoneRoot",
        pelvis="CC_Base_Hip",
        pelvis_extra="CC_Base_Pelvis",
        thigh="CC_Base_{L}_Thigh",
        shin="CC_Base_{L}_Calf",
        foot="CC_Base_{L}_Foot",
        toe="CC_Base_{L}_ToeBase",
        spine=["CC_Base_Waist", "CC_Base_Spine01", "CC_Base_Spine02"],
        neck=["CC_Base_NeckTwist01", "CC_Base_NeckTwist02"],
        head="CC_Base_Head",
        clavicle="CC_Base_{L}_Clavicle",
        upper_arm="CC_Base_{L}_Upperarm",
        forearm="CC_Base_{L}_Forearm",
        hand="CC_Base_{L}_Hand",
        upper_twist_leaf="CC_Base_{L}_UpperarmTwist01",
        forearm_twist_leaf="CC_Base_{L}_ForearmTwist01",
        thigh_twist_leaf="CC_Base_{L}_ThighTwist01",
        shin_twist_leaf="CC_Base_{L}_CalfTwist01",
        fingers=["CC_Base_{L}_Index1"],
        head_extras=["CC_Base_{L}_Eye"],
    ),
    "vrm": dict(
        root="Root",
        pelvis="J_Bip_C_Hips",
        spine=["J_Bip_C_Spine", "J_Bip_C_Chest", "J_Bip_C_UpperChest"],
        neck=["J_Bip_C_Neck"],
        head="J_Bip_C_Head",
        clavicle="J_Bip_{L}_Shoulder",
        upper_arm="J_Bip_{L}_UpperArm",
        forearm="J_Bip_{L}_LowerArm",
        hand="J_Bip_{L}_Hand",
        thigh="J_Bip_{L}_UpperLeg",
        shin="J_Bip_{L}_LowerLeg",
        foot="J_Bip_{L}_Foot",
        toe="J_Bip_{L}_ToeBase",
        fingers=["J_Bip_{L}_Index1"],
        head_extras=["J_Adj_{L}_FaceEye", "J_Sec_Hair1_0{l}"],
    ),
    "unity_humanoid": dict(
        pelvis="Hips",
        spine=["Spine", "Chest", "UpperChest"],
        neck=["Neck"],
        head="Head",
        clavicle="{Left}Shoulder",
        upper_arm="{Left}UpperArm",
        forearm="{Left}LowerArm",
        hand="{Left}Hand",
        thigh="{Left}UpperLeg",
        shin="{Left}LowerLeg",
        foot="{Left}Foot",
        toe="{Left}Toes",
        fingers=["{Left}IndexProximal", "{Left}ThumbProximal"],
        head_extras=["{Left}Eye"],
    ),
    "makehuman": dict(
        pelvis="root",
        hip="pelvis.{L}",
        thigh="upperleg01.{L}",
        thigh_twist="upperleg02.{L}",
        shin="lowerleg01.{L}",
        shin_twist="lowerleg02.{L}",
        foot="foot.{L}",
        toe="toe1-1.{L}",
        spine=["spine05", "spine04", "spine03", "spine02", "spine01"],
        neck=["neck01", "neck02", "neck03"],
        head="head",
        clavicle="clavicle.{L}",
        shoulder2="shoulder01.{L}",
        upper_arm="upperarm01.{L}",
        upper_arm_twist="upperarm02.{L}",
        forearm="lowerarm01.{L}",
        forearm_twist="lowerarm02.{L}",
        hand="wrist.{L}",
        fingers=["finger2-1.{L}", "finger1-1.{L}"],
        head_extras=["eye.{L}"],
    ),
    "plain_dot_L": dict(
        pelvis="hips",
        spine=["spine1", "spine2", "chest"],
        neck=["neck"],
        head="head",
        clavicle="clavicle.{L}",
        upper_arm="upperarm.{L}",
        forearm="forearm.{L}",
        hand="hand.{L}",
        thigh="thigh.{L}",
        shin="shin.{L}",
        foot="foot.{L}",
        toe="toe.{L}",
        upper_twist_leaf="upperarm_twist.{L}",
        ik=["foot_ik.{L}", "knee_pole.{L}"],
    ),
    "plain_underscore_L": dict(
        pelvis="Hips",
        spine=["Spine_01", "Spine_02", "Chest"],
        neck=["Neck"],
        head="Head",
        clavicle="Clavicle_{L}",
        upper_arm="UpperArm_{L}",
        forearm="ForeArm_{L}",
        hand="Hand_{L}",
        thigh="Thigh_{L}",
        shin="Calf_{L}",
        foot="Foot_{L}",
        toe="Toe_{L}",
        upper_twist_leaf="UpperArm_Twist_{L}",
        head_end="Head_End",
    ),
    "plain_dash_l": dict(
        pelvis="pelvis",
        spine=["spine-1", "spine-2", "spine-3"],
        neck=["neck"],
        head="head",
        clavicle="collar-{l}",
        upper_arm="arm-{l}",
        forearm="elbow-{l}",
        hand="wrist-{l}",
        thigh="thigh-{l}",
        shin="knee-{l}",
        foot="ankle-{l}",
        toe="ball-{l}",
        forearm_twist_leaf="elbow-roll-{l}",
    ),
    "left_prefix": dict(
        pelvis="Pelvis",
        spine=["LowerSpine", "MiddleSpine", "UpperSpine"],
        neck=["Neck"],
        head="Head",
        clavicle="{Left}Clavicle",
        upper_arm="{Left}UpperArm",
        forearm="{Left}Forearm",
        hand="{Left}Hand",
        thigh="{Left}Thigh",
        shin="{Left}Shin",
        foot="{Left}Foot",
        toe="{Left}Toe",
        upper_twist_leaf="{Left}ArmRoll",
        fingers=["{Left}Finger1"],
    ),
    "unreal_l": dict(
        root="root",
        pelvis="pelvis",
        spine=["spine_01", "spine_02", "spine_03", "spine_04", "spine_05"],
        neck=["neck_01", "neck_02"],
        head="head",
        clavicle="clavicle_{l}",
        upper_arm="upperarm_{l}",
        forearm="lowerarm_{l}",
        hand="hand_{l}",
        thigh="thigh_{l}",
        shin="calf_{l}",
        foot="foot_{l}",
        toe="ball_{l}",
        upper_twist_leaf="upperarm_twist_01_{l}",
        forearm_twist_leaf="lowerarm_twist_01_{l}",
        thigh_twist_leaf="thigh_twist_01_{l}",
        shin_twist_leaf="calf_twist_01_{l}",
        ik=["ik_foot_{l}"],
        fingers=["index_01_{l}"],
    ),
    "mixamo_prefix": dict(
        pelvis="mixamorig:Hips",
        spine=["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"],
        neck=["mixamorig:Neck"],
        head="mixamorig:Head",
        head_end="mixamorig:HeadTop_End",
        clavicle="mixamorig:{Left}Shoulder",
        upper_arm="mixamorig:{Left}Arm",
        forearm="mixamorig:{Left}ForeArm",
        hand="mixamorig:{Left}Hand",
        thigh="mixamorig:{Left}UpLeg",
        shin="mixamorig:{Left}Leg",
        foot="mixamorig:{Left}Foot",
        toe="mixamorig:{Left}ToeBase",
        fingers=["mixamorig:{Left}HandIndex1"],
    ),
    "mixamo_no_prefix_no_toes": dict(
        pelvis="Hips",
        spine=["Spine", "Spine1", "Spine2"],
        neck=["Neck"],
        head="Head",
        clavicle="{Left}Shoulder",
        upper_arm="{Left}Arm",
        forearm="{Left}ForeArm",
        hand="{Left}Hand",
        thigh="{Left}UpLeg",
        shin="{Left}Leg",
        foot="{Left}Foot",
        upper_twist_leaf="{Left}ArmTwist",
        fingers=["{Left}HandThumb1"],
    ),
    "cmu_bvh": dict(
        pelvis="Hips",
        hip="{L}HipJoint",
        thigh="{Left}UpLeg",
        shin="{Left}Leg",
        foot="{Left}Foot",
        toe="{Left}ToeBase",
        spine=["LowerBack", "Spine", "Spine1"],
        neck=["Neck", "Neck1"],
        head="Head",
        clavicle="{Left}Shoulder",
        upper_arm="{Left}Arm",
        forearm="{Left}ForeArm",
        hand="{Left}Hand",
        fingers=["{Left}FingerBase", "{L}Thumb"],
    ),
    # A well-known CC0 game-asset pack's knight (glTF, as imported), and its other spellings.
    "game_pack": dict(
        pelvis="Hips",
        spine=["Abdomen", "Torso"],
        neck=["Neck"],
        head="Head",
        clavicle="Shoulder.{L}",
        upper_arm="UpperArm.{L}",
        forearm="LowerArm.{L}",
        hand="Palm.{L}",
        thigh="UpperLeg.{L}",
        shin="LowerLeg.{L}",
        foot="Foot.{L}",
    ),
    "game_pack_spelled": dict(
        pelvis="Hips",
        spine=["Abdomen", "Torso"],
        neck=["Neck"],
        head="Head",
        clavicle="Shoulder_{L}",
        upper_arm="Upper_Arm_{L}",
        forearm="Lower_Arm_{L}",
        hand="Hand_{L}",
        thigh="Upper_Leg_{L}",
        shin="Lower_Leg_{L}",
        foot="Ankle_{L}",
        toe="Toes_{L}",
    ),
    "biped_3dsmax": dict(
        root="Bip01",
        pelvis="Bip01 Pelvis",
        spine=["Bip01 Spine", "Bip01 Spine1", "Bip01 Spine2"],
        neck=["Bip01 Neck"],
        head="Bip01 Head",
        clavicle="Bip01 {L} Clavicle",
        upper_arm="Bip01 {L} UpperArm",
        forearm="Bip01 {L} Forearm",
        hand="Bip01 {L} Hand",
        thigh="Bip01 {L} Thigh",
        shin="Bip01 {L} Calf",
        foot="Bip01 {L} Foot",
        toe="Bip01 {L} Toe0",
        fingers=["Bip01 {L} Finger0"],
    ),
    "auto_rig_pro_deform": dict(
        pelvis="root.x",
        spine=["spine_01.x", "spine_02.x", "spine_03.x"],
        neck=["neck.x"],
        head="head.x",
        clavicle="shoulder.{l}",
        upper_arm="arm.{l}",
        forearm="forearm.{l}",
        hand="hand.{l}",
        thigh="thigh.{l}",
        shin="leg.{l}",
        foot="foot.{l}",
        toe="toes_01.{l}",
    ),
    "sketchfab_export": dict(
        pelvis="Armature_Hips_01",
        spine=["Armature_Spine_02", "Armature_Spine1_03", "Armature_Spine2_04"],
        neck=["Armature_Neck_05"],
        head="Armature_Head_06",
        clavicle="Armature_{Left}Shoulder_07",
        upper_arm="Armature_{Left}Arm_08",
        forearm="Armature_{Left}ForeArm_09",
        hand="Armature_{Left}Hand_010",
        thigh="Armature_{Left}UpLeg_023",
        shin="Armature_{Left}Leg_024",
        foot="Armature_{Left}Foot_025",
        toe="Armature_{Left}ToeBase_026",
    ),
    # A family's names for the trunk (Mixamo's, unprefixed) with a game pack's limbs.
    "mixamo_trunk_game_limbs": dict(
        pelvis="Hips",
        spine=["Spine", "Spine1", "Spine2"],
        neck=["Neck"],
        head="Head",
        clavicle="Shoulder.{L}",
        upper_arm="UpperArm.{L}",
        forearm="LowerArm.{L}",
        hand="Palm.{L}",
        thigh="UpperLeg.{L}",
        shin="LowerLeg.{L}",
        foot="Foot.{L}",
        toe="Toes.{L}",
    ),
}


def _build(name, scheme):
    rows = skeleton(scheme)
    arm = build_armature(name, [(n, p, h, t, False) for n, p, h, t, _r in rows])
    return arm, {n: r for n, p, h, t, r in rows}


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_naming_scheme_maps_every_role_to_its_bone(fresh, name):
    arm, expected = _build(name, SCHEMES[name])
    m = rig_mapping.detect(arm)
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    wrong = {b: (got[b], want) for b, want in expected.items() if got[b] != want}
    assert not wrong, f"{name} ({m.family}): bone -> (got, wanted) {wrong}"
    toes = "toe" in SCHEMES[name]
    assert set(m.missing) == (set() if toes else {"toe.L", "toe.R"}), m.missing


def _braking_car(frames=72):
    car = demo_scene.box("car", (0, -0.4, 0.05), (1.6, 3.6, 0.1))
    from devkit.synthetic import braking_distance

    t = np.arange(frames) / 24.0
    y = -braking_distance(t, 14.0, 8.0, 0.5)
    for i in range(frames):
        car.location = (0.0, float(y[i]), 0.0)
        car.keyframe_insert("location", index=1, frame=i + 1)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, frames
    return car


def _ends(arm, car, names):
    """(F, n, 2, 3) heads and tails of the named bones in the car's frame."""
    scene = bpy.context.scene
    out = []
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        m = np.linalg.inv(np.array(car.matrix_world)) @ np.array(arm.matrix_world)
        out.append(
            [
                [(m @ np.append(np.array(p), 1.0))[:3] for p in (arm.pose.bones[n].head, arm.pose.bones[n].tail)]
                for n in names
            ]
        )
    return np.array(out)


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_naming_scheme_bakes_with_hands_and_feet_held(fresh, name):
    arm, expected = _build(name, SCHEMES[name])
    car = _braking_car()
    arm.parent = car
    held = [b for b, r in expected.items() if r in ("hand.L", "hand.R", "foot.L", "foot.R")]
    heads = [b for b, r in expected.items() if r == "head"]
    before = _ends(arm, car, held + heads)
    report = bk.bake(bpy.context.scene, [bk.Rider(arm, car, preset("car_driver"))])[0]
    after = _ends(arm, car, held + heads)
    d = np.linalg.norm(after[:, : len(held)] - before[:, : len(held)], axis=-1).max()
    assert d < 1e-3, f"{name}: a hand or foot leaves its contact by {d * 1000:.2f} mm"
    moved = np.linalg.norm(after[:, len(held) :] - before[:, len(held) :], axis=-1).max()
    assert moved > 0.01, f"{name}: the braking must move the head, it moved {moved * 100:.2f} cm"
    assert report.solver["max_contact_error"] < 1e-3


def test_the_issue_rig_of_plain_names_no_longer_walks_the_spine_into_an_arm(fresh):
    arm, expected = _build("plain", SCHEMES["plain_dot_L"])
    m = rig_mapping.detect(arm)
    assert m.found["spine"] == ["spine1", "spine2", "chest"] and m.found["neck"] == ["neck"]
    assert m.found["head"] == ["head"] and m.found["hand.R"] == ["hand.R"]


def _anonymous(scheme, rename=True):
    rows = skeleton(scheme)
    names = {n: f"b{i:02d}" for i, (n, *_r) in enumerate(rows)} if rename else {n: n for n, *_r in rows}
    return [(names[n], names.get(p) if p else None, h, t, r) for n, p, h, t, r in rows]


def test_shape_alone_maps_an_anonymous_rig_with_split_limbs(fresh):
    rows = _anonymous(SCHEMES["makehuman"])
    arm = build_armature("anon", [(n, p, h, t, False) for n, p, h, t, _r in rows])
    m = rig_mapping.detect(arm)
    assert m.family == "bone tree"
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    for n, _p, _h, _t, want in rows:
        if want in ("pelvis", "head") or want.startswith(("hand", "foot", "forearm", "shin")):
            assert got[n] == want, f"{n}: {got[n]!r} instead of {want!r}"


def test_an_implausible_guess_is_refused_and_nothing_is_written(fresh, tmp_path):
    """No names to go by, no neck, and 'arms' shorter than the spine: refused, exit 2."""
    rows = [
        ("b0", None, (0, 0, 1.0), (0, 0, 1.1)),
        ("b1", "b0", (0, 0, 1.1), (0, 0, 1.5)),
        ("b2", "b1", (0, 0, 1.5), (0, 0, 1.9)),
        ("b3", "b2", (0, 0, 1.9), (0, 0, 2.1)),
    ]  # spine and a head
    for s, x in (("l", 1), ("r", -1)):
        rows += [
            (f"a1{s}", "b2", (0.05 * x, 0, 1.88), (0.12 * x, 0, 1.86)),  # stubby arms
            (f"a2{s}", f"a1{s}", (0.12 * x, 0, 1.86), (0.18 * x, 0, 1.84)),
            (f"a3{s}", f"a2{s}", (0.18 * x, 0, 1.84), (0.22 * x, 0, 1.83)),
            (f"g1{s}", "b0", (0.1 * x, 0, 1.0), (0.1 * x, 0, 0.55)),
            (f"g2{s}", f"g1{s}", (0.1 * x, 0, 0.55), (0.1 * x, 0, 0.1)),
            (f"g3{s}", f"g2{s}", (0.1 * x, 0, 0.1), (0.1 * x, -0.12, 0.02)),
        ]
    arm = build_armature("blob", [(n, p, h, t, False) for n, p, h, t in rows])
    with pytest.raises(rig_mapping.MappingError, match="upper_arm"):
        rig_mapping.detect(arm)
    car = _braking_car(24)
    arm.parent = car
    path = str(tmp_path / "blob.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    before = md5(path)
    out = str(tmp_path / "out.blend")
    code, _o, err = run_cli(path, "--armature", "blob", "--vehicle", "car", "--output", out)
    assert code == 2 and "upper_arm" in err and "by hand" in err, err
    assert not os.path.exists(out) and md5(path) == before


def test_a_side_crossing_the_body_is_refused(fresh):
    scheme = dict(SCHEMES["plain_dot_L"])
    arm, _expected = _build("crossed", scheme)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    eb = arm.data.edit_bones
    eb["hand.L"].name = "tmp"
    eb["hand.R"].name = "hand.L"
    eb["tmp"].name = "hand.R"
    bpy.ops.object.mode_set(mode="OBJECT")
    with pytest.raises(rig_mapping.MappingError, match="hand"):
        rig_mapping.detect(arm)


def _three_spine_manual():
    return {
        "pelvis": ["hips"],
        "spine": ["spine1", "spine2", "chest"],
        "neck": ["neck"],
        "head": ["head"],
        **{
            f"{r}.{s}": [f"{b}.{s}"]
            for s in "LR"
            for r, b in (
                ("clavicle", "clavicle"),
                ("upper_arm", "upperarm"),
                ("forearm", "forearm"),
                ("hand", "hand"),
                ("thigh", "thigh"),
                ("shin", "shin"),
                ("foot", "foot"),
                ("toe", "toe"),
            )
        },
    }


def test_a_manual_map_with_three_spine_bones_bakes_all_three_and_the_cli_map_agrees(fresh, tmp_path):
    arm, _expected = _build("rider", SCHEMES["plain_dot_L"])
    car = _braking_car(48)
    arm.parent = car
    path = str(tmp_path / "plain.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    manual = _three_spine_manual()
    m = rig_mapping.detect(arm, manual)
    assert m.family == "manual" and m.found["spine"] == ["spine1", "spine2", "chest"]
    # Through the panel's list (several entries with the role 'spine').
    import addon

    addon.register()
    try:
        props = arm.ridealong
        props.use_manual_map = True
        for role, bones in manual.items():
            for b in bones:
                item = props.roles.add()
                item.role, item.bone = role, b
        from addon.blender import request

        stored = request.manual_map(props)
        assert stored["spine"] == ["spine1", "spine2", "chest"]
        report = bk.bake(bpy.context.scene, [bk.Rider(arm, car, preset("car_driver"), manual_map=stored)])[0]
    finally:
        addon.unregister()
    assert report.roles["spine"] == ["spine1", "spine2", "chest"]
    panel_keys = action_keys(keys.assigned(arm)[0])
    assert any('"spine2"' in k[0] for k in panel_keys), "every spine bone is keyed"
    out = str(tmp_path / "cli.blend")
    args = [path, "--armature", "rider", "--vehicle", "car", "--output", out, "--preset", "car_driver"]
    for role, bones in manual.items():
        args += ["--map", f"{role}={','.join(bones)}"]
    code, _o, err = run_cli(*args)
    assert code == 0, err
    bpy.ops.wm.open_mainfile(filepath=out)
    cli_keys = action_keys(keys.assigned(bpy.data.objects["rider"])[0])
    assert cli_keys.keys() == panel_keys.keys()
    assert all(np.array_equal(cli_keys[k], panel_keys[k]) for k in cli_keys), "--map and the panel differ"
    mapfile = tmp_path / "map.json"
    mapfile.write_text(json.dumps(manual))
    out2 = str(tmp_path / "cli2.blend")
    code, _o, err = run_cli(
        path,
        "--armature",
        "rider",
        "--vehicle",
        "car",
        "--output",
        out2,
        "--preset",
        "car_driver",
        "--map-file",
        str(mapfile),
    )
    assert code == 0, err
    bpy.ops.wm.open_mainfile(filepath=out2)
    file_keys = action_keys(keys.assigned(bpy.data.objects["rider"])[0])
    assert all(np.array_equal(file_keys[k], panel_keys[k]) for k in file_keys)


def test_detect_prints_the_mapping_and_bakes_nothing(fresh, tmp_path):
    arm, _e = _build("rider", SCHEMES["daz_genesis8"])
    path = str(tmp_path / "daz.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    code, out, err = run_cli(path, "--armature", "rider", "--detect")
    assert code == 0, err
    assert "upper_arm.L: lShldrBend, lShldrTwist" in out and "pelvis: hip" in out
    assert "missing: none" in out
    assert sorted(os.listdir(tmp_path)) == ["daz.blend"]
    code, _o, err = run_cli(path, "--armature", "rider", "--detect", "--map", "spine=nope")
    assert code == 2 and "'nope'" in err


def _ik_style(scheme, ends):
    """The scheme's bones with its feet (and toes) or hands hanging from a root bone at the
    origin, as IK-style game rigs have them: the names say what they are, the tree does not."""
    rows = skeleton(dict(scheme, root="root"))
    names = {r: n for n, _p, _h, _t, r in rows if r}
    moved = {names[e + "." + s] for e in ends for s in "LR"}
    return [(n, "root" if n in moved else p, h, t, r) for n, p, h, t, r in rows]


@pytest.mark.parametrize("named", [True, False], ids=["named", "unnamed"])
@pytest.mark.parametrize("ends", [("foot",), ("hand",), ("foot", "hand")], ids=["feet", "hands", "both"])
def test_feet_and_hands_that_hang_from_the_root_are_mapped_where_their_limb_ends_and_held(fresh, ends, named):
    """An IK-style rig: its feet (with their toes) or hands (with their fingers) hang from the
    root. By their names, or with no names to go by (bones renamed b00, b01 ...) by the rest
    pose, which puts each where a leg or an arm ends: every role lands on its bone and the bake
    keeps them on their contacts."""
    rows = _ik_style(SCHEMES["plain_dot_L"], ends)
    rows = rows if named else _renamed(rows)
    arm = build_armature("ik", [(n, p, h, t, False) for n, p, h, t, _r in rows])
    m = rig_mapping.detect(arm)
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    wrong = {n: (got[n], r) for n, _p, _h, _t, r in rows if got[n] != r}
    assert not wrong, f"bone -> (got, wanted) {wrong}"
    car = _braking_car()
    arm.parent = car
    held = [n for n, _p, _h, _t, r in rows if r in ("hand.L", "hand.R", "foot.L", "foot.R")]
    before = _ends(arm, car, held)
    report = bk.bake(bpy.context.scene, [bk.Rider(arm, car, preset("car_driver"))])[0]
    after = _ends(arm, car, held)
    assert np.linalg.norm(after - before, axis=-1).max() < 1e-3, "a detached hand or foot leaves its contact"
    assert report.solver["max_contact_error"] < 1e-3


def test_a_detached_foot_far_from_where_its_leg_ends_is_refused(fresh):
    rows = _ik_style(SCHEMES["plain_dot_L"], ("foot",))
    rows = [(n, p, (h[0], h[1] - 0.4, h[2]) if r == "foot.L" else h, t, r) for n, p, h, t, r in rows]
    arm = build_armature("ik", [(n, p, h, t, False) for n, p, h, t, _r in rows])
    with pytest.raises(rig_mapping.MappingError, match="does not start where it ends"):
        rig_mapping.detect(arm)


def _skin(arm, bones):
    """A mesh skinned to the armature: a vertex at each named bone's head, weighted 1 to it."""
    heads = [tuple(arm.data.bones[b].head_local) for b in bones]
    me = bpy.data.meshes.new("skin")
    me.from_pydata(heads, [], [])
    obj = bpy.data.objects.new("skin", me)
    bpy.context.scene.collection.objects.link(obj)
    for i, b in enumerate(bones):
        obj.vertex_groups.new(name=b).add([i], 1.0, "REPLACE")
    obj.modifiers.new("Armature", "ARMATURE").object = arm
    return obj


def test_from_the_shape_alone_ends_without_skin_weights_are_not_taken_for_feet(fresh):
    """An anonymous rig with IK targets at the ground under its root, marked deform as an FBX
    import marks every bone: by the shape they are the lowest ends, and the guess either fails
    or takes them for feet. With the skin, which gives them no weight, the rig maps as it does
    without them."""
    rows = _anonymous(dict(SCHEMES["plain_dot_L"], root="root"))
    real = [(n, p, h, t, False) for n, p, h, t, _r in rows]
    base = rig_mapping.detect(build_armature("plain", real))
    assert {r for r in base.found} >= {"pelvis", "head", "hand.L", "foot.L", "foot.R"}, base.found
    feet = [h for _n, _p, h, _t, r in rows if r in ("foot.L", "foot.R")]
    targets = [(f"t{k}", "b00", (h[0], h[1], -0.02), (h[0], h[1] - 0.1, -0.02), False) for k, h in enumerate(feet)]
    arm = build_armature("anon", real + targets)
    try:
        fooled = rig_mapping.detect(arm).found != base.found
    except rig_mapping.MappingError:
        fooled = True
    assert fooled, "the test rig must fool the shape alone"
    _skin(arm, [n for n, *_rest in real])
    m = rig_mapping.detect(arm)
    assert m.found == base.found, {r: (m.found.get(r), base.found.get(r)) for r in set(m.found) | set(base.found)}


def test_shape_alone_takes_the_hand_not_a_twist_leaf_off_the_upper_arm(fresh):
    """The plain scheme anonymised: its upper arms carry a twist leaf that sticks out about as
    far sideways as the hand. The hand is the end farthest along the arm; before, the arms came
    out one part off (the clavicle as the upper arm, a finger as the hand) and baked."""
    rows = _anonymous(dict(SCHEMES["plain_dot_L"], root="root"))
    arm = build_armature("anon", [(n, p, h, t, False) for n, p, h, t, _r in rows])
    m = rig_mapping.detect(arm)
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    wrong = {n: (got[n], r) for n, _p, _h, _t, r in rows if got[n] != r}
    assert not wrong, f"bone -> (got, wanted) {wrong}"


def _renamed(rows):
    """The rows with every bone renamed b00, b01, ...: no names to go by."""
    names = {n: f"b{i:02d}" for i, (n, *_r) in enumerate(rows)}
    return [(names[n], names.get(p) if p else None, h, t, r) for n, p, h, t, r in rows]


def test_unnamed_detached_feet_beside_ik_targets_are_told_apart_by_the_skin(fresh):
    """The unnamed IK-style rig also has an IK target at each ankle, hanging from the root: a
    target and the foot start at the same point. The skin weights the foot and not the target,
    so the foot is mapped; without a skin the rig is refused, not guessed."""
    rows = _renamed(_ik_style(SCHEMES["plain_dot_L"], ("foot",)))
    feet = [h for _n, _p, h, _t, r in rows if r in ("foot.L", "foot.R")]
    targets = [(f"t{k}", "b00", h, (h[0], h[1] - 0.1, h[2]), "") for k, h in enumerate(feet)]
    bare = build_armature("bare", [(n, p, h, t, False) for n, p, h, t, _r in rows + targets])
    with pytest.raises(rig_mapping.MappingError):
        rig_mapping.detect(bare)
    arm = build_armature("ik", [(n, p, h, t, False) for n, p, h, t, _r in rows + targets])
    _skin(arm, [n for n, *_rest in rows])
    m = rig_mapping.detect(arm)
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    wrong = {n: (got[n], r) for n, _p, _h, _t, r in rows + targets if got[n] != r}
    assert not wrong, f"bone -> (got, wanted) {wrong}"


def test_unnamed_feet_under_controls_at_the_ankle_are_joined_where_the_shin_ends(fresh):
    """The unnamed IK-style feet hang from controls that sit at the ankle (under the root), as
    a rig's foot controls do; the skin gives the controls no weight, so they are not the body
    and the feet join where the shins end."""
    rows = _renamed(_ik_style(SCHEMES["plain_dot_L"], ("foot",)))
    feet = {n: h for n, _p, h, _t, r in rows if r in ("foot.L", "foot.R")}
    controls = [(f"c{k}", "b00", h, (h[0], h[1], h[2] + 0.1), "") for k, h in enumerate(feet.values())]
    under = dict(zip(feet, (c[0] for c in controls)))
    rows = [(n, under.get(n, p), h, t, r) for n, p, h, t, r in rows]
    rows = rows[:1] + controls + rows[1:]  # the controls after the root they hang from
    arm = build_armature("ik", [(n, p, h, t, False) for n, p, h, t, _r in rows])
    _skin(arm, [n for n, *_rest in rows if not n.startswith("c")])
    m = rig_mapping.detect(arm)
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    wrong = {n: (got[n], r) for n, _p, _h, _t, r in rows if got[n] != r}
    assert not wrong, f"bone -> (got, wanted) {wrong}"


def test_shape_alone_takes_the_head_not_a_face_bone_at_its_pivot(fresh):
    """As in Blender's human metarig: a 'face' bone starts at the head's pivot, under the head,
    and the jaw, the eyes and the nose hang from it. By the shape alone it is where the chain
    branches, and it was taken for the head; the head is the bone that carries it."""
    rows = _anonymous(dict(SCHEMES["plain_dot_L"], root="root"), rename=False)
    head = next((h, t) for n, _p, h, t, r in rows if r == "head")
    pivot, top = head
    face = [("face", "head", pivot, _lerp(pivot, top, 0.45), "")]
    for n, off in (("jaw", (0, -0.09, -0.03)), ("eye.L", (0.03, -0.1, 0.1)), ("eye.R", (-0.03, -0.1, 0.1))):
        at = tuple(a + b for a, b in zip(pivot, off))
        face.append((n, "face", at, (at[0], at[1] - 0.03, at[2]), ""))
    rows = _renamed(rows + face)
    arm = build_armature("meta", [(n, p, h, t, False) for n, p, h, t, _r in rows])
    m = rig_mapping.detect(arm)
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    wrong = {n: (got[n], r) for n, _p, _h, _t, r in rows if got[n] != r}
    assert not wrong, f"bone -> (got, wanted) {wrong}"


def test_a_family_that_matches_three_names_does_not_hide_the_general_mapper(fresh):
    """The knight of a game-asset pack: Mixamo's Hips, Neck and Head among names no family has."""
    arm, expected = _build("knight", SCHEMES["game_pack"])
    m = rig_mapping.detect(arm)
    assert m.family == "names and tree", m.family
    assert m.decided.startswith("the general mapper (names and tree): 18 of 20 roles"), m.decided  # no toes
    assert "the mixamo names only 3" in m.decided, m.decided
    got = {b.name: r for b, r in zip(arm.data.bones, m.roles)}
    assert all(got[b] == r for b, r in expected.items()), {b: (got[b], r) for b, r in expected.items() if got[b] != r}
    full = rig_mapping.detect(_build("mixamo", SCHEMES["mixamo_prefix"])[0])
    assert full.family == "mixamo" and full.decided == "the mixamo names: every role", full.decided


def test_detect_on_the_knight_names_every_role(fresh, tmp_path):
    arm, expected = _build("knight", SCHEMES["game_pack"])
    path = str(tmp_path / "knight.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    code, out, err = run_cli("--detect", path, "--armature", "knight")
    assert code == 0, err
    assert "decided by the general mapper" in out, out
    for role in sorted(set(expected.values()) - {""}):
        bones = sorted(b for b, r in expected.items() if r == role)
        line = next((ln for ln in out.splitlines() if ln.strip().startswith(f"{role}:")), None)
        assert line is not None and sorted(x.strip() for x in line.split(":", 1)[1].split(",")) == bones, (role, line)
