"""A seamless loop (--loop, "Loop"): the frame range is one cycle of a repeating ride; the bake
is its periodic solution with cyclic keys, so Blender plays it with no step at the seam; a shot
that does not repeat is refused saying what differs, with nothing written."""

import json

import bpy
import numpy as np
import pytest

from addon import cli
from addon.blender import bake as bk
from addon.blender import keys, record
from addon.solver import Settings
from devkit import demo_scene

from .conftest import fresh_scene
from .helpers import relative_to, world_joints

FPS, N = 24, 48  # a 2 s cycle


@pytest.fixture
def road(tmp_path):
    """The braking demo's car re-keyed on a repeating rough road, frames 1-48 one cycle."""
    fresh_scene()
    car, rider = demo_scene.build_braking_scene(fps=FPS, duration=3.0)
    demo_scene.rough_road_cycle(car, FPS, 1, N)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, N
    path = str(tmp_path / "road.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    yield path
    fresh_scene()


def _steps(rider, car, frames, names):
    rel = relative_to(car, frames, world_joints(rider, frames, names))
    return np.linalg.norm(np.diff(rel, axis=0), axis=-1).max(axis=(1, 2))  # (F-1,) largest step a frame


@pytest.mark.parametrize("extra", [(), ("--layer",), ("--reduce", "0.5"), ("--layer", "--reduce", "0.5")])
def test_a_loop_plays_with_no_step_at_its_seam(road, tmp_path, extra):
    out, report = str(tmp_path / "loop.blend"), str(tmp_path / "report.json")
    args = ["bake", road, "--armature", "rider", "--output", out, "--report", report, "--quiet", "--loop", *extra]
    assert cli.run(args) == 0
    r = json.loads(open(report).read())["loop"]
    assert r and 2 <= r["settled_after"] <= r["cycles"], r
    bpy.ops.wm.open_mainfile(filepath=out)
    rider, car = bpy.data.objects["rider"], bpy.data.objects["car"]
    names = ["spine.006", "hand.L", "forearm.R", "spine.003"]
    # Two cycles as Blender plays them: the seam is between frames N and N + 1.
    steps = _steps(rider, car, list(range(1, 2 * N + 1)), names)
    seam, inside = steps[N - 1], np.delete(steps, N - 1).max()
    assert seam <= 1.2 * inside, f"the seam steps {1000 * seam:.2f} mm, the steps inside at most {1000 * inside:.2f}"
    action = rider.animation_data.nla_tracks["Ridealong layer"].strips[0].action if "--layer" in extra else None
    action = action or keys.assigned(rider)[0]
    baked = set(rider.get(record.CHANNELS, {}).keys())
    curves = [  # the rotations every baked bone has written (other curves may be the authored ones, copied)
        fc for fc in keys.fcurves_of(action) if fc.data_path.split('"')[1] in baked and ".rotation_" in fc.data_path
    ]
    assert curves and all(any(m.type == "CYCLES" for m in fc.modifiers) for fc in curves), "a curve is not cyclic"
    for fc in curves:
        k = keys.curve_keys(fc)
        assert k[0, 0] == 1 and k[-1, 0] == N + 1, (fc.data_path, k[0, 0], k[-1, 0])
        assert abs(k[0, 1] - k[-1, 1]) < 1e-6, f"{fc.data_path}[{fc.array_index}]: the last key does not close"


def test_a_plain_bake_of_the_cycle_pops_at_the_seam(road, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=road)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    bk.bake(scene, [bk.Rider(rider, car, Settings())], 1, N)
    rel = relative_to(car, list(range(1, N + 1)), world_joints(rider, list(range(1, N + 1)), ["spine.006"]))
    inside = np.linalg.norm(np.diff(rel, axis=0), axis=-1).max()
    pop = np.linalg.norm(rel[-1] - rel[0])
    assert pop > 1.5 * inside, f"no pop to show: {1000 * pop:.2f} mm against {1000 * inside:.2f} mm"


def test_a_shot_that_does_not_repeat_is_refused_and_nothing_is_written(demo_file, tmp_path):
    out = tmp_path / "x.blend"
    code = cli.run(["bake", demo_file, "--armature", "rider", "--output", str(out), "--frames", "1:48", "--loop"])
    assert code == 2 and not out.exists()
    bpy.ops.wm.open_mainfile(filepath=demo_file)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    before = {a.name for a in bpy.data.actions}
    with pytest.raises(bk.BakeError, match="does not loop: the vehicle's (velocity|acceleration) differs by"):
        bk.bake(scene, [bk.Rider(rider, car, Settings(), loop=True)], 1, 48)
    assert {a.name for a in bpy.data.actions} == before and keys.assigned(rider)[0].name == "rider_seated"


def test_the_preview_shows_the_loop_and_refuses_a_shot_that_does_not_repeat(registered, road, demo_file):
    from addon.blender import preview

    bpy.ops.wm.open_mainfile(filepath=road)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    rider.ridealong.vehicle = car
    rider.ridealong.bake_loop = True
    preview.enable(rider, scene)
    preview.work()
    assert preview.get(rider).phase == "showing", preview.get(rider).status()
    frames = list(range(1, N + 1))
    shown = world_joints(rider, frames, ["spine.006", "hand.L"])
    preview.disable(rider)
    bk.bake(scene, [bk.Rider(rider, car, Settings(), loop=True)], 1, N)
    assert np.abs(world_joints(rider, frames, ["spine.006", "hand.L"]) - shown).max() < 1e-3, "not the loop"
    bpy.ops.wm.open_mainfile(filepath=demo_file)
    rider, car, scene = bpy.data.objects["rider"], bpy.data.objects["car"], bpy.context.scene
    rider.ridealong.vehicle = car
    rider.ridealong.bake_loop = True
    scene.frame_end = 48
    preview.enable(rider, scene)
    preview.work()
    p = preview.get(rider)
    assert p.error and "does not loop" in p.error, (p.phase, p.error)
    preview.disable(rider)
