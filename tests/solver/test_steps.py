"""simulate_steps (the live preview's way: short steps) run to its end is simulate, bit for bit,
whatever the size of its pose-out steps (simulate itself takes bigger ones)."""

import numpy as np
import pytest

from addon.solver import Settings, simulate
from addon.solver.steps import drain
from addon.solver.timeline import simulate_steps
from devkit import synthetic as syn


@pytest.mark.parametrize("scale", [1.0, 0.01])
def test_the_steps_give_the_result_of_simulate_whatever_their_size(scale):
    body = syn.metarig_rider()
    fps = 24.0
    t = np.arange(70) / fps
    vehicle = syn.translation_track(np.outer(8.0 * t + 8.0 * np.sin(3 * t), syn.FORWARD))
    inputs = syn.static_inputs(body, vehicle)
    if scale != 1.0:  # an FBX's armature in centimetres: the solver works in metres inside
        body = body.scaled(1.0 / scale)
        arm = inputs.armature.copy()
        arm[:, :3, :3] *= scale
        pose = inputs.pose.copy()
        pose[..., :3, 3] /= scale
        inputs = type(inputs)(inputs.vehicle, arm, pose, inputs.user_force, inputs.colliders)
    settings = Settings(head_level=0.6, preroll_frames=5)
    whole = simulate(body, settings, inputs, fps)
    for block in (1, 3, 8, 300):
        steps = drain(simulate_steps(body, settings, inputs, fps, pose_block=block))
        for name in ("pose", "rotation", "location", "scale", "positions"):
            np.testing.assert_array_equal(getattr(steps, name), getattr(whole, name), err_msg=f"{name}, block {block}")
