"""Fewer keys (--reduce DEG, "Reduce Keys"): the reduced bake plays back within its tolerance of
the dense bake, keeps the hands and feet where the dense bake has them, and writes far fewer keys;
for quaternion and Euler rigs and an armature object scaled and turned."""

import json
import math

import bpy
import numpy as np
import pytest

from addon import cli
from addon.blender import bake as bk
from addon.blender import keys, record
from addon.blender.request import rider_request
from addon.cli.manifest import Manifest
from addon.solver import Settings

from .conftest import ROOT
from .helpers import world_joints

CONTACT_BONES = ("hand.L", "hand.R", "foot.L", "foot.R")


def _open(path):
    bpy.ops.wm.open_mainfile(filepath=path)
    return bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene


def _baked_curves(arm):
    baked = set(arm.get(record.CHANNELS, {}).keys())
    slot = arm.animation_data.action_slot if keys.SLOTTED else None
    return [
        fc
        for fc in keys.fcurves_of(keys.assigned(arm)[0], slot)
        if fc.data_path.startswith("pose.bones[") and fc.data_path.split('"')[1] in baked
    ]


def _bases(arm, frames):
    """(F, B, 3, 3) every pose bone's rotation in its own space (matrix_basis) per frame."""
    out = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        out.append([np.array(pb.matrix_basis)[:3, :3] for pb in arm.pose.bones])
    return np.array(out)


def _angle(a, b):
    a = a / np.linalg.norm(a, axis=-2, keepdims=True)
    b = b / np.linalg.norm(b, axis=-2, keepdims=True)
    cos = (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _bake_twice(scene, rider, car, degrees, start, end):
    """(dense, reduced) world joints and rotations of a rider baked with a key per frame and with
    reduced keys, the keys each wrote (on the curves the dense bake keys every frame of) and the
    kinds of those keys (interpolation, handle type)."""
    frames = list(range(start, end + 1))
    out, written = [], None
    for reduce in (None, degrees):
        bk.bake(scene, [bk.Rider(rider, car, Settings(), reduce=reduce)], start, end)
        curves = _baked_curves(rider)
        if written is None:
            written = {(fc.data_path, fc.array_index) for fc in curves if len(fc.keyframe_points) == len(frames)}
        mine = [fc for fc in curves if (fc.data_path, fc.array_index) in written]
        n = sum(len(fc.keyframe_points) for fc in mine)
        kinds = {(k.interpolation, k.handle_left_type, k.handle_right_type) for fc in mine for k in fc.keyframe_points}
        out.append((world_joints(rider, frames), _bases(rider, frames), n, kinds))
    return out


@pytest.mark.parametrize("variant", ["quaternion", "euler", "scaled"])
def test_reduced_keys_play_within_the_tolerance_and_hold_the_hands_and_feet(demo_file, variant):
    rider, car, scene = _open(demo_file)
    if variant == "euler":
        for pb in rider.pose.bones:
            pb.rotation_mode = "YXZ"
    if variant == "scaled":  # the armature object at half size and turned: tolerances are in world units
        rider.scale = (0.5, 0.5, 0.5)
        rider.rotation_euler = (0.0, 0.0, 0.4)
    authored = keys.assigned(rider)[0]
    before = {k: v.copy() for k, v in _keys_of(authored).items()}
    (jd, rd, nd, kd), (jr, rr, nr, kr) = _bake_twice(scene, rider, car, 0.5, 1, 121)
    assert {i for i, *_h in kd} == {"LINEAR"}, kd
    assert kr == {("BEZIER", "FREE", "FREE")}, f"reduced keys: {kr}"
    assert nr <= 0.4 * nd, f"{nr} reduced keys of {nd}"
    names = [pb.name for pb in rider.pose.bones]
    ends = [names.index(n) for n in CONTACT_BONES]
    off = np.linalg.norm(jr - jd, axis=-1)
    assert off[:, ends].max() < 1e-3, f"a hand or foot moved {1000 * off[:, ends].max():.3f} mm off the dense bake"
    turned = _angle(rr, rd)
    assert turned.max() <= 0.5 + 0.02, f"a bone turned {turned.max():.3f} degrees off the dense bake"
    assert off.max() < 0.02, f"a joint moved {1000 * off.max():.1f} mm"
    after = _keys_of(authored)
    assert after.keys() == before.keys() and all(np.array_equal(after[k], before[k]) for k in before)


def _keys_of(action):
    return {(fc.data_path, fc.array_index): keys.curve_keys(fc) for fc in keys.fcurves_of(action)}


def test_city_braking_at_half_a_degree_keeps_at_most_a_third_of_the_keys(tmp_path):
    sample = f"{ROOT}/blend_samples/city_braking.blend"
    counts = []
    for reduce in ("0", "0.5"):
        out = str(tmp_path / f"r{reduce}.blend")
        assert cli.run(["bake", sample, "--armature", "rider", "--output", out, "--quiet", "--reduce", reduce]) == 0
        bpy.ops.wm.open_mainfile(filepath=out)
        counts.append(sum(len(fc.keyframe_points) for fc in _baked_curves(bpy.data.objects["rider"])))
    assert counts[1] <= counts[0] / 3, f"{counts[1]} of {counts[0]} keys remain"


def test_the_riders_saved_choice_the_command_line_and_the_manifest(registered, demo_file, tmp_path):
    rider, _car, _scene = _open(demo_file)
    props = rider.ridealong
    assert rider_request(rider).reduce is None, "reduced by default"
    props.reduce_keys = True
    props.reduce_tolerance = math.radians(0.8)
    assert rider_request(rider).reduce == pytest.approx(0.8)
    assert rider_request(rider, reduce=0).reduce is None, "--reduce 0 gives a key per frame"
    path = str(tmp_path / "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    rider, _car, _scene = _open(path)
    assert rider.ridealong.reduce_keys and math.degrees(rider.ridealong.reduce_tolerance) == pytest.approx(0.8)
    out = str(tmp_path / "x.blend")
    assert cli.run(["bake", demo_file, "--armature", "rider", "--output", out, "--reduce", "-1"]) == 2
    assert cli.run(["bake", demo_file, "--armature", "rider", "--output", out, "--reduce", "50"]) == 2
    manifest = tmp_path / "m.json"
    manifest.write_text(json.dumps([{"input": demo_file, "armature": "rider", "output": out, "reduce": 0.25}]))
    shot = Manifest.load(str(manifest)).shot(0)
    assert shot.reduce == 0.25 and shot.argv()[-2:] == ["--reduce", "0.25"], shot.argv()
    manifest.write_text(json.dumps([{"input": demo_file, "armature": "rider", "output": out, "reduce": "lots"}]))
    with pytest.raises(cli.CliError, match="reduce must be a number of degrees"):
        Manifest.load(str(manifest)).shot(0)
