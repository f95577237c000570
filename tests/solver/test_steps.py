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


@pytest.mark.parametrize("damping", [0.0, 0.6])
def test_the_tick_loop_gives_the_same_result_whatever_its_block(monkeypatch, damping):
    """The tick loop makes its inputs (the strain limiter's rows, the step's terms) a block of
    ticks at once; blocks of 7 ticks (a block boundary every few frames, the goals at the start
    of each block's first tick carried over) give the result of one block, bit for bit, with the
    talk's damping and with recovery_damping."""
    from addon.solver import timeline

    body = syn.metarig_rider()
    fps = 24.0
    t = np.arange(60) / fps
    vehicle = syn.translation_track(np.outer(8.0 * t + 8.0 * np.sin(3 * t), syn.FORWARD))
    inputs = syn.static_inputs(body, vehicle)
    settings = Settings(recovery_damping=damping, user_force_y=40.0)
    whole = simulate(body, settings, inputs, fps)
    assert whole.stats.ticks > 7
    monkeypatch.setattr(timeline, "_BLOCK", 7)
    blocks = simulate(body, settings, inputs, fps)
    for name in ("rotation", "location", "positions"):
        np.testing.assert_array_equal(getattr(blocks, name), getattr(whole, name), err_msg=name)
    assert np.abs(whole.positions - whole.goals).max() > 1e-3  # the body did move off its goals
