"""The amount (Settings.amount): the secondary motion scaled inside the solve, where the bone
lengths and contacts are restored, so that 0 gives the authored pose, a half gives about half the
head's excursion, and the contacts hold at every amount."""

import numpy as np
import pytest

from addon.solver import Settings, pose
from devkit import synthetic as syn

from .helpers import body_and_bones, crash_vehicle, run


def _peak(result, vehicle, particle):
    """The farthest the particle gets from its goal in the vehicle's frame, metres."""
    sim = syn.relative_to_vehicle(result.positions, vehicle)[:, particle]
    goal = syn.relative_to_vehicle(result.goals, vehicle)[:, particle]
    return float(np.linalg.norm(sim - goal, axis=-1).max())


@pytest.mark.parametrize("kind", ["metarig", "mixamo"])
def test_amount_zero_is_the_authored_pose_and_a_half_is_half_the_head(kind):
    body, head, _chest = body_and_bones(kind)
    fps = 60.0
    vehicle = crash_vehicle(fps)
    inputs = syn.static_inputs(body, vehicle)
    base = Settings(head_level=0.5, lean_into_acceleration=0.3)
    full = run(body, vehicle, fps, base, inputs)
    half = run(body, vehicle, fps, Settings(**{**base.__dict__, "amount": 0.5}), inputs)
    none = run(body, vehicle, fps, Settings(**{**base.__dict__, "amount": 0.0}), inputs)
    authored = pose.joint_points(body, inputs.armature[:, None] @ inputs.pose)
    off = np.linalg.norm(none.positions - authored, axis=-1).max()
    assert off < 1e-9, f"amount 0 moved a joint {off} m off the authored pose"
    ratio = _peak(half, vehicle, head) / _peak(full, vehicle, head)
    assert 0.45 <= ratio <= 0.55, f"a half amount gave {ratio:.3f} of the head's peak"
    assert _peak(full, vehicle, head) > 0.05, "the crash hardly moved the head"
    for r in (full, half, none):
        assert r.stats.max_contact_error < 1e-3, f"a contact is {r.stats.max_contact_error} m off"


def test_amount_one_is_the_default_bit_for_bit():
    body, _h, _c = body_and_bones("metarig")
    vehicle = crash_vehicle(24.0)
    a = run(body, vehicle, 24.0, Settings())
    b = run(body, vehicle, 24.0, Settings(amount=1.0))
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.rotation, b.rotation)


def test_amount_outside_zero_to_one_is_refused():
    from addon.solver.errors import SettingsError

    with pytest.raises(SettingsError, match="amount"):
        Settings(amount=1.5)
