"""What an engine gets: a bake exported with Blender's own glTF exporter at its default options and
imported again plays Blender's evaluated pose within 1 mm at every frame: a plain bake, a loop,
and a layer (the exporter writes each action as a clip, so a layer keeps its whole result as the
action RIDER_ridealong too; in the exporter's Scene mode the layer itself is baked). A Rigify
bake onto the controls exports its deform bones within 1 mm of what the exporter makes of the
rig's own action."""

import addon_utils
import bpy
import numpy as np
import pytest

from addon.blender import bake as bk
from addon.solver import Settings
from devkit import demo_scene

from .conftest import fresh_scene


@pytest.fixture(scope="module", autouse=True)
def gltf():
    addon_utils.enable("io_scene_gltf2", default_set=False)
    yield


def _heads(arm, frames):
    """(F, B, 3) every pose bone's head in armature space per frame, by name order."""
    out = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        out.append([np.array(arm.pose.bones[n].head) for n in sorted(b.name for b in arm.pose.bones)])
    return np.array(out)


def _round_trip(arm, path, clip, **options):
    """Export the armature alone to glTF, import it into an empty scene, play the clip whose name
    contains `clip`; (F, B, 3) its heads per frame."""
    frames = list(range(bpy.context.scene.frame_start, bpy.context.scene.frame_end + 1))
    for o in bpy.data.objects:
        o.select_set(o == arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.export_scene.gltf(filepath=path, use_selection=True, **options)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.import_scene.gltf(filepath=path)
    imp = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    imp.animation_data.action = next(a for a in bpy.data.actions if a.name == clip or clip == "")
    return _heads(imp, frames), sorted(a.name for a in bpy.data.actions)


@pytest.mark.parametrize("layer", [False, True])
def test_a_glb_of_the_bake_plays_the_evaluated_pose(demo_file, tmp_path, layer):
    bpy.ops.wm.open_mainfile(filepath=demo_file)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 60
    bk.bake(scene, [bk.Rider(rider, car, Settings(), layer=layer)], 1, 60)
    want = _heads(rider, list(range(1, 61)))
    got, clips = _round_trip(rider, str(tmp_path / "bake.glb"), "rider_ridealong")
    off = np.linalg.norm(got - want, axis=-1).max()
    assert off < 1e-3, f"the glb's clip (of {clips}) is {1000 * off:.3f} mm off Blender's evaluated pose"
    if layer:
        assert "rider_ridealong_layer" in clips, clips


def test_a_layer_in_the_exporters_scene_mode(demo_file, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=demo_file)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 60
    bk.bake(scene, [bk.Rider(rider, car, Settings(), layer=True)], 1, 60)
    want = _heads(rider, list(range(1, 61)))
    got, clips = _round_trip(rider, str(tmp_path / "scene.glb"), "", export_animation_mode="SCENE")
    off = np.linalg.norm(got - want, axis=-1).max()
    assert off < 1e-3, f"the glb's clip (of {clips}) is {1000 * off:.3f} mm off Blender's evaluated pose"


def test_a_glb_of_a_loop_plays_the_cycle_and_closes_it(tmp_path):
    fresh_scene()
    car, rider = demo_scene.build_braking_scene(fps=24, duration=3.0)
    demo_scene.rough_road_cycle(car, 24, 1, 48)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 48
    bk.bake(scene, [bk.Rider(rider, car, Settings(), loop=True)], 1, 48)
    scene.frame_end = 49  # the closing key: the next cycle's first frame
    want = _heads(rider, list(range(1, 50)))
    assert np.abs(want[-1] - want[0]).max() < 1e-5, "the cycle does not close in Blender"
    got, clips = _round_trip(rider, str(tmp_path / "loop.glb"), "rider_ridealong")
    off = np.linalg.norm(got - want, axis=-1).max()
    assert off < 1e-3, f"the loop's clip (of {clips}) is {1000 * off:.3f} mm off Blender's evaluated pose"
    assert np.abs(got[-1] - got[0]).max() < 1e-3, "the glb's clip does not close its cycle"


def test_a_glb_of_the_deform_bones_of_a_bake_onto_the_controls(registered, tmp_path):
    """A Rigify rider baked onto its controls (the deform bones follow them by constraints):
    Blender's exporter, deform bones only, samples the evaluated deform pose. It cannot play
    this rig exactly even unbaked: under Rigify's stretched shins (the IK's stretch) a child's
    pose is a shear of its parent's that a joint's translation, rotation and scale cannot hold,
    and the rider's own action exports its feet some 7 mm off. The bake onto the controls adds
    no more than 1 mm to what the exporter does with the rig itself, at every frame."""
    from dataclasses import replace

    from addon.blender import request

    from .conftest import ROOT

    path = f"{ROOT}/blend_samples/rigify_driver.blend"
    frames = list(range(20, 61))

    def exported(bake):
        bpy.ops.wm.open_mainfile(filepath=path)
        rider, scene = bpy.data.objects["rider"], bpy.context.scene
        scene.frame_start, scene.frame_end = frames[0], frames[-1]
        clip = rider.animation_data.action.name
        if bake:
            (rep,) = bk.bake(scene, replace(request.request_of(rider)[0], onto="controls"), frames[0], frames[-1])
            assert rep.onto == "controls"
            clip = "rider_ridealong"
        deform = sorted(b.name for b in rider.data.bones if b.use_deform)
        want = []
        for f in frames:
            scene.frame_set(f)
            want.append([np.array(rider.pose.bones[n].head) for n in deform])
        got, clips = _round_trip(rider, str(tmp_path / f"{clip}.glb"), clip, export_def_bones=True)
        assert got.shape[1] == len(deform), (got.shape, len(deform))
        return np.linalg.norm(got - np.array(want), axis=-1).max(axis=1), clips

    rig, _clips = exported(False)
    off, clips = exported(True)
    worst = int(np.argmax(off - rig))
    assert off[worst] <= rig[worst] + 1e-3, (
        f"frame {frames[worst]}: the glb's clip (of {clips}) is {1000 * off[worst]:.3f} mm off Blender's "
        f"evaluated deform pose, where the rig's own action exports {1000 * rig[worst]:.3f} mm off"
    )
