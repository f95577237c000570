"""The envelopes of issue 14 through the whole bake: the braking demo shot built at 60 fps
(8 m/s^2 from 15 m/s), baked in Blender, the head read back from the baked file."""

import bpy
import numpy as np
import plausibility as pl
import pytest

from addon.blender import bake as bk
from addon.solver import preset
from devkit import demo_scene

from .helpers import relative_to, world_joints


@pytest.mark.parametrize("name", ["car_driver", "car_driver_belted"])
def test_a_baked_braking_at_60_fps_stays_inside_the_envelopes(fresh, name):
    fps = 60
    car, rider = demo_scene.build_braking_scene(fps=fps, v0=pl.V_BRAKE, decel=pl.DECEL, t_brake=pl.T_ONSET)
    scene = bpy.context.scene
    frames = np.arange(scene.frame_start, scene.frame_end + 1)
    before = relative_to(car, frames, world_joints(rider, frames, ["spine.006"]))[:, 0, 1]
    bk.bake(scene, bk.Rider(rider, car, preset(name)))
    after = relative_to(car, frames, world_joints(rider, frames, ["spine.006"]))[:, 0, 1]
    forward = (after - before) @ np.array([0.0, -1.0, 0.0])  # the car drives toward -Y
    t = (frames - frames[0]) / fps
    f = pl.figures(t, forward, pl.T_ONSET, pl.T_ONSET + pl.V_BRAKE / pl.DECEL)
    missed = pl.check("braking", f)
    assert not missed, f"{name}: {missed} ({f})"
