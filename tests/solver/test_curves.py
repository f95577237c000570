"""A setting is a curve (DESIGN rule 17, issue 45, in part): the stiffnesses may change over a shot,
given per frame in FrameInputs.curves and read by the ticks between frames. A flat curve is the
constant setting, bit for bit; a change acts from its frame on, and does not pop."""

from dataclasses import replace

import numpy as np
import pytest

from addon.solver import InputError, Settings, preset, simulate
from addon.solver.loop import LoopError
from addon.solver.loop import solve as solve_loop
from devkit import synthetic as syn

from .helpers import crash_vehicle

FPS = 24


def _crash():
    body = syn.metarig_rider()
    return body, syn.static_inputs(body, crash_vehicle(FPS))


@pytest.mark.parametrize("sized", [True, False])
def test_a_flat_curve_is_the_constant_setting_bit_for_bit(sized):
    body, inputs = _crash()
    settings = preset("car_passenger", sized_tone=sized, stiffness_arms=0.3, stiffness_spine=0.07)
    F = len(inputs.pose)
    flat = {"stiffness_arms": np.full(F, 0.3), "stiffness_spine": np.full(F, 0.07)}
    a = simulate(body, settings, inputs, FPS)
    b = simulate(body, settings, replace(inputs, curves=flat), FPS)
    for name in ("positions", "pose", "rotation", "location"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_a_stiffness_change_acts_from_its_frame_on_and_does_not_pop():
    """A passenger's arms (hands free) stiffening from 0.08 to 0.6 at frame 25 of the crash:
    every frame before stays within 0.05 mm of the bake without the change, the arms move less
    after it, and no frame-to-frame step of any joint is over 1.5 times the largest without it."""
    body, inputs = _crash()
    settings = preset("car_passenger")
    F = len(inputs.pose)
    curve = np.where(np.arange(F) < 25, 0.08, 0.6)
    base = simulate(body, settings.replace(stiffness_arms=0.08), inputs, FPS)
    got = simulate(body, settings.replace(stiffness_arms=0.08), replace(inputs, curves={"stiffness_arms": curve}), FPS)
    before = np.linalg.norm(got.positions[:24] - base.positions[:24], axis=-1).max()
    assert before <= 5e-5, f"frames before the change moved {before * 1000:.3f} mm"
    hand = body.tail_particle[body.bone_index("hand.L")]

    def off(r):
        rel = syn.relative_to_vehicle(r.positions, inputs.vehicle) - syn.relative_to_vehicle(r.goals, inputs.vehicle)
        return np.linalg.norm(rel[:, hand], axis=-1)

    assert off(got)[30:].max() < 0.8 * off(base)[30:].max(), "the stiffer arms swing as far"
    step = np.linalg.norm(np.diff(got.positions, axis=0), axis=-1).max()
    step0 = np.linalg.norm(np.diff(base.positions, axis=0), axis=-1).max()
    assert step <= 1.5 * step0, f"a step of {step * 1000:.1f} mm against {step0 * 1000:.1f} mm without the change"


@pytest.mark.parametrize(
    "curves, words",
    [
        ({"solver_rate": 60.0}, "cannot change over a shot"),
        ({"stiffness_arms": np.full(3, 0.1)}, "one value a frame"),
        ({"stiffness_arms": 1.5}, "outside its range"),
        ({"stiffness_legs": np.nan}, "outside its range"),
    ],
)
def test_a_bad_curve_is_refused_naming_the_setting(curves, words):
    body, inputs = _crash()
    F = len(inputs.pose)
    curves = {k: (v if isinstance(v, np.ndarray) else np.full(F, v)) for k, v in curves.items()}
    with pytest.raises(InputError, match=words) as e:
        simulate(body, Settings(), replace(inputs, curves=curves), FPS)
    assert next(iter(curves)) in str(e.value)


def test_a_loop_whose_curve_does_not_meet_itself_is_refused():
    """A repeating ride (the vehicle cruising) with the arms' stiffness rising over the range:
    the cycle's seam would jump, so the loop is refused naming the setting; a flat one loops."""
    body = syn.metarig_rider()
    n = 48
    veh = syn.translation_track(np.outer(np.arange(n + 3) / FPS * 10.0, syn.FORWARD))
    inputs = syn.static_inputs(body, veh)
    rising = {"stiffness_arms": np.linspace(0.08, 0.3, n + 3)}
    with pytest.raises(LoopError, match="'stiffness_arms'"):
        solve_loop(body, Settings(), replace(inputs, curves=rising), 0, n, FPS)
    flat = {"stiffness_arms": np.full(n + 3, 0.2)}
    assert solve_loop(body, Settings(), replace(inputs, curves=flat), 0, n, FPS) is not None


# A value off each keyable setting's default, and a shot where it matters: the crash for the
# seated driver (a rolled car for the head level and the sway, a tilted one for gravity).
FLAT = {
    "amount": 0.6,
    "stiffness_pelvis": 0.4,
    "stiffness_spine": 0.07,
    "stiffness_neck_head": 0.06,
    "stiffness_arms": 0.3,
    "stiffness_legs": 0.25,
    "calm_stiffness": 0.5,
    "head_level": 0.7,
    "gravity_scale": 1.5,
    "lateral_sway": 2.0,
    "amount_spine": 0.5,
    "amount_neck_head": 0.5,
    "amount_arms": 0.5,
    "amount_legs": 0.5,
    "hold_hand_l": 0.5,
    "hold_hand_r": 0.0,
    "hold_foot_l": 0.5,
    "hold_foot_r": 0.0,
    "pin_hands": 0.5,
    "pin_feet": 0.5,
    "pin_pelvis": 0.5,
    "lean_into_acceleration": 0.5,
    "balance_reaction_time": 0.1,
    "balance_max_lean": 5.0,
    "balance_limit": 0.5,
}
# The preset a setting is tried with where the driver's does not use it.
PRESET_OF = {n: "truck_bed_standing" for n in ("balance_limit", "balance_max_lean", "balance_reaction_time")}


@pytest.mark.parametrize("name", sorted(FLAT))
def test_every_keyable_setting_as_a_flat_curve_is_the_constant_bit_for_bit(name):
    from addon.solver.settings import KEYABLE

    assert set(FLAT) == set(KEYABLE)
    body, inputs = _crash()
    roll = syn.rotation_y(0.15)  # the car rolled 8.6 degrees: the head level and the sway act
    inputs = replace(inputs, vehicle=inputs.vehicle @ roll, armature=inputs.armature @ roll)
    F = len(inputs.pose)
    kind = PRESET_OF.get(name, "car_driver")
    settings = preset(kind, **{name: FLAT[name]})
    a = simulate(body, settings, inputs, FPS)
    b = simulate(body, settings, replace(inputs, curves={name: np.full(F, FLAT[name])}), FPS)
    for field in ("positions", "pose", "rotation", "location"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    other = simulate(body, preset(kind), inputs, FPS)
    assert not np.array_equal(a.positions, other.positions), f"{name} at {FLAT[name]} changes nothing here"


@pytest.mark.parametrize("name, start, end", [("head_level", 0.0, 1.0), ("gravity_scale", 1.0, 3.0)])
def test_a_keyed_change_of_the_head_level_or_gravity_acts_from_its_frame(name, start, end):
    body, inputs = _crash()
    roll = syn.rotation_y(0.15)
    inputs = replace(inputs, vehicle=inputs.vehicle @ roll, armature=inputs.armature @ roll)
    F = len(inputs.pose)
    curve = np.where(np.arange(F) < 30, start, end)
    settings = preset("car_driver", **{name: start})
    base = simulate(body, settings, inputs, FPS)
    got = simulate(body, settings, replace(inputs, curves={name: curve}), FPS)
    w0, w1 = base.world, got.world
    before = np.abs(w1[:29] - w0[:29]).max()
    assert before <= 5e-5, f"{name}: the frames before the change differ by {before}"
    assert np.abs(w1[32:] - w0[32:]).max() > 1e-3, f"{name}: the change does nothing"


def test_a_flat_amount_curve_is_the_constant_amount_bit_for_bit():
    body, inputs = _crash()
    F = len(inputs.pose)
    for amount in (1.0, 0.4):
        settings = preset("car_driver", amount=amount, head_level=0.5)
        a = simulate(body, settings, inputs, FPS)
        b = simulate(body, settings, replace(inputs, curves={"amount": np.full(F, amount)}), FPS)
        for name in ("positions", "pose", "rotation", "location"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (amount, name)


def test_fading_the_amount_out_in_a_crash_does_not_snap_and_ends_on_the_authored_pose():
    """The amount from 1 to 0 over frames 35 to 41 of the crash (the head thrown forward, on its
    way back): the frames before are the bake's, no frame-to-frame step is over 1.5 times the
    shot's largest, and from frame 41 on every joint is where the authored pose has it (within
    0.01 mm)."""
    from addon.solver.pose import joint_points

    body, inputs = _crash()
    F = len(inputs.pose)
    settings = preset("car_driver", head_level=0.5)
    fade = np.interp(np.arange(F), [35, 41], [1.0, 0.0])
    base = simulate(body, settings, inputs, FPS)
    got = simulate(body, settings, replace(inputs, curves={"amount": fade}), FPS)
    before = np.linalg.norm(got.positions[:34] - base.positions[:34], axis=-1).max()
    assert before <= 5e-5, f"the frames before the fade moved {before * 1000:.3f} mm"
    step = np.linalg.norm(np.diff(got.positions, axis=0), axis=-1).max()
    step0 = np.linalg.norm(np.diff(base.positions, axis=0), axis=-1).max()
    assert step <= 1.5 * step0, f"a step of {step * 1000:.1f} mm against {step0 * 1000:.1f} mm without the fade"
    authored = joint_points(body, inputs.armature[:, None] @ inputs.pose)
    off = np.linalg.norm(got.positions[41:] - authored[41:], axis=-1).max()
    assert off <= 1e-5, f"at amount 0 a joint is {off * 1000:.3f} mm from the authored pose"


@pytest.mark.parametrize(
    "name, start, end",
    [
        ("lean_into_acceleration", 1.0, 0.3),
        ("balance_reaction_time", 0.3, 0.05),
        ("balance_max_lean", 30.0, 3.0),
        ("balance_limit", 2.0, 0.3),
    ],
)
def test_a_keyed_balance_setting_acts_from_its_frame(name, start, end):
    """A standing rider on a bed that brakes from 1 s on: the balance's strength, reaction time,
    lean cap and feet-in-place limit keyed to another value at frame 20 (before the braking)
    leave the frames before it as they were and change the ride after it."""
    body = syn.metarig_rider()
    inputs = syn.static_inputs(body, syn.braking_vehicle(FPS))
    F = len(inputs.pose)
    curve = np.where(np.arange(F) < 20, start, end)
    settings = preset("truck_bed_standing", **{name: start})
    base = simulate(body, settings, inputs, FPS)
    got = simulate(body, settings, replace(inputs, curves={name: curve}), FPS)
    before = np.abs(got.world[:19] - base.world[:19]).max()
    assert before <= 5e-5, f"{name}: the frames before the change differ by {before}"
    assert np.abs(got.world[22:] - base.world[22:]).max() > 1e-3, f"{name}: the change does nothing"
