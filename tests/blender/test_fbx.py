"""What a game engine gets from FBX (issue 46, item 2): a bake exported with Blender's FBX exporter
at the options the guide gives for engines, and imported again, plays what Blender plays within
1 mm at every frame: the crash sample's plain bake and a layer bake (its joints in the car's frame,
the car too), and a loop (rough_road_loop's cycle). And why those options: at the exporter's
defaults, with its curve simplification, or imported with the importer's default one-frame
offset, the same bake comes back off by centimetres.

The cause of the figures of the issue: the exporter writes each frame at its own time (frame f at
f / fps s); Blender's FBX importer adds `anim_offset` (1 frame by default) to every key, so a
shot starting at frame 1 plays one frame late after a round trip (578.7 mm for a car at 50 km/h;
the crash, where the rider moves in the car, 154 mm at its head). An engine reads the times as
written. The exporter's simplification (1.0 by default) drops keys of a sharp stop (28 mm on
the car at frame 29), and at its defaults every action is a take for every object, so the importer
shows the first take's name: `rider|rider|car_motion`."""

import os

import addon_utils
import bpy
import numpy as np
import pytest

from .conftest import ROOT, run_cli

SAMPLES = os.path.join(ROOT, "blend_samples")
# The exporter's options for an engine (docs/guide.md, "To a game engine"): the scene's own
# animation as one take, sampled at every frame and kept as sampled.
ENGINE_FBX = dict(bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False, bake_anim_simplify_factor=0.0)
# Blender's importer reads times as an engine does with no offset.
ENGINE_IMPORT = dict(anim_offset=0.0)


@pytest.fixture(scope="module", autouse=True)
def fbx():
    addon_utils.enable("io_scene_fbx", default_set=False)
    yield


def _played(arm_name, vehicle, frames, names=None):
    """(F, B, 3) every bone's head in the vehicle's frame, and the vehicle's place (F, 3), as the
    open file plays; names: the bones (all, by name, by default)."""
    scene = bpy.context.scene
    arm, veh = bpy.data.objects[arm_name], bpy.data.objects[vehicle]
    names = names or sorted(b.name for b in arm.data.bones)
    joints, places = [], []
    for f in frames:
        scene.frame_set(f)
        m = np.linalg.inv(np.array(veh.matrix_world)) @ np.array(arm.matrix_world)
        joints.append([(m @ np.append(np.array(arm.pose.bones[n].head), 1.0))[:3] for n in names])
        places.append(np.array(veh.matrix_world)[:3, 3])
    return np.array(joints), np.array(places), names


def _round_trip(path, fbx_path, arm_name, vehicle, export, imported=None):
    """Open `path`, play it, export it to FBX with `export`, import that into an empty scene
    with `imported` and play it: (largest joint distance, largest vehicle distance) in metres,
    over the frames, and the imported armature's action name."""
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    want, want_car, names = _played(arm_name, vehicle, frames)
    bpy.ops.export_scene.fbx(filepath=fbx_path, **export)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.import_scene.fbx(filepath=fbx_path, **(imported or {}))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    action = arm.animation_data.action.name if arm.animation_data and arm.animation_data.action else None
    got, got_car, _ = _played(arm.name, vehicle, frames, names)
    return (
        float(np.linalg.norm(got - want, axis=-1).max()),
        float(np.linalg.norm(got_car - want_car, axis=-1).max()),
        action,
    )


def _baked(tmp_path, sample, *options):
    out = str(tmp_path / f"{sample}_baked.blend")
    src = os.path.join(SAMPLES, f"{sample}.blend")
    code, _o, err = run_cli(src, "--armature", "rider", "--output", out, *options)
    assert code == 0, err
    return out


@pytest.mark.parametrize(
    "sample, options",
    [("car_crash", []), ("car_crash", ["--layer"]), ("rough_road_loop", ["--loop"])],
    ids=["plain", "layer", "loop"],
)
def test_an_fbx_for_an_engine_plays_the_bake_within_a_millimetre(tmp_path, sample, options):
    baked = _baked(tmp_path, sample, *options)
    joints, car, _action = _round_trip(baked, str(tmp_path / "engine.fbx"), "rider", "car", ENGINE_FBX, ENGINE_IMPORT)
    assert joints < 1e-3, f"{sample} {options}: a joint comes back {joints * 1000:.2f} mm off"
    assert car < 1e-3, f"{sample} {options}: the car comes back {car * 1000:.2f} mm off"


def test_the_defaults_are_why_the_options_are_given(tmp_path):
    """At the exporter's defaults, the importer assigns the car's motion's take to the rider;
    with the simplification on, the stop loses centimetres; with the importer's default offset,
    everything plays a frame late."""
    baked = _baked(tmp_path, "car_crash")
    fbx = str(tmp_path / "x.fbx")
    _j, _c, action = _round_trip(baked, fbx, "rider", "car", {}, ENGINE_IMPORT)
    assert action != "rider|rider|rider_ridealong", action
    simplified = dict(ENGINE_FBX, bake_anim_simplify_factor=1.0)
    _j, car, _a = _round_trip(baked, fbx, "rider", "car", simplified, ENGINE_IMPORT)
    assert car > 0.01, f"the simplified car is {car * 1000:.1f} mm off"
    joints, car, _a = _round_trip(baked, fbx, "rider", "car", ENGINE_FBX)
    assert joints > 0.05 and car > 0.5, f"a frame late: {joints * 1000:.0f} mm, the car {car * 1000:.0f} mm"
