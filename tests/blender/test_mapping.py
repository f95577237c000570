"""Automatic role mapping on the rig families, the tree fallback and the manual map."""

import os

import bpy
import pytest

from addon.blender import rig_mapping
from devkit import demo_scene
from devkit import synthetic as syn

from .helpers import build_armature


def _bones_from_body(body, rename=None):
    rename = rename or {}
    out = []
    for i, n in enumerate(body.names):
        p = body.parents[i]
        head = body.rest[i, :3, 3]
        tail = head + body.rest[i, :3, 1] * body.lengths[i]
        out.append(
            (
                rename.get(n, n),
                rename.get(body.names[p], body.names[p]) if p >= 0 else None,
                tuple(head),
                tuple(tail),
                False,
            )
        )
    return out


def test_rigify_metarig_maps_completely(fresh):
    arm = demo_scene.add_metarig()
    m = rig_mapping.detect(arm)
    assert m.family == "rigify_metarig" and not m.missing, m.summary()
    assert m.found["pelvis"] == ["spine"] and m.found["hand.L"] == ["hand.L"]
    assert len(arm.data.bones) > 150 and sum(1 for r in m.roles if r) == 23


def test_mixamo_names_map(fresh):
    arm = build_armature("mixamo", _bones_from_body(syn.mixamo_rider()))
    m = rig_mapping.detect(arm)
    assert m.family == "mixamo" and not m.missing, m.summary()
    assert m.found["upper_arm.R"] == ["mixamorig:RightArm"]
    assert "mixamorig:LeftForeArmTwist" not in sum(m.found.values(), [])


UNREAL = {
    "mixamorig:Hips": "pelvis",
    "mixamorig:Spine": "spine_01",
    "mixamorig:Spine1": "spine_02",
    "mixamorig:Spine2": "spine_03",
    "mixamorig:Spine3": "spine_04",
    "mixamorig:Neck": "neck_01",
    "mixamorig:Head": "head",
    "mixamorig:HeadTop_End": "head_end",
}
for _s, _u in (("Left", "l"), ("Right", "r")):
    UNREAL.update(
        {
            f"mixamorig:{_s}Shoulder": f"clavicle_{_u}",
            f"mixamorig:{_s}Arm": f"upperarm_{_u}",
            f"mixamorig:{_s}ForeArm": f"lowerarm_{_u}",
            f"mixamorig:{_s}ForeArmTwist": f"lowerarm_twist_01_{_u}",
            f"mixamorig:{_s}Hand": f"hand_{_u}",
            f"mixamorig:{_s}HandIndex1": f"index_01_{_u}",
            f"mixamorig:{_s}UpLeg": f"thigh_{_u}",
            f"mixamorig:{_s}Leg": f"calf_{_u}",
            f"mixamorig:{_s}Foot": f"foot_{_u}",
            f"mixamorig:{_s}ToeBase": f"ball_{_u}",
        }
    )


def test_unreal_names_map(fresh):
    arm = build_armature("ue", _bones_from_body(syn.mixamo_rider(), UNREAL))
    m = rig_mapping.detect(arm)
    assert m.family == "unreal" and not m.missing, m.summary()
    assert m.found["shin.L"] == ["calf_l"] and m.found["toe.R"] == ["ball_r"]


def test_tree_fallback_without_known_names(fresh):
    body = syn.metarig_rider()
    rename = {n: f"b{i:02d}" for i, n in enumerate(body.names)}
    arm = build_armature("anon", _bones_from_body(body, rename))
    m = rig_mapping.detect(arm)
    assert m.family == "bone tree"
    want = {r: [rename[n]] for n, r in zip(body.names, body.roles) if r and r not in ("spine", "neck")}
    for role, bones in want.items():
        assert m.found.get(role) == bones, f"{role}: {m.found.get(role)} instead of {bones}"


def test_manual_map_wins_and_is_checked(fresh):
    arm = demo_scene.add_metarig()
    arm.data[rig_mapping.MANUAL_KEY] = {"pelvis": "spine", "spine": "spine.001", "head": "spine.006"}
    m = rig_mapping.detect(arm)
    assert m.family == "manual" and m.found == {"pelvis": ["spine"], "spine": ["spine.001"], "head": ["spine.006"]}
    assert "hand.L" in m.missing
    arm.data[rig_mapping.MANUAL_KEY] = {"pelvis": "nope"}
    with pytest.raises(rig_mapping.MappingError, match="'nope'"):
        rig_mapping.detect(arm)


def _leg(side, sx):
    s = side[0]
    return (
        f"{s}HipJoint",
        (0, 0, 0),
        [
            (
                f"{side}UpLeg",
                (sx * 1.36, -1.79, 0.84),
                [
                    (
                        f"{side}Leg",
                        (sx * 2.44, -6.72, 0),
                        [
                            (
                                f"{side}Foot",
                                (sx * 2.56, -7.03, 0),
                                [(f"{side}ToeBase", (sx * 0.16, -0.45, 2.16), [(None, (0, 0, 1.0), [])])],
                            )
                        ],
                    )
                ],
            )
        ],
    )


def _arm(side, sx):
    return (
        f"{side}Shoulder",
        (0, 0, 0),
        [
            (
                f"{side}Arm",
                (sx * 3.28, 0.41, 0.04),
                [
                    (
                        f"{side}ForeArm",
                        (sx * 5.04, 0, 0),
                        [(f"{side}Hand", (sx * 3.43, 0, 0), [(None, (sx * 1.0, 0, 0), [])])],
                    )
                ],
            )
        ],
    )


# A CMU-style skeleton (Y up, as BVH files come), with the CMU hip joints between the hips and legs.
CMU = (
    "Hips",
    (0, 0, 0),
    [
        _leg("Left", 1),
        _leg("Right", -1),
        (
            "LowerBack",
            (0, 0, 0),
            [
                (
                    "Spine",
                    (0.03, 2.04, -0.06),
                    [
                        (
                            "Spine1",
                            (0.05, 2.06, -0.03),
                            [
                                (
                                    "Neck",
                                    (0, 0, 0),
                                    [
                                        (
                                            "Neck1",
                                            (-0.03, 1.66, 0.03),
                                            [("Head", (-0.05, 1.67, -0.07), [(None, (0, 1.5, 0), [])])],
                                        )
                                    ],
                                ),
                                _arm("Left", 1),
                                _arm("Right", -1),
                            ],
                        )
                    ],
                )
            ],
        ),
    ],
)


def _bvh_text():
    lines, count = [], [0]

    def emit(node, depth, root=False):
        name, off, kids = node
        pad = "  " * depth
        if name is None:
            lines.extend([pad + "End Site", pad + "{", pad + "  OFFSET {:g} {:g} {:g}".format(*off), pad + "}"])
            return
        lines.append(pad + ("ROOT " if root else "JOINT ") + name)
        lines.append(pad + "{")
        lines.append(pad + "  OFFSET {:g} {:g} {:g}".format(*off))
        if root:
            lines.append(pad + "  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
            count[0] += 6
        else:
            lines.append(pad + "  CHANNELS 3 Zrotation Yrotation Xrotation")
            count[0] += 3
        for k in kids:
            emit(k, depth + 1)
        lines.append(pad + "}")

    emit(CMU, 0, root=True)
    motion = ["MOTION", "Frames: 2", "Frame Time: 0.041667"] + [" ".join(["0"] * count[0])] * 2
    return "HIERARCHY\n" + "\n".join(lines + motion) + "\n"


def test_bvh_import_maps(fresh, tmp_path):
    path = os.path.join(tmp_path, "cmu.bvh")
    with open(path, "w") as fh:
        fh.write(_bvh_text())
    assert bpy.ops.import_anim.bvh(filepath=path, global_scale=0.056) == {"FINISHED"}
    arm = bpy.context.active_object
    assert arm.type == "ARMATURE"
    m = rig_mapping.detect(arm)
    assert m.family == "bvh_cmu", m.summary()
    assert not m.missing, m.summary()
    assert m.found["thigh.L"] == ["LeftUpLeg"] and m.found["spine"] == ["LowerBack", "Spine", "Spine1"]
